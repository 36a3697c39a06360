// Scene prior (pro3d/tools/prior/) and drift score (pro3d/models/data/drift.h) on small synthetic
// images whose answer is known by construction; the expected values are computed here, not by the
// code under test.
#include <catch.hpp>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>
#include <opencv2/imgproc.hpp>

#include "engine/check.h"
#include "pro3d/models/data/drift.h"
#include "pro3d/tools/prior/prior.h"
#include "pro3d/tools/prior/run.h"
#include "pro3d/tools/prior/sources.h"

using namespace p3d;
using namespace p3d::prior;
namespace fs = std::filesystem;

namespace {

fs::path temp_dir(const std::string& name) {
    const char* b = std::getenv("P3D_BINARY_DIR");
    fs::path p = fs::path(b ? b : fs::temp_directory_path().string()) / ("prior_test_" + name);
    fs::remove_all(p);
    fs::create_directories(p);
    return p;
}

// Frame k of a 3-frame stream: pixel (x, y) channel c = 10 * (k + 1) + x + 3 * y + c.
cv::Mat ramp(int W, int H, int k) {
    cv::Mat m(H, W, CV_8UC3);
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x)
            for (int c = 0; c < 3; ++c) m.at<cv::Vec3b>(y, x)[c] = (uint8_t)(10 * (k + 1) + x + 3 * y + c);
    return m;
}

// A textured "static scene": smooth blobs and straight edges (road-marking-like), deterministic.
cv::Mat scene(int W, int H) {
    cv::Mat m(H, W, CV_8UC3, cv::Scalar(90, 100, 110));
    cv::RNG rng(7);
    for (int i = 0; i < 60; ++i) {
        cv::Point a(rng.uniform(0, W), rng.uniform(0, H)), b(rng.uniform(0, W), rng.uniform(0, H));
        cv::Scalar col(rng.uniform(0, 255), rng.uniform(0, 255), rng.uniform(0, 255));
        if (i % 3 == 0)
            cv::line(m, a, b, col, rng.uniform(2, 6));
        else if (i % 3 == 1)
            cv::circle(m, a, rng.uniform(5, 30), col, -1);
        else
            cv::rectangle(m, a, b, col, -1);
    }
    cv::GaussianBlur(m, m, cv::Size(5, 5), 1.2);
    return m;
}

cv::Mat rotate_shift(const cv::Mat& img, double deg, double tx, double ty) {
    cv::Mat A = cv::getRotationMatrix2D(cv::Point2f(img.cols / 2.f, img.rows / 2.f), deg, 1.0);
    A.at<double>(0, 2) += tx;
    A.at<double>(1, 2) += ty;
    cv::Mat out;
    cv::warpAffine(img, out, A, img.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
    return out;
}

}  // namespace

TEST_CASE("mask-mean averages only unmasked pixels and fills never-seen ones from the median", "[prior]") {
    const int W = 8, H = 6;
    PriorAccumulator acc(10);
    // Frame 0 masks the left half, frame 1 the top row, frame 2 nothing; pixel (7, 5)... all seen.
    // Column 0..3 of row 0 is masked in frames 0 and 1: seen only in frame 2.
    std::vector<cv::Mat> masks(3);
    for (int k = 0; k < 3; ++k) masks[k] = cv::Mat::zeros(H, W, CV_8U);
    masks[0](cv::Rect(0, 0, 4, H)).setTo(1);
    masks[1](cv::Rect(0, 0, W, 1)).setTo(1);
    // Pixel (6, 3) is masked in every frame: filled from the median of the 3 frames (frame 1).
    for (int k = 0; k < 3; ++k) masks[k].at<uint8_t>(3, 6) = 1;
    for (int k = 0; k < 3; ++k) acc.add(ramp(W, H, k), masks[k], "frame" + std::to_string(k));
    PriorStats st;
    cv::Mat p = acc.build(Method::mask_mean, &st);
    CHECK(st.frames == 3);
    CHECK(st.filled == 1);
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
            double base = x + 3 * y;
            std::vector<int> seen;
            for (int k = 0; k < 3; ++k)
                if (!masks[k].at<uint8_t>(y, x)) seen.push_back(k);
            for (int c = 0; c < 3; ++c) {
                int expect;
                if (seen.empty()) {
                    expect = (int)(20 + base + c);  // median of 10, 20, 30 offsets
                } else {
                    double s = 0;
                    for (int k : seen) s += 10 * (k + 1) + base + c;
                    expect = (int)std::floor(s / seen.size() + 0.5);
                }
                INFO("x " << x << " y " << y << " c " << c);
                REQUIRE((int)p.at<cv::Vec3b>(y, x)[c] == expect);
            }
        }
}

TEST_CASE("median of a stream with transient objects recovers the background exactly", "[prior]") {
    const int W = 16, H = 12;
    cv::Mat bg = scene(W, H);
    PriorAccumulator acc(50);
    // 7 frames; every pixel is covered by a bright "object" in at most 3 of them.
    for (int k = 0; k < 7; ++k) {
        cv::Mat f = bg.clone();
        if (k < 3) f(cv::Rect(2 * k, k, 6, 5)).setTo(cv::Scalar(255, 255, 255));
        acc.add(f, cv::Mat(), "f");
    }
    cv::Mat med = acc.build(Method::median);
    CHECK(cv::norm(med, bg, cv::NORM_INF) == 0);
    CHECK(std::isinf(psnr(med, bg)));
    // With masks over the objects mask-mean gives the background too.
    PriorAccumulator acc2(50);
    for (int k = 0; k < 7; ++k) {
        cv::Mat f = bg.clone(), m = cv::Mat::zeros(H, W, CV_8U);
        if (k < 3) {
            f(cv::Rect(2 * k, k, 6, 5)).setTo(cv::Scalar(255, 255, 255));
            mask_boxes({{2.0 * k, (double)k, 2.0 * k + 6, k + 5.0}}, 0, m);
        }
        acc2.add(f, m, "f");
    }
    CHECK(cv::norm(acc2.build(Method::mask_mean), bg, cv::NORM_INF) == 0);
}

TEST_CASE("temporal median is the lower middle value per channel", "[prior]") {
    std::vector<cv::Mat> fr;
    const int vals[4] = {200, 10, 50, 90};  // sorted: 10 50 90 200 -> lower middle 50
    for (int v : vals) fr.push_back(cv::Mat(2, 3, CV_8UC3, cv::Scalar(v, 255 - v, v / 2)));
    cv::Mat m = temporal_median(fr);
    CHECK(m.at<cv::Vec3b>(1, 2) == cv::Vec3b(50, 255 - 90, 25));  // 255-v sorted: 55 165 205 245 -> 165
}

TEST_CASE("frame sample stays bounded and evenly spaced", "[prior]") {
    FrameSample s(4);
    for (int k = 0; k < 13; ++k) s.offer(cv::Mat(1, 1, CV_8UC3, cv::Scalar(k, 0, 0)));
    // cap 4: strides double at frames 4 and 8 -> kept 0, 4, 8, 12.
    REQUIRE(s.frames().size() == 4);
    CHECK(s.stride() == 4);
    for (int i = 0; i < 4; ++i) CHECK((int)s.frames()[i].at<cv::Vec3b>(0, 0)[0] == 4 * i);
}

TEST_CASE("mask_boxes covers floor/ceil pixel ranges with margin, clipped", "[prior]") {
    cv::Mat m = cv::Mat::zeros(10, 10, CV_8U);
    mask_boxes({{2.5, 3.2, 4.1, 5.0}, {8.5, -3, 30, 1}}, 1.0, m);
    for (int y = 0; y < 10; ++y)
        for (int x = 0; x < 10; ++x) {
            bool a = x >= 1 && x < 6 && y >= 2 && y < 6;  // [floor(1.5), ceil(5.1)) x [floor(2.2), ceil(6))
            bool b = x >= 7 && y < 2;
            INFO(x << "," << y);
            CHECK((bool)m.at<uint8_t>(y, x) == (a || b));
        }
}

TEST_CASE("frames of a different size are an input error naming the frame", "[prior]") {
    PriorAccumulator acc;
    acc.add(cv::Mat(4, 4, CV_8UC3, cv::Scalar(1, 2, 3)), cv::Mat(), "a.png");
    REQUIRE_THROWS_WITH(acc.add(cv::Mat(4, 5, CV_8UC3), cv::Mat(), "b.png"), Catch::Contains("b.png: frame is 5x4"));
}

TEST_CASE("day/night split by mean luma, box files, atomic output", "[prior]") {
    fs::path d = temp_dir("split");
    fs::create_directories(d / "frames");
    fs::create_directories(d / "boxes");
    // 3 bright frames (luma ~ 180) and 2 dark ones (~ 20); the threshold 60 separates them.
    cv::Mat day = scene(32, 24), night;
    day.convertTo(night, -1, 0.1, 5);
    for (int k = 0; k < 5; ++k) {
        char n[32];
        std::snprintf(n, sizeof n, "%03d", k);
        cv::Mat f = (k % 2 == 0 ? day : night).clone();
        f(cv::Rect(3 * k, 2, 5, 5)).setTo(cv::Scalar(0, 0, 255));  // day and night squares are disjoint
        cv::imwrite((d / "frames" / (std::string(n) + ".png")).string(), f);
        std::ofstream((d / "boxes" / (std::string(n) + ".json")).string())
            << "{\"detections\": [{\"box\": [" << 3 * k << ", 2, " << 3 * k + 5 << ", 7], \"score\": 0.9},"
            << " {\"box\": [0, 0, 32, 24], \"score\": 0.1}]}";
    }
    CHECK(mean_luma(day) > 60);
    CHECK(mean_luma(night) < 60);
    PriorOptions o;
    o.frames_dir = (d / "frames").string();
    o.boxes_dir = (d / "boxes").string();
    o.out = (d / "p.png").string();
    o.split = "day-night";
    o.box_margin = 0;
    o.progress = false;
    PriorSummary s = run_prior(o);
    CHECK(s.day == 3);
    CHECK(s.night == 2);
    CHECK(s.filled == 0);  // the low-score full-image box is dropped (score 0.1 < 0.3)
    cv::Mat pd = cv::imread((d / "p_day.png").string()), pn = cv::imread((d / "p_night.png").string());
    CHECK(cv::norm(pd, day, cv::NORM_INF) == 0);
    CHECK(cv::norm(pn, night, cv::NORM_INF) == 0);
    CHECK(!fs::exists(d / "p_day.png.tmp"));
    // A box file with a malformed box names the file.
    std::ofstream((d / "boxes" / "003.json").string()) << "{\"detections\": [{\"box\": [1, 2, 3]}]}";
    o.split.clear();
    REQUIRE_THROWS_WITH(run_prior(o), Catch::Contains("003.json: detections[0].box"));
}

TEST_CASE("drift score is zero for the same image and grows with a known shift and rotation", "[prior][drift]") {
    const int W = 480, H = 270;
    cv::Mat img = scene(W, H);
    DriftEstimate e0;
    CHECK(drift_score(img, img, &e0) < 0.05);
    CHECK(e0.ok);
    // Pure translations: the recovered centre motion matches within 0.25 px.
    double prev = -1;
    for (double t : {0.5, 1.0, 2.0, 4.0, 8.0}) {
        DriftEstimate e;
        double s = drift_score(rotate_shift(img, 0, t, -t / 2), img, &e);
        INFO("shift " << t);
        CHECK(std::fabs(e.tx_px - t) < 0.25);
        CHECK(std::fabs(e.ty_px + t / 2) < 0.25);
        CHECK(std::fabs(e.rot_deg) < 0.05);
        CHECK(s > prev);
        prev = s;
    }
    // Rotations about the centre: corners move by r * angle (r = half diagonal).
    prev = -1;
    const double r = std::hypot(W / 2.0, H / 2.0);
    for (double deg : {0.25, 0.5, 1.0, 2.0}) {
        DriftEstimate e;
        double s = drift_score(rotate_shift(img, deg, 0, 0), img, &e);
        INFO("rotation " << deg);
        CHECK(std::fabs(e.rot_deg - deg) < 0.1 * deg + 0.03);  // quadrant shifts model a small rotation
        CHECK(std::fabs(e.tx_px) < 0.3);
        CHECK(std::fabs(s - r * deg * M_PI / 180) < 0.1 * r * deg * M_PI / 180 + 0.3);
        CHECK(s > prev);
        prev = s;
    }
    // Full-resolution units: the same 2 px shift on a 2x image reports ~2 px, not ~1.
    cv::Mat big;
    cv::resize(img, big, cv::Size(2 * W, 2 * H), 0, 0, cv::INTER_CUBIC);
    DriftEstimate eb;
    drift_score(rotate_shift(big, 0, 2, 0), big, &eb);
    CHECK(std::fabs(eb.tx_px - 2) < 0.4);
    // Deterministic: the same inputs give the same bits.
    cv::Mat moved = rotate_shift(img, 0.7, 1.5, 0.5);
    CHECK(drift_score(moved, img) == drift_score(moved, img));
}

TEST_CASE("a video is read frame by frame (OpenCV videoio, MJPG in AVI)", "[prior]") {
    fs::path d = temp_dir("video");
    const cv::Mat bg = scene(64, 48);
    const std::string path = (d / "v.avi").string();
    {
        cv::VideoWriter vw(path, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10.0, bg.size());
        REQUIRE(vw.isOpened());
        vw.set(cv::VIDEOWRITER_PROP_QUALITY, 100);
        for (int k = 0; k < 7; ++k) {
            cv::Mat f = bg.clone();
            if (k < 3) f(cv::Rect(8 * k, 10, 12, 12)).setTo(cv::Scalar(255, 255, 255));  // transient object
            vw.write(f);
        }
    }
    PriorOptions o;
    o.video = path;
    o.method = "median";
    o.out = (d / "p.png").string();
    o.progress = false;
    PriorSummary s = run_prior(o);
    CHECK(s.frames == 7);
    // MJPG is lossy: the prior must be as close to the scene as a decoded object-free frame is
    // (within 1 dB), which a prior still showing the object (3 of 7 frames) is not.
    cv::VideoCapture cap(path);
    cv::Mat f;
    for (int k = 0; k < 6; ++k) cap.read(f);
    const double clean = psnr(f, bg);
    const cv::Mat p = cv::imread(o.out);
    CHECK(psnr(p, bg) > clean - 1);
    cv::Mat with_obj = bg.clone();
    with_obj(cv::Rect(8, 10, 12, 12)).setTo(cv::Scalar(255, 255, 255));
    CHECK(psnr(with_obj, bg) < clean - 1);
    o.max_frames = 2;
    CHECK(run_prior(o).frames == 2);
}
