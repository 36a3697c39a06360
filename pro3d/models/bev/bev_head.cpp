#include "pro3d/models/bev/bev_head.h"

#include <cstring>

namespace p3d {

const char* const CenterHead::kBranchNames[kBranches] = {"reg", "height", "dim", "rot", "vel", "heatmap"};

void BevTrunk::load(WeightStore& ws, const std::string& p, int cin, int base, const std::vector<int>& blocks,
                    const std::vector<int>& strides) {
    P3D_CHECK(blocks.size() == strides.size() && !blocks.empty(), p, ": trunk blocks/strides mismatch");
    Conv2dGeom g;
    g.cin = cin, g.cout = base, g.kh = g.kw = 7, g.sh = g.sw = 2, g.ph = g.pw = 3;
    stem.load(ws, p + ".conv1", g, false, {p + ".bn1"}, Act::relu);
    stages.assign(blocks.size(), {});
    int in = base;
    for (size_t s = 0; s < blocks.size(); ++s) {
        const int planes = base << s;
        stages[s].resize(blocks[s]);
        for (int b = 0; b < blocks[s]; ++b) {
            const int st = b == 0 ? strides[s] : 1;
            const bool down = b == 0 && (st != 1 || in != planes);
            stages[s][b].load(ws, p + ".layer" + std::to_string(s + 1) + "." + std::to_string(b), in, planes, st, down);
            in = planes;
        }
    }
}

void BevTrunk::forward(const Tensor& x, Ctx& ctx, Tensor* outs) const {
    Tensor h = stem.forward(x, ctx);
    for (size_t s = 0; s < stages.size(); ++s) {
        for (const BasicBlock& b : stages[s]) h = b.forward(std::move(h), ctx);
        outs[s] = h;
    }
}

void CenterHead::load(WeightStore& ws, const std::string& p, int in, int share, int head_conv,
                      const std::vector<int>& task_classes) {
    Conv2dGeom g;
    g.cin = in, g.cout = share, g.kh = g.kw = 3, g.ph = g.pw = 1;
    shared.load(ws, p + ".shared_conv.conv", g, false, {p + ".shared_conv.bn"}, Act::relu);
    tasks.assign(task_classes.size(), {});
    this->head_conv = head_conv;
    const int ks[kBranches - 1] = {2, 1, 3, 2, 2};
    for (size_t t = 0; t < task_classes.size(); ++t) {
        Task& T = tasks[t];
        T.n_cls = task_classes[t];
        Conv2dGeom gm;
        gm.cin = share, gm.cout = head_conv, gm.kh = gm.kw = 3, gm.ph = gm.pw = 1;
        std::vector<std::string> mids;
        std::vector<BnSpec> bns;
        for (int b = 0; b < kBranches; ++b) {
            const std::string q = p + ".task_heads." + std::to_string(t) + "." + kBranchNames[b];
            mids.push_back(q + ".0.conv");
            bns.push_back({q + ".0.bn"});
        }
        T.mid.load_stacked(ws, mids, gm, false, bns, Act::relu);
        for (int b = 0; b < kBranches; ++b) {
            const std::string q = p + ".task_heads." + std::to_string(t) + "." + kBranchNames[b];
            Conv2dGeom go = gm;
            go.cin = head_conv, go.cout = b < kBranches - 1 ? ks[b] : T.n_cls;
            T.out[b].load(ws, q + ".1", go, true);
        }
    }
}

void CenterHead::forward(Tensor x, Ctx& ctx, std::vector<TaskHeadOutputs>& out, Tensor* shared_tap) const {
    Tensor s;
    {
        auto t = ctx.prof.scope("bev.head.shared");
        s = shared.forward(x, ctx);
    }
    x = Tensor();
    if (shared_tap) *shared_tap = s;
    if (out.size() != tasks.size()) out.resize(tasks.size());  // once: the caller reuses `out`
    for (size_t t = 0; t < tasks.size(); ++t) {
        const Task& T = tasks[t];
        Tensor* dst[kBranches] = {&out[t].reg, &out[t].height, &out[t].dim, &out[t].rot, &out[t].vel, &out[t].heatmap};
        Tensor m;
        {
            auto tm = ctx.prof.scope("bev.head.mid");
            m = T.mid.forward(s, ctx);  // [N, 6 * head_conv, Y, X]
        }
        const int64_t N = m.dim(0), Y = m.dim(2), X = m.dim(3);
        for (int b = 0; b < kBranches; ++b) {
            auto to = ctx.prof.scope("bev.head.out");
            Tensor mb;
            if (N == 1) {  // branch b's channels are contiguous: a view
                mb = m.index0(0).slice0((int64_t)b * head_conv, (int64_t)(b + 1) * head_conv).reshape({1, head_conv, Y, X});
            } else {
                mb = ctx.arena.alloc({N, head_conv, Y, X});
                const int64_t plane = (int64_t)head_conv * Y * X;
                for (int64_t i = 0; i < N; ++i)
                    std::memcpy(mb.data() + i * plane, m.data() + (i * kBranches + b) * plane, sizeof(float) * plane);
            }
            *dst[b] = T.out[b].forward(mb, ctx);
        }
    }
}

}  // namespace p3d
