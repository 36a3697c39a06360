// Positional encodings. Arithmetic follows the PyTorch reference op by op in float32 (cumsum,
// divide, multiply by the scale, divide by T^(2 floor(k/2) / F), sin/cos) so that the results
// agree to float rounding.
#include "layers/pos_embed.h"

#include <cmath>

#include "engine/parallel.h"

namespace p3d {

namespace {
constexpr float kTwoPi = 6.283185307179586f;

// dim_t[k] = T^(2 floor(k/2) / F), k < F (kept on the stack: F <= 1024).
constexpr int64_t kMaxFeats = 1024;
void dim_t(float T, int64_t F, float* out) {
    for (int64_t k = 0; k < F; ++k) out[k] = std::pow(T, (float)(2 * (k / 2)) / (float)F);
}
// out[k] = (k even ? sin : cos)(v / dt[k]), the interleaved layout
inline void interleaved(float v, const float* dt, int64_t F, float* out, int64_t stride) {
    for (int64_t k = 0; k < F; ++k) {
        const float a = v / dt[k];
        out[k * stride] = (k & 1) ? std::cos(a) : std::sin(a);
    }
}
}  // namespace

SinePosEmbed SinePosEmbed::dino() { return SinePosEmbed{}; }

SinePosEmbed SinePosEmbed::deformable() {
    SinePosEmbed p;
    p.temperature_h = p.temperature_w = 10000.f;
    p.offset = 0.5f;
    return p;
}

Tensor SinePosEmbed::forward(const Tensor* mask, int64_t b, int64_t h, int64_t w, Ctx& ctx) const {
    P3D_CHECK(num_feats > 0 && num_feats % 2 == 0 && num_feats <= kMaxFeats, "sine positional encoding: num_feats ",
              num_feats, " (even, <= ", kMaxFeats, ")");
    if (mask) {
        P3D_CHECK(mask->ndim() == 3, "sine positional encoding: mask ", mask->shape().to_string(),
                  ", expected [B, H, W]");
        b = mask->dim(0);
        h = mask->dim(1);
        w = mask->dim(2);
    }
    const int64_t F = num_feats, hw = h * w;
    Tensor out = ctx.arena.alloc({b, 2 * F, h, w});
    if (b * hw == 0) return out;
    // y/x embeddings: cumulative sums of the valid (not padded) indicator along H and along W.
    Tensor ye = ctx.arena.alloc({b, h, w}), xe = ctx.arena.alloc({b, h, w}), yl = ctx.arena.alloc({w});
    for (int64_t n = 0; n < b; ++n) {
        const float* m = mask ? mask->data() + n * hw : nullptr;
        float* y = ye.data() + n * hw;
        float* x = xe.data() + n * hw;
        for (int64_t i = 0; i < h; ++i)
            for (int64_t j = 0; j < w; ++j) {
                const float valid = m && m[i * w + j] != 0.f ? 0.f : 1.f;
                y[i * w + j] = (i ? y[(i - 1) * w + j] : 0.f) + valid;
                x[i * w + j] = (j ? x[i * w + j - 1] : 0.f) + valid;
            }
        if (normalize) {
            // The normaliser is the un-offset value of the last row / column (the valid count).
            float* last_row = yl.data();
            for (int64_t j = 0; j < w; ++j) last_row[j] = y[(h - 1) * w + j];
            for (int64_t i = 0; i < h; ++i)
                for (int64_t j = 0; j < w; ++j) y[i * w + j] = (y[i * w + j] - offset) / (last_row[j] + eps) * scale;
            for (int64_t i = 0; i < h; ++i) {
                const float last = x[i * w + w - 1];
                for (int64_t j = 0; j < w; ++j) x[i * w + j] = (x[i * w + j] - offset) / (last + eps) * scale;
            }
        }
    }
    float dth[kMaxFeats], dtw[kMaxFeats];
    dim_t(temperature_h, F, dth);
    dim_t(temperature_w, F, dtw);
    parallel_for(b * h, [&](int64_t nr) {
        const int64_t n = nr / h, i = nr % h;
        float* o = out.data() + n * 2 * F * hw + i * w;
        for (int64_t j = 0; j < w; ++j) {
            interleaved(ye.data()[n * hw + i * w + j], dth, F, o + j, hw);
            interleaved(xe.data()[n * hw + i * w + j], dtw, F, o + F * hw + j, hw);
        }
    });
    return out;
}

Tensor query_sine_embed(const Tensor& pos, Ctx& ctx, int64_t num_feats, float temperature) {
    P3D_CHECK(pos.ndim() >= 1 && (pos.dim(-1) == 2 || pos.dim(-1) == 4), "query sine embedding: ",
              pos.shape().to_string(), ", expected [..., 2] or [..., 4]");
    P3D_CHECK(num_feats > 0 && num_feats <= kMaxFeats, "query sine embedding: num_feats ", num_feats);
    const int64_t r = pos.dim(-1), rows = pos.numel() / r, F = num_feats;
    Shape s = pos.shape();
    s.d[s.nd - 1] = r * F;
    Tensor out = ctx.arena.alloc(s);
    float dt[kMaxFeats];
    dim_t(temperature, F, dt);
    // output block order: y, x, then w, h
    static constexpr int kOrder[4] = {1, 0, 2, 3};
    parallel_for_range(rows, 16, [&](int64_t r0, int64_t r1) {
        for (int64_t i = r0; i < r1; ++i)
            for (int64_t c = 0; c < r; ++c)
                interleaved(pos.data()[i * r + kOrder[c]] * kTwoPi, dt, F, out.data() + i * r * F + c * F, 1);
    });
    return out;
}

void RandomFourierPE::load(WeightStore& ws, const std::string& name, int64_t feats_) {
    P3D_CHECK(feats_ > 0, name, ": random Fourier features ", feats_);
    feats = feats_;
    gauss = ws.get(name, {2, feats});
}

Tensor RandomFourierPE::encode_unit(const Tensor& u, Ctx& ctx) const {
    P3D_CHECK(u.ndim() >= 1 && u.dim(-1) == 2, "random Fourier PE expects [..., 2], got ", u.shape().to_string());
    const int64_t rows = u.numel() / 2, F = feats;
    Shape s = u.shape();
    s.d[s.nd - 1] = 2 * F;
    Tensor out = ctx.arena.alloc(s);
    const float* g = gauss.data();
    parallel_for_range(rows, 64, [&](int64_t r0, int64_t r1) {
        for (int64_t i = r0; i < r1; ++i) {
            const float cx = 2.f * u.data()[2 * i] - 1.f, cy = 2.f * u.data()[2 * i + 1] - 1.f;
            float* o = out.data() + i * 2 * F;
            for (int64_t k = 0; k < F; ++k) {
                const float v = kTwoPi * (cx * g[k] + cy * g[F + k]);
                o[k] = std::sin(v);
                o[F + k] = std::cos(v);
            }
        }
    });
    return out;
}

Tensor RandomFourierPE::encode_coords(const Tensor& coords, float img_h, float img_w, Ctx& ctx) const {
    P3D_CHECK(coords.ndim() >= 1 && coords.dim(-1) == 2, "random Fourier PE expects [..., 2], got ",
              coords.shape().to_string());
    P3D_CHECK(img_h > 0 && img_w > 0, "random Fourier PE: image size ", img_w, "x", img_h);
    Tensor u = ctx.arena.alloc(coords.shape());
    for (int64_t i = 0; i < coords.numel() / 2; ++i) {
        u.data()[2 * i] = coords.data()[2 * i] / img_w;
        u.data()[2 * i + 1] = coords.data()[2 * i + 1] / img_h;
    }
    return encode_unit(u, ctx);
}

Tensor RandomFourierPE::dense(int64_t h, int64_t w, Ctx& ctx) const {
    P3D_CHECK(h > 0 && w > 0, "random Fourier PE: grid ", h, "x", w);
    Tensor u = ctx.arena.alloc({h, w, 2});
    for (int64_t i = 0; i < h; ++i)
        for (int64_t j = 0; j < w; ++j) {
            u.data()[(i * w + j) * 2] = ((float)(j + 1) - 0.5f) / (float)w;
            u.data()[(i * w + j) * 2 + 1] = ((float)(i + 1) - 0.5f) / (float)h;
        }
    Tensor e = encode_unit(u, ctx);  // [h, w, 2F]
    const int64_t C = 2 * feats;
    Tensor out = ctx.arena.alloc({1, C, h, w});
    for (int64_t p = 0; p < h * w; ++p)
        for (int64_t c = 0; c < C; ++c) out.data()[c * h * w + p] = e.data()[p * C + c];
    return out;
}

}  // namespace p3d
