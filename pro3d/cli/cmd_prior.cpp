// pro3d prior --frames DIR | --video FILE --out prior.png [--method mask-mean|median]
//             [--detector W | --boxes DIR] [--split day-night] [--threads N]
// Builds a fixed camera's scene prior (empty background) from its frames (pro3d/tools/prior/,
// docs/pro3d.md "Scene prior").
#include <cmath>
#include <cstdio>
#include <string>

#include "engine/check.h"
#include "pro3d/cli/cli.h"
#include "pro3d/tools/prior/run.h"

namespace p3d::cli {

void add_prior_cmd(CLI::App& app) {
    auto* sub = app.add_subcommand("prior", "build a camera's scene prior (empty background) from its frames");
    static prior::PriorOptions opt;
    static int threads = 0;
    static bool quiet = false;
    sub->add_option("--frames", opt.frames_dir, "folder of the camera's frames (images, sorted by name)");
    sub->add_option("--video", opt.video, "video file of the camera (any format OpenCV's videoio opens)");
    sub->add_option("--out", opt.out, "output .png (with --split: <stem>_day.png and <stem>_night.png)")->required();
    sub->add_option("--method", opt.method,
                    "mask-mean (mean of pixels outside the objects' 2D boxes; default) or median (per-pixel temporal median)");
    sub->add_option("--detector", opt.detector, "mask-mean: DINO weights; boxes come from the 2D detector");
    sub->add_option("--boxes", opt.boxes_dir,
                    "mask-mean: folder of per-frame box files <stem>.json (pro3d detect2d output or a DAIR label) or "
                    "<stem>.txt (KITTI label)");
    sub->add_option("--score-thresh", opt.score_thresh, "detector / detect2d boxes kept at score >= T (default 0.3)");
    sub->add_option("--box-margin", opt.box_margin, "pixels added around every box (default 2)");
    sub->add_option("--split", opt.split, "day-night: write <stem>_day and <stem>_night priors from a brightness split");
    sub->add_option("--night-luma", opt.night_luma, "split: a frame whose mean luma (0-255) is below this is night (default 60)");
    sub->add_option("--max-frames", opt.max_frames, "use only the first N frames (default: all)");
    sub->add_option("--median-frames", opt.median_frames,
                    "frames kept (evenly spaced) for the temporal median and the mask-mean fill (default 50)");
    sub->add_option("--psnr-ref", opt.psnr_ref, "print the prior's PSNR against this image (e.g. a SynRoad background)");
    sub->add_flag("-q,--quiet", quiet, "no progress bar");
    add_threads_option(sub, threads);
    sub->callback([] {
        apply_threads(threads);
        opt.progress = !quiet;
        prior::PriorSummary s = prior::run_prior(opt);
        std::printf("prior: %d frames", s.frames);
        if (!opt.split.empty()) std::printf(" (%d day, %d night)", s.day, s.night);
        if (opt.method == "mask-mean") std::printf(", %ld pixels never unmasked (median fill)", s.filled);
        if (!opt.psnr_ref.empty()) std::printf(", PSNR %.2f dB vs %s", s.psnr, opt.psnr_ref.c_str());
        std::printf(" -> %s\n", opt.out.c_str());
        exit_code = 0;
    });
}

}  // namespace p3d::cli
