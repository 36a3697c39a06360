// Per-frame path of the geometry half: after the first frame, preprocessing (PIL-exact resize),
// fused voxel pooling and decoding + NMS make NO heap allocation (counted process-wide).
#include <catch.hpp>

#include <random>

#include "alloc_counter.h"
#include "engine/parallel.h"
#include "pro3d/models/bev/decode.h"
#include "pro3d/models/bev/preprocess.h"
#include "pro3d/models/bev/voxel_pool.h"

using namespace p3d;

TEST_CASE("geometry half per frame: no heap allocation after the first frame", "[engine]") {
    set_num_threads(2);
    CameraModel cam = read_dair_camera("tests/data/calib/dair_intrinsic.json", "tests/data/calib/dair_l2c.json");
    PreprocessConfig pc;  // pil_bicubic, 1920x1080 -> 1536x864
    pc.src_w = 480, pc.src_h = 270, pc.final_w = 384, pc.final_h = 216;
    Preprocessor pre(pc);
    cv::Mat img(270, 480, CV_8UC3);
    cv::randu(img, 0, 255);
    std::vector<float> buf((size_t)3 * 216 * 384);
    BevGridConfig g;
    g.final_h = 216, g.final_w = 384, g.downsample = 8, g.d_bound = {-2.0, 0.0, 16};
    g.x_bound = {0, 102.4, 0.8}, g.y_bound = {-51.2, 51.2, 0.8};
    FrustumPlan plan = build_frustum_plan(cam, pre.aug().ida, mat4_identity(), g);
    Ctx ctx;
    Tensor prob = Tensor::empty({1, 16, 27, 48}), context = Tensor::empty({1, 24, 27, 48});
    std::mt19937 rng(3);
    std::normal_distribution<float> nd(0.f, 1.f);
    for (int64_t i = 0; i < prob.numel(); ++i) prob.data()[i] = std::fabs(nd(rng));
    for (int64_t i = 0; i < context.numel(); ++i) context.data()[i] = nd(rng);
    DecodeConfig dc;
    std::vector<TaskHeadOutputs> heads(6);
    auto rnd = [&](int k, float m) {
        Tensor x = Tensor::empty({1, k, 64, 64});
        for (int64_t i = 0; i < x.numel(); ++i) x.data()[i] = nd(rng) + m;
        return x;
    };
    for (int i = 0; i < 6; ++i)
        heads[i] = {rnd(2, 0), rnd(1, 0), rnd(3, 0), rnd(2, 0), rnd(2, 0), rnd(dc.task_classes[i], -2.f)};
    BoxDecoder dec(dc);
    std::vector<Box3D> boxes;
    float sink = 0;
    auto frame = [&] {
        pre.run(img, buf.data());
        Tensor bev = voxel_pool_fused(prob, context, plan, ctx);
        dec.decode(heads, 0, boxes);
        sink += buf[7] + bev.data()[11] + (float)boxes.size();
    };
    frame();
    long n = count_allocations([&] {
        frame();
        frame();
    });
    CHECK(n == 0);
    CHECK(boxes.size() > 0);
    static int* volatile p;
    CHECK(count_allocations([] {
              p = new int(1);
              delete p;
          }) >= 1);
}
