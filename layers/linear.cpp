#include "layers/linear.h"

#include <algorithm>

#include "engine/kernels/gemm_bf16.h"
#include "engine/parallel.h"
#include "layers/precision.h"

namespace p3d {

void Linear::load_raw(const float* wt, const float* b, int64_t in_, int64_t out_, Act a, Precision prec) {
    P3D_CHECK(in_ > 0 && out_ > 0, "linear: bad size in=", in_, " out=", out_);
    in = in_;
    out = out_;
    act = a;
    // nn.Linear computes x W^T, W [out, in]: B = W^T is W read transposed (ldb = in).
    if (prec == Precision::fp16fma) {
        check_precision(prec);  // throws unless P3D_HAVE_GEMM_F16
#ifdef P3D_HAVE_GEMM_F16
        w = PackedB{};
        wh = gemm_pack_b_h(in, out, wt, in, /*trans_b=*/true);
#endif
    } else {
        w = pack_gemm_weights(prec, in, out, wt, in, /*trans_b=*/true);
#ifdef P3D_HAVE_GEMM_F16
        wh = PackedBH{};
#endif
    }
    bias = Tensor::zeros({out});
    if (b) bias.copy_from(Tensor::view(b, {out}));
}

void Linear::load(WeightStore& ws, const std::string& prefix, int64_t in_, int64_t out_, bool has_bias, Act a) {
    P3D_CHECK(in_ > 0 && out_ > 0, prefix, ": bad linear size in=", in_, " out=", out_);
    Tensor wt = ws.get(prefix + ".weight", {out_, in_});
    Tensor b;
    if (has_bias) b = ws.get(prefix + ".bias", {out_});
    load_raw(wt.data(), has_bias ? b.data() : nullptr, in_, out_, a, ws.precision);
}

void Linear::forward_rows(int64_t m, const float* x, int64_t lda, float* y, int64_t ldy) const {
    if (m <= 0) return;
#ifdef P3D_HAVE_GEMM_F16
    if (wh.N > 0) {  // fp16fma
        gemm_f16_packed(m, x, lda, wh, bias.data(), act, y, ldy);
        return;
    }
#endif
    gemm_f32_packed(m, x, lda, w, bias.data(), act, y, ldy);
}

Tensor Linear::forward(const Tensor& x, Ctx& ctx) const {
    P3D_CHECK(x.ndim() >= 1 && x.dim(-1) == in, "linear expects [..., ", in, "], got ", x.shape().to_string());
    Shape s = x.shape();
    s.d[s.nd - 1] = out;
    Tensor y = ctx.arena.alloc(s);
    forward_rows(x.numel() / in, x.data(), in, y.data(), out);
    return y;
}

Tensor feed_forward(const Linear& up, const Linear& down, const Tensor& x, Ctx& ctx) {
    P3D_CHECK(x.ndim() >= 1 && x.dim(-1) == up.in, "feed_forward expects [..., ", up.in, "], got ", x.shape().to_string());
    P3D_CHECK(down.in == up.out, "feed_forward: hidden size ", up.out, " vs ", down.in);
    constexpr int64_t R = 112;  // 8 micro-panels of 14 rows
    const int64_t rows = x.numel() / up.in, nt = num_threads();
    if (rows < 8 * R * nt) return down.forward(up.forward(x, ctx), ctx);  // too few blocks to balance
    if (ffn_bf16_fits(up.w, down.w)) {  // --precision bf16: the hidden rows as bf16 pairs
        Shape s = x.shape();
        s.d[s.nd - 1] = down.out;
        Tensor y = ctx.arena.alloc(s);
        const int64_t words = ffn_bf16_scratch(R, up.w);
        Tensor h = ctx.arena.alloc({nt * words});  // 32-bit words, before the region
        parallel_for_dynamic((rows + R - 1) / R, [&](int64_t b) {
            const int64_t r0 = b * R, m = std::min(R, rows - r0);
            uint32_t* sc = reinterpret_cast<uint32_t*>(h.data()) + thread_index() * words;
            ffn_bf16_rows(m, x.data() + r0 * up.in, up.in, up.w, up.bias.data(), up.act, down.w, down.bias.data(),
                          down.act, y.data() + r0 * down.out, down.out, sc);
        });
        return y;
    }
    const int64_t hs = gemm_unaliased_ld(up.out);  // `down` then reads the hidden rows in place
    Shape s = x.shape();
    s.d[s.nd - 1] = down.out;
    Tensor y = ctx.arena.alloc(s);
    Tensor h = ctx.arena.alloc({nt * R * hs});  // before the region: the arena is not thread-safe
    parallel_for_dynamic((rows + R - 1) / R, [&](int64_t b) {
        const int64_t r0 = b * R, m = std::min(R, rows - r0);
        float* hb = h.data() + thread_index() * R * hs;
        up.forward_rows(m, x.data() + r0 * up.in, up.in, hb, hs);  // serial inside the region
        down.forward_rows(m, hb, hs, y.data() + r0 * down.out, down.out);
    });
    return y;
}

}  // namespace p3d
