#include "pro3d/models/bev/preprocess.h"

#include <cmath>
#include <filesystem>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "engine/check.h"
#include "pro3d/models/data/image_io.h"
#include "engine/parallel.h"
#include "weights_io/atomic_file.h"

namespace p3d {

static int interp_code(const std::string& s) {
    if (s == "pil_bicubic") return 1000;
    if (s == "cubic") return cv::INTER_CUBIC;
    if (s == "linear") return cv::INTER_LINEAR;
    if (s == "area") return cv::INTER_AREA;
    if (s == "nearest") return cv::INTER_NEAREST;
    return -1;
}

PreprocessConfig PreprocessConfig::from_json(const nlohmann::json& j, const std::string& where) {
    PreprocessConfig c;
    if (!j.is_object()) throw_input(where, ": preprocessing config must be a JSON object");
    try {
        auto hw = [&](const char* key, int& h, int& w) {
            if (!j.contains(key)) return;
            const auto& v = j[key];
            if (!v.is_array() || v.size() != 2) throw_input(where, ": '", key, "' must be [H, W]");
            // range-checked before narrowing (found by tests/fuzz: 8.9e18 -> int was undefined)
            auto dim = [&](const nlohmann::json& e) {
                const double d = e.is_number() ? e.get<double>() : 0.0;
                if (!e.is_number() || !(d >= 1 && d <= 32768) || d != std::floor(d))
                    throw_input(where, ": '", key, "' must be [H, W] of whole numbers in [1, 32768], got ", e.dump());
                return (int)d;
            };
            h = dim(v[0]);
            w = dim(v[1]);
        };
        hw("src_dim", c.src_h, c.src_w);
        hw("final_dim", c.final_h, c.final_w);
        if (j.contains("bot_pct_lim")) c.bot_pct_lim = j["bot_pct_lim"].get<std::array<double, 2>>();
        if (j.contains("mean")) c.mean = j["mean"].get<std::array<float, 3>>();
        if (j.contains("std")) c.std = j["std"].get<std::array<float, 3>>();
        if (j.contains("bgr_quirk")) c.bgr_quirk = j["bgr_quirk"].get<bool>();
        if (j.contains("interp")) c.interp = j["interp"].get<std::string>();
    } catch (const nlohmann::json::exception& e) {
        throw_input(where, ": preprocessing config: ", e.what());
    }
    c.validate(where);
    return c;
}

nlohmann::json PreprocessConfig::to_json() const {
    return {{"src_dim", {src_h, src_w}}, {"final_dim", {final_h, final_w}}, {"bot_pct_lim", bot_pct_lim},
            {"mean", mean}, {"std", std}, {"bgr_quirk", bgr_quirk}, {"interp", interp}};
}

void PreprocessConfig::validate(const std::string& where) const {
    if (src_w < 1 || src_h < 1 || final_w < 1 || final_h < 1 || src_w > 32768 || src_h > 32768 ||
        final_w > 32768 || final_h > 32768)
        throw_input(where, ": image sizes must be in [1, 32768]");
    for (int i = 0; i < 3; ++i)
        if (!std::isfinite(mean[i]) || !std::isfinite(std[i]) || !(std[i] > 0))
            throw_input(where, ": mean/std must be finite and std > 0");
    if (!std::isfinite(bot_pct_lim[0]) || !std::isfinite(bot_pct_lim[1]))
        throw_input(where, ": 'bot_pct_lim' must be finite");
    if (interp_code(interp) < 0)
        throw_input(where, ": unknown interp '", interp, "' (expected pil_bicubic, cubic, linear, area or nearest)");
}

ImageAug test_time_aug(const PreprocessConfig& c) {
    ImageAug a;
    a.resize = std::max((double)c.final_h / c.src_h, (double)c.final_w / c.src_w);
    a.resize_w = (int)(c.src_w * a.resize);
    a.resize_h = (int)(c.src_h * a.resize);
    const double mean_bot = (c.bot_pct_lim[0] + c.bot_pct_lim[1]) / 2.0;
    a.crop_y0 = (int)((1.0 - mean_bot) * a.resize_h) - c.final_h;
    a.crop_x0 = (int)(std::max(0, a.resize_w - c.final_w) / 2.0);
    a.ida = mat4_identity();
    a.ida[0] = a.ida[5] = a.resize;
    a.ida[3] = -a.crop_x0;
    a.ida[7] = -a.crop_y0;
    return a;
}

cv::Mat read_image_bgr(const std::string& path, bool exif_rotate) {
    return read_image_file_bgr(path, exif_rotate);  // header size check before decoding (limits.h)
}

void write_image_file(const std::string& path, const cv::Mat& img) {
    const std::string ext = std::filesystem::path(path).extension().string();
    std::vector<uchar> buf;
    bool ok = false;
    try {
        ok = !ext.empty() && cv::imencode(ext, img, buf);
    } catch (const cv::Exception&) {
        ok = false;
    }
    if (!ok) throw_input(path, ": cannot write image: cannot encode the extension '", ext, "'");
    write_file_atomic(path, buf.data(), buf.size(), "cannot write image");
}

Preprocessor::Preprocessor(const PreprocessConfig& cfg) : cfg_(cfg), aug_(test_time_aug(cfg)) {
    cfg_.validate("preprocessing config");
    if (cfg_.interp == "pil_bicubic")
        pil_ = std::make_shared<PilResizer>(cfg_.src_w, cfg_.src_h, aug_.resize_w, aug_.resize_h);
}

void Preprocessor::run(const cv::Mat& bgr, float* out, const std::string& where) {
    if (bgr.empty() || bgr.type() != CV_8UC3) throw_input(where, ": expected an 8-bit 3-channel image");
    if (bgr.cols != cfg_.src_w || bgr.rows != cfg_.src_h)
        throw_input(where, ": image is ", bgr.cols, "x", bgr.rows, " but the model config expects ", cfg_.src_w, "x",
                    cfg_.src_h, " (intrinsics are not rescaled)");
    // resized_ keeps its buffer across frames (cv::resize reuses a Mat of the right size)
    if (pil_) pil_->run(bgr, resized_);
    else cv::resize(bgr, resized_, cv::Size(aug_.resize_w, aug_.resize_h), 0, 0, interp_code(cfg_.interp));
    const int fH = cfg_.final_h, fW = cfg_.final_w, x0 = aug_.crop_x0, y0 = aug_.crop_y0;
    // mmcv imnormalize: mean = float64(mean), stdinv = 1 / float64(std) (mean/std are float32 in
    // BEVHeight's dataset); cv2.subtract / cv2.multiply of the float32 image by these float64
    // scalars compute in double and round to float32 after each step (tests/bev_normalize.sh).
    double m[3], s[3];
    for (int c = 0; c < 3; ++c) {
        m[c] = (double)cfg_.mean[c];
        s[c] = 1.0 / (double)cfg_.std[c];
    }
    const int64_t plane = (int64_t)fH * fW;
    // rows in parallel (each output row written by one thread: deterministic)
    parallel_for(fH, [&](int64_t y) {
        const int sy = (int)y + y0;
        const bool row_in = sy >= 0 && sy < resized_.rows;
        const uint8_t* src = row_in ? resized_.ptr<uint8_t>(sy) : nullptr;
        float* o[3] = {out + y * fW, out + plane + y * fW, out + 2 * plane + y * fW};
        for (int x = 0; x < fW; ++x) {
            const int sx = x + x0;
            const bool in = row_in && sx >= 0 && sx < resized_.cols;
            for (int c = 0; c < 3; ++c) {
                // quirk: network channel c = BGR channel c; otherwise RGB order
                const int sc = cfg_.bgr_quirk ? c : 2 - c;
                const float v = in ? (float)src[sx * 3 + sc] : 0.f;
                o[c][x] = bev_normalize(v, m[c], s[c]);
            }
        }
    });
}

}  // namespace p3d
