#pragma once
// Multi-scale deformable attention core (Deformable-DETR / DINO MSDeformAttn, docs/attention.md),
// everything after the four projections, fused in one pass per query:
//   a[m, l*P+p]  = softmax over the L*P logits of head m
//   loc[m,l,p]   = ref_l.xy + off[m,l,p] / (W_l, H_l)                  (ref_dim 2)
//                = ref_l.xy + off[m,l,p] / P * ref_l.wh * 0.5          (ref_dim 4, boxes cx,cy,w,h)
//   out[q, m*Dh + t] = sum_{l,p} a[m,l,p] * bilinear(value_l[:, m*Dh + t], loc[m,l,p])
// bilinear = grid_sample(align_corners=False, zeros): w_im = loc_x*W - 0.5, h_im = loc_y*H - 0.5;
// skipped unless -1 < h_im < H and -1 < w_im < W; taps outside the map contribute 0.
// Layouts (floats; tokens of batch b are rows b*sb + i*st, see MsdaShape):
//   value  [B, N, M*Dh] token-major, levels concatenated (level l rows start[l] .. start[l]+H_l*W_l,
//          row-major within the level), already value_proj'ed and padding-zeroed
//   ref    [B, Lq, L, ref_dim]   offsets [B, Lq, M*L*P*2] index ((m*L + l)*P + p)*2 + xy (x first)
//   logits [B, Lq, M*L*P]        out [B, Lq, M*Dh]
// One query row per work item, fixed order: bit-identical for any thread count.
#include <cstdint>

namespace p3d {

struct MsdaLevels {
    static constexpr int kMax = 8;
    int n = 0;
    int64_t h[kMax] = {}, w[kMax] = {}, start[kMax] = {};
    // From (H, W) pairs; start is the exclusive cumulative sum of H*W.
    static MsdaLevels from_hw(const int64_t* hw, int n_levels);
    int64_t tokens() const { return n ? start[n - 1] + h[n - 1] * w[n - 1] : 0; }
};

struct MsdaShape {
    int64_t batch = 1, lq = 0, heads = 8, points = 4, dh = 32;
    int ref_dim = 2;  // 2: (x, y) points; 4: (cx, cy, w, h) boxes
    // Query-side rows (ref, offsets, logits, out) and value rows: row of (b, i) = b*sb + i*st, in
    // units of the tensor's row length. batch-first: sb = L, st = 1; sequence-first: sb = 1, st = B.
    int64_t q_sb = 0, q_st = 1, v_sb = 0, v_st = 1;
};

void ms_deform_attn_f32(const MsdaShape& s, const MsdaLevels& lv, const float* value, const float* ref,
                        const float* offsets, const float* logits, float* out);
void ms_deform_attn_f32_ref(const MsdaShape& s, const MsdaLevels& lv, const float* value, const float* ref,
                            const float* offsets, const float* logits, float* out);
// The plain twin of ms_deform_attn_f32's vector tap passes and gather: the same sampling with the
// scalar tap pass and one fma chain per channel; the vector paths promise its bits (docs/arm.md).
void ms_deform_attn_f32_plain(const MsdaShape& s, const MsdaLevels& lv, const float* value, const float* ref,
                              const float* offsets, const float* logits, float* out);
// The same with the value tensor in bfloat16 (bits; `--precision bf16`: half the bytes that the
// gathers move): each value widened exactly to fp32, then ms_deform_attn_f32's arithmetic, so the
// result equals ms_deform_attn_f32 on the widened values bit for bit. _plain: its plain twin.
void ms_deform_attn_bf16v(const MsdaShape& s, const MsdaLevels& lv, const uint16_t* value, const float* ref,
                          const float* offsets, const float* logits, float* out);
void ms_deform_attn_bf16v_plain(const MsdaShape& s, const MsdaLevels& lv, const uint16_t* value, const float* ref,
                                const float* offsets, const float* logits, float* out);

}  // namespace p3d
