// ViT backbone + SimpleFeaturePyramid (vit.h): loading, the token trunk and the pyramid.
#include "pro3d/models/dino/vit.h"

#include <algorithm>
#include <cmath>

#include "engine/check.h"
#include "engine/kernels/activations.h"
#include "engine/kernels/gemm.h"
#include "engine/kernels/select.h"
#include "engine/kernels/softmax.h"
#include "engine/parallel.h"
#include "layers/eltwise.h"
#include "layers/pool.h"

namespace p3d::dino {

namespace {

// PyTorch's cubic convolution weights (A = -0.75) for fractional offset t: taps at -1, 0, 1, 2.
template <class T>
void cubic_weights(T t, T* w) {
    const T A = (T)-0.75;
    auto c1 = [&](T x) { return ((A + 2) * x - (A + 3)) * x * x + 1; };
    auto c2 = [&](T x) { return ((A * x - 5 * A) * x + 8 * A) * x - 4 * A; };
    w[0] = c2(t + 1);
    w[1] = c1(t);
    w[2] = c1(1 - t);
    w[3] = c2(2 - t);
}

// Source index floor and fraction of output o for in -> n (align_corners=False, not clamped).
template <class T>
int64_t cubic_src(int64_t in, int64_t n, int64_t o, T& frac) {
    const T scale = (T)in / (T)n;
    const T s = scale * ((T)o + (T)0.5) - (T)0.5;
    const T f = std::floor(s);
    frac = s - f;
    return (int64_t)f;
}

inline int64_t clampi(int64_t v, int64_t hi) { return v < 0 ? 0 : (v > hi ? hi : v); }

Conv2dGeom geom(int cin, int cout, int k, int s, int p) {
    Conv2dGeom g;
    g.cin = cin;
    g.cout = cout;
    g.kh = g.kw = k;
    g.sh = g.sw = s;
    g.ph = g.pw = p;
    return g;
}

ConvT2dGeom up_geom(int cin, int cout) {
    ConvT2dGeom g;
    g.cin = cin;
    g.cout = cout;
    g.kh = g.kw = 2;
    g.sh = g.sw = 2;
    return g;
}

// LayerNorm over the channels of x [1, C, H, W] (detectron2's channels-first LayerNorm).
Tensor channel_ln(const LayerNorm& ln, const Tensor& x, Ctx& ctx) {
    const int64_t C = x.dim(1), hw = x.dim(2) * x.dim(3);
    Tensor t = ctx.arena.alloc({hw, C});
    transpose_f32(C, hw, x.data(), t.data());
    ln.forward_rows_inplace(hw, t.data());
    Tensor y = ctx.arena.alloc(x.shape());
    transpose_f32(hw, C, t.data(), y.data());
    return y;
}

// x += y (same shape), rows in parallel.
void add_inplace(Tensor& x, const Tensor& y) {
    float* a = x.data();
    const float* b = y.data();
    parallel_for_range(x.numel(), 1 << 14, [&](int64_t s, int64_t e) {
        for (int64_t i = s; i < e; ++i) a[i] += b[i];
    });
}

// Global multi-head self-attention on packed rows qkv [T, 3D] ([q | k | v], heads head-major):
// o[i, h] = softmax_j(<q_i,h * scale, k_j,h>) v_j,h, per head and block of kRows queries as two
// GEMMs (scores [rows, T] in `s`, row stride ls) around a row softmax. q is scaled in place first
// (the reference's (q * dh^-1/2) @ k^T). Each output element comes from one GEMM call with a fixed
// k order: bit-identical for any thread count.
constexpr int64_t kRows = 512;
void global_attention(int64_t T, int64_t D, int64_t heads, float* qkv, float* o, float* s, int64_t ls) {
    const int64_t dh = D / heads, ld = 3 * D;
    const float scale = (float)(1.0 / std::sqrt((double)dh));
    parallel_for_range(T, 64, [&](int64_t r0, int64_t r1) {
        for (int64_t r = r0; r < r1; ++r)
            for (int64_t c = 0; c < D; ++c) qkv[r * ld + c] *= scale;
    });
    for (int64_t h = 0; h < heads; ++h) {
        const float* q = qkv + h * dh;
        const float* k = qkv + D + h * dh;
        const float* v = qkv + 2 * D + h * dh;
        for (int64_t i0 = 0; i0 < T; i0 += kRows) {
            const int64_t m = std::min(kRows, T - i0);
            gemm_f32(m, T, dh, q + i0 * ld, ld, false, k, ld, true, 0.f, s, ls);
            parallel_for_range(m, 8, [&](int64_t a, int64_t b) {
                for (int64_t r = a; r < b; ++r) softmax_row_inplace_f32(T, s + r * ls);
            });
            gemm_f32(m, dh, T, s, ls, false, v, ld, false, 0.f, o + i0 * D + h * dh, D);
        }
    }
}

}  // namespace

void pos_bicubic_f32(int64_t G, int64_t D, const float* table, int64_t gh, int64_t gw, float* out) {
    parallel_for(gh, [&](int64_t oy) {
        float ty, wy[4];
        const int64_t iy = cubic_src<float>(G, gh, oy, ty);
        cubic_weights(ty, wy);
        for (int64_t ox = 0; ox < gw; ++ox) {
            float tx, wx[4];
            const int64_t ix = cubic_src<float>(G, gw, ox, tx);
            cubic_weights(tx, wx);
            float* o = out + (oy * gw + ox) * D;
            for (int64_t c = 0; c < D; ++c) o[c] = 0.f;
            for (int k = 0; k < 4; ++k) {
                const int64_t r = clampi(iy - 1 + k, G - 1);
                const float* p0 = table + (r * G + clampi(ix - 1, G - 1)) * D;
                const float* p1 = table + (r * G + clampi(ix, G - 1)) * D;
                const float* p2 = table + (r * G + clampi(ix + 1, G - 1)) * D;
                const float* p3 = table + (r * G + clampi(ix + 2, G - 1)) * D;
                for (int64_t c = 0; c < D; ++c)
                    o[c] += wy[k] * (wx[0] * p0[c] + wx[1] * p1[c] + wx[2] * p2[c] + wx[3] * p3[c]);
            }
        }
    });
}

void pos_bicubic_f32_ref(int64_t G, int64_t D, const float* table, int64_t gh, int64_t gw, float* out) {
    for (int64_t oy = 0; oy < gh; ++oy)
        for (int64_t ox = 0; ox < gw; ++ox) {
            double ty, tx, wy[4], wx[4];
            const int64_t iy = cubic_src<double>(G, gh, oy, ty), ix = cubic_src<double>(G, gw, ox, tx);
            cubic_weights(ty, wy);
            cubic_weights(tx, wx);
            for (int64_t c = 0; c < D; ++c) {
                double s = 0;
                for (int a = 0; a < 4; ++a)
                    for (int b = 0; b < 4; ++b)
                        s += wy[a] * wx[b] * table[(clampi(iy - 1 + a, G - 1) * G + clampi(ix - 1 + b, G - 1)) * D + c];
                out[(oy * gw + ox) * D + c] = (float)s;
            }
        }
}

void VitBackbone::load(WeightStore& ws, const std::string& prefix, const VitConfig& c) {
    cfg = c;
    const int D = c.dim, G = c.pretrain_grid, C = c.sfp_channels;
    const std::string n = prefix + ".net";
    patch_embed.load(ws, n + ".patch_embed.proj", geom(3, D, c.patch, c.patch, 0), true);
    pos_embed = ws.get(n + ".pos_embed", {1, 1 + (int64_t)G * G, D}).reshape({1 + (int64_t)G * G, D});
    cls_token = c.use_cls_token ? ws.get(n + ".cls_token", {1, 1, D}).reshape({D}) : Tensor();
    blocks.assign((size_t)c.depth, VitBlock{});
    for (int i = 0; i < c.depth; ++i) {
        const std::string p = n + ".blocks." + std::to_string(i);
        VitBlock& b = blocks[(size_t)i];
        b.norm1.load(ws, p + ".norm1", D, 1e-6f);
        b.qkv.load(ws, p + ".attn.qkv", D, 3 * D, true);
        b.proj.load(ws, p + ".attn.proj", D, D, true);
        b.norm2.load(ws, p + ".norm2", D, 1e-6f);
        b.fc1.load(ws, p + ".mlp.fc1", D, c.mlp_dim, true);
        b.fc2.load(ws, p + ".mlp.fc2", c.mlp_dim, D, true);
    }
    if (c.final_norm) norm.load(ws, n + ".norm", D, 1e-6f);
    sfp.assign(c.scale_factors.size(), SfpBranch{});
    for (size_t i = 0; i < sfp.size(); ++i) {
        SfpBranch& b = sfp[i];
        b.scale = c.scale_factors[i];
        b.stage = (int)std::lround(std::log2((double)c.patch / b.scale));
        const std::string p = prefix + ".simfp_" + std::to_string(b.stage) + ".";
        int j = 0, od = D;
        if (b.scale == 4.f) {
            b.up1.load(ws, p + "0", up_geom(D, D / 2), true);
            b.up_ln.load(ws, p + "1", D / 2, 1e-6f);
            b.up2.load(ws, p + "3", up_geom(D / 2, D / 4), true);
            j = 4;
            od = D / 4;
        } else if (b.scale == 2.f) {
            b.up1.load(ws, p + "0", up_geom(D, D / 2), true);
            j = 1;
            od = D / 2;
        } else if (b.scale == 0.5f) {
            j = 1;  // simfp_{s}.0 is the max-pool (no weights)
        }
        b.c1.load(ws, p + std::to_string(j), geom(od, C, 1, 1, 0), false);
        b.ln1.load(ws, p + std::to_string(j) + ".norm", C, 1e-6f);
        b.c3.load(ws, p + std::to_string(j + 1), geom(C, C, 3, 1, 1), false);
        b.ln3.load(ws, p + std::to_string(j + 1) + ".norm", C, 1e-6f);
    }
}

void VitBackbone::forward(const Tensor& x, Ctx& ctx, Tensor* out, std::map<std::string, Tensor>* taps) const {
    P3D_CHECK(x.ndim() == 4 && x.dim(0) == 1 && x.dim(1) == 3, "ViT expects one image [1, 3, H, W], got ",
              x.shape().to_string());
    const int64_t H = x.dim(2), W = x.dim(3), p = cfg.patch, D = cfg.dim, G = cfg.pretrain_grid;
    if (H % p || W % p)
        throw_input("image of ", H, "x", W, " (network input) is not a multiple of the ViT patch size ", p,
                    " in both sides (set resize_short / resize_max so that it is)");
    const int64_t gh = H / p, gw = W / p, N = gh * gw, cls = cfg.use_cls_token ? 1 : 0, T = N + cls;
    Tensor tok = ctx.arena.alloc({T, D});
    {
        auto t = ctx.prof.scope("dino.vit.embed");
        Tensor f = patch_embed.forward(x, ctx);  // [1, D, gh, gw]
        transpose_f32(D, N, f.data(), tok.data() + cls * D);
        Tensor pos;
        if (gh == G && gw == G) {
            pos = Tensor::view(pos_embed.data() + D, {N, D});
        } else {
            pos = ctx.arena.alloc({N, D});
            pos_bicubic_f32(G, D, pos_embed.data() + D, gh, gw, pos.data());
        }
        Tensor body = Tensor::view(tok.data() + cls * D, {N, D});
        add_inplace(body, pos);
        if (cls)
            for (int64_t c = 0; c < D; ++c) tok.data()[c] = cls_token.data()[c] + pos_embed.data()[c];
        if (taps) (*taps)["vit_pos"] = pos.clone().reshape({1, N, D});
    }
    const int64_t ls = gemm_unaliased_ld(T);
    Tensor scores = ctx.arena.alloc({std::min(kRows, T) * ls});  // one query block's scores
    for (const VitBlock& b : blocks) {
        {
            auto t = ctx.prof.scope("dino.vit.attn");
            Tensor qkv = b.qkv.forward(b.norm1.forward(tok, ctx), ctx);  // [T, 3D]
            Tensor o = ctx.arena.alloc({T, D});
            global_attention(T, D, cfg.heads, qkv.data(), o.data(), scores.data(), ls);
            qkv = Tensor();
            add_inplace(tok, b.proj.forward(o, ctx));
        }
        {
            auto t = ctx.prof.scope("dino.vit.mlp");
            Tensor h = b.fc1.forward(b.norm2.forward(tok, ctx), ctx);
            gelu_f32(h.numel(), h.data(), h.data());
            add_inplace(tok, b.fc2.forward(h, ctx));
        }
    }
    if (cfg.final_norm) norm.forward_rows_inplace(T, tok.data());
    Tensor feat = ctx.arena.alloc({1, D, gh, gw});
    transpose_f32(N, D, tok.data() + cls * D, feat.data());
    tok = Tensor();
    scores = Tensor();
    if (taps) (*taps)["vit_out"] = feat;
    auto t = ctx.prof.scope("dino.vit.pyramid");
    for (size_t i = 0; i < sfp.size(); ++i) {
        const SfpBranch& b = sfp[i];
        Tensor y = feat;
        if (b.scale == 4.f) {
            y = channel_ln(b.up_ln, b.up1.forward(feat, ctx), ctx);
            gelu_f32(y.numel(), y.data(), y.data());
            y = b.up2.forward(y, ctx);
        } else if (b.scale == 2.f) {
            y = b.up1.forward(feat, ctx);
        } else if (b.scale == 0.5f) {
            y = MaxPool2d::make(2, 2).forward(feat, ctx);
        }
        y = channel_ln(b.ln1, b.c1.forward(y, ctx), ctx);
        out[i] = channel_ln(b.ln3, b.c3.forward(y, ctx), ctx);
    }
    if (cfg.top_maxpool) out[sfp.size()] = MaxPool2d::make(1, 2).forward(out[sfp.size() - 1], ctx);
}

}  // namespace p3d::dino
