// DINO: loading, backbone + input projections + positional terms, and post-processing.
// The transformer (encoder, query selection, decoder) is in dino_transformer.cpp.
#include <array>
#include <cstring>

#include "engine/check.h"
#include "pro3d/models/dino/dino_model.h"
#include "pro3d/models/dino/dino_ops.h"

namespace p3d::dino {

void Mlp::load(WeightStore& ws, const std::string& prefix, int64_t in, int64_t hidden, int64_t out, int n) {
    layers.assign((size_t)n, Linear{});
    for (int i = 0; i < n; ++i) {
        const int64_t a = i == 0 ? in : hidden, b = i == n - 1 ? out : hidden;
        layers[(size_t)i].load(ws, prefix + ".layers." + std::to_string(i), a, b, true,
                               i < n - 1 ? Act::relu : Act::none);
    }
}

Tensor Mlp::forward(const Tensor& x, Ctx& ctx) const {
    Tensor y = layers[0].forward(x, ctx);
    for (size_t i = 1; i < layers.size(); ++i) y = layers[i].forward(y, ctx);
    return y;
}

namespace {

// The released state dict repeats the shared heads under every decoder index and again under
// transformer.decoder.*; they must be the very same tensors as index 0 (checked bit for bit).
void accept_duplicates(WeightStore& ws, const std::string& base, const std::vector<std::string>& dup_prefixes,
                       const std::vector<std::string>& suffixes) {
    for (const std::string& s : suffixes) {
        Tensor ref;
        for (const std::string& d : dup_prefixes) {
            const std::string name = d + s;
            if (!ws.has(name)) continue;
            if (!ref.defined()) ref = ws.get(base + s);
            Tensor t = ws.get(name, ref.shape());
            if (std::memcmp(t.data(), ref.data(), (size_t)t.numel() * sizeof(float)) != 0)
                throw_input(ws.file().path(), ": tensor '", name, "': differs from '", base, s,
                            "' (DINO shares one head across decoder layers)");
        }
    }
}

Conv2dGeom conv_geom(int cin, int cout, int k, int s, int p) {
    Conv2dGeom g;
    g.cin = cin;
    g.cout = cout;
    g.kh = g.kw = k;
    g.sh = g.sw = s;
    g.ph = g.pw = p;
    return g;
}

}  // namespace

void DinoModel::load(WeightStore& ws, const DinoConfig& c) {
    cfg = c;
    const int64_t d = c.d_model, L = c.num_levels, C = c.num_classes;
    if (c.is_vit()) {
        vit.load(ws, "backbone.0", c.vit);
    } else {
        ResNetConfig rc;
        rc.depth = c.backbone_depth;
        rc.base_width = c.backbone_width;
        backbone.load(ws, "backbone.0.body", rc);
    }
    const int n_back = c.backbone_levels();
    auto back_ch = [&](int l) {
        return c.is_vit() ? vit.out_channels() : backbone.out_channels(c.return_interm_indices[(size_t)l]);
    };
    proj_conv.assign((size_t)L, Conv2d{});
    proj_gn.assign((size_t)L, GroupNorm{});
    for (int l = 0; l < L; ++l) {
        const std::string p = "input_proj." + std::to_string(l);
        if (l < n_back) {
            const int cin = back_ch(l);
            proj_conv[(size_t)l].load(ws, p + ".0", conv_geom(cin, (int)d, 1, 1, 0), true);
        } else {
            // the first extra level convolves the raw last backbone map, later ones the previous level
            const int cin = l == n_back ? back_ch(n_back - 1) : (int)d;
            proj_conv[(size_t)l].load(ws, p + ".0", conv_geom(cin, (int)d, 3, 2, 1), true);
        }
        proj_gn[(size_t)l].load(ws, p + ".1", c.gn_groups, d, 1e-5f);
    }
    pe = SinePosEmbed::dino();
    pe.num_feats = d / 2;
    pe.temperature_h = pe.temperature_w = c.pe_temperature;

    level_embed = ws.get("transformer.level_embed", {L, d});
    enc.assign((size_t)c.enc_layers, EncoderLayer{});
    for (int i = 0; i < c.enc_layers; ++i) {
        const std::string p = "transformer.encoder.layers." + std::to_string(i);
        EncoderLayer& e = enc[(size_t)i];
        e.self_attn.load(ws, p + ".self_attn", d, c.nheads, L, c.enc_points);
        e.norm1.load(ws, p + ".norm1", d);
        e.linear1.load(ws, p + ".linear1", d, c.dim_feedforward, true, Act::relu);
        e.linear2.load(ws, p + ".linear2", c.dim_feedforward, d, true);
        e.norm2.load(ws, p + ".norm2", d);
    }
    enc_output.load(ws, "transformer.enc_output", d, d, true);
    enc_output_norm.load(ws, "transformer.enc_output_norm", d);
    enc_class.load(ws, "transformer.enc_out_class_embed", d, C, true);
    enc_bbox.load(ws, "transformer.enc_out_bbox_embed", d, d, 4, 3);
    tgt_embed = ws.get("transformer.tgt_embed.weight", {c.num_queries, d});

    dec.assign((size_t)c.dec_layers, DecoderLayer{});
    for (int i = 0; i < c.dec_layers; ++i) {
        const std::string p = "transformer.decoder.layers." + std::to_string(i);
        DecoderLayer& e = dec[(size_t)i];
        e.cross_attn.load(ws, p + ".cross_attn", d, c.nheads, L, c.dec_points);
        e.norm1.load(ws, p + ".norm1", d);
        e.self_attn.load(ws, p + ".self_attn", d, c.nheads);
        e.norm2.load(ws, p + ".norm2", d);
        e.linear1.load(ws, p + ".linear1", d, c.dim_feedforward, true, Act::relu);
        e.linear2.load(ws, p + ".linear2", c.dim_feedforward, d, true);
        e.norm3.load(ws, p + ".norm3", d);
    }
    dec_norm.load(ws, "transformer.decoder.norm", d);
    ref_point_head.load(ws, "transformer.decoder.ref_point_head", 2 * d, d, d, 2);
    class_embed.load(ws, "class_embed.0", d, C, true);
    bbox_embed.load(ws, "bbox_embed.0", d, d, 4, 3);
    std::vector<std::string> cls_dups, box_dups;
    for (int i = 0; i < c.dec_layers; ++i) {
        const std::string s = std::to_string(i);
        if (i > 0) cls_dups.push_back("class_embed." + s);
        if (i > 0) box_dups.push_back("bbox_embed." + s);
        cls_dups.push_back("transformer.decoder.class_embed." + s);
        box_dups.push_back("transformer.decoder.bbox_embed." + s);
    }
    accept_duplicates(ws, "class_embed.0", cls_dups, {".weight", ".bias"});
    accept_duplicates(ws, "bbox_embed.0", box_dups,
                      {".layers.0.weight", ".layers.0.bias", ".layers.1.weight", ".layers.1.bias", ".layers.2.weight",
                       ".layers.2.bias"});
    // DN-only label embedding (Embedding(dn_labelbook_size + 1, d)): shape-checked, never used.
    if (ws.has("label_enc.weight")) ws.get("label_enc.weight", {c.dn_labelbook_size + 1, d});
}

DinoOutput DinoModel::forward(const Tensor& x, Ctx& ctx, DinoTaps* taps, const TopkHook* topk_hook) const {
    P3D_CHECK(x.ndim() == 4 && x.dim(0) == 1 && x.dim(1) == 3, "DINO expects one image [1, 3, H, W], got ",
              x.shape().to_string());
    const int64_t d = cfg.d_model, L = cfg.num_levels;
    const int n_back = cfg.backbone_levels();
    P3D_CHECK(L <= MsdaLevels::kMax, "at most ", MsdaLevels::kMax, " levels");
    std::array<Tensor, MsdaLevels::kMax> srcs;  // [1, d, H_l, W_l] (no per-frame heap: fixed array)
    Tensor last_raw;
    {
        auto t = ctx.prof.scope("dino.backbone");
        if (cfg.is_vit()) {
            vit.forward(x, ctx, srcs.data());
        } else {
            std::array<Tensor, 4> cs = backbone.forward(x, ctx);
            for (int l = 0; l < n_back; ++l) srcs[(size_t)l] = cs[(size_t)cfg.return_interm_indices[(size_t)l]];
        }
        if (taps)
            for (int l = 0; l < n_back; ++l) (*taps)["backbone" + std::to_string(l)] = srcs[(size_t)l];
        last_raw = srcs[(size_t)n_back - 1];
    }
    {
        auto t = ctx.prof.scope("dino.neck");
        for (int l = 0; l < L; ++l) {
            const Tensor& in = l < n_back ? srcs[(size_t)l] : (l == n_back ? last_raw : srcs[(size_t)l - 1]);
            srcs[(size_t)l] = proj_gn[(size_t)l].forward(proj_conv[(size_t)l].forward(in, ctx), ctx);
            if (taps) (*taps)["src" + std::to_string(l)] = srcs[(size_t)l];
        }
    }
    int64_t hw[2 * MsdaLevels::kMax];
    for (int l = 0; l < L; ++l) {
        hw[2 * l] = srcs[(size_t)l].dim(2);
        hw[2 * l + 1] = srcs[(size_t)l].dim(3);
    }
    MsdaLevels lv = MsdaLevels::from_hw(hw, (int)L);
    const int64_t N = lv.tokens();
    if (N < cfg.num_queries)
        throw_input("image of ", x.dim(2), "x", x.dim(3), " (network input) gives ", N,
                    " encoder tokens, fewer than num_queries = ", cfg.num_queries);
    Tensor src = ctx.arena.alloc({1, N, d}), pos = ctx.arena.alloc({1, N, d});
    {
        auto t = ctx.prof.scope("dino.neck");
        for (int l = 0; l < L; ++l) {
            const int64_t n = lv.h[l] * lv.w[l], s0 = lv.start[l];
            transpose_f32(d, n, srcs[(size_t)l].data(), src.data() + s0 * d);
            Tensor p = pe.forward(nullptr, 1, lv.h[l], lv.w[l], ctx);  // [1, d, H, W]
            float* pd = pos.data() + s0 * d;
            transpose_f32(d, n, p.data(), pd);
            const float* le = level_embed.data() + l * d;
            for (int64_t i = 0; i < n; ++i)
                for (int64_t c = 0; c < d; ++c) pd[i * d + c] += le[c];
        }
        for (Tensor& s : srcs) s = Tensor();
        last_raw = Tensor();
    }
    Tensor memory = encoder(src, pos, lv, ctx);
    if (taps) (*taps)["memory"] = memory;
    Tensor ref_unsig = select_queries(memory, lv, ctx, taps, topk_hook);
    return decoder(memory, ref_unsig, lv, ctx, taps);
}

Tensor DinoModel::post_process(const DinoOutput& out, float orig_h, float orig_w, Ctx& ctx) const {
    auto t = ctx.prof.scope("dino.post_process");
    const int64_t Q = out.logits.dim(0), C = out.logits.dim(1), K = cfg.num_select;
    Tensor dets = ctx.arena.alloc({K, 6});
    Tensor prob = ctx.arena.alloc({Q * C}), idx = ctx.arena.alloc({Q * C}), top = ctx.arena.alloc({K});
    static_assert(sizeof(float) == sizeof(int32_t), "int32 scratch in float buffers");
    post_process_f32(Q, C, out.logits.data(), out.boxes.data(), K, orig_h, orig_w, dets.data(), prob.data(),
                     reinterpret_cast<int32_t*>(idx.data()), reinterpret_cast<int32_t*>(top.data()));
    return dets;
}

}  // namespace p3d::dino
