// Golden-graph runners for the attention area (reference/p3d_ref/graphs/attention.py).
#include <cmath>
#include <limits>
#include <string>

#include "engine/check.h"
#include "engine/kernels/activations.h"
#include "layers/activations.h"
#include "layers/attention.h"
#include "layers/deform_attn.h"
#include "layers/norm.h"
#include "layers/pos_embed.h"
#include "pro3d/tools/golden/golden.h"

namespace p3d {

namespace {

using Outs = std::map<std::string, Tensor>;

const nlohmann::json& cfg_key(GoldenCase& c, const char* k) {
    if (!c.config.is_object() || !c.config.contains(k)) throw_input(c.file.path(), ": config has no key '", k, "'");
    return c.config[k];
}
int64_t cfg_int(GoldenCase& c, const char* k, int64_t lo = 1) {
    const auto& v = cfg_key(c, k);
    if (!v.is_number_integer()) throw_input(c.file.path(), ": config '", k, "' must be an integer");
    const int64_t x = v.get<int64_t>();
    if (x < lo) throw_input(c.file.path(), ": config '", k, "' = ", x, " must be >= ", lo);
    return x;
}
double cfg_num(GoldenCase& c, const char* k) {
    const auto& v = cfg_key(c, k);
    if (!v.is_number() || !std::isfinite(v.get<double>()))
        throw_input(c.file.path(), ": config '", k, "' must be a finite number");
    return v.get<double>();
}
bool cfg_bool(GoldenCase& c, const char* k) {
    const auto& v = cfg_key(c, k);
    if (!v.is_boolean()) throw_input(c.file.path(), ": config '", k, "' must be true or false");
    return v.get<bool>();
}
std::string cfg_str(GoldenCase& c, const char* k, std::initializer_list<const char*> allowed) {
    const auto& v = cfg_key(c, k);
    std::string s = v.is_string() ? v.get<std::string>() : std::string();
    for (const char* a : allowed)
        if (s == a) return s;
    std::string list;
    for (const char* a : allowed) list += std::string(list.empty() ? "" : "|") + a;
    throw_input(c.file.path(), ": config '", k, "' must be one of ", list);
}
// An input with the expected number of dims.
const Tensor& input_nd(GoldenCase& c, const char* name, int nd) {
    const Tensor& t = c.input(name);
    if (t.ndim() != nd)
        throw_input(c.file.path(), ": input 'in/", name, "' has shape ", t.shape().to_string(), ", expected ", nd,
                    " dims");
    return t;
}
void same_shape(GoldenCase& c, const char* name, const Tensor& t, const Shape& s) {
    if (t.shape() != s)
        throw_input(c.file.path(), ": input 'in/", name, "' has shape ", t.shape().to_string(), ", expected ",
                    s.to_string());
}
// Bool mask (0/1) -> additive (0 / -inf).
Tensor bool_to_additive(const Tensor& m, Ctx& ctx) {
    Tensor a = ctx.arena.alloc(m.shape());
    for (int64_t i = 0; i < m.numel(); ++i) a.data()[i] = m.data()[i] != 0.f ? -std::numeric_limits<float>::infinity() : 0.f;
    return a;
}
// [A, B, rest...] -> [B, A, rest...]
Tensor swap01(const Tensor& x, Ctx& ctx) {
    Shape s = x.shape();
    std::swap(s.d[0], s.d[1]);
    Tensor y = ctx.arena.alloc(s);
    const int64_t A = x.dim(0), B = x.dim(1), inner = A * B != 0 ? x.numel() / (A * B) : 0;
    for (int64_t a = 0; a < A; ++a)
        for (int64_t b = 0; b < B; ++b)
            for (int64_t i = 0; i < inner; ++i) y.data()[(b * A + a) * inner + i] = x.data()[(a * B + b) * inner + i];
    return y;
}

Outs run_layernorm(GoldenCase& c, Ctx& ctx) {
    const Tensor& x = c.input("x");
    if (x.ndim() < 1) throw_input(c.file.path(), ": input 'in/x' is 0-d");
    LayerNorm ln;
    ln.load(c.ws, "norm", x.dim(-1), (float)cfg_num(c, "eps"), cfg_bool(c, "affine"));
    if (cfg_bool(c, "residual")) {
        const Tensor& r = c.input("residual");
        same_shape(c, "residual", r, x.shape());
        return {{"y", ln.forward_add(x, r, ctx)}};
    }
    return {{"y", ln.forward(x, ctx)}};
}

Outs run_groupnorm(GoldenCase& c, Ctx& ctx) {
    const Tensor& x = c.input("x");
    if (x.ndim() < 2) throw_input(c.file.path(), ": input 'in/x' needs at least 2 dims");
    const int64_t groups = cfg_int(c, "groups");
    if (x.dim(1) % groups) throw_input(c.file.path(), ": ", x.dim(1), " channels are not divisible by ", groups, " groups");
    GroupNorm gn;
    gn.load(c.ws, "norm", groups, x.dim(1), (float)cfg_num(c, "eps"), cfg_bool(c, "affine"));
    return {{"y", gn.forward(x, ctx)}};
}

Outs run_softmax(GoldenCase& c, Ctx& ctx) {
    const Tensor& x = c.input("x");
    const std::string kind = cfg_str(c, "mask", {"none", "additive", "boolean"});
    if (kind == "none") return {{"y", softmax(x, ctx)}};
    const Tensor& m = c.input("mask");
    return {{"y", softmax(x, ctx, &m, kind == "boolean" ? MaskKind::boolean : MaskKind::additive)}};
}

Outs run_act(GoldenCase& c, Ctx& ctx) {
    const Tensor& x = c.input("x");
    if (cfg_str(c, "act", {"relu", "gelu"}) == "gelu") return {{"y", gelu(x, ctx)}};
    Tensor y = ctx.arena.alloc(x.shape());
    relu_f32(x.numel(), x.data(), y.data());
    return {{"y", y}};
}

Outs run_mha(GoldenCase& c, Ctx& ctx) {
    const int64_t d = cfg_int(c, "d"), heads = cfg_int(c, "heads");
    if (d % heads) throw_input(c.file.path(), ": config d = ", d, " is not divisible by heads = ", heads);
    const SeqLayout layout = cfg_bool(c, "batch_first") ? SeqLayout::batch_first : SeqLayout::seq_first;
    MultiheadAttention mha;
    mha.load(c.ws, "attn", d, heads);
    Tensor q, k, v;
    if (cfg_bool(c, "self_attn")) {
        const Tensor& tgt = input_nd(c, "tgt", 3);
        const Tensor& pos = c.input("pos");
        same_shape(c, "pos", pos, tgt.shape());
        q = ctx.arena.alloc(tgt.shape());
        for (int64_t i = 0; i < q.numel(); ++i) q.data()[i] = tgt.data()[i] + pos.data()[i];
        k = q;
        v = tgt;
    } else {
        q = input_nd(c, "query", 3);
        k = input_nd(c, "key", 3);
        v = input_nd(c, "value", 3);
    }
    if (q.dim(2) != d || k.shape() != v.shape() || k.dim(2) != d)
        throw_input(c.file.path(), ": q/k/v shapes ", q.shape().to_string(), " ", k.shape().to_string(), " ",
                    v.shape().to_string(), " do not fit d = ", d);
    const int64_t B = layout == SeqLayout::batch_first ? q.dim(0) : q.dim(1);
    const int64_t lq = layout == SeqLayout::batch_first ? q.dim(1) : q.dim(0);
    const int64_t lk = layout == SeqLayout::batch_first ? k.dim(1) : k.dim(0);
    const Tensor* kpm = nullptr;
    if (cfg_bool(c, "key_padding")) {
        kpm = &c.input("key_padding_mask");
        same_shape(c, "key_padding_mask", *kpm, {B, lk});
    }
    const std::string am_kind = cfg_str(c, "attn_mask", {"none", "additive", "boolean"});
    Tensor am;
    if (am_kind != "none") {
        am = c.input("attn_mask");
        same_shape(c, "attn_mask", am, {lq, lk});
        if (am_kind == "boolean") am = bool_to_additive(am, ctx);
    }
    return {{"out", mha.forward(q, k, v, ctx, layout, kpm, am.defined() ? &am : nullptr)}};
}

Outs run_sam(GoldenCase& c, Ctx& ctx) {
    const int64_t d = cfg_int(c, "d"), heads = cfg_int(c, "heads"), rate = cfg_int(c, "downsample_rate");
    if (d % rate || (d / rate) % heads)
        throw_input(c.file.path(), ": config d = ", d, " / downsample_rate = ", rate, " is not divisible by heads = ", heads);
    SamAttention at;
    at.load(c.ws, "attn", d, heads, rate);
    const Tensor &q = input_nd(c, "q", 3), &k = input_nd(c, "k", 3), &v = input_nd(c, "v", 3);
    if (q.dim(2) != d || k.shape() != v.shape() || k.dim(2) != d || k.dim(0) != q.dim(0))
        throw_input(c.file.path(), ": q/k/v shapes do not fit d = ", d);
    const Tensor* kpm = nullptr;
    if (cfg_bool(c, "key_padding")) {
        kpm = &c.input("key_padding_mask");
        same_shape(c, "key_padding_mask", *kpm, {k.dim(0), k.dim(1)});
    }
    return {{"out", at.forward(q, k, v, ctx, kpm)}};
}

Outs run_sine(GoldenCase& c, Ctx& ctx) {
    SinePosEmbed pe = cfg_str(c, "variant", {"dino", "deformable"}) == "dino" ? SinePosEmbed::dino()
                                                                             : SinePosEmbed::deformable();
    pe.num_feats = cfg_int(c, "num_feats", 2);
    if (pe.num_feats % 2 || pe.num_feats > 1024) throw_input(c.file.path(), ": config 'num_feats' must be even and <= 1024");
    const Tensor& m = input_nd(c, "mask", 3);
    if (cfg_bool(c, "use_mask")) return {{"pos", pe.forward(&m, 0, 0, 0, ctx)}};
    return {{"pos", pe.forward(nullptr, m.dim(0), m.dim(1), m.dim(2), ctx)}};
}

Outs run_query_sine(GoldenCase& c, Ctx& ctx) {
    const Tensor& p = c.input("pos");
    if (p.ndim() < 1 || (p.dim(-1) != 2 && p.dim(-1) != 4))
        throw_input(c.file.path(), ": input 'in/pos' has shape ", p.shape().to_string(), ", expected [..., 2|4]");
    return {{"qse", query_sine_embed(p, ctx)}};
}

Outs run_fourier(GoldenCase& c, Ctx& ctx) {
    RandomFourierPE pe;
    pe.load(c.ws, "pe.positional_encoding_gaussian_matrix", cfg_int(c, "feats"));
    const float ih = (float)cfg_num(c, "img_h"), iw = (float)cfg_num(c, "img_w");
    if (!(ih > 0 && iw > 0)) throw_input(c.file.path(), ": config img_h / img_w must be positive");
    const Tensor& coords = c.input("coords");
    if (coords.ndim() < 1 || coords.dim(-1) != 2)
        throw_input(c.file.path(), ": input 'in/coords' has shape ", coords.shape().to_string(), ", expected [..., 2]");
    const Tensor& boxes = input_nd(c, "boxes", 2);
    if (boxes.dim(1) != 4) throw_input(c.file.path(), ": input 'in/boxes' must be [B, 4]");
    // SAM _embed_boxes: pixel centres (+0.5), corners [B, 2, 2] = [[x0, y0], [x1, y1]]
    Tensor corners = ctx.arena.alloc({boxes.dim(0), 2, 2});
    for (int64_t i = 0; i < boxes.numel(); ++i) corners.data()[i] = boxes.data()[i] + 0.5f;
    return {{"points", pe.encode_coords(coords, ih, iw, ctx)},
            {"boxes", pe.encode_coords(corners, ih, iw, ctx)},
            {"dense", pe.dense(cfg_int(c, "dense_h"), cfg_int(c, "dense_w"), ctx)}};
}

Outs run_msda(GoldenCase& c, Ctx& ctx) {
    const int64_t d = cfg_int(c, "d"), heads = cfg_int(c, "heads"), points = cfg_int(c, "points");
    if (d % heads) throw_input(c.file.path(), ": config d = ", d, " is not divisible by heads = ", heads);
    const Tensor& ss = input_nd(c, "spatial_shapes", 2);
    if (ss.dim(1) != 2 || ss.dim(0) < 1 || ss.dim(0) > MsdaLevels::kMax)
        throw_input(c.file.path(), ": input 'in/spatial_shapes' has shape ", ss.shape().to_string(),
                    ", expected [L, 2] with 1 <= L <= ", MsdaLevels::kMax);
    int64_t hw[2 * MsdaLevels::kMax];
    for (int64_t i = 0; i < ss.numel(); ++i) {
        const float v = ss.data()[i];
        if (!(v >= 1.f && v == std::floor(v) && v < 1e7f))
            throw_input(c.file.path(), ": input 'in/spatial_shapes' holds ", v, ", expected positive integers");
        hw[i] = (int64_t)v;
    }
    const MsdaLevels lv = MsdaLevels::from_hw(hw, (int)ss.dim(0));
    const Tensor &query = input_nd(c, "query", 3), &ref = input_nd(c, "ref", 4), &input = input_nd(c, "input", 3);
    const int64_t B = query.dim(0), lq = query.dim(1);
    same_shape(c, "query", query, {B, lq, d});
    same_shape(c, "input", input, {B, lv.tokens(), d});
    if (ref.dim(3) != 2 && ref.dim(3) != 4) throw_input(c.file.path(), ": input 'in/ref' must end in 2 or 4");
    same_shape(c, "ref", ref, {B, lq, lv.n, ref.dim(3)});
    const Tensor* pm = nullptr;
    if (cfg_bool(c, "padding")) {
        pm = &c.input("padding_mask");
        same_shape(c, "padding_mask", *pm, {B, lv.tokens()});
    }
    MSDeformAttn at;
    at.load(c.ws, "attn", d, heads, lv.n, points);
    Tensor core;
    if (cfg_str(c, "layout", {"batch_first", "seq_first"}) == "seq_first") {
        // the seq-first strided paths of the kernel: query/ref [Lq, B, ..], input [N, B, d]
        Tensor out = at.forward(swap01(query, ctx), swap01(ref, ctx), swap01(input, ctx), lv, pm, ctx,
                                SeqLayout::seq_first, SeqLayout::seq_first, &core);
        return {{"out", swap01(out, ctx)}, {"core", swap01(core, ctx)}};
    }
    Tensor out = at.forward(query, ref, input, lv, pm, ctx, SeqLayout::batch_first, SeqLayout::batch_first, &core);
    return {{"out", out}, {"core", core}};
}

}  // namespace

std::vector<GoldenGraph> golden_graphs_attention() {
    return {
        {"attention_layernorm", run_layernorm}, {"attention_groupnorm", run_groupnorm},
        {"attention_softmax", run_softmax},     {"attention_act", run_act},
        {"attention_mha", run_mha},             {"attention_sam", run_sam},
        {"attention_sine", run_sine},           {"attention_query_sine", run_query_sine},
        {"attention_fourier", run_fourier},     {"attention_msda", run_msda},
    };
}

}  // namespace p3d
