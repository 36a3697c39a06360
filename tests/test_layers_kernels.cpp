// Fast kernels vs their naive twins on awkward shapes: pool, resize, conv-transpose, eltwise.
// Exact ops (max, copies, index selection) must match bit for bit; sums within 1e-5.
// Plus: results are bit-identical for 1 and 2 threads, and a ResNet frame makes no new arena
// blocks after the first (no per-frame heap allocation).
#include <cstring>
#include <vector>

#include "engine/kernels/conv_transpose2d.h"
#include "engine/kernels/eltwise.h"
#include "engine/kernels/pool.h"
#include "engine/kernels/resize.h"
#include "engine/parallel.h"
#include "layers/resnet.h"
#include "test_layers_util.h"

using namespace p3d;
using test::rand_tensor;

TEST_CASE("maxpool2d fast == ref (bit-exact) over kernel/stride/pad/dilation/ceil sweeps", "[kernel]") {
    uint32_t seed = 100;
    int tested = 0;
    for (int n : {1, 2})
        for (int c : {1, 3})
            for (int h : {1, 2, 7, 16})
                for (int w : {1, 5, 17})
                    for (int k : {1, 2, 3, 5})
                        for (int s : {1, 2, 3})
                            for (int p = 0; 2 * p <= k; ++p)
                                for (int d : {1, 2})
                                    for (bool ceil : {false, true}) {
                                        Pool2dShape ps{n, c, h, w, k, k, s, s, p, p, d, d, ceil};
                                        if (ps.oh() <= 0 || ps.ow() <= 0) continue;
                                        Tensor x = rand_tensor({n, c, h, w}, seed++);
                                        if (tested % 7 == 0) x.data()[x.numel() / 2] = NAN;  // NaN propagation
                                        std::vector<float> a((size_t)n * c * ps.oh() * ps.ow()), b(a.size());
                                        maxpool2d_nchw_f32(ps, x.data(), a.data());
                                        maxpool2d_nchw_f32_ref(ps, x.data(), b.data());
                                        INFO("n" << n << " c" << c << " " << h << "x" << w << " k" << k << " s" << s << " p" << p
                                                 << " d" << d << " ceil" << ceil);
                                        REQUIRE(test::bit_equal(a.data(), b.data(), (int64_t)a.size(), "maxpool"));
                                        ++tested;
                                    }
    CHECK(tested > 500);
}

TEST_CASE("maxpool2d 3x3/2 vector path (16 outputs per step) == ref, bit-exact with NaNs and -inf", "[kernel]") {
    uint32_t seed = 7000;
    for (int w : {33, 34, 35, 64, 97, 130})
        for (int h : {5, 8})
            for (int p : {0, 1})
                for (bool ceil : {false, true}) {
                    Pool2dShape ps{2, 3, h, w, 3, 3, 2, 2, p, p, 1, 1, ceil};
                    Tensor x = rand_tensor({2, 3, h, w}, seed++);
                    float* d = x.data();
                    d[(w + 5) % x.numel()] = NAN;  // two different NaN payloads: the later one wins
                    d[(w + 6) % x.numel()] = -NAN;
                    d[(3 * w + 20) % x.numel()] = -INFINITY;
                    d[x.numel() - 1] = NAN;  // in the last window of the last plane
                    std::vector<float> a((size_t)2 * 3 * ps.oh() * ps.ow()), b(a.size());
                    maxpool2d_nchw_f32(ps, x.data(), a.data());
                    maxpool2d_nchw_f32_ref(ps, x.data(), b.data());
                    INFO(h << "x" << w << " p" << p << " ceil" << ceil);
                    REQUIRE(test::bit_equal(a.data(), b.data(), (int64_t)a.size(), "maxpool 3x3/2"));
                }
}

TEST_CASE("maxpool2d output size follows PyTorch (ceil_mode drops windows starting in the padding)", "[kernel]") {
    // Values from torch.nn.MaxPool2d on these sizes.
    CHECK(Pool2dShape::out_size(7, 2, 2, 0, 1, true) == 4);
    CHECK(Pool2dShape::out_size(7, 2, 2, 0, 1, false) == 3);
    CHECK(Pool2dShape::out_size(8, 3, 2, 1, 1, true) == 5);
    CHECK(Pool2dShape::out_size(5, 3, 3, 1, 1, true) == 2);  // 3rd window would start in the right padding
    CHECK(Pool2dShape::out_size(6, 2, 2, 1, 1, true) == 4);
    CHECK(Pool2dShape::out_size(112 * 2, 3, 2, 1, 1, false) == 112);
    CHECK(Pool2dShape::out_size(1, 2, 2, 1, 1, false) == 1);
}

TEST_CASE("adaptive avgpool fast == ref", "[kernel]") {
    uint32_t seed = 200;
    for (int h : {1, 3, 7, 54})
        for (int w : {1, 4, 10, 96})
            for (int oh : {1, 2, 3, 5})
                for (int ow : {1, 3, 4}) {
                    Tensor x = rand_tensor({6, h, w}, seed++);
                    std::vector<float> a((size_t)6 * oh * ow), b(a.size());
                    adaptive_avgpool2d_nchw_f32(6, h, w, oh, ow, x.data(), a.data());
                    adaptive_avgpool2d_nchw_f32_ref(6, h, w, oh, ow, x.data(), b.data());
                    INFO(h << "x" << w << " -> " << oh << "x" << ow);
                    REQUIRE(test::bit_equal(a.data(), b.data(), (int64_t)a.size(), "adaptive avgpool"));
                }
}

TEST_CASE("nearest / bilinear upsample fast == ref (bit-exact)", "[kernel]") {
    uint32_t seed = 300;
    for (int h : {1, 2, 5, 27})
        for (int w : {1, 3, 8, 48})
            for (int oh : {1, 2, 4, 5, 11, 54})
                for (int ow : {1, 3, 6, 16, 96}) {
                    Tensor x = rand_tensor({3, h, w}, seed++);
                    const size_t n = (size_t)3 * oh * ow;
                    std::vector<float> a(n), b(n);
                    for (double sf : {0.0, 1.5}) {
                        float rh = resize_scale(h, oh, false, sf), rw = resize_scale(w, ow, false, sf);
                        upsample_nearest_nchw_f32(3, h, w, oh, ow, rh, rw, x.data(), a.data());
                        upsample_nearest_nchw_f32_ref(3, h, w, oh, ow, rh, rw, x.data(), b.data());
                        INFO("nearest " << h << "x" << w << " -> " << oh << "x" << ow << " sf " << sf);
                        REQUIRE(test::bit_equal(a.data(), b.data(), (int64_t)n, "nearest"));
                    }
                    for (bool ac : {false, true}) {
                        float rh = resize_scale(h, oh, ac, 0.0), rw = resize_scale(w, ow, ac, 0.0);
                        upsample_bilinear_nchw_f32(3, h, w, oh, ow, rh, rw, ac, x.data(), a.data());
                        upsample_bilinear_nchw_f32_ref(3, h, w, oh, ow, rh, rw, ac, x.data(), b.data());
                        INFO("bilinear " << h << "x" << w << " -> " << oh << "x" << ow << " ac " << ac);
                        REQUIRE(test::bit_equal(a.data(), b.data(), (int64_t)n, "bilinear"));
                    }
                }
}

TEST_CASE("resize index rules match ATen on hand-checked cases", "[kernel]") {
    // nearest 5 -> 3 (scale 5/3): src = floor(dst * 1.6667) = 0, 1, 3.
    float x[5] = {10, 11, 12, 13, 14}, y[3];
    upsample_nearest_nchw_f32(1, 1, 5, 1, 3, 1.f, resize_scale(5, 3, false, 0.0), x, y);
    CHECK(y[0] == 10);
    CHECK(y[1] == 11);
    CHECK(y[2] == 13);
    // bilinear 2 -> 4, align_corners=false: src = 0.5*(d+0.5)-0.5 = -0.25(->0), 0.25, 0.75, 1.25(->i0=1).
    float a[2] = {0, 4}, b[4];
    upsample_bilinear_nchw_f32(1, 1, 2, 1, 4, 1.f, resize_scale(2, 4, false, 0.0), false, a, b);
    CHECK(b[0] == 0.f);
    CHECK(b[1] == 1.f);
    CHECK(b[2] == 3.f);
    CHECK(b[3] == 4.f);
    // align_corners=true 2 -> 3: 0, 2, 4.
    float c[3];
    upsample_bilinear_nchw_f32(1, 1, 2, 1, 3, 1.f, resize_scale(2, 3, true, 0.0), true, a, c);
    CHECK(c[1] == 2.f);
    CHECK(c[2] == 4.f);
}

TEST_CASE("conv_transpose2d fast == ref over stride/pad/output_padding/dilation/groups/batch", "[kernel]") {
    struct G { int cin, cout, k, s, p, op, d, groups; };
    std::vector<G> geoms = {
        {4, 6, 2, 2, 0, 0, 1, 1},  {3, 5, 4, 4, 0, 0, 1, 1},  {17, 3, 1, 1, 0, 0, 1, 1}, {6, 4, 8, 8, 0, 0, 1, 2},
        {4, 6, 3, 2, 1, 1, 1, 1},  {4, 6, 3, 1, 2, 0, 2, 2},  {3, 3, 3, 3, 1, 0, 1, 1},  {5, 5, 3, 2, 0, 1, 1, 5},
        {2, 7, 5, 3, 2, 2, 1, 1},  {6, 6, 2, 2, 0, 1, 1, 3},  {1, 1, 3, 1, 1, 0, 3, 1},  {8, 16, 2, 2, 0, 0, 1, 1},
    };
    uint32_t seed = 400;
    Arena scratch;
    for (const G& q : geoms)
        for (int n : {1, 2})
            for (auto [h, w] : {std::pair{1, 1}, {3, 5}, {7, 4}, {16, 17}}) {
                ConvT2dGeom g{q.cin, q.cout, q.k, q.k, q.s, q.s, q.p, q.p, q.op, q.op, q.d, q.d, q.groups};
                ConvT2dShape s{g, n, h, w};
                if (s.oh() <= 0 || s.ow() <= 0 || (h > 8 && q.k > 3)) continue;  // keep the naive twin fast
                Tensor x = rand_tensor({n, g.cin, h, w}, seed++);
                Tensor wt = rand_tensor({g.cin, g.cout / g.groups, g.kh, g.kw}, seed++);
                Tensor b = rand_tensor({g.cout}, seed++);
                PackedConvT pw = conv_transpose2d_pack(g, wt.data());
                const size_t ny = (size_t)n * g.cout * s.oh() * s.ow();
                for (Act act : {Act::none, Act::relu}) {
                    std::vector<float> a(ny), e(ny);
                    conv_transpose2d_nchw_f32(s, x.data(), pw, b.data(), act, a.data(), scratch);
                    conv_transpose2d_nchw_f32_ref(s, x.data(), wt.data(), b.data(), act, e.data());
                    INFO("cin " << q.cin << " cout " << q.cout << " k" << q.k << " s" << q.s << " p" << q.p << " op" << q.op
                                << " d" << q.d << " g" << q.groups << " n" << n << " " << h << "x" << w);
                    REQUIRE(test::all_close(a.data(), e.data(), (int64_t)ny, 1e-5, 1e-5, "deconv"));
                }
                // No bias.
                std::vector<float> a(ny), e(ny);
                conv_transpose2d_nchw_f32(s, x.data(), pw, nullptr, Act::none, a.data(), scratch);
                conv_transpose2d_nchw_f32_ref(s, x.data(), wt.data(), nullptr, Act::none, e.data());
                REQUIRE(test::all_close(a.data(), e.data(), (int64_t)ny, 1e-5, 1e-5, "deconv no bias"));
            }
}

TEST_CASE("add / concat fast == ref", "[kernel]") {
    uint32_t seed = 500;
    for (int64_t n : {1, 7, 16, 17, 1000, 40000}) {
        Tensor a = rand_tensor({n}, seed++), b = rand_tensor({n}, seed++);
        if (n > 8) a.data()[3] = NAN;
        std::vector<float> y(n), e(n);
        for (Act act : {Act::none, Act::relu}) {
            add_f32(n, a.data(), b.data(), act, y.data());
            add_f32_ref(n, a.data(), b.data(), act, e.data());
            REQUIRE(test::bit_equal(y.data(), e.data(), n, "add"));
        }
        if (n > 8) CHECK(std::isnan(y[3]));  // torch.relu(NaN) is NaN
    }
    for (int64_t batch : {1, 3})
        for (int64_t hw : {1, 6, 35}) {
            int64_t cs[3] = {1, 17, 4};
            Tensor x0 = rand_tensor({batch, cs[0], hw}, seed++), x1 = rand_tensor({batch, cs[1], hw}, seed++),
                   x2 = rand_tensor({batch, cs[2], hw}, seed++);
            const float* xs[3] = {x0.data(), x1.data(), x2.data()};
            std::vector<float> y((size_t)(batch * 22 * hw)), e(y.size());
            concat_channels_nchw_f32(batch, hw, 3, xs, cs, y.data());
            concat_channels_nchw_f32_ref(batch, hw, 3, xs, cs, e.data());
            REQUIRE(test::bit_equal(y.data(), e.data(), (int64_t)y.size(), "concat"));
        }
}

// A random-weight ResNet written to a temp file, for the threading / allocation tests.
static std::string write_resnet(const ResNetConfig& c, uint32_t seed, const std::string& prefix = "",
                                const std::string& skip = "") {
    TensorWriter tw;
    auto conv = [&](const std::string& n, int64_t co, int64_t ci, int64_t k) {
        if (prefix + n + ".weight" != skip) tw.add(prefix + n + ".weight", rand_tensor({co, ci, k, k}, seed++, -0.3f, 0.3f));
    };
    auto bn = [&](std::string n, int64_t ch) {
        n = prefix + n;
        tw.add(n + ".weight", rand_tensor({ch}, seed++, 0.5f, 1.f));
        tw.add(n + ".bias", rand_tensor({ch}, seed++, -0.1f, 0.1f));
        tw.add(n + ".running_mean", rand_tensor({ch}, seed++, -0.1f, 0.1f));
        tw.add(n + ".running_var", rand_tensor({ch}, seed++, 0.5f, 1.5f));
    };
    conv("conv1", c.base_width, c.in_channels, 7);
    bn("bn1", c.base_width);
    auto blocks = resnet_blocks(c.depth);
    int in = c.base_width;
    for (int s = 0; s < 4; ++s) {
        int planes = c.base_width << s;
        for (int b = 0; b < blocks[s]; ++b) {
            std::string p = "layer" + std::to_string(s + 1) + "." + std::to_string(b);
            conv(p + ".conv1", planes, in, 3);
            bn(p + ".bn1", planes);
            conv(p + ".conv2", planes, planes, 3);
            bn(p + ".bn2", planes);
            if (b == 0 && (s > 0 || in != planes)) {
                conv(p + ".downsample.0", planes, in, 1);
                bn(p + ".downsample.1", planes);
            }
            in = planes;
        }
    }
    std::string path = test::temp_path("resnet18");
    tw.save(path);
    return path;
}

TEST_CASE("ResNet: bit-identical for 1 and 2 threads; no new arena blocks after frame 1", "[layer]") {
    ResNetConfig c;
    c.depth = 18;
    c.base_width = 8;
    std::string path = write_resnet(c, 7);
    TensorFile f = TensorFile::open(path);
    WeightStore ws(f);
    ResNet net;
    net.load(ws, "", c);
    ws.check_all_used();
    std::remove(path.c_str());
    Tensor x = rand_tensor({2, 3, 45, 61}, 11);
    const int before = num_threads();
    std::array<Tensor, 4> ref;
    for (int threads : {1, 2}) {
        set_num_threads(threads);
        Ctx ctx;
        std::array<Tensor, 4> o = net.forward(x, ctx);
        for (int s = 0; s < 4; ++s) o[s] = o[s].clone();
        if (threads == 1) {
            ref = o;
            CHECK(ref[0].shape() == Shape{2, 8, 12, 16});
            CHECK(ref[3].shape() == Shape{2, 64, 2, 2});
        } else {
            for (int s = 0; s < 4; ++s) REQUIRE(test::bit_equal(o[s].data(), ref[s].data(), o[s].numel(), "threads"));
        }
        size_t blocks = ctx.arena.blocks_created();
        for (int frame = 0; frame < 2; ++frame) {
            std::array<Tensor, 4> again = net.forward(x, ctx);
            CHECK(ctx.arena.blocks_created() == blocks);
            REQUIRE(test::bit_equal(again[3].data(), ref[3].data(), again[3].numel(), "repeat"));
        }
    }
    set_num_threads(before);
}

TEST_CASE("ResNet loads under a module prefix; missing weights and bad configs are errors", "[layer]") {
    ResNetConfig c;
    c.depth = 18;
    c.base_width = 4;
    {
        std::string path = write_resnet(c, 21, "backbone.img_backbone.");
        TensorFile f = TensorFile::open(path);
        WeightStore ws(f);
        ResNet net;
        net.load(ws, "backbone.img_backbone", c);
        ws.check_all_used();
        std::remove(path.c_str());
        Ctx ctx;
        std::array<Tensor, 4> o = net.forward(rand_tensor({1, 3, 32, 32}, 3), ctx);
        CHECK(o[3].shape() == Shape{1, 32, 1, 1});
        CHECK(net.out_channels(3) == 32);
    }
    {
        std::string path = write_resnet(c, 21, "", "layer3.0.downsample.0.weight");
        TensorFile f = TensorFile::open(path);
        WeightStore ws(f);
        ResNet net;
        CHECK_THROWS_WITH(net.load(ws, "", c), Catch::Contains("layer3.0.downsample.0.weight"));
        std::remove(path.c_str());
    }
    {
        std::string path = write_resnet(c, 21);
        TensorFile f = TensorFile::open(path);
        WeightStore ws(f);
        ResNet net;
        ResNetConfig bad = c;
        bad.depth = 19;
        CHECK_THROWS_AS(net.load(ws, "", bad), ShapeError);
        bad = c;
        bad.base_width = 8;  // every shape in the file is half the expected width
        CHECK_THROWS_WITH(net.load(ws, "", bad), Catch::Contains("conv1.weight"));
        std::remove(path.c_str());
    }
}

TEST_CASE("Profiler::conv_shapes names each conv call by its path and shape", "[layer][profiler]") {
    Conv2d c;
    c.g.cin = 8, c.g.cout = 16, c.g.kh = c.g.kw = 3, c.g.sh = c.g.sw = 2, c.g.ph = c.g.pw = 1;
    Tensor w = test::rand_tensor({16, 8, 3, 3}, 5);
    c.w = conv2d_pack(c.g, w.data());
    c.bias = Tensor::zeros({16});
    Tensor x = test::rand_tensor({1, 8, 9, 11}, 6);
    Ctx ctx;
    ctx.prof.enabled = true;
    c.forward(x, ctx);
    REQUIRE(ctx.prof.entries().size() == 1);
    CHECK(std::string(ctx.prof.entries()[0].name) == "conv.kxk.strided");
    ctx.prof.reset();
    ctx.prof.conv_shapes = true;
    c.forward(x, ctx);
    c.forward(x, ctx);
    REQUIRE(ctx.prof.entries().size() == 1);  // one interned name for both calls
    CHECK(std::string(ctx.prof.entries()[0].name) == "conv.kxk.strided 8>16 k3x3 s2 d1 g1 9x11");
    CHECK(ctx.prof.entries()[0].calls == 2);
    CHECK(ctx.prof.intern("a b") == ctx.prof.intern(std::string("a ") + "b"));
    CHECK(ctx.prof.intern("a b") != ctx.prof.intern("a c"));
}
