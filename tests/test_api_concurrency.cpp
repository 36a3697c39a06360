// The public API under concurrency (docs/reliability.md "Concurrency"): N = 2..4 detectors that
// share one pro3d::Model run different frames on N threads, and every output equals a
// single-threaded run bit for bit; one instance called from two threads refuses with
// Error{busy} and never races. Built for ThreadSanitizer too (scripts/test_sanitize.sh, clang++
// with LLVM's libomp and the Archer tool, which tells TSan about OpenMP's synchronisation): the
// detectors run 2 engine threads each, so OpenMP teams run inside the test's threads. Under GCC's
// TSan (libgomp is not instrumented: its barriers look like races) they run 1 engine thread.
#include <catch.hpp>

#include <atomic>
#include <chrono>
#include <thread>

#include "api_case.h"

#if defined(__SANITIZE_THREAD__)
#define P3D_TSAN 1
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer)
#define P3D_TSAN 1
#endif
#endif

using api_test::Case;
using api_test::digest;

namespace {

#if defined(P3D_TSAN) && !defined(__clang__)
constexpr int kInnerThreads = 1;
#else
constexpr int kInnerThreads = 2;
#endif

pro3d::Frame frame_of(const Case& c, int i, bool prior, const cv::Mat& px, const pro3d::Image& prior_img) {
    pro3d::Frame f;
    f.image = api_test::image_of(px);
    f.calib = &c.cal;
    f.prompts = &c.prompts[(size_t)i];
    f.prior = prior ? &prior_img : nullptr;
    f.name = "frame" + std::to_string(i);
    return f;
}

}  // namespace

TEST_CASE("api concurrency: detectors sharing one Model on 2..4 threads equal a single-threaded run",
          "[api][concurrency]") {
    for (const char* stem : {"tiny_joint", "tiny_pp", "tiny_prior"}) {
        const bool prior = std::string(stem) == "tiny_prior";
        pro3d::Options one;
        one.threads = 1;
        pro3d::Model model = pro3d::Model::load(api_test::case_dir() + "/" + stem + ".safetensors", one);
        CHECK(model.kind() == pro3d::ModelKind::pro3d);
        pro3d::Detector ref_det = pro3d::Detector::open(model, one);
        const Case c(ref_det);
        const pro3d::Image prior_img = api_test::image_of(c.prior);
        // the reference: one detector, the calling thread, one engine thread
        std::vector<std::string> ref(3);
        for (int i = 0; i < 3; ++i) {
            pro3d::Result r;
            ref_det.run(frame_of(c, i, prior, c.frames[(size_t)i], prior_img), r);
            ref[(size_t)i] = digest(r);
            INFO(stem << " frame " << i);
            REQUIRE(r.prompted);
            REQUIRE(r.detections2d.size() == c.prompts[(size_t)i].size());
        }
        size_t boxes = 0;
        {
            pro3d::Result r;
            ref_det.run(frame_of(c, 2, prior, c.frames[2], prior_img), r);
            boxes = r.boxes.size();
        }
        CHECK(boxes > 0);  // the case exports boxes: the digests compare real outputs
        CHECK(ref[0] != ref[1]);
        CHECK(ref[1] != ref[2]);

        for (int n = 2; n <= 4; ++n) {
            constexpr int kIters = 6;
            std::vector<int> mismatches((size_t)n, 0), runs((size_t)n, 0);
            std::vector<std::string> errors((size_t)n);
            std::vector<std::thread> pool;
            for (int t = 0; t < n; ++t)
                pool.emplace_back([&, t] {
                    try {
                        pro3d::Options o;
                        o.threads = kInnerThreads;
                        pro3d::Detector det = pro3d::Detector::open(model, o);
                        pro3d::Result r;  // reused: the frames alternate, so a stale output shows
                        for (int j = 0; j < kIters; ++j) {
                            const int i = (t + j) % 3;
                            det.run(frame_of(c, i, prior, c.frames[(size_t)i], prior_img), r);
                            mismatches[(size_t)t] += digest(r) != ref[(size_t)i];
                            ++runs[(size_t)t];
                        }
                    } catch (const std::exception& e) {
                        errors[(size_t)t] = e.what();
                    }
                });
            for (std::thread& th : pool) th.join();
            for (int t = 0; t < n; ++t) {
                INFO(stem << ": " << n << " threads, thread " << t);
                CHECK(errors[(size_t)t] == "");
                CHECK(runs[(size_t)t] == kIters);
                CHECK(mismatches[(size_t)t] == 0);
            }
        }
    }
}

TEST_CASE("api concurrency: one instance called from two threads refuses with Error{busy}", "[api][concurrency]") {
    pro3d::Options o;
    o.threads = 1;
    pro3d::Detector det = pro3d::Detector::open(api_test::case_dir() + "/tiny_joint.safetensors", o);
    const Case c(det);
    const pro3d::Image none;
    std::string ref;
    {
        pro3d::Result r;
        det.run(frame_of(c, 0, false, c.frames[0], none), r);
        ref = digest(r);
    }
    // Two threads call run() on the same instance until one of them has seen Error{busy} and 4
    // calls have completed (bounded by a deadline): every call either completes with the reference output or throws
    // busy; anything else (another error, a wrong output) fails.
    std::atomic<int> busy[2] = {0, 0}, ok[2] = {0, 0}, wrong{0}, other{0};
    std::string other_what[2];
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    auto worker = [&](int t) {
        pro3d::Result r;
        while (std::chrono::steady_clock::now() < deadline && (busy[0] + busy[1] == 0 || ok[0] + ok[1] < 4)) {
            try {
                det.run(frame_of(c, 0, false, c.frames[0], none), r);
                ++ok[t];
                wrong += digest(r) != ref;
            } catch (const pro3d::Error& e) {
                if (e.kind() == pro3d::Error::Kind::busy) {
                    ++busy[t];
                } else {
                    ++other;
                    other_what[t] = e.what();
                }
            } catch (const std::exception& e) {
                ++other;
                other_what[t] = e.what();
            }
        }
    };
    std::thread a(worker, 0), b(worker, 1);
    a.join();
    b.join();
    const int nbusy = busy[0].load() + busy[1].load(), nok = ok[0].load() + ok[1].load();
    INFO("busy " << busy[0].load() << "/" << busy[1].load() << ", completed " << ok[0].load() << "/" << ok[1].load()
                 << "; " << other_what[0] << other_what[1]);
    CHECK(other.load() == 0);
    CHECK(wrong.load() == 0);
    CHECK(nbusy > 0);
    CHECK(nok >= 4);
    // the instance is usable again afterwards, with the same output
    pro3d::Result r;
    det.run(frame_of(c, 0, false, c.frames[0], none), r);
    CHECK(digest(r) == ref);
}

TEST_CASE("api: an empty Model is refused", "[api][concurrency]") {
    pro3d::Model m;
    CHECK(m.empty());
    try {
        pro3d::Detector::open(m);
        FAIL("opened an empty Model");
    } catch (const pro3d::Error& e) {
        CHECK(e.kind() == pro3d::Error::Kind::bad_input);
        CHECK(std::string(e.what()).find("empty") != std::string::npos);
    }
}
