// Golden-graph runners for the layers area (reference/p3d_ref/graphs/layers.py): each builds the
// layer from the golden's config (every value validated: a bad one is an InputError naming the
// key), loads its weights by their state-dict names and runs it on in/x.
#include <cmath>
#include <string>

#include "engine/check.h"
#include "layers/activations.h"
#include "layers/conv.h"
#include "layers/conv_transpose.h"
#include "layers/eltwise.h"
#include "layers/linear.h"
#include "layers/pool.h"
#include "layers/resize.h"
#include "layers/resnet.h"
#include "pro3d/tools/golden/golden.h"

namespace p3d {
namespace {

using json = nlohmann::json;
using Outputs = std::map<std::string, Tensor>;

[[noreturn]] void bad_key(const GoldenCase& c, const char* key, const std::string& why) {
    throw_input(c.file.path(), ": config key '", key, "': ", why);
}
const json& need(const GoldenCase& c, const char* key) {
    if (!c.config.is_object() || !c.config.contains(key)) bad_key(c, key, "missing");
    return c.config[key];
}
int get_int(const GoldenCase& c, const char* key, int lo, int hi) {
    const json& v = need(c, key);
    if (!v.is_number_integer() || v.get<int64_t>() < lo || v.get<int64_t>() > hi)
        bad_key(c, key, "must be an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " + v.dump());
    return v.get<int>();
}
bool get_bool(const GoldenCase& c, const char* key) {
    const json& v = need(c, key);
    if (!v.is_boolean()) bad_key(c, key, "must be true or false, got " + v.dump());
    return v.get<bool>();
}
float get_pos_float(const GoldenCase& c, const char* key) {
    const json& v = need(c, key);
    if (!v.is_number() || !std::isfinite(v.get<double>()) || v.get<double>() <= 0)
        bad_key(c, key, "must be a finite number > 0, got " + v.dump());
    return v.get<float>();
}
Act get_act(const GoldenCase& c, const char* key) {
    const json& v = need(c, key);
    if (v == "none") return Act::none;
    if (v == "relu") return Act::relu;
    bad_key(c, key, "must be \"none\" or \"relu\", got " + v.dump());
}
// An int or a [h, w] pair, each in [lo, hi].
std::array<int, 2> get_pair(const GoldenCase& c, const char* key, int lo, int hi) {
    const json& v = need(c, key);
    auto ok = [&](const json& e) { return e.is_number_integer() && e.get<int64_t>() >= lo && e.get<int64_t>() <= hi; };
    if (ok(v)) return {v.get<int>(), v.get<int>()};
    if (v.is_array() && v.size() == 2 && ok(v[0]) && ok(v[1])) return {v[0].get<int>(), v[1].get<int>()};
    bad_key(c, key, "must be an integer or [h, w] in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " + v.dump());
}
// The input "in/<name>" as a 4-D tensor.
const Tensor& input4(const GoldenCase& c, const char* name) {
    const Tensor& x = c.input(name);
    if (x.ndim() != 4) throw_input(c.file.path(), ": golden input 'in/", name, "' must be [N, C, H, W], got ", x.shape().to_string());
    return x;
}

Outputs run_linear(GoldenCase& c, Ctx& ctx) {
    const Tensor& x = c.input("x");
    if (x.ndim() < 1) throw_input(c.file.path(), ": golden input 'in/x' must have at least 1 dim");
    Linear l;
    l.load(c.ws, "fc", x.dim(-1), get_int(c, "out", 1, 1 << 20), get_bool(c, "bias"), get_act(c, "act"));
    return {{"y", l.forward(x, ctx)}};
}

Outputs run_conv2d(GoldenCase& c, Ctx& ctx) {
    const Tensor& x = input4(c, "x");
    Conv2dGeom g;
    g.cin = (int)x.dim(1);
    g.cout = get_int(c, "cout", 1, 1 << 16);
    auto k = get_pair(c, "kernel", 1, 64), s = get_pair(c, "stride", 1, 64), p = get_pair(c, "padding", 0, 64),
         d = get_pair(c, "dilation", 1, 64);
    g.kh = k[0], g.kw = k[1], g.sh = s[0], g.sw = s[1], g.ph = p[0], g.pw = p[1], g.dh = d[0], g.dw = d[1];
    g.groups = get_int(c, "groups", 1, 1 << 16);
    if (g.cin % g.groups || g.cout % g.groups) bad_key(c, "groups", "must divide the input channels and cout");
    BnSpec bn;
    if (get_bool(c, "bn")) bn = {"bn", get_pos_float(c, "bn_eps")};
    Conv2d conv;
    conv.load(c.ws, "conv", g, get_bool(c, "bias"), bn, get_act(c, "act"));
    Tensor res;
    if (get_bool(c, "residual")) res = input4(c, "residual");
    return {{"y", conv.forward(x, ctx, res.defined() ? &res : nullptr)}};
}

Outputs run_conv_transpose2d(GoldenCase& c, Ctx& ctx) {
    const Tensor& x = input4(c, "x");
    ConvT2dGeom g;
    g.cin = (int)x.dim(1);
    g.cout = get_int(c, "cout", 1, 1 << 16);
    auto k = get_pair(c, "kernel", 1, 64), s = get_pair(c, "stride", 1, 64), p = get_pair(c, "padding", 0, 64),
         op = get_pair(c, "output_padding", 0, 63), d = get_pair(c, "dilation", 1, 64);
    g.kh = k[0], g.kw = k[1], g.sh = s[0], g.sw = s[1], g.ph = p[0], g.pw = p[1], g.oph = op[0], g.opw = op[1];
    g.dh = d[0], g.dw = d[1];
    g.groups = get_int(c, "groups", 1, 1 << 16);
    if (g.cin % g.groups || g.cout % g.groups) bad_key(c, "groups", "must divide the input channels and cout");
    if (g.oph >= g.sh && g.oph >= g.dh) bad_key(c, "output_padding", "must be smaller than stride or dilation");
    if (g.opw >= g.sw && g.opw >= g.dw) bad_key(c, "output_padding", "must be smaller than stride or dilation");
    BnSpec bn;
    if (get_bool(c, "bn")) bn = {"bn", get_pos_float(c, "bn_eps")};
    ConvTranspose2d conv;
    conv.load(c.ws, "conv", g, get_bool(c, "bias"), bn, get_act(c, "act"));
    return {{"y", conv.forward(x, ctx)}};
}

Outputs run_maxpool2d(GoldenCase& c, Ctx& ctx) {
    const Tensor& x = input4(c, "x");
    MaxPool2d m;
    m.kh = m.kw = get_int(c, "kernel", 1, 64);
    int s = get_int(c, "stride", 0, 64);  // 0 = kernel (PyTorch's stride=None)
    m.sh = m.sw = s ? s : m.kh;
    m.ph = m.pw = get_int(c, "padding", 0, 32);
    if (2 * m.ph > m.kh) bad_key(c, "padding", "must be at most half the kernel size");
    m.dh = m.dw = get_int(c, "dilation", 1, 64);
    m.ceil_mode = get_bool(c, "ceil_mode");
    return {{"y", m.forward(x, ctx)}};
}

Outputs run_adaptive_avgpool2d(GoldenCase& c, Ctx& ctx) {
    auto o = get_pair(c, "output_size", 1, 1 << 16);
    AdaptiveAvgPool2d p{o[0], o[1]};
    return {{"y", p.forward(input4(c, "x"), ctx)}};
}

Outputs run_relu(GoldenCase& c, Ctx& ctx) { return {{"y", relu(c.input("x"), ctx)}}; }

Outputs run_add(GoldenCase& c, Ctx& ctx) {
    const Tensor &a = c.input("x"), &b = c.input("b");
    if (a.shape() != b.shape())
        throw_input(c.file.path(), ": golden inputs 'in/x' ", a.shape().to_string(), " and 'in/b' ", b.shape().to_string(), " differ");
    return {{"y", add(a, b, ctx, get_act(c, "act"))}};
}

Outputs run_concat(GoldenCase& c, Ctx& ctx) {
    const json& ch = need(c, "channels");
    if (!ch.is_array() || ch.size() > 15) bad_key(c, "channels", "must be a list of at most 15 channel counts");
    std::vector<Tensor> xs{input4(c, "x")};
    for (size_t i = 0; i < ch.size(); ++i) {
        const Tensor& t = input4(c, std::string("x").append(std::to_string(i + 1)).c_str());
        if (!ch[i].is_number_integer() || ch[i].get<int64_t>() != t.dim(1))
            bad_key(c, "channels", "entry " + std::to_string(i) + " does not match in/x" + std::to_string(i + 1));
        if (t.dim(0) != xs[0].dim(0) || t.dim(2) != xs[0].dim(2) || t.dim(3) != xs[0].dim(3))
            throw_input(c.file.path(), ": golden input 'in/x", i + 1, "' differs from 'in/x' outside the channel dim");
        xs.push_back(t);
    }
    return {{"y", concat_channels(xs.data(), (int)xs.size(), ctx)}};
}

// size ([h, w] or int) xor scale_factor (number or [sh, sw]) -> the Upsample's fields.
Upsample get_resize(const GoldenCase& c, UpsampleMode mode) {
    const json &size = need(c, "size"), &sf = need(c, "scale_factor");
    if (size.is_null() == sf.is_null()) bad_key(c, "size", "exactly one of size / scale_factor must be given");
    Upsample u;
    u.mode = mode;
    if (!size.is_null()) {
        auto s = get_pair(c, "size", 1, 1 << 16);
        u.out_h = s[0], u.out_w = s[1];
    } else {
        auto ok = [](const json& e) {
            return e.is_number() && std::isfinite(e.get<double>()) && e.get<double>() > 0 && e.get<double>() <= 1e4;
        };
        if (ok(sf)) {
            u.scale_h = u.scale_w = sf.get<double>();
        } else if (sf.is_array() && sf.size() == 2 && ok(sf[0]) && ok(sf[1])) {
            u.scale_h = sf[0].get<double>(), u.scale_w = sf[1].get<double>();
        } else {
            bad_key(c, "scale_factor", "must be a number in (0, 10000] or [sh, sw], got " + sf.dump());
        }
    }
    if (mode == UpsampleMode::bilinear) u.align_corners = get_bool(c, "align_corners");
    return u;
}

Outputs run_upsample(GoldenCase& c, Ctx& ctx, UpsampleMode mode) {
    const Tensor& x = input4(c, "x");
    Upsample u = get_resize(c, mode);
    auto [oh, ow] = u.out_size((int)x.dim(2), (int)x.dim(3));
    if (oh < 1 || ow < 1) bad_key(c, "scale_factor", "gives an empty output");
    if (oh > (1 << 16) || ow > (1 << 16)) bad_key(c, "scale_factor", "gives an output larger than 65536 pixels per side");
    return {{"y", u.forward(x, ctx)}};
}
Outputs run_upsample_nearest(GoldenCase& c, Ctx& ctx) { return run_upsample(c, ctx, UpsampleMode::nearest); }
Outputs run_upsample_bilinear(GoldenCase& c, Ctx& ctx) { return run_upsample(c, ctx, UpsampleMode::bilinear); }

template <class Block>
Outputs run_block(GoldenCase& c, Ctx& ctx) {
    const Tensor& x = input4(c, "x");
    const int planes = get_int(c, "planes", 1, 1 << 14), stride = get_int(c, "stride", 1, 8);
    const bool down = get_bool(c, "downsample");
    if (!down && (stride != 1 || x.dim(1) != planes * Block::kExpansion))
        bad_key(c, "downsample", "false needs stride 1 and input channels = planes * expansion");
    Block b;
    b.load(c.ws, "", (int)x.dim(1), planes, stride, down, get_pos_float(c, "bn_eps"));
    return {{"y", b.forward(x, ctx)}};
}

Outputs run_resnet(GoldenCase& c, Ctx& ctx) {
    const Tensor& x = input4(c, "x");
    ResNetConfig rc;
    rc.depth = get_int(c, "depth", 18, 152);
    if (rc.depth != 18 && rc.depth != 34 && rc.depth != 50 && rc.depth != 101 && rc.depth != 152)
        bad_key(c, "depth", "must be 18, 34, 50, 101 or 152");
    rc.base_width = get_int(c, "base_width", 1, 1024);
    rc.in_channels = (int)x.dim(1);
    rc.bn_eps = get_pos_float(c, "bn_eps");
    rc.num_stages = get_int(c, "num_stages", 1, 4);
    rc.maxpool = get_bool(c, "maxpool");
    rc.stem_channels = get_int(c, "stem_channels", 0, 4096);
    ResNet net;
    net.load(c.ws, "", rc);
    std::array<Tensor, 4> outs = net.forward(x, ctx);
    Outputs o;
    for (int s = 0; s < rc.num_stages; ++s) o[std::string("c").append(std::to_string(s + 2))] = outs[s];
    return o;
}

}  // namespace

std::vector<GoldenGraph> golden_graphs_layers() {
    return {
        {"layers_linear", run_linear},
        {"layers_conv2d", run_conv2d},
        {"layers_conv_transpose2d", run_conv_transpose2d},
        {"layers_maxpool2d", run_maxpool2d},
        {"layers_adaptive_avgpool2d", run_adaptive_avgpool2d},
        {"layers_relu", run_relu},
        {"layers_add", run_add},
        {"layers_concat", run_concat},
        {"layers_upsample_nearest", run_upsample_nearest},
        {"layers_upsample_bilinear", run_upsample_bilinear},
        {"layers_basicblock", run_block<BasicBlock>},
        {"layers_bottleneck", run_block<Bottleneck>},
        {"layers_resnet", run_resnet},
    };
}

}  // namespace p3d
