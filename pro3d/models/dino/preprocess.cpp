#include "pro3d/models/dino/preprocess.h"

#include <cmath>
#include <cstdio>
#include <fstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "engine/check.h"
#include "engine/parallel.h"
#include "pro3d/models/data/image_io.h"
#include "pro3d/models/data/pil_resize.h"

namespace p3d::dino {

void dino_resize_hw(int h, int w, int size, int max_size, int& oh, int& ow) {
    if (max_size > 0) {
        const double mn = std::min(w, h), mx = std::max(w, h);
        // python: int(round(max_size * mn / mx)) (round half to even, as Python's round)
        if (mx / mn * size > max_size) size = (int)std::nearbyint(max_size * mn / mx);
    }
    if ((w <= h && w == size) || (h <= w && h == size)) {
        oh = h;
        ow = w;
    } else if (w < h) {
        ow = size;
        oh = (int)((double)size * h / w);
    } else {
        oh = size;
        ow = (int)((double)size * w / h);
    }
}

cv::Mat read_image_quiet(const std::string& path, bool exif_rotate) {
    return read_image_file_bgr(path, exif_rotate);  // header size check before decoding, stderr silenced
}

DinoImage load_dino_image(const std::string& path, const DinoConfig& cfg, Ctx& ctx, bool exif_rotate) {
    return preprocess_dino(read_image_quiet(path, exif_rotate), cfg, ctx, path);
}

DinoImage preprocess_dino(const cv::Mat& img, const DinoConfig& cfg, Ctx& ctx, const std::string& path) {
    DinoPreprocessor pre;
    return pre.run(img, cfg, ctx, path);
}

DinoImage DinoPreprocessor::run(const cv::Mat& img, const DinoConfig& cfg, Ctx& ctx, const std::string& path) {
    if (img.depth() != CV_8U || img.channels() != 3) throw_input(path, ": image must decode to 8-bit colour");
    if (img.rows < 2 || img.cols < 2) throw_input(path, ": image is too small (", img.cols, "x", img.rows, ")");
    DinoImage out;
    out.orig_h = img.rows;
    out.orig_w = img.cols;
    int oh = 0, ow = 0;
    dino_resize_hw(img.rows, img.cols, cfg.resize_short, cfg.resize_max, oh, ow);
    if (oh < 1 || ow < 1) throw_input(path, ": image ", img.cols, "x", img.rows, " resizes to an empty size");
    const cv::Mat* src = &img;
    if (oh != img.rows || ow != img.cols) {
        if (cfg.resize == "cv_linear") {
            cv::resize(img, resized_, cv::Size(ow, oh), 0, 0, cv::INTER_LINEAR);
        } else {
            if (!pil_ || pil_->in_w() != img.cols || pil_->in_h() != img.rows || pil_->out_w() != ow ||
                pil_->out_h() != oh)
                pil_ = std::make_unique<PilResizer>(img.cols, img.rows, ow, oh, PilFilter::Bilinear);
            pil_->run(img, resized_);
        }
        src = &resized_;
    }
    out.x = ctx.arena.alloc({1, 3, oh, ow});
    float* x = out.x.data();
    const int64_t plane = (int64_t)oh * ow;
    const float mean[3] = {cfg.mean[0], cfg.mean[1], cfg.mean[2]}, sd[3] = {cfg.std[0], cfg.std[1], cfg.std[2]};
    parallel_for(oh, [&](int64_t i) {
        const uint8_t* row = src->ptr<uint8_t>((int)i);
        for (int c = 0; c < 3; ++c) {  // RGB channel c is BGR channel 2 - c
            float* o = x + c * plane + i * ow;
            const uint8_t* p = row + (2 - c);
            // numpy: (x.astype(f32) / f32(255) - mean) / std, all float32
            for (int j = 0; j < ow; ++j) o[j] = ((float)p[j * 3] / 255.f - mean[c]) / sd[c];
        }
    });
    return out;
}

}  // namespace p3d::dino
