// Frame and box inputs of `pro3d prior` (pro3d/tools/prior/sources.h).
#include "pro3d/tools/prior/sources.h"

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <filesystem>

#include <fcntl.h>
#include <unistd.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "engine/check.h"
#include "engine/parallel.h"
#include "pro3d/models/data/image_io.h"
#include "pro3d/models/data/labels.h"
#include "weights_io/json_depth.h"

namespace p3d::prior {

namespace fs = std::filesystem;

namespace {

bool is_image_ext(std::string e) {
    for (char& c : e) c = (char)std::tolower((unsigned char)c);
    for (const char* k : {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp"})
        if (e == k) return true;
    return false;
}


cv::Mat decode(const std::string& path) {
    return read_image_file_bgr(path, true);  // header size check before decoding (limits.h)
}

std::vector<Box> boxes_from_json(const std::string& path, double min_score) {
    nlohmann::json j;
    try {
        const std::string text = read_text_file(path);
        check_json_depth(text, path);
        j = nlohmann::json::parse(text);
    } catch (const nlohmann::json::exception& e) {
        throw_input(path, ": invalid JSON (", e.what(), ")");
    }
    std::vector<Box> out;
    if (j.is_array()) {  // a DAIR-V2X label list
        for (const DairObject& d : read_dair_label(path)) out.push_back({d.box2d[0], d.box2d[1], d.box2d[2], d.box2d[3]});
        return out;
    }
    if (!j.is_object() || !j.contains("detections") || !j["detections"].is_array())
        throw_input(path, ": expected a `pro3d detect2d` object with a \"detections\" list or a DAIR label list");
    size_t i = 0;
    for (const auto& d : j["detections"]) {
        const auto& b = d.is_object() && d.contains("box") ? d["box"] : nlohmann::json();
        bool ok = b.is_array() && b.size() == 4;
        for (size_t k = 0; ok && k < 4; ++k) ok = b[k].is_number();
        if (!ok) throw_input(path, ": detections[", i, "].box: expected 4 numbers [x0, y0, x1, y1]");
        double s = 1.0;
        if (d.contains("score")) {
            if (!d["score"].is_number()) throw_input(path, ": detections[", i, "].score: expected a number");
            s = d["score"].get<double>();
        }
        Box bx{b[0].get<double>(), b[1].get<double>(), b[2].get<double>(), b[3].get<double>()};
        if (!(bx.x1 >= bx.x0 && bx.y1 >= bx.y0))
            throw_input(path, ": detections[", i, "].box: x1 < x0 or y1 < y0");
        if (s >= min_score) out.push_back(bx);
        ++i;
    }
    return out;
}

}  // namespace

std::vector<std::string> list_frames(const std::string& dir) {
    std::error_code ec;
    if (!fs::is_directory(dir, ec)) throw_input(dir, ": not a folder");
    std::vector<std::string> files;
    for (const auto& e : fs::directory_iterator(dir, ec))
        if (e.is_regular_file(ec) && is_image_ext(e.path().extension().string())) files.push_back(e.path().string());
    if (ec) throw_input(dir, ": cannot list the folder");
    if (files.empty()) throw_input(dir, ": no image files (.jpg .jpeg .png .bmp .tif .tiff .webp)");
    std::sort(files.begin(), files.end());
    return files;
}

FrameSource FrameSource::folder(const std::string& dir, int max_frames) {
    FrameSource s;
    s.files_ = list_frames(dir);
    if (max_frames > 0 && (int)s.files_.size() > max_frames) s.files_.resize(max_frames);
    s.total_ = (long)s.files_.size();
    return s;
}

FrameSource FrameSource::video(const std::string& path, int max_frames) {
    std::error_code ec;
    if (!fs::is_regular_file(path, ec)) throw_input(path, ": no such video file");
    FrameSource s;
    s.video_path_ = path;
    {
        QuietStderr quiet(true);  // FFmpeg logs its own lines for broken files
        s.cap_ = std::make_shared<cv::VideoCapture>(path);
    }
    if (!s.cap_->isOpened()) throw_input(path, ": cannot open the video");
    double n = s.cap_->get(cv::CAP_PROP_FRAME_COUNT);
    s.total_ = n > 0 ? (long)n : -1;
    s.max_frames_ = max_frames > 0 ? max_frames : -1;
    if (s.max_frames_ > 0 && (s.total_ < 0 || s.total_ > s.max_frames_)) s.total_ = s.max_frames_;
    return s;
}

bool FrameSource::next_batch(int n, std::vector<cv::Mat>& out, std::vector<std::string>& names,
                             std::vector<std::string>& stems) {
    out.clear(), names.clear(), stems.clear();
    if (cap_) {
        for (int i = 0; i < n && (max_frames_ < 0 || read_ < max_frames_); ++i) {
            cv::Mat f;
            bool ok;
            {
                QuietStderr quiet(true);  // FFmpeg logs its own lines for broken files
                ok = cap_->read(f);
            }
            if (!ok || f.empty()) break;
            if (f.type() != CV_8UC3) throw_input(video_path_, ": frame ", read_, " is not 8-bit 3-channel");
            char b[32];
            std::snprintf(b, sizeof b, "%06ld", read_);
            out.push_back(f);
            names.push_back(video_path_ + " frame " + std::to_string(read_));
            stems.push_back(b);
            ++read_;
        }
        if (read_ == 0 && out.empty()) throw_input(video_path_, ": the video has no decodable frame");
        return !out.empty();
    }
    const size_t end = std::min(files_.size(), pos_ + (size_t)n);
    if (pos_ >= end) return false;
    const int m = (int)(end - pos_);
    out.resize(m);
    std::vector<std::string> errors(m);
    // An exception must not leave an OpenMP region: errors are collected and the first rethrown.
    parallel_for_dynamic(m, [&](int64_t j) {
        try {
            out[j] = decode(files_[pos_ + j]);
        } catch (const std::exception& e) {
            errors[j] = e.what();
        }
    });
    for (const std::string& e : errors)
        if (!e.empty()) throw InputError(e);
    for (int j = 0; j < m; ++j) {
        names.push_back(files_[pos_ + j]);
        stems.push_back(fs::path(files_[pos_ + j]).stem().string());
    }
    pos_ = end;
    return true;
}

std::vector<Box> read_boxes(const std::string& dir, const std::string& stem, double min_score) {
    std::error_code ec;
    const fs::path js = fs::path(dir) / (stem + ".json"), txt = fs::path(dir) / (stem + ".txt");
    if (fs::is_regular_file(js, ec)) return boxes_from_json(js.string(), min_score);
    if (fs::is_regular_file(txt, ec)) {
        std::vector<Box> out;
        for (const KittiObject& k : read_kitti_label(txt.string()))
            out.push_back({k.box2d[0], k.box2d[1], k.box2d[2], k.box2d[3]});
        return out;
    }
    throw_input(js.string(), ": no box file for this frame (expected ", stem, ".json or ", stem, ".txt in ", dir, ")");
}

}  // namespace p3d::prior
