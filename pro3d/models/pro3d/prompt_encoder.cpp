#include "pro3d/models/pro3d/prompt_encoder.h"

#include "engine/check.h"

namespace p3d {

void PromptEncoder::load_pe(WeightStore& ws, const std::string& prefix, int d_, PromptPe pe_) {
    P3D_CHECK(d_ > 0 && (pe_ == PromptPe::linear || d_ % 2 == 0), prefix, ": prompt encoder width ", d_,
              " (fourier needs it even)");
    d = d_;
    pe = pe_;
    if (pe == PromptPe::fourier)
        fourier.load(ws, prefix + ".pe_gaussian", d / 2);
    else
        linear_g = ws.get(prefix + ".pe_gaussian", {2, d});
}

void PromptEncoder::load(WeightStore& ws, const std::string& prefix, int d_, int ncls, int fh, int fw, PromptPe pe_,
                         bool half, ClassToken tok) {
    P3D_CHECK(ncls > 0 && fh > 0 && fw > 0, prefix, ": prompt encoder with ", ncls, " classes on ", fw, "x", fh);
    load_pe(ws, prefix, d_, pe_);
    num_classes = ncls;
    final_h = fh;
    final_w = fw;
    half_pixel = half;
    class_token = tok;
    corner_embed = ws.get(prefix + ".corner_embed.weight", {2, d});
    if (tok == ClassToken::embed) class_embed = ws.get(prefix + ".class_embed.weight", {ncls, d});
}

Tensor PromptEncoder::encode_unit(const Tensor& u, Ctx& ctx) const {
    if (pe == PromptPe::fourier) return fourier.encode_unit(u, ctx);
    P3D_CHECK(u.ndim() >= 1 && u.dim(-1) == 2, "linear prompt PE expects [..., 2], got ", u.shape().to_string());
    const int64_t rows = u.numel() / 2;
    Shape s = u.shape();
    s.d[s.nd - 1] = d;
    Tensor out = ctx.arena.alloc(s);
    const float* g = linear_g.data();
    for (int64_t i = 0; i < rows; ++i) {
        const float cx = 2.f * u.data()[2 * i] - 1.f, cy = 2.f * u.data()[2 * i + 1] - 1.f;
        float* o = out.data() + i * d;
        for (int k = 0; k < d; ++k) o[k] = cx * g[k] + cy * g[d + k];
    }
    return out;
}

Tensor PromptEncoder::forward(const float* boxes, const int* classes, int k, Ctx& ctx) const {
    P3D_CHECK(k >= 1, "prompt encoder: ", k, " prompts");
    for (int p = 0; p < k; ++p)
        if (classes[p] < 0 || classes[p] >= num_classes)
            throw_input("prompt ", p, ": class id ", classes[p], " outside [0, ", num_classes, ")");
    Tensor u = ctx.arena.alloc({(int64_t)k, 2, 2});
    const float off = half_pixel ? 0.5f : 0.f;
    for (int p = 0; p < k; ++p)
        for (int c = 0; c < 2; ++c) {
            u.data()[(p * 2 + c) * 2] = (boxes[p * 4 + c * 2] + off) / (float)final_w;
            u.data()[(p * 2 + c) * 2 + 1] = (boxes[p * 4 + c * 2 + 1] + off) / (float)final_h;
        }
    Tensor e = encode_unit(u, ctx);  // [K, 2, d]
    Tensor t = ctx.arena.alloc({1, 3 * (int64_t)k, d});
    for (int p = 0; p < k; ++p) {
        for (int c = 0; c < 2; ++c) {
            const float* src = e.data() + (p * 2 + c) * d;
            const float* emb = corner_embed.data() + c * d;
            float* o = t.data() + (3 * p + c) * d;
            for (int i = 0; i < d; ++i) o[i] = src[i] + emb[i];
        }
        float* o = t.data() + (3 * p + 2) * d;
        if (class_token == ClassToken::embed) {
            const float* emb = class_embed.data() + (int64_t)classes[p] * d;
            for (int i = 0; i < d; ++i) o[i] = emb[i];
        } else {
            for (int i = 0; i < d; ++i) o[i] = (float)(classes[p] + 1);
        }
    }
    return t;
}

Tensor PromptEncoder::dense_tokens(int64_t h, int64_t w, Ctx& ctx) const {
    P3D_CHECK(h > 0 && w > 0, "prompt encoder: dense PE grid ", h, "x", w);
    Tensor u = ctx.arena.alloc({h * w, 2});
    for (int64_t i = 0; i < h; ++i)
        for (int64_t j = 0; j < w; ++j) {
            u.data()[(i * w + j) * 2] = ((float)(j + 1) - 0.5f) / (float)w;
            u.data()[(i * w + j) * 2 + 1] = ((float)(i + 1) - 0.5f) / (float)h;
        }
    return encode_unit(u, ctx).reshape({1, h * w, (int64_t)d});
}

}  // namespace p3d
