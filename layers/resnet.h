#pragma once
// ResNet (torchvision / mmdet "pytorch" style: stride on the 3x3 conv of a Bottleneck), returning
// C2..C5. Parameter names are torchvision's (conv1, bn1, layer1.0.conv1, layer1.0.downsample.0/1,
// ...; no fc), which mmdet's ResNet shares. Every BatchNorm is folded into its conv at load; the
// ReLUs and the residual add run in the conv epilogue (Conv2d::forward's residual argument).
#include <array>
#include <string>
#include <vector>

#include "layers/conv.h"
#include "layers/pool.h"

namespace p3d {

// Joins a module prefix and a child name the way state-dict keys are built ("" + "conv1" = "conv1").
inline std::string join_name(const std::string& prefix, const std::string& child) {
    return prefix.empty() ? child : prefix + "." + child;
}

// conv1 3x3 (stride) -> bn1 -> ReLU -> conv2 3x3 -> bn2, + identity (or downsample(x)) -> ReLU.
struct BasicBlock {
    static constexpr int kExpansion = 1;
    int in = 0, planes = 0, stride = 1;
    Conv2d conv1, conv2;  // [planes, in, 3, 3], [planes, planes, 3, 3]
    bool has_down = false;
    Conv2d down;          // downsample.0 (1x1, stride) + downsample.1 (BN): [planes, in, 1, 1]

    // Reads prefix.{conv1,bn1,conv2,bn2}[,downsample.0,downsample.1]. `dilation` is the 3x3 convs'
    // dilation (= their padding), 1 for every standard ResNet.
    void load(WeightStore& ws, const std::string& prefix, int in, int planes, int stride, bool downsample,
              float bn_eps = 1e-5f, int dilation = 1);
    int out_channels() const { return planes * kExpansion; }
    // x [N, in, H, W] -> [N, planes, H/stride, W/stride]
    // x by value: pass it with std::move when the caller no longer needs it, so the residual sum
    // can overwrite the shortcut's storage (Conv2d::forward_onto).
    Tensor forward(Tensor x, Ctx& ctx) const;
};

// conv1 1x1 -> bn1 -> ReLU -> conv2 3x3 (stride) -> bn2 -> ReLU -> conv3 1x1 (x4) -> bn3,
// + identity (or downsample(x)) -> ReLU.
struct Bottleneck {
    static constexpr int kExpansion = 4;
    int in = 0, planes = 0, stride = 1;
    Conv2d conv1, conv2, conv3;  // [planes, in, 1, 1], [planes, planes, 3, 3], [4 planes, planes, 1, 1]
    bool has_down = false;
    Conv2d down;                 // [4 planes, in, 1, 1], stride

    void load(WeightStore& ws, const std::string& prefix, int in, int planes, int stride, bool downsample,
              float bn_eps = 1e-5f, int dilation = 1);
    int out_channels() const { return planes * kExpansion; }
    // x [N, in, H, W] -> [N, 4 planes, H/stride, W/stride]
    // x by value: pass it with std::move when the caller no longer needs it, so the residual sum
    // can overwrite the shortcut's storage (Conv2d::forward_onto).
    Tensor forward(Tensor x, Ctx& ctx) const;
};

struct ResNetConfig {
    int depth = 50;          // 18 | 34 | 50 | 101 | 152
    int base_width = 64;     // 64 = torchvision; smaller for tests (full depth, reduced width).
                             // Stage s (0..3) has planes base_width * 2^s.
    int in_channels = 3;
    float bn_eps = 1e-5f;
    // Beyond torchvision (mmdet options used by BEVHeight's BEV trunk: in_channels 80,
    // base_width 160, num_stages 3, maxpool false):
    int num_stages = 4;      // 1..4; forward's outputs past num_stages are undefined tensors
    bool maxpool = true;     // the stem's 3x3 s2 p1 max-pool
    int stem_channels = 0;   // conv1's output channels; 0 = base_width
};

// Blocks per stage for a depth, and whether it uses Bottlenecks. Throws ShapeError for other depths.
std::array<int, 4> resnet_blocks(int depth);
bool resnet_uses_bottleneck(int depth);

struct ResNet {
    ResNetConfig cfg;
    Conv2d conv1;  // 7x7 s2 p3 + bn1 + ReLU: [stem, in_channels, 7, 7]
    MaxPool2d pool = MaxPool2d::make(3, 2, 1);
    std::array<std::vector<BasicBlock>, 4> basic;       // used when depth is 18 / 34
    std::array<std::vector<Bottleneck>, 4> bottleneck;  // used when depth is 50 / 101 / 152

    // prefix: "" or e.g. "backbone.img_backbone". Checks every weight's shape; no fc is read.
    void load(WeightStore& ws, const std::string& prefix, const ResNetConfig& cfg);
    // Output channels of stage s (C2..C5 = s 0..3).
    int out_channels(int s) const;
    // x [N, in_channels, H, W] -> C2..C5: [N, planes_s * expansion, H/4 .. H/32, W/4 .. W/32]
    // (strides 2, 4, 8, 16 without the max-pool).
    std::array<Tensor, 4> forward(const Tensor& x, Ctx& ctx) const;
    // The same, handing each stage output to on_stage(s, const Tensor&) as soon as it exists and
    // keeping none: a consumer (an FPN) can reduce it right away, so C2..C4 need not stay alive.
    template <class F>
    void forward_each(const Tensor& x, Ctx& ctx, F&& on_stage) const {
        check_input(x);
        static constexpr const char* kStage[4] = {"resnet.layer1", "resnet.layer2", "resnet.layer3", "resnet.layer4"};
        Tensor h;
        {
            auto t = ctx.prof.scope("resnet.stem");
            h = conv1.forward(x, ctx);
            if (cfg.maxpool) h = pool.forward(h, ctx);
        }
        for (int s = 0; s < cfg.num_stages; ++s) {
            {
                auto t = ctx.prof.scope(kStage[s < 4 ? s : 3]);
                for (const BasicBlock& b : basic[s]) h = b.forward(std::move(h), ctx);
                for (const Bottleneck& b : bottleneck[s]) h = b.forward(std::move(h), ctx);
            }
            on_stage(s, static_cast<const Tensor&>(h));
        }
    }

  private:
    void check_input(const Tensor& x) const;
};

}  // namespace p3d
