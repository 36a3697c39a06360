#include "pro3d/models/bev/height_net.h"

#include <cmath>
#include <cstring>
#include <vector>

#include "engine/kernels/channel_ops.h"
#include "engine/parallel.h"
#include "layers/precision.h"

namespace p3d {

// ---------------------------------------------------------------------------------------------

void Aspp::load(WeightStore& ws, const std::string& p, int cin_, int mid_) {
    cin = cin_, mid = mid_;
    Conv2dGeom g1;
    g1.cin = cin, g1.cout = mid;
    b1.load(ws, p + ".aspp1.atrous_conv", g1, false, {p + ".aspp1.bn"}, Act::relu);
    Conv2d* br[3] = {&b2, &b3, &b4};
    const int dil[3] = {6, 12, 18};
    for (int i = 0; i < 3; ++i) {
        Conv2dGeom g;
        g.cin = cin, g.cout = mid, g.kh = g.kw = 3, g.ph = g.pw = g.dh = g.dw = dil[i];
        const std::string q = p + ".aspp" + std::to_string(i + 2);
        br[i]->load(ws, q + ".atrous_conv", g, false, {q + ".bn"}, Act::relu);
    }
    {
        Tensor w = ws.get(p + ".global_avg_pool.1.weight", {mid, cin, 1, 1});
        Tensor sc, sh;
        load_bn_affine(ws, p + ".global_avg_pool.2", mid, 1e-5f, sc, sh);
        for (int o = 0; o < mid; ++o)
            for (int i = 0; i < cin; ++i) w.data()[(int64_t)o * cin + i] *= sc.data()[o];
        gp.load_raw(w.data(), sh.data(), cin, mid, Act::relu, ws.precision);
    }
    {
        Tensor w = ws.get(p + ".conv1.weight", {mid, 5 * mid, 1, 1});
        Tensor sc, sh;
        load_bn_affine(ws, p + ".bn1", mid, 1e-5f, sc, sh);
        Tensor w4 = Tensor::empty({mid, 4 * mid, 1, 1}), w5 = Tensor::empty({mid, mid});
        for (int o = 0; o < mid; ++o) {
            const float* src = w.data() + (int64_t)o * 5 * mid;
            for (int i = 0; i < 4 * mid; ++i) w4.data()[(int64_t)o * 4 * mid + i] = src[i] * sc.data()[o];
            for (int i = 0; i < mid; ++i) w5.data()[(int64_t)o * mid + i] = src[4 * mid + i] * sc.data()[o];
        }
        Conv2dGeom g;
        g.cin = 4 * mid, g.cout = mid;
        fuse.g = g;
        fuse.act = Act::relu;
        fuse.bias = sh;
        fuse.w = conv2d_pack(g, w4.data(), KernelIsa::best, WinoMode::auto_, WinoWeights::both, 0, conv_precision(ws.precision, g));
        gp_fuse.load_raw(w5.data(), nullptr, mid, mid, Act::none, ws.precision);
    }
}

Tensor Aspp::forward(const Tensor& x, Ctx& ctx) const {
    P3D_CHECK(x.ndim() == 4 && x.dim(1) == cin, "ASPP expects [N, ", cin, ", H, W], got ", x.shape().to_string());
    const int64_t n = x.dim(0), hw = x.dim(2) * x.dim(3);
    // pooled branch: mean over the map (double accumulation like PyTorch's CPU avg pool)
    Tensor pooled = ctx.arena.alloc({n, (int64_t)cin});
    parallel_for(n * cin, [&](int64_t j) {
        const float* xi = x.data() + j * hw;
        double s = 0;
        for (int64_t p = 0; p < hw; ++p) s += xi[p];
        pooled.data()[j] = (float)(s / (double)hw);
    });
    Tensor x5 = gp.forward(pooled, ctx);        // [N, mid]
    Tensor add5 = gp_fuse.forward(x5, ctx);     // [N, mid]: conv1's pooled-branch term
    Tensor cat = ctx.arena.alloc({n, 4 * (int64_t)mid, x.dim(2), x.dim(3)});
    const Conv2d* br[4] = {&b1, &b2, &b3, &b4};
    for (int i = 0; i < 4; ++i) {
        Tensor t = br[i]->forward(x, ctx);
        for (int64_t b = 0; b < n; ++b)
            std::memcpy(cat.data() + (b * 4 * mid + (int64_t)i * mid) * hw, t.data() + b * mid * hw,
                        sizeof(float) * mid * hw);
    }
    Tensor res = ctx.arena.alloc({n, (int64_t)mid, x.dim(2), x.dim(3)});
    parallel_for(n * mid, [&](int64_t j) {
        float* r = res.data() + j * hw;
        const float v = add5.data()[j];
        for (int64_t p = 0; p < hw; ++p) r[p] = v;
    });
    return fuse.forward(cat, ctx, &res);
}

// ---------------------------------------------------------------------------------------------

// ---------------------------------------------------------------------------------------------

void HeightNet::load(WeightStore& ws, const std::string& p, int cin_, int mid_, int context_, int bins_,
                     int dcn_groups) {
    cin = cin_, mid = mid_, context = context_, bins = bins_;
    Conv2dGeom g3;
    g3.cin = cin, g3.cout = mid, g3.kh = g3.kw = 3, g3.ph = g3.pw = 1;
    reduce.load(ws, p + ".reduce_conv.0", g3, true, {p + ".reduce_conv.1"}, Act::relu);
    // BatchNorm1d(27) kept as its own affine (PyTorch's eval form x * alpha + beta) rather than
    // folded into fc1: the camera vector holds values ~1e3 (fx, fy) whose normalisation cancels
    // digits, and folding would round differently from the reference.
    load_bn_affine(ws, p + ".bn", 27, 1e-5f, cam_scale, cam_shift);
    ctx_fc1.load(ws, p + ".context_mlp.fc1", 27, mid, true, Act::relu);
    ctx_fc2.load(ws, p + ".context_mlp.fc2", mid, mid, true);
    h_fc1.load(ws, p + ".height_mlp.fc1", 27, mid, true, Act::relu);
    h_fc2.load(ws, p + ".height_mlp.fc2", mid, mid, true);
    auto se = [&](Linear& l, const std::string& name, Act a) {
        Tensor w = ws.get(name + ".weight", {mid, mid, 1, 1});
        Tensor b = ws.get(name + ".bias", {mid});
        l.load_raw(w.data(), b.data(), mid, mid, a, ws.precision);
    };
    se(ctx_se_r, p + ".context_se.conv_reduce", Act::relu);
    se(ctx_se_e, p + ".context_se.conv_expand", Act::none);
    se(h_se_r, p + ".height_se.conv_reduce", Act::relu);
    se(h_se_e, p + ".height_se.conv_expand", Act::none);
    Conv2dGeom g1;
    g1.cin = mid, g1.cout = context;
    context_conv.load(ws, p + ".context_conv", g1, true);
    for (int i = 0; i < 3; ++i) blocks[i].load(ws, p + ".height_conv." + std::to_string(i), mid, mid, 1, false);
    aspp.load(ws, p + ".height_conv.3", mid, mid);
    dcn.load(ws, p + ".height_conv.4", mid, dcn_groups);
    g1.cout = bins;
    height_layer.load(ws, p + ".height_layer", g1, true);
}

void HeightNet::forward(const Tensor& x, const Tensor& cam_vec, Ctx& ctx, Tensor& logits, Tensor& ctx_out) const {
    P3D_CHECK(x.ndim() == 4 && x.dim(1) == cin, "HeightNet expects [N, ", cin, ", H, W], got ", x.shape().to_string());
    const int64_t n = x.dim(0), hw = x.dim(2) * x.dim(3);
    P3D_CHECK(cam_vec.numel() == n * 27, "HeightNet camera vector must be [", n, ", 27], got ",
              cam_vec.shape().to_string());
    Tensor v = ctx.arena.alloc({n, 27});
    for (int64_t b = 0; b < n; ++b)
        for (int i = 0; i < 27; ++i)
            v.data()[b * 27 + i] = cam_vec.data()[b * 27 + i] * cam_scale.data()[i] + cam_shift.data()[i];
    Tensor r = reduce.forward(x, ctx);  // [N, mid, H, W]
    // context branch
    {
        Tensor g = ctx_se_e.forward(ctx_se_r.forward(ctx_fc2.forward(ctx_fc1.forward(v, ctx), ctx), ctx), ctx);
        Tensor t = ctx.arena.alloc(r.shape());
        se_gate_nchw_f32(r.data(), g.data(), n, mid, hw, t.data());
        ctx_out = context_conv.forward(t, ctx);
    }
    // height branch
    Tensor g = h_se_e.forward(h_se_r.forward(h_fc2.forward(h_fc1.forward(v, ctx), ctx), ctx), ctx);
    Tensor h = ctx.arena.alloc(r.shape());
    se_gate_nchw_f32(r.data(), g.data(), n, mid, hw, h.data());
    r = Tensor();
    for (const BasicBlock& blk : blocks) h = blk.forward(std::move(h), ctx);
    h = aspp.forward(h, ctx);
    h = dcn.forward(h, ctx);
    logits = height_layer.forward(h, ctx);
}

}  // namespace p3d
