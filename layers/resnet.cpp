#include "layers/resnet.h"

namespace p3d {

static Conv2dGeom geom(int cin, int cout, int k, int stride, int pad, int dil = 1) {
    Conv2dGeom g;
    g.cin = cin;
    g.cout = cout;
    g.kh = g.kw = k;
    g.sh = g.sw = stride;
    g.ph = g.pw = pad;
    g.dh = g.dw = dil;
    return g;
}

static void load_downsample(WeightStore& ws, const std::string& prefix, int in, int out, int stride, float eps,
                            Conv2d& down) {
    down.load(ws, join_name(prefix, "downsample.0"), geom(in, out, 1, stride, 0), false,
              BnSpec{join_name(prefix, "downsample.1"), eps}, Act::none);
}

void BasicBlock::load(WeightStore& ws, const std::string& p, int in_, int planes_, int stride_, bool downsample,
                      float eps, int dil) {
    P3D_CHECK(in_ > 0 && planes_ > 0 && stride_ >= 1 && dil >= 1, p, ": bad BasicBlock(", in_, ", ", planes_, ", ", stride_, ")");
    in = in_;
    planes = planes_;
    stride = stride_;
    // Without a downsample the identity must already have the output's shape.
    P3D_CHECK(downsample || (in == planes && stride == 1), p, ": BasicBlock(", in, ", ", planes, ", stride ", stride,
              ") needs a downsample");
    conv1.load(ws, join_name(p, "conv1"), geom(in, planes, 3, stride, dil, dil), false, BnSpec{join_name(p, "bn1"), eps}, Act::relu);
    conv2.load(ws, join_name(p, "conv2"), geom(planes, planes, 3, 1, dil, dil), false, BnSpec{join_name(p, "bn2"), eps}, Act::relu);
    has_down = downsample;
    if (has_down) load_downsample(ws, p, in, planes, stride, eps, down);
}

Tensor BasicBlock::forward(Tensor x, Ctx& ctx) const {
    Tensor identity = has_down ? down.forward(x, ctx) : x;
    Tensor out = conv1.forward(x, ctx);
    x = Tensor();                                           // identity may now own the storage alone
    return conv2.forward_onto(out, ctx, std::move(identity));  // relu(bn2(conv2(out)) + identity)
}

void Bottleneck::load(WeightStore& ws, const std::string& p, int in_, int planes_, int stride_, bool downsample,
                      float eps, int dil) {
    P3D_CHECK(in_ > 0 && planes_ > 0 && stride_ >= 1 && dil >= 1, p, ": bad Bottleneck(", in_, ", ", planes_, ", ", stride_, ")");
    in = in_;
    planes = planes_;
    stride = stride_;
    P3D_CHECK(downsample || (in == planes * kExpansion && stride == 1), p, ": Bottleneck(", in, ", ", planes,
              ", stride ", stride, ") needs a downsample");
    conv1.load(ws, join_name(p, "conv1"), geom(in, planes, 1, 1, 0), false, BnSpec{join_name(p, "bn1"), eps}, Act::relu);
    conv2.load(ws, join_name(p, "conv2"), geom(planes, planes, 3, stride, dil, dil), false, BnSpec{join_name(p, "bn2"), eps}, Act::relu);
    conv3.load(ws, join_name(p, "conv3"), geom(planes, planes * kExpansion, 1, 1, 0), false, BnSpec{join_name(p, "bn3"), eps},
               Act::relu);
    has_down = downsample;
    if (has_down) load_downsample(ws, p, in, planes * kExpansion, stride, eps, down);
}

Tensor Bottleneck::forward(Tensor x, Ctx& ctx) const {
    Tensor identity = has_down ? down.forward(x, ctx) : x;
    Tensor a = conv1.forward(x, ctx);
    x = Tensor();  // identity may now own the storage alone
    Tensor b = conv2.forward(a, ctx);
    a = Tensor();  // hand a's range back to the arena before conv3 allocates
    return conv3.forward_onto(b, ctx, std::move(identity));
}

std::array<int, 4> resnet_blocks(int depth) {
    switch (depth) {
        case 18: return {2, 2, 2, 2};
        case 34: return {3, 4, 6, 3};
        case 50: return {3, 4, 6, 3};
        case 101: return {3, 4, 23, 3};
        case 152: return {3, 8, 36, 3};
    }
    P3D_CHECK(false, "resnet depth must be 18, 34, 50, 101 or 152 (got ", depth, ")");
    return {};
}
bool resnet_uses_bottleneck(int depth) {
    resnet_blocks(depth);
    return depth >= 50;
}

int ResNet::out_channels(int s) const {
    P3D_CHECK(s >= 0 && s < cfg.num_stages, "resnet stage ", s, " out of range");
    return (cfg.base_width << s) * (resnet_uses_bottleneck(cfg.depth) ? Bottleneck::kExpansion : BasicBlock::kExpansion);
}

void ResNet::load(WeightStore& ws, const std::string& prefix, const ResNetConfig& c) {
    const std::array<int, 4> blocks = resnet_blocks(c.depth);
    const bool bottle = resnet_uses_bottleneck(c.depth);
    P3D_CHECK(c.base_width > 0 && c.in_channels > 0 && c.stem_channels >= 0 && c.bn_eps > 0.f, "resnet: bad config");
    P3D_CHECK(c.num_stages >= 1 && c.num_stages <= 4, "resnet: num_stages must be 1..4 (got ", c.num_stages, ")");
    cfg = c;
    const int stem = c.stem_channels > 0 ? c.stem_channels : c.base_width;
    conv1.load(ws, join_name(prefix, "conv1"), geom(c.in_channels, stem, 7, 2, 3), false,
               BnSpec{join_name(prefix, "bn1"), c.bn_eps}, Act::relu);
    int in = stem;
    for (int s = 0; s < 4; ++s) {
        basic[s].clear();
        bottleneck[s].clear();
        if (s >= c.num_stages) continue;
        const int planes = c.base_width << s, stride = s == 0 ? 1 : 2;
        const std::string layer = join_name(prefix, "layer" + std::to_string(s + 1));
        for (int b = 0; b < blocks[s]; ++b) {
            const std::string name = layer + "." + std::to_string(b);
            const int st = b == 0 ? stride : 1;
            if (bottle) {
                // torchvision adds a downsample iff stride != 1 or the channels change.
                const bool down = b == 0 && (st != 1 || in != planes * Bottleneck::kExpansion);
                bottleneck[s].emplace_back().load(ws, name, in, planes, st, down, c.bn_eps);
                in = planes * Bottleneck::kExpansion;
            } else {
                const bool down = b == 0 && (st != 1 || in != planes);
                basic[s].emplace_back().load(ws, name, in, planes, st, down, c.bn_eps);
                in = planes;
            }
        }
    }
}

void ResNet::check_input(const Tensor& x) const {
    P3D_CHECK(x.ndim() == 4 && x.dim(1) == cfg.in_channels, "resnet expects [N, ", cfg.in_channels, ", H, W], got ",
              x.shape().to_string());
}

std::array<Tensor, 4> ResNet::forward(const Tensor& x, Ctx& ctx) const {
    std::array<Tensor, 4> outs;
    forward_each(x, ctx, [&](int s, const Tensor& h) { outs[s] = h; });
    return outs;
}

}  // namespace p3d
