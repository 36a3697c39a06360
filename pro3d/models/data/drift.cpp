// Camera drift score (pro3d/models/data/drift.h): ECC alignment of a frame to its scene prior.
#include "pro3d/models/data/drift.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include "engine/check.h"

namespace p3d {

namespace {

cv::Mat gray_float(const cv::Mat& img, cv::Size size) {
    cv::Mat g;
    if (img.channels() == 3)
        cv::cvtColor(img, g, cv::COLOR_BGR2GRAY);
    else
        g = img;
    cv::Mat s;
    cv::resize(g, s, size, 0, 0, cv::INTER_AREA);
    cv::Mat f;
    s.convertTo(f, CV_32F, 1.0 / 255.0);
    return f;
}

}  // namespace

double drift_score(const cv::Mat& frame_bgr, const cv::Mat& prior_bgr, DriftEstimate* est, const DriftOptions& opt) {
    P3D_CHECK(!frame_bgr.empty() && frame_bgr.size() == prior_bgr.size(), "drift_score: frame ", frame_bgr.cols, "x",
              frame_bgr.rows, " vs prior ", prior_bgr.cols, "x", prior_bgr.rows);
    P3D_CHECK(frame_bgr.depth() == CV_8U && prior_bgr.depth() == CV_8U &&
                  (frame_bgr.channels() == 3 || frame_bgr.channels() == 1) &&
                  (prior_bgr.channels() == 3 || prior_bgr.channels() == 1),
              "drift_score: 8-bit BGR or gray images expected");
    P3D_CHECK(opt.width >= 32 && opt.iterations >= 1, "drift_score: bad options");
    DriftEstimate e;
    const int W = frame_bgr.cols, H = frame_bgr.rows;
    const int w1 = std::min(W, opt.width);
    const double scale = (double)W / w1;  // full-resolution pixels per aligned pixel
    const cv::Size s1(w1, std::max(8, (int)std::lround(H / scale)));
    const cv::Size s0(std::max(16, s1.width / 2), std::max(8, s1.height / 2));
    cv::Mat warp = cv::Mat::eye(2, 3, CV_32F);
    try {
        const cv::TermCriteria crit(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, opt.iterations, opt.eps);
        // Coarse level: half the width; its translation is doubled for the fine level.
        cv::Mat t0 = gray_float(prior_bgr, s0), i0 = gray_float(frame_bgr, s0);
        cv::findTransformECC(t0, i0, warp, cv::MOTION_EUCLIDEAN, crit, cv::noArray(), 3);
        warp.at<float>(0, 2) *= (float)s1.width / s0.width;
        warp.at<float>(1, 2) *= (float)s1.height / s0.height;
        cv::Mat t1 = gray_float(prior_bgr, s1), i1 = gray_float(frame_bgr, s1);
        e.correlation = cv::findTransformECC(t1, i1, warp, cv::MOTION_EUCLIDEAN, crit, cv::noArray(), 5);
        e.ok = std::isfinite(e.correlation);
    } catch (const cv::Exception&) {
        e.ok = false;
    }
    if (!e.ok) {
        e.score_px = std::numeric_limits<double>::infinity();
        if (est) *est = e;
        return e.score_px;
    }
    // warp maps prior coordinates to frame coordinates: p' = A p + b (aligned pixels).
    const double a00 = warp.at<float>(0, 0), a01 = warp.at<float>(0, 1), b0 = warp.at<float>(0, 2);
    const double a10 = warp.at<float>(1, 0), a11 = warp.at<float>(1, 1), b1 = warp.at<float>(1, 2);
    auto motion = [&](double x, double y, double& dx, double& dy) {
        dx = (a00 * x + a01 * y + b0 - x) * scale;
        dy = (a10 * x + a11 * y + b1 - y) * scale;
    };
    motion(s1.width / 2.0, s1.height / 2.0, e.tx_px, e.ty_px);
    // Image y points down, so a counter-clockwise rotation on screen has a negative angle in (x, y).
    e.rot_deg = -std::atan2(a10, a00) * 180.0 / M_PI;
    double worst = 0;
    for (int k = 0; k < 4; ++k) {
        double dx, dy;
        motion(k & 1 ? s1.width : 0.0, k & 2 ? s1.height : 0.0, dx, dy);
        worst = std::max(worst, std::hypot(dx, dy));
    }
    e.score_px = worst;
    if (est) *est = e;
    return worst;
}

}  // namespace p3d
