// The public API's steady state makes no heap allocation (docs/reliability.md "Soak"): a Pro3D
// frame end to end (preprocessing, prompts, network in joint and per-prompt fusion, decode, export,
// the 2D <-> 3D link, the Result's boxes and strings) through Detector::run into a reused Result,
// after each frame size / prompt count has been seen once. Counted process-wide by interposing
// malloc (tests/alloc_counter.h), so this file is not part of the sanitizer builds.
#include <catch.hpp>

#include "alloc_counter.h"
#include "api_case.h"

using api_test::Case;

TEST_CASE("api: Pro3D frames through Detector::run make no heap allocation after the first", "[api][alloc]") {
    for (const char* stem : {"tiny_joint", "tiny_pp"}) {
        for (int threads : {1, 2}) {
            pro3d::Options o;
            o.threads = threads;
            pro3d::Detector det = pro3d::Detector::open(api_test::case_dir() + "/" + stem + ".safetensors", o);
            const Case c(det);
            std::vector<pro3d::Frame> frames(3);
            for (int i = 0; i < 3; ++i) {
                frames[(size_t)i].image = api_test::image_of(c.frames[(size_t)i]);
                frames[(size_t)i].calib = &c.cal;
                frames[(size_t)i].prompts = &c.prompts[(size_t)i];
                frames[(size_t)i].name = "a frame name longer than the small-string buffer " + std::to_string(i);
            }
            pro3d::Result r;
            std::vector<std::string> first(3);
            for (int i = 0; i < 3; ++i) {  // warm-up: each prompt count once
                det.run(frames[(size_t)i], r);
                first[(size_t)i] = api_test::digest(r);
            }
            size_t boxes = 0;
            const long n = count_allocations([&] {
                for (int j = 0; j < 6; ++j) {
                    det.run(frames[(size_t)(j % 3)], r);
                    boxes += r.boxes.size();
                }
            });
            INFO(stem << ", " << threads << " threads");
            CHECK(n == 0);
            CHECK(boxes > 0);
            CHECK(r.prompted);
            CHECK(api_test::digest(r) == first[2]);  // the last frame run was frame 2
        }
    }
    static int* volatile sink;  // the counter counts
    CHECK(count_allocations([] {
              sink = new int(3);
              delete sink;
          }) >= 1);
}

namespace {

std::string bundled(const std::string& file) {
    const char* s = std::getenv("P3D_SOURCE_DIR");
    return std::string(s ? s : ".") + "/pro3d/weights/" + file;
}

// A 1920x1080 BGR image: smooth gradients plus seeded noise (values only need to be fixed).
cv::Mat synthetic_frame(unsigned seed) {
    cv::Mat m(1080, 1920, CV_8UC3);
    cv::RNG rng(seed);
    for (int y = 0; y < m.rows; ++y)
        for (int x = 0; x < m.cols; ++x) {
            cv::Vec3b& p = m.at<cv::Vec3b>(y, x);
            p[0] = (uint8_t)((x / 8 + rng.uniform(0, 24)) & 255);
            p[1] = (uint8_t)((y / 5 + rng.uniform(0, 24)) & 255);
            p[2] = (uint8_t)(((x + y) / 11 + rng.uniform(0, 24)) & 255);
        }
    return m;
}

}  // namespace

TEST_CASE("api: the bundled 2D detector and Pro3D with its own prompts and a prior make no heap allocation "
          "after the first frame", "[api][alloc]") {
    const std::vector<cv::Mat> imgs = {synthetic_frame(1), synthetic_frame(2)};
    const cv::Mat prior_day = synthetic_frame(3), prior_night = synthetic_frame(4);
    const pro3d::Calibration cal = pro3d::Calibration::load(api_test::case_dir() + "/intr.json," +
                                                                api_test::case_dir() + "/l2c.json",
                                                            pro3d::CalibFormat::dair);
    for (int threads : {1, 2}) {
        INFO(threads << " threads");
        pro3d::Options o;
        o.threads = threads;
        {  // DINO alone
            pro3d::Detector det = pro3d::Detector::open(bundled("dino_tiny.safetensors"), o);
            det.set_score_threshold_2d(0.0f);  // every query: the most boxes a frame can give
            std::vector<pro3d::Frame> frames(2);
            for (int i = 0; i < 2; ++i) frames[(size_t)i].image = api_test::image_of(imgs[(size_t)i]);
            pro3d::Result r;
            for (const pro3d::Frame& f : frames) det.run(f, r);
            const std::string last = api_test::digest(r);
            const long n = count_allocations([&] {
                for (int j = 0; j < 4; ++j) det.run(frames[(size_t)(j % 2)], r);
            });
            CHECK(n == 0);
            CHECK(r.detections2d.size() > 0);
            CHECK(api_test::digest(r) == last);
        }
        {  // Pro3D prompted by its own DINO, with a scene prior that changes (day / night) between frames
            pro3d::Options po = o;
            po.detector2d = bundled("dino_tiny.safetensors");
            po.drift_interval = 0;
            pro3d::Detector det = pro3d::Detector::open(bundled("pro3d_tiny.safetensors"), po);
            det.set_score_threshold_2d(0.0f);
            const pro3d::Image pd = api_test::image_of(prior_day), pn = api_test::image_of(prior_night);
            std::vector<pro3d::Frame> frames(3);
            for (int i = 0; i < 3; ++i) {
                frames[(size_t)i].image = api_test::image_of(imgs[(size_t)(i % 2)]);
                frames[(size_t)i].calib = &cal;
                frames[(size_t)i].prior = i == 2 ? &pn : &pd;
            }
            pro3d::Result r;
            std::vector<std::string> first;
            for (const pro3d::Frame& f : frames) {
                det.run(f, r);
                first.push_back(api_test::digest(r));
            }
            size_t boxes = 0;
            const long n = count_allocations([&] {
                for (int j = 0; j < 6; ++j) {
                    det.run(frames[(size_t)(j % 3)], r);
                    boxes += r.boxes.size();
                    CHECK(r.drift_px == -1);
                }
            });
            CHECK(n == 0);
            CHECK(boxes > 0);
            CHECK(api_test::digest(r) == first[2]);
            // the same frames again: the cached prior gives the same results as a fresh detector's
            pro3d::Detector fresh = pro3d::Detector::open(bundled("pro3d_tiny.safetensors"), po);
            fresh.set_score_threshold_2d(0.0f);
            for (int i : {2, 0, 1}) {
                fresh.run(frames[(size_t)i], r);
                CHECK(api_test::digest(r) == first[(size_t)i]);
            }
        }
    }
}

TEST_CASE("api: drift_interval measures the drift on every N-th frame with a prior", "[api]") {
    const cv::Mat img = synthetic_frame(5), prior = synthetic_frame(6);
    const pro3d::Calibration cal = pro3d::Calibration::load(api_test::case_dir() + "/intr.json," +
                                                                api_test::case_dir() + "/l2c.json",
                                                            pro3d::CalibFormat::dair);
    pro3d::Options o;
    o.threads = 1;
    o.detector2d = bundled("dino_tiny.safetensors");
    o.drift_interval = 3;
    pro3d::Detector det = pro3d::Detector::open(bundled("pro3d_tiny.safetensors"), o);
    const pro3d::Image pi = api_test::image_of(prior);
    pro3d::Frame f;
    f.image = api_test::image_of(img);
    f.calib = &cal;
    f.prior = &pi;
    pro3d::Result r;
    for (int i = 0; i < 7; ++i) {
        det.run(f, r);
        INFO("frame " << i);
        CHECK((r.drift_px != -1) == (i % 3 == 0));
    }
    o.drift_interval = -1;
    CHECK_THROWS_AS(pro3d::Detector::open(bundled("pro3d_tiny.safetensors"), o), pro3d::Error);
}
