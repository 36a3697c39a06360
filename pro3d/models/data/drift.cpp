// Camera drift score (pro3d/models/data/drift.h): phase correlation of the four quadrants of a
// frame against its scene prior, refined to sub-pixel by Gauss-Newton, rotation + translation
// fitted to their shifts.
#include "pro3d/models/data/drift.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "engine/check.h"

namespace p3d {

namespace {

cv::Mat gray_small(const cv::Mat& img, cv::Size size) {
    cv::Mat g, s, f;
    if (img.channels() == 3)
        cv::cvtColor(img, g, cv::COLOR_BGR2GRAY);
    else
        g = img;
    cv::resize(g, s, size, 0, 0, cv::INTER_AREA);
    s.convertTo(f, CV_32F);
    return f;
}

// Sub-pixel refinement of a quadrant's phase-correlation shift (its peak centroid is biased
// towards whole pixels by up to ~0.3 px): Gauss-Newton on the translation, three steps, with the
// prior's gradients; pixels whose residual exceeds 24 grey levels (objects that are not in the
// prior) and an 8-px frame are left out. False if the system is singular or the shift runs away.
bool refine_shift(const cv::Mat& tmpl, const cv::Mat& frame, const cv::Rect& r, cv::Point2d& d) {
    cv::Mat gx, gy, warped;
    cv::Sobel(tmpl, gx, CV_32F, 1, 0, 3, 1.0 / 8);
    cv::Sobel(tmpl, gy, CV_32F, 0, 1, 3, 1.0 / 8);
    const int m = 8;
    const cv::Point2d d0 = d;
    for (int it = 0; it < 3; ++it) {
        cv::Matx23d M(1, 0, r.x + d.x, 0, 1, r.y + d.y);  // warped(x) = frame(r.tl() + x + d)
        cv::warpAffine(frame, warped, M, r.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REPLICATE);
        double a = 0, b = 0, c = 0, u = 0, v = 0;
        for (int y = m; y < r.height - m; ++y) {
            const float* t = tmpl.ptr<float>(y);
            const float* w = warped.ptr<float>(y);
            const float* px = gx.ptr<float>(y);
            const float* py = gy.ptr<float>(y);
            for (int x = m; x < r.width - m; ++x) {
                const double e = (double)w[x] - t[x];
                if (std::fabs(e) > 24) continue;
                a += (double)px[x] * px[x], b += (double)px[x] * py[x], c += (double)py[x] * py[x];
                u += px[x] * e, v += py[x] * e;
            }
        }
        const double det = a * c - b * b;
        if (!(det > 1e-9 * (a + c) * (a + c)) || a + c <= 0) return false;
        // grad . delta = -e  ->  delta = -H^-1 sum(grad e)
        const double dx = -(c * u - b * v) / det, dy = -(a * v - b * u) / det;
        d.x += dx, d.y += dy;
        if (std::hypot(d.x - d0.x, d.y - d0.y) > 3) return false;
        if (std::hypot(dx, dy) < 1e-3) break;
    }
    return true;
}

}  // namespace

double drift_score(const cv::Mat& frame_bgr, const cv::Mat& prior_bgr, DriftEstimate* est, const DriftOptions& opt) {
    P3D_CHECK(!frame_bgr.empty() && frame_bgr.size() == prior_bgr.size(), "drift_score: frame ", frame_bgr.cols, "x",
              frame_bgr.rows, " vs prior ", prior_bgr.cols, "x", prior_bgr.rows);
    P3D_CHECK(frame_bgr.depth() == CV_8U && prior_bgr.depth() == CV_8U &&
                  (frame_bgr.channels() == 3 || frame_bgr.channels() == 1) &&
                  (prior_bgr.channels() == 3 || prior_bgr.channels() == 1),
              "drift_score: 8-bit BGR or gray images expected");
    P3D_CHECK(frame_bgr.cols >= 64 && frame_bgr.rows >= 32 && opt.width >= 64, "drift_score: image or width too small");
    DriftEstimate e;
    const int W = frame_bgr.cols, H = frame_bgr.rows;
    const int w = std::min(W, opt.width) & ~3;  // even quadrants: an odd DFT size biases the peak by ~0.5 px
    const double scale = (double)W / w;  // full-resolution pixels per aligned pixel
    const int h = std::max(32, (int)std::lround(H / scale)) & ~3;
    const cv::Mat f = gray_small(frame_bgr, {w, h}), p = gray_small(prior_bgr, {w, h});
    const int qw = w / 2, qh = h / 2;
    // Separable Hann window (cv::createHanningWindow's formula, without its per-pixel cosines).
    std::vector<float> hx(qw), hy(qh);
    for (int i = 0; i < qw; ++i) hx[i] = (float)(0.5 - 0.5 * std::cos(2 * M_PI * i / (qw - 1)));
    for (int i = 0; i < qh; ++i) hy[i] = (float)(0.5 - 0.5 * std::cos(2 * M_PI * i / (qh - 1)));
    cv::Mat win(qh, qw, CV_32F);
    for (int y = 0; y < qh; ++y)
        for (int x = 0; x < qw; ++x) win.at<float>(y, x) = hy[y] * hx[x];
    struct Q {
        double cx, cy, dx, dy, resp;
        bool use;
    };
    Q q[4];
    for (int k = 0; k < 4; ++k) {
        const int x0 = (k & 1) * qw, y0 = (k >> 1) * qh;
        const cv::Rect r(x0, y0, qw, qh);
        double resp = 0;
        // phaseCorrelate(a, b) returns the shift of b relative to a: b(x + d) = a(x).
        cv::Point2d d = cv::phaseCorrelate(p(r).clone(), f(r).clone(), win, &resp);
        bool finite = std::isfinite(d.x) && std::isfinite(d.y) && std::isfinite(resp);
        if (finite && resp >= opt.min_response) finite = refine_shift(p(r), f, r, d);
        q[k] = {x0 + qw / 2.0 - w / 2.0, y0 + qh / 2.0 - h / 2.0, d.x, d.y, resp, finite && resp >= opt.min_response};
    }
    // Small-angle model about the image centre: shift(c) = t + theta * (-c.y, c.x) (image axes,
    // y down: theta > 0 turns clockwise on screen). Weighted least squares in (tx, ty, theta).
    double tx = 0, ty = 0, theta = 0;
    auto fit = [&]() {
        double A[3][3] = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}}, b[3] = {0, 0, 0};
        int n = 0;
        for (const Q& z : q) {
            if (!z.use) continue;
            ++n;
            const double wk = z.resp, rx[3] = {1, 0, -z.cy}, ry[3] = {0, 1, z.cx};
            for (int i = 0; i < 3; ++i) {
                for (int j = 0; j < 3; ++j) A[i][j] += wk * (rx[i] * rx[j] + ry[i] * ry[j]);
                b[i] += wk * (rx[i] * z.dx + ry[i] * z.dy);
            }
        }
        if (n < 2) return false;
        cv::Matx33d M(A[0][0], A[0][1], A[0][2], A[1][0], A[1][1], A[1][2], A[2][0], A[2][1], A[2][2]);
        cv::Vec3d sol;
        if (!cv::solve(M, cv::Vec3d(b[0], b[1], b[2]), sol, cv::DECOMP_LU)) return false;
        tx = sol[0], ty = sol[1], theta = sol[2];
        return true;
    };
    auto residual = [&](const Q& z) { return std::hypot(tx - theta * z.cy - z.dx, ty + theta * z.cx - z.dy); };
    e.ok = fit();
    if (e.ok) {
        int worst_k = -1, n = 0;
        double worst_r = 1.0;  // aligned px
        for (int k = 0; k < 4; ++k)
            if (q[k].use) {
                ++n;
                if (residual(q[k]) > worst_r) worst_r = residual(q[k]), worst_k = k;
            }
        if (worst_k >= 0 && n >= 3) {
            q[worst_k].use = false;
            e.ok = fit();
        }
    }
    if (!e.ok) {
        e.score_px = std::numeric_limits<double>::infinity();
        if (est) *est = e;
        return e.score_px;
    }
    for (const Q& z : q)
        if (z.use) e.used++, e.response += z.resp;
    e.response /= e.used;
    e.tx_px = tx * scale, e.ty_px = ty * scale;
    e.rot_deg = -theta * 180.0 / M_PI;
    double worst = 0;
    for (int k = 0; k < 4; ++k) {
        const double x = (k & 1 ? w / 2.0 : -w / 2.0), y = (k & 2 ? h / 2.0 : -h / 2.0);
        worst = std::max(worst, std::hypot(tx - theta * y, ty + theta * x) * scale);
    }
    e.score_px = worst;
    if (est) *est = e;
    return worst;
}

}  // namespace p3d
