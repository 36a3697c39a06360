// pro3d detect: BEVHeight / Pro3D 3D detection, or the weights-free proj-prior baseline
// (--baseline, docs/pro3d.md), for one frame (--image/--calib) or many (--list), writing
// per frame DIR/<image stem>.txt (KITTI label lines, BEVHeight's result2kitti format; written
// even when empty) and DIR/<image stem>.json (ego + camera frame values). docs/bevheight-io.md.
// Outputs are written durably (temporary name, fsync, rename); --resume skips list frames whose
// outputs are complete. --video / --watch: a stream of frames, one JSON line each
// (cmd_detect_stream.cpp, docs/reliability.md).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/check.h"
#include "pro3d/api/pro3d.h"
#include "pro3d/models/bev/preprocess.h"
#include "pro3d/models/data/camera.h"
#include "pro3d/models/data/labels.h"
#include "pro3d/models/data/limits.h"
#include "pro3d/cli/cli.h"
#include "pro3d/cli/detect_stream.h"
#include "pro3d/tools/prior/prior.h"
#include "weights_io/atomic_file.h"

namespace p3d::cli {

namespace {

struct FrameSpec {
    std::string image, calib, where, prompts;
};

// List file: one frame per line, "IMAGE CALIB" (CALIB as --calib); '#' comments and blank lines
// skipped; relative paths are relative to the list file's folder.
std::vector<FrameSpec> read_list(const std::string& path) {
    namespace fs = std::filesystem;
    std::error_code ec;
    if (!fs::exists(path, ec)) throw_input(path, ": list file not found");
    {
        std::ifstream f(path);
        if (!f) throw_input(path, ": cannot open list file");
    }
    std::istringstream f(read_text_file(path, kMaxListFileBytes));  // size-capped (limits.h)
    const fs::path base = fs::path(path).parent_path();
    auto resolve = [&](const std::string& p) {
        std::string out;
        std::stringstream ss(p);
        std::string part;
        while (std::getline(ss, part, ',')) {
            fs::path q(part);
            if (q.is_relative()) q = base / q;
            out += (out.empty() ? "" : ",") + q.string();
        }
        return out;
    };
    std::vector<FrameSpec> frames;
    std::string line;
    int n = 0;
    while (std::getline(f, line)) {
        ++n;
        if (!line.empty() && line.back() == '\r') line.pop_back();
        size_t h = line.find('#');
        if (h != std::string::npos) line.resize(h);
        std::istringstream ls(line);
        std::string img, cal, pr, extra;
        if (!(ls >> img)) continue;
        if (!(ls >> cal) || ((ls >> pr) && (ls >> extra)))
            throw_input(path, ":", n, ": expected 'IMAGE CALIB [PROMPTS]'");
        if (frames.size() >= (size_t)kMaxListFrames)
            throw_input(path, ":", n, ": more than the limit of ", kMaxListFrames, " frames in a list");
        frames.push_back({resolve(img), resolve(cal), path + ":" + std::to_string(n), pr.empty() ? "" : resolve(pr)});
    }
    if (frames.empty()) throw_input(path, ": list file has no frames");
    return frames;
}

void write_file(const std::string& path, const std::string& text) {
    write_file_atomic(path, text, "cannot write output file");
}

// --resume: a frame is complete when both outputs exist (each is renamed into place whole) and the
// JSON names the same image.
bool outputs_complete(const std::string& txt, const std::string& json, const std::string& image) {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(txt, ec) || !std::filesystem::is_regular_file(json, ec)) return false;
    std::ifstream f(json);
    try {
        nlohmann::json j = nlohmann::json::parse(f);
        return j.is_object() && j.value("image", std::string()) == image;
    } catch (const nlohmann::json::exception&) {
        return false;
    }
}

void progress(size_t done, size_t total, double ms) {
    const int width = 30;
    const int fill = (int)(width * done / std::max<size_t>(total, 1));
    std::fprintf(stderr, "\r[%.*s%.*s] %zu/%zu  %.1f ms/frame", fill, "==============================", width - fill,
                 "                              ", done, total, ms);
    if (done == total) std::fputc('\n', stderr);
    std::fflush(stderr);
}

}  // namespace

const pro3d::Image* PriorSet::pick(const cv::Mat& bgr, std::string& name) const {
    if (night && p3d::prior::mean_luma(bgr) < night_luma) {
        name = night_name;
        return night;
    }
    name = day_name;
    return day;
}

// --winograd and --exact: one mode.
static pro3d::Winograd winograd_mode(const std::string& w, bool exact) {
    if (!w.empty() && w != "per-call" && w != "stored" && w != "off")
        throw_input("--winograd '", w, "': expected per-call, stored or off");
    if (exact && !w.empty() && w != "off") throw_input("--exact conflicts with --winograd ", w);
    if (exact || w == "off") return pro3d::Winograd::off;
    return w == "stored" ? pro3d::Winograd::stored : pro3d::Winograd::per_call;
}

void add_detect_cmd(CLI::App& app) {
    auto* sub = app.add_subcommand("detect", "3D detection (BEVHeight or Pro3D weights): KITTI label + JSON per frame");
    static std::string weights, image, calib, list, format = "dair", out, prompts, prior, prior_night, det2d,
        baseline, baseline_cfg, precision, winograd;
    static double thresh2d = 0.3, night_luma = 60;
    static int threads = 0, drift_every = 1;
    static bool exact = false, quiet = false, exif_rotate = false, resume = false;
    static StreamSpec stream;
    sub->add_option("--weights", weights, "weights file written by reference/export.py --ckpt");
    sub->add_option("--baseline", baseline,
                    "weights-free baseline instead of --weights: proj-prior (2D prompt -> ground plane + class "
                    "size/yaw prior, docs/pro3d.md)");
    sub->add_option("--baseline-config", baseline_cfg, "JSON of the baseline's config keys (prior, yaw_prior, ...)");
    sub->add_option("--image", image, "image file (the model's source size, 1920x1080 for DAIR/Rope3D)");
    sub->add_option("--calib", calib,
                    "calibration: dair INTR.json[,L2C.json] | kitti CALIB.txt[,DENORM.txt] | rope3d CALIB.txt[,DENORM.txt]");
    sub->add_option("--list", list, "file of 'IMAGE CALIB [PROMPTS]' lines (many frames)");
    sub->add_option("--prompts", prompts, "Pro3D: 2D boxes from any detector (JSON, docs/pro3d.md 'Prompts')");
    sub->add_option("--prior", prior,
                    "Pro3D / BEVHeight with use_prior: the camera's scene prior image (pro3d prior); with "
                    "--prior-night, the day prior");
    sub->add_option("--prior-night", prior_night,
                    "the night prior (pro3d prior --split day-night); a frame whose mean luma is below "
                    "--night-luma uses it, the others --prior");
    sub->add_option("--night-luma", night_luma, "with --prior-night: night below this mean luma, 0-255 (default 60)")
        ->check(CLI::Range(0.0, 255.0));
    sub->add_option("--detector2d", det2d, "Pro3D: DINO weights that make the prompts when none are given");
    sub->add_option("--drift-every", drift_every,
                    "with --prior: measure the camera drift on every N-th frame (default 1; 0 = never)");
    sub->add_option("--score-thresh-2d", thresh2d, "Pro3D: 2D detections kept as prompts (default 0.3)");
    sub->add_option("--format", format, "calibration format: dair | kitti | rope3d");
    sub->add_option("--out", out, "output folder (--image / --list)");
    sub->add_flag("--resume", resume, "--list: skip frames whose outputs in --out are complete (a restarted run)");
    sub->add_option("--video", stream.video,
                    "stream: a video file, a device (0, /dev/video0) or a URL (rtsp://, http://); one JSON line per frame");
    sub->add_option("--watch", stream.watch,
                    "stream: a folder; new image files are detected in name order, each once; one JSON line per frame");
    sub->add_option("--jsonl", stream.jsonl, "stream: append the JSON lines to this file (default: stdout)");
    sub->add_option("--max-latency-ms", stream.max_latency_ms,
                    "stream: skip frames this far behind the stream clock (video) or older than this (watched "
                    "file's mtime); 0 = off (default)")
        ->check(CLI::NonNegativeNumber);
    sub->add_option("--poll-ms", stream.poll_ms, "--watch: folder scan period in ms (default 200)")
        ->check(CLI::Range(1, 60000));
    sub->add_option("--max-frames", stream.max_frames, "stream: stop after this many frames (default: no limit)")
        ->check(CLI::NonNegativeNumber);
    add_threads_option(sub, threads);
    add_precision_option(sub, precision);
    sub->add_flag("--exact", exact, "disable Winograd (direct summation order; = --winograd off)");
    sub->add_option("--winograd", winograd,
                    "3x3 convs' Winograd weights: per-call (default: rebuilt each call, least memory), stored "
                    "(built at load: ~5 % faster Pro3D R101 frames for ~2x the RSS; convs on maps too small to "
                    "pay for Winograd run it anyway, so the last digits may differ), off (= --exact)");
    sub->add_flag("-q,--quiet", quiet, "no progress bar");
    sub->add_flag("--exif-rotate", exif_rotate, "apply a JPEG's EXIF Orientation tag (default: pixels as stored, as PIL's Image.open)");
    sub->callback([] {
        apply_threads(threads);
        const Precision prec = parse_precision(precision);
        const CalibFormat fmt = parse_calib_format(format);
        if (weights.empty() == baseline.empty())
            throw_input("pro3d detect: give either --weights or --baseline proj-prior");
        if (!baseline.empty() && baseline != "proj-prior")
            throw_input("pro3d detect: --baseline '", baseline, "': the baselines are: proj-prior");
        if (baseline.empty() && !baseline_cfg.empty()) throw_input("pro3d detect: --baseline-config needs --baseline");
        const bool streaming = !stream.video.empty() || !stream.watch.empty();
        if (streaming) {
            if (!stream.video.empty() && !stream.watch.empty())
                throw_input("pro3d detect: give either --video or --watch");
            if (!list.empty() || !image.empty() || !out.empty() || resume)
                throw_input("pro3d detect: --video / --watch write JSON lines (--jsonl); they take no --image, "
                            "--list, --out or --resume");
            if (calib.empty()) throw_input("pro3d detect: --video / --watch need --calib (one fixed camera)");
            if (!prompts.empty())
                throw_input("pro3d detect: --video / --watch take no --prompts (per-frame prompts come from "
                            "--detector2d)");
            if (!baseline.empty())
                throw_input("pro3d detect: --baseline proj-prior needs per-frame --prompts; not available with "
                            "--video / --watch");
        } else {
            if (out.empty()) throw_input("pro3d detect: --out is required (or --video / --watch)");
            if (!stream.jsonl.empty() || stream.max_latency_ms > 0 || stream.max_frames > 0)
                throw_input("pro3d detect: --jsonl, --max-latency-ms and --max-frames need --video or --watch");
            if (resume && list.empty()) throw_input("pro3d detect: --resume needs --list");
        }
        std::vector<FrameSpec> frames;  // stays empty for a stream: its frames come from the source
        if (streaming) {
            // nothing to read up front
        } else if (!list.empty()) {
            if (!image.empty() || !calib.empty()) throw_input("pro3d detect: use either --list or --image/--calib");
            frames = read_list(list);
        } else {
            if (image.empty() || calib.empty()) throw_input("pro3d detect: --image and --calib are required (or --list)");
            frames.push_back({image, calib, image, prompts});
        }
        namespace fs = std::filesystem;
        std::error_code ec;
        if (!streaming) {
            fs::create_directories(out, ec);
            if (!fs::is_directory(out, ec)) throw_input(out, ": cannot create output folder");
        }
        // Validate every frame's inputs up front: a bad list entry fails before minutes of work.
        const pro3d::CalibFormat afmt = fmt == CalibFormat::kitti    ? pro3d::CalibFormat::kitti
                                        : fmt == CalibFormat::rope3d ? pro3d::CalibFormat::rope3d
                                                                     : pro3d::CalibFormat::dair;
        std::vector<pro3d::Calibration> cams;
        if (streaming) cams.push_back(pro3d::Calibration::load(calib, afmt));
        for (const FrameSpec& f : frames) {
            if (!fs::exists(f.image, ec)) throw_input(f.image, ": image file not found");
            cams.push_back(pro3d::Calibration::load(f.calib, afmt));
        }
        pro3d::Options opt;
        opt.winograd = winograd_mode(winograd, exact);
        opt.label_format = afmt;
        opt.detector2d = det2d;
        opt.baseline_config = baseline_cfg;
        opt.drift_interval = drift_every;
        opt.precision = prec == Precision::bf16 ? pro3d::Precision::bf16
                        : prec == Precision::fp16    ? pro3d::Precision::fp16
                        : prec == Precision::fp16fma ? pro3d::Precision::fp16fma
                                                     : pro3d::Precision::fp32;
        pro3d::Detector det = baseline.empty() ? pro3d::Detector::open(weights, opt)
                                               : pro3d::Detector::open_baseline(pro3d::Baseline::proj_prior, opt);
        if (det.kind() == pro3d::ModelKind::dino)
            throw_input(weights, ": a 2D (dino) model; use `pro3d detect2d`");
        if (!prior_night.empty() && prior.empty()) throw_input("pro3d detect: --prior-night needs --prior (the day prior)");
        if (det.kind() == pro3d::ModelKind::proj_prior && !prior.empty())
            throw_input("pro3d detect: --baseline proj-prior takes no --prior");
        const bool is_pro3d = det.kind() == pro3d::ModelKind::pro3d || det.kind() == pro3d::ModelKind::proj_prior;
        if (!is_pro3d && (!prompts.empty() || !det2d.empty()))
            throw_input(weights, ": --prompts and --detector2d need Pro3D weights (graph 'pro3d')");
        if (det.kind() == pro3d::ModelKind::pro3d) det.set_score_threshold_2d((float)thresh2d);
        cv::Mat prior_img, night_img;
        pro3d::Image prior_px, night_px;
        PriorSet priors;
        if (!prior.empty()) {
            prior_img = read_image_bgr(prior);
            prior_px = {prior_img.data, prior_img.cols, prior_img.rows, prior_img.step[0], pro3d::PixelFormat::bgr};
            priors.day = &prior_px;
            priors.day_name = prior;
        }
        if (!prior_night.empty()) {
            night_img = read_image_bgr(prior_night);
            if (night_img.size() != prior_img.size())
                throw_input(prior_night, ": the night prior is ", night_img.cols, "x", night_img.rows, ", the day prior ",
                            prior_img.cols, "x", prior_img.rows);
            night_px = {night_img.data, night_img.cols, night_img.rows, night_img.step[0], pro3d::PixelFormat::bgr};
            priors.night = &night_px;
            priors.night_name = prior_night;
            priors.night_luma = night_luma;
        }
        if (streaming) {
            stream.calib = calib;
            stream.exif_rotate = exif_rotate;
            exit_code = run_stream(det, cams[0], priors, stream);
            return;
        }
        std::vector<pro3d::Box2D> frame_prompts;
        std::vector<double> times;
        pro3d::Result r;
        size_t skipped = 0;
        for (size_t i = 0; i < frames.size(); ++i) {
            const std::string stem = fs::path(frames[i].image).stem().string();
            const std::string txt_path = (fs::path(out) / (stem + ".txt")).string();
            const std::string json_path = (fs::path(out) / (stem + ".json")).string();
            if (resume && outputs_complete(txt_path, json_path, frames[i].image)) {
                ++skipped;
                continue;
            }
            auto t0 = std::chrono::steady_clock::now();
            cv::Mat img = read_image_bgr(frames[i].image, exif_rotate);
            pro3d::Frame fr;
            fr.image = {img.data, img.cols, img.rows, img.step[0], pro3d::PixelFormat::bgr};
            fr.calib = &cams[i];
            fr.name = frames[i].image;
            std::string prior_name;
            const pro3d::Image* frame_prior = priors.pick(img, prior_name);
            if (frame_prior) fr.prior = frame_prior, fr.prior_name = prior_name;
            if (!frames[i].prompts.empty()) {
                if (!is_pro3d) throw_input(frames[i].where, ": prompts need Pro3D weights");
                frame_prompts = det.read_prompts(frames[i].prompts, img.cols, img.rows);
                fr.prompts = &frame_prompts;
            }
            det.run(fr, r);
            if (r.drift_warning)
                std::fprintf(stderr, "pro3d detect: warning: %s: camera moved %.1f px from its scene prior; the prior and the calibration may no longer hold\n",
                             frames[i].image.c_str(), r.drift_px);
            write_file(txt_path, r.kitti_labels());
            std::vector<std::pair<std::string, std::string>> extra = {{"image", frames[i].image},
                                                                       {"calib", frames[i].calib}};
            if (!frames[i].prompts.empty()) extra.push_back({"prompts_file", frames[i].prompts});
            if (frame_prior) extra.push_back({"prior", prior_name});
            write_file(json_path, r.json(extra));
            times.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
            if (!quiet && frames.size() > 1) progress(i + 1, frames.size(), times.back());
        }
        if (resume) std::printf("%zu frame(s) skipped as complete (--resume)\n", skipped);
        if (times.empty()) {
            std::printf("0 frame(s) run\n");
            exit_code = 0;
            return;
        }
        std::vector<double> s = times;
        std::sort(s.begin(), s.end());
        double sum = 0;
        for (double t : times) sum += t;
        std::printf("%zu frame(s), %zu box(es) in the last; per frame ms: mean %.1f  median %.1f  min %.1f  max %.1f"
                    "  (first frame %.1f, includes plan build and warm-up)\n",
                    times.size(), r.boxes.size(), sum / times.size(), s[s.size() / 2], s.front(), s.back(), times[0]);
        std::printf("last frame: preprocess %.1f ms, network %.1f ms, decode+export %.1f ms\n", r.timing.preprocess_ms,
                    r.timing.network_ms, r.timing.decode_ms);
        exit_code = 0;
    });
}

}  // namespace p3d::cli
