// `pro3d prior` driver (pro3d/tools/prior/run.h): frames -> boxes -> masks -> accumulators ->
// prior image(s). Frames are added in stream order, so the output does not depend on the thread
// count (decoding runs in parallel batches, accumulation in parallel over rows of integer sums).
#include "pro3d/tools/prior/run.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>

#include <opencv2/imgcodecs.hpp>
#include <unistd.h>

#include "engine/check.h"
#include "engine/parallel.h"
#include "pro3d/models/dino/detector.h"
#include "pro3d/tools/prior/prior.h"
#include "pro3d/tools/prior/sources.h"

namespace p3d::prior {

namespace fs = std::filesystem;

namespace {

void progress_bar(long done, long total, double secs) {
    const int width = 30;
    char tail[64];
    int filled = total > 0 ? (int)(std::min(done, total) * width / total) : 0;
    std::string bar(filled, '#');
    bar += std::string(width - filled, '.');
    if (total > 0)
        std::snprintf(tail, sizeof tail, "%ld/%ld frames", done, total);
    else
        std::snprintf(tail, sizeof tail, "%ld frames", done);
    std::fprintf(stderr, "\rprior [%s] %s  %.1f frames/s", bar.c_str(), tail, secs > 0 ? done / secs : 0.0);
    std::fflush(stderr);
}

std::string with_suffix(const std::string& out, const std::string& suffix) {
    fs::path p(out);
    return (p.parent_path() / (p.stem().string() + suffix + p.extension().string())).string();
}

}  // namespace

PriorSummary run_prior(const PriorOptions& opt) {
    if (opt.frames_dir.empty() == opt.video.empty()) throw_input("give exactly one of --frames DIR and --video FILE");
    if (opt.out.empty()) throw_input("--out: an output image is required");
    Method method;
    if (opt.method == "mask-mean")
        method = Method::mask_mean;
    else if (opt.method == "median")
        method = Method::median;
    else
        throw_input("--method '", opt.method, "': unknown method (mask-mean or median)");
    if (method == Method::mask_mean && opt.detector.empty() == opt.boxes_dir.empty())
        throw_input("--method mask-mean: give exactly one of --detector W and --boxes DIR");
    if (method == Method::median && !(opt.detector.empty() && opt.boxes_dir.empty()))
        throw_input("--method median: takes no --detector or --boxes");
    if (!opt.split.empty() && opt.split != "day-night") throw_input("--split '", opt.split, "': only day-night");
    if (!(opt.night_luma >= 0 && opt.night_luma <= 255)) throw_input("--night-luma: must be in [0, 255]");
    if (!(opt.box_margin >= 0 && opt.box_margin <= 1000)) throw_input("--box-margin: must be in [0, 1000] px");
    if (!(opt.score_thresh >= 0 && opt.score_thresh <= 1)) throw_input("--score-thresh: must be in [0, 1]");
    if (opt.median_frames < 1 || opt.median_frames > 10000) throw_input("--median-frames: must be in 1..10000");
    if (opt.max_frames < 0) throw_input("--max-frames: must be >= 0");
    if (!opt.boxes_dir.empty() && !fs::is_directory(opt.boxes_dir)) throw_input(opt.boxes_dir, ": not a folder");
    std::optional<cv::Mat> ref;
    if (!opt.psnr_ref.empty()) {
        if (!opt.split.empty()) throw_input("--psnr-ref: not with --split (compare each output separately)");
        cv::Mat r = cv::imread(opt.psnr_ref, cv::IMREAD_COLOR);
        if (r.empty()) throw_input(opt.psnr_ref, ": cannot read the reference image");
        ref = r;
    }
    {
        const fs::path parent = fs::path(opt.out).parent_path();
        if (!parent.empty() && !fs::is_directory(parent)) throw_input(opt.out, ": the output folder does not exist");
        const std::string ext = fs::path(opt.out).extension().string();
        if (ext != ".png" && ext != ".PNG") throw_input(opt.out, ": the output must be a .png (lossless) file");
    }

    FrameSource src = opt.video.empty() ? FrameSource::folder(opt.frames_dir, opt.max_frames)
                                        : FrameSource::video(opt.video, opt.max_frames);
    std::unique_ptr<dino::DinoDetector> det;
    if (!opt.detector.empty()) det = std::make_unique<dino::DinoDetector>(opt.detector, WinoWeights::per_call, false);
    const bool split = !opt.split.empty();
    PriorAccumulator acc_day(opt.median_frames), acc_night(opt.median_frames);
    const bool show = opt.progress && isatty(2);
    const auto t0 = std::chrono::steady_clock::now();
    PriorSummary sum;
    std::vector<cv::Mat> batch;
    std::vector<std::string> names, stems;
    std::vector<dino::Detection2D> dets;
    const int bs = std::max(2, num_threads() * 2);
    while (src.next_batch(bs, batch, names, stems)) {
        for (size_t i = 0; i < batch.size(); ++i) {
            const cv::Mat& f = batch[i];
            cv::Mat mask;
            if (method == Method::mask_mean) {
                std::vector<Box> boxes;
                if (det) {
                    det->run(f, (float)opt.score_thresh, dets, names[i]);
                    for (const auto& d : dets) boxes.push_back({d.x0, d.y0, d.x1, d.y1});
                } else {
                    boxes = read_boxes(opt.boxes_dir, stems[i], opt.score_thresh);
                }
                mask = cv::Mat::zeros(f.size(), CV_8U);
                mask_boxes(boxes, opt.box_margin, mask);
            }
            const bool night = split && mean_luma(f) < opt.night_luma;
            (night ? acc_night : acc_day).add(f, mask, names[i]);
            (night ? sum.night : sum.day)++;
            sum.frames++;
            // Both accumulators must agree on the frame size.
            const PriorAccumulator& other = night ? acc_day : acc_night;
            if (other.frames() > 0 && other.size() != f.size())
                throw_input(names[i], ": frame is ", f.cols, "x", f.rows, ", the first frame was ", other.size().width,
                            "x", other.size().height);
        }
        if (show)
            progress_bar(sum.frames, src.total(),
                         std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    if (show) std::fprintf(stderr, "\n");
    const std::string where = opt.video.empty() ? opt.frames_dir : opt.video;
    if (sum.frames == 0) throw_input(where, ": no frames");
    auto finish = [&](const PriorAccumulator& acc, const std::string& path) {
        PriorStats st;
        cv::Mat img = acc.build(method, &st);
        sum.filled += st.filled;
        if (ref) {
            if (ref->size() != img.size())
                throw_input(opt.psnr_ref, ": reference is ", ref->cols, "x", ref->rows, ", the frames are ", img.cols, "x",
                            img.rows);
            sum.psnr = psnr(img, *ref);
        }
        write_image_atomic(path, img);
    };
    if (!split) {
        finish(acc_day, opt.out);
        return sum;
    }
    if (sum.day == 0 || sum.night == 0)
        throw_input(where, ": --split day-night found ", sum.day, " day and ", sum.night, " night frames (mean luma < ",
                    opt.night_luma, " is night; see --night-luma)");
    finish(acc_day, with_suffix(opt.out, "_day"));
    finish(acc_night, with_suffix(opt.out, "_night"));
    return sum;
}

}  // namespace p3d::prior
