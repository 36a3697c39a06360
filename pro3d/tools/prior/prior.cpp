// Scene prior accumulation (pro3d/tools/prior/prior.h). Integer sums and counts, so the result
// does not depend on the thread count or the order rows are processed in.
#include "pro3d/tools/prior/prior.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "engine/check.h"
#include "engine/parallel.h"
#include "pro3d/models/data/labels.h"
#include "weights_io/atomic_file.h"

namespace p3d::prior {

void mask_boxes(const std::vector<Box>& boxes, double margin, cv::Mat& mask) {
    P3D_CHECK(mask.type() == CV_8U, "mask_boxes: CV_8U mask expected");
    for (const Box& b : boxes) {
        if (!(std::isfinite(b.x0) && std::isfinite(b.y0) && std::isfinite(b.x1) && std::isfinite(b.y1))) continue;
        int x0 = (int)std::max(0.0, std::floor(b.x0 - margin)), y0 = (int)std::max(0.0, std::floor(b.y0 - margin));
        int x1 = (int)std::min((double)mask.cols, std::ceil(b.x1 + margin));
        int y1 = (int)std::min((double)mask.rows, std::ceil(b.y1 + margin));
        if (x1 <= x0 || y1 <= y0) continue;
        mask(cv::Rect(x0, y0, x1 - x0, y1 - y0)).setTo(1);
    }
}

FrameSample::FrameSample(int cap) : cap_(std::max(1, cap)) {}

void FrameSample::offer(const cv::Mat& bgr) {
    const long t = seen_++;
    if (t % stride_ != 0) return;
    if ((int)kept_.size() == cap_) {
        // Full: keep every other frame (those at multiples of the doubled stride).
        std::vector<cv::Mat> half;
        for (size_t i = 0; i < kept_.size(); i += 2) half.push_back(std::move(kept_[i]));
        kept_ = std::move(half);
        stride_ *= 2;
        if (t % stride_ != 0) return;
    }
    kept_.push_back(bgr.clone());
}

cv::Mat temporal_median(const std::vector<cv::Mat>& frames) {
    P3D_CHECK(!frames.empty(), "temporal_median: no frames");
    const cv::Mat& f0 = frames[0];
    for (const cv::Mat& f : frames)
        P3D_CHECK(f.size() == f0.size() && f.type() == f0.type() && f.depth() == CV_8U && f.isContinuous(),
                  "temporal_median: frames must be continuous 8-bit images of one size and type");
    const int n = (int)frames.size();
    const int64_t row = (int64_t)f0.cols * f0.channels();
    cv::Mat out(f0.size(), f0.type());
    parallel_for(f0.rows, [&](int64_t y) {
        std::vector<uint8_t> v(n);
        uint8_t* o = out.ptr<uint8_t>((int)y);
        for (int64_t i = 0; i < row; ++i) {
            for (int k = 0; k < n; ++k) v[k] = frames[k].ptr<uint8_t>((int)y)[i];
            std::nth_element(v.begin(), v.begin() + (n - 1) / 2, v.end());
            o[i] = v[(n - 1) / 2];
        }
    });
    return out;
}

PriorAccumulator::PriorAccumulator(int max_sample) : sample_(max_sample) {}

void PriorAccumulator::add(const cv::Mat& bgr_in, const cv::Mat& mask, const std::string& where) {
    if (bgr_in.empty() || bgr_in.type() != CV_8UC3) throw_input(where, ": not an 8-bit 3-channel image");
    if (stats_.frames == 0) {
        W_ = bgr_in.cols, H_ = bgr_in.rows;
        sum_.assign((size_t)W_ * H_ * 3, 0);
        count_.assign((size_t)W_ * H_, 0);
    } else if (bgr_in.cols != W_ || bgr_in.rows != H_) {
        throw_input(where, ": frame is ", bgr_in.cols, "x", bgr_in.rows, ", the first frame was ", W_, "x", H_);
    }
    P3D_CHECK(mask.empty() || (mask.type() == CV_8U && mask.cols == W_ && mask.rows == H_), "prior: mask size");
    const cv::Mat bgr = bgr_in.isContinuous() ? bgr_in : bgr_in.clone();
    parallel_for(H_, [&](int64_t y) {
        const uint8_t* p = bgr.ptr<uint8_t>((int)y);
        const uint8_t* m = mask.empty() ? nullptr : mask.ptr<uint8_t>((int)y);
        uint32_t* s = &sum_[(size_t)y * W_ * 3];
        uint32_t* c = &count_[(size_t)y * W_];
        for (int x = 0; x < W_; ++x) {
            if (m && m[x]) continue;
            c[x]++;
            s[3 * x] += p[3 * x], s[3 * x + 1] += p[3 * x + 1], s[3 * x + 2] += p[3 * x + 2];
        }
    });
    sample_.offer(bgr);
    stats_.frames++;
}

cv::Mat PriorAccumulator::build(Method m, PriorStats* stats) const {
    P3D_CHECK(stats_.frames > 0, "prior: no frames added");
    PriorStats st = stats_;
    cv::Mat med = temporal_median(sample_.frames());
    if (m == Method::median) {
        if (stats) *stats = st;
        return med;
    }
    cv::Mat out(H_, W_, CV_8UC3);
    std::vector<long> filled(H_, 0);
    parallel_for(H_, [&](int64_t y) {
        const uint32_t* s = &sum_[(size_t)y * W_ * 3];
        const uint32_t* c = &count_[(size_t)y * W_];
        const uint8_t* md = med.ptr<uint8_t>((int)y);
        uint8_t* o = out.ptr<uint8_t>((int)y);
        for (int x = 0; x < W_; ++x) {
            if (c[x] == 0) {
                for (int k = 0; k < 3; ++k) o[3 * x + k] = md[3 * x + k];
                filled[y]++;
                continue;
            }
            for (int k = 0; k < 3; ++k) o[3 * x + k] = (uint8_t)((s[3 * x + k] + c[x] / 2) / c[x]);
        }
    });
    for (long f : filled) st.filled += f;
    if (stats) *stats = st;
    return out;
}

double mean_luma(const cv::Mat& bgr) {
    cv::Mat g;
    cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
    return cv::mean(g)[0];
}

double psnr(const cv::Mat& a, const cv::Mat& b) {
    P3D_CHECK(a.size() == b.size() && a.type() == b.type() && a.depth() == CV_8U, "psnr: images differ in size or type");
    double se = 0;
    for (int y = 0; y < a.rows; ++y) {
        const uint8_t* p = a.ptr<uint8_t>(y);
        const uint8_t* q = b.ptr<uint8_t>(y);
        for (int64_t i = 0; i < (int64_t)a.cols * a.channels(); ++i) {
            double d = (double)p[i] - q[i];
            se += d * d;
        }
    }
    if (se == 0) return std::numeric_limits<double>::infinity();
    double mse = se / ((double)a.total() * a.channels());
    return 10.0 * std::log10(255.0 * 255.0 / mse);
}

void write_image_atomic(const std::string& path, const cv::Mat& img) {
    namespace fs = std::filesystem;
    const std::string ext = fs::path(path).extension().string();
    std::vector<uchar> buf;
    bool ok = false;
    try {
        ok = !ext.empty() && cv::imencode(ext, img, buf);
    } catch (const cv::Exception&) {
        ok = false;
    }
    if (!ok) throw_input(path, ": cannot encode an image with extension '", ext, "' (use .png)");
    write_file_atomic(path, buf.data(), buf.size(), "cannot write the prior image");
}

}  // namespace p3d::prior
