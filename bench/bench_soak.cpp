// Soak: many frames through the public API (pro3d::Detector::run into one reused Result) on a
// small Pro3D model, alternating three different frames (different images and prompt counts).
// Every --report frames it prints the resident set (/proc/self/statm), the heap allocations of
// the process during those frames (malloc interposed, tests/alloc_counter.h) and whether every
// frame's output equals that frame's first output (a digest of every Result field but the
// timing). The three frames' outputs must differ from each other, so a stale Result shows.
// Last line JSON. --check exits 1 on any allocation after the warm-up (one run of each frame),
// RSS growth beyond --rss-bound-mb after the warm-up, or a changed output (no timing check).
//
//   bench_soak --case build/api_case [--weights tiny_joint] [--frames 10000] [--report 1000]
//              [--threads 1] [--check] [--rss-bound-mb 4]
// The case directory is written by tests/bevgeom/make_api_case.py (ctest fixture api_case).
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "../tests/alloc_counter.h"
#include "bench/common.h"
#include "pro3d/api/pro3d.h"

namespace {

double rss_mb() {
    std::ifstream f("/proc/self/statm");
    long pages_total = 0, pages_resident = 0;
    f >> pages_total >> pages_resident;
    return (double)pages_resident * (double)sysconf(_SC_PAGESIZE) / (1024.0 * 1024.0);
}

// FNV-1a over every Result field except the timing (floats bit for bit).
struct Fnv {
    uint64_t h = 1469598103934665603ull;
    void add(const void* p, size_t n) {
        const auto* b = static_cast<const unsigned char*>(p);
        for (size_t i = 0; i < n; ++i) h = (h ^ b[i]) * 1099511628211ull;
    }
    template <class T>
    void pod(const T& v) {
        add(&v, sizeof v);
    }
};

uint64_t digest(const pro3d::Result& r) {
    Fnv f;
    f.pod(r.boxes.size());
    for (const pro3d::Box3D& b : r.boxes) {
        for (float v : {b.x, b.y, b.z, b.w, b.l, b.h, b.yaw, b.score, b.iou_2d}) f.pod(v);
        f.pod(b.class_index);
        f.pod(b.prompt);
        f.pod(b.unsupported);
        f.add(b.label.data(), b.label.size() + 1);
        for (double v : {b.camera.x, b.camera.y, b.camera.z, b.camera.h, b.camera.w, b.camera.l, b.camera.ry,
                         b.camera.alpha})
            f.pod(v);
        f.add(b.camera.box2d, sizeof b.camera.box2d);
    }
    f.pod(r.detections2d.size());
    for (const pro3d::Box2D& d : r.detections2d)
        for (float v : {d.x0, d.y0, d.x1, d.y1, (float)d.class_id, d.score}) f.pod(v);
    f.pod(r.unlifted.size());
    for (int u : r.unlifted) f.pod(u);
    f.pod(r.num_decoded);
    f.pod(r.prompted);
    f.pod(r.drift_px);
    return f.h;
}

[[noreturn]] void usage(const char* msg) {
    std::fprintf(stderr, "bench_soak: %s\n", msg);
    std::exit(2);
}

}  // namespace

int main(int argc, char** argv) {
    std::string dir = "build/api_case", stem = "tiny_joint";
    long frames = 10000, report = 1000;
    int threads = 1;
    bool check = false;
    double rss_bound = 4.0;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        auto val = [&]() -> std::string {
            if (i + 1 >= argc) usage((a + " needs a value").c_str());
            return argv[++i];
        };
        if (a == "--case") dir = val();
        else if (a == "--weights") stem = val();
        else if (a == "--frames") frames = std::atol(val().c_str());
        else if (a == "--report") report = std::atol(val().c_str());
        else if (a == "--threads") threads = std::atoi(val().c_str());
        else if (a == "--rss-bound-mb") rss_bound = std::atof(val().c_str());
        else if (a == "--check") check = true;
        else usage(("unknown argument " + a).c_str());
    }
    if (frames < 3 || report < 1 || threads < 1) usage("--frames >= 3, --report >= 1, --threads >= 1");

    std::printf("%s\n", p3d::bench::machine_line().c_str());
    if (!check) std::printf("fma peak: %.1f GFLOP/s (%d threads; not used by this bench)\n",
                            p3d::bench::measure_fma_peak_gflops(threads), threads);
    try {
        pro3d::Options opt;
        opt.threads = threads;
        const std::string weights = dir + "/" + stem + ".safetensors";
        pro3d::Model model = pro3d::Model::load(weights, opt);
        pro3d::Detector det = pro3d::Detector::open(model, opt);
        pro3d::Calibration cal = pro3d::Calibration::load(dir + "/intr.json," + dir + "/l2c.json", pro3d::CalibFormat::dair);
        std::vector<cv::Mat> px;
        std::vector<std::vector<pro3d::Box2D>> prompts;
        std::vector<pro3d::Frame> fr(3);
        cv::Mat prior = cv::imread(dir + "/prior.png", cv::IMREAD_COLOR);
        const pro3d::Image prior_img{prior.data, prior.cols, prior.rows, prior.step[0], pro3d::PixelFormat::bgr};
        for (int i = 0; i < 3; ++i) {
            px.push_back(cv::imread(dir + "/frame" + std::to_string(i) + ".png", cv::IMREAD_COLOR));
            if (px.back().empty()) usage(("cannot read " + dir + "/frame" + std::to_string(i) + ".png").c_str());
            prompts.push_back(det.read_prompts(dir + "/prompts" + std::to_string(i) + ".json", px.back().cols,
                                               px.back().rows));
        }
        for (int i = 0; i < 3; ++i) {
            fr[(size_t)i].image = {px[(size_t)i].data, px[(size_t)i].cols, px[(size_t)i].rows, px[(size_t)i].step[0],
                                   pro3d::PixelFormat::bgr};
            fr[(size_t)i].calib = &cal;
            fr[(size_t)i].prompts = &prompts[(size_t)i];
            fr[(size_t)i].prior = stem == "tiny_prior" ? &prior_img : nullptr;
            fr[(size_t)i].name = dir + "/frame" + std::to_string(i) + ".png";
        }
        std::printf("weights %s (%dx%d source), frames 0..2 with %zu/%zu/%zu prompts, %d engine thread(s)\n",
                    weights.c_str(), det.source_width(), det.source_height(), prompts[0].size(), prompts[1].size(),
                    prompts[2].size(), threads);

        pro3d::Result r;
        uint64_t first[3];
        size_t boxes[3];
        for (int i = 0; i < 3; ++i) {  // warm-up: each frame once
            det.run(fr[(size_t)i], r);
            first[i] = digest(r);
            boxes[i] = r.boxes.size();
        }
        const bool distinct = first[0] != first[1] && first[1] != first[2] && first[0] != first[2];
        std::printf("warm-up: boxes %zu/%zu/%zu, outputs of the three frames %s\n", boxes[0], boxes[1], boxes[2],
                    distinct ? "differ" : "DO NOT DIFFER");
        long allocs_total = 0, mismatches_total = 0;
        // the bench's own buffers are touched before the baseline, so their pages are not growth
        std::vector<double> ms((size_t)frames, 0.0), window_ms((size_t)report, 0.0);
        window_ms.clear();
        const double rss0 = rss_mb();
        double rss_max = rss0, rss = rss0;
        alloc_count = 0;
        alloc_counting = true;
        long window_allocs_base = 0, window_mismatch = 0;
        for (long f = 0; f < frames; ++f) {
            const int i = (int)(f % 3);
            const auto t0 = std::chrono::steady_clock::now();
            det.run(fr[(size_t)i], r);
            const double t = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
            ms[(size_t)f] = t;
            window_ms.push_back(t);
            window_mismatch += digest(r) != first[i];
            if ((f + 1) % report == 0 || f + 1 == frames) {
                alloc_counting = false;  // the report itself may allocate
                const long a = alloc_count.load() - window_allocs_base;
                rss = rss_mb();
                rss_max = std::max(rss_max, rss);
                std::nth_element(window_ms.begin(), window_ms.begin() + (long)window_ms.size() / 2, window_ms.end());
                std::printf("frames %6ld: rss %.2f MB (%+.2f since warm-up), heap allocations %ld, outputs %s, "
                            "median %.2f ms/frame\n",
                            f + 1, rss, rss - rss0, a, window_mismatch ? "CHANGED" : "identical",
                            window_ms[window_ms.size() / 2]);
                std::fflush(stdout);
                allocs_total += a;
                mismatches_total += window_mismatch;
                window_mismatch = 0;
                window_ms.clear();
                window_allocs_base = alloc_count.load();
                alloc_counting = true;
            }
        }
        alloc_counting = false;
        std::sort(ms.begin(), ms.end());
        const bool ok = allocs_total == 0 && mismatches_total == 0 && rss_max - rss0 <= rss_bound && distinct;
        std::printf(
            "{\"bench\": \"soak\", \"weights\": \"%s\", \"frames\": %ld, \"threads\": %d, \"rss_mb_warm\": %.2f, "
            "\"rss_mb_last\": %.2f, \"rss_mb_max\": %.2f, \"heap_allocations\": %ld, \"changed_outputs\": %ld, "
            "\"distinct_frames\": %s, \"median_ms\": %.3f, \"peak_rss_mb\": %.2f, \"ok\": %s}\n",
            stem.c_str(), frames, threads, rss0, rss, rss_max, allocs_total, mismatches_total,
            distinct ? "true" : "false", ms[ms.size() / 2], p3d::bench::peak_rss_mb(), ok ? "true" : "false");
        if (check && !ok) {
            std::fprintf(stderr, "bench_soak: FAILED (allocations %ld, changed outputs %ld, rss growth %.2f MB > %.2f, "
                         "distinct %d)\n", allocs_total, mismatches_total, rss_max - rss0, rss_bound, (int)distinct);
            return 1;
        }
    } catch (const pro3d::Error& e) {
        std::fprintf(stderr, "bench_soak: %s\n", e.what());
        return 2;
    }
    return 0;
}
