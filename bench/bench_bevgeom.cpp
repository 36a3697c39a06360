// bench_bevgeom: the geometry half at full DAIR size (R101 config): frustum plan build (once per
// calibration), fused voxel pooling (90x54x96 frustum, 80 channels, 256x256 BEV) vs the naive
// outer-product twin, preprocessing (PIL-exact bicubic vs OpenCV), decoding + NMS.
//   bench_bevgeom [--threads N] [--reps R]
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>

#include <opencv2/imgproc.hpp>

#include "bench/common.h"
#include "engine/kernels/voxel_pool.h"
#include "engine/parallel.h"
#include "pro3d/models/bev/decode.h"
#include "pro3d/models/bev/preprocess.h"
#include "pro3d/models/bev/voxel_pool.h"

using namespace p3d;

int main(int argc, char** argv) {
    int threads = 0, reps = 10;
    for (int i = 1; i + 1 < argc; ++i) {
        if (!std::strcmp(argv[i], "--threads")) threads = std::atoi(argv[i + 1]);
        if (!std::strcmp(argv[i], "--reps")) reps = std::atoi(argv[i + 1]);
    }
    if (threads > 0) set_num_threads(threads);
    std::printf("%s, threads %d\n", bench::machine_line().c_str(), num_threads());
    CameraModel cam = read_dair_camera("tests/data/calib/dair_intrinsic.json", "tests/data/calib/dair_l2c.json");
    PreprocessConfig pc;
    ImageAug aug = test_time_aug(pc);
    BevGridConfig g;
    FrustumPlan plan;
    double t = bench::median_ms([&] { plan = build_frustum_plan(cam, aug.ida, mat4_identity(), g); }, 1, 3);
    std::printf("frustum plan build (geometry + CSR, once per calibration): %.1f ms, %lld of %d points kept\n", t,
                (long long)plan.kept(), 90 * 54 * 96);
    const int C = 80;
    std::mt19937 rng(1);
    std::uniform_real_distribution<float> u(0.f, 1.f);
    Tensor prob = Tensor::empty({1, 90, 54, 96}), context = Tensor::empty({1, C, 54, 96});
    for (int64_t i = 0; i < prob.numel(); ++i) prob.data()[i] = u(rng);
    for (int64_t i = 0; i < context.numel(); ++i) context.data()[i] = u(rng);
    Ctx ctx;
    t = bench::median_ms([&] { Tensor b = voxel_pool_fused(prob, context, plan, ctx); }, 2, reps);
    std::printf("voxel_pool_fused [1,80,256,256]: %.2f ms (median of %d)\n", t, reps);
    {
        const int64_t P = 90 * 54 * 96;
        std::vector<int32_t> cell(P, -1);
        for (size_t v = 0; v + 1 < plan.offsets.size(); ++v)
            for (int32_t i = plan.offsets[v]; i < plan.offsets[v + 1]; ++i) cell[plan.point[i]] = (int32_t)v;
        std::vector<float> feat(P * C), out((size_t)C * 256 * 256);
        VoxelPoolShape s{P, 54 * 96, C, 256 * 256};
        t = bench::median_ms([&] { voxel_pool_f32_ref(s, cell.data(), prob.data(), context.data(), feat.data(), out.data()); },
                             1, 3);
        std::printf("naive twin (materialised 37.3M-float outer product + scatter, 1 thread): %.1f ms\n", t);
    }
    cv::Mat img(1080, 1920, CV_8UC3);
    cv::randu(img, 0, 255);
    cv::GaussianBlur(img, img, cv::Size(5, 5), 1.5);
    std::vector<float> buf((size_t)3 * 864 * 1536);
    for (const char* interp : {"pil_bicubic", "cubic", "area"}) {
        PreprocessConfig p2;
        p2.interp = interp;
        Preprocessor pre(p2);
        t = bench::median_ms([&] { pre.run(img, buf.data()); }, 1, reps);
        std::printf("preprocess 1920x1080 -> [3,864,1536] (%s): %.1f ms\n", interp, t);
    }
    DecodeConfig dc;
    std::vector<TaskHeadOutputs> heads(6);
    std::normal_distribution<float> nd(0.f, 1.f);
    auto rnd = [&](int k, float m) {
        Tensor x = Tensor::empty({1, k, 256, 256});
        for (int64_t i = 0; i < x.numel(); ++i) x.data()[i] = nd(rng) + m;
        return x;
    };
    for (int i = 0; i < 6; ++i)
        heads[i] = {rnd(2, 0), rnd(1, 0), rnd(3, 0), rnd(2, 0), rnd(2, 0), rnd(dc.task_classes[i], -3.f)};
    BoxDecoder dec(dc);
    std::vector<Box3D> boxes;
    t = bench::median_ms([&] { dec.decode(heads, 0, boxes); }, 1, reps);
    std::printf("decode + circle NMS, 6 tasks at 256x256: %.2f ms (%zu boxes)\n", t, boxes.size());
    return 0;
}
