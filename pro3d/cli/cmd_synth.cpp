// pro3d synth --out DIR --cameras K --frames N --seed S [--size WxH] [--night F] [--drift-deg D] [--static-bg]
// SynRoad: synthetic roadside frames in the DAIR-V2X-I layout (docs/synroad.md).
#include <cstdio>
#include <string>

#include "engine/check.h"
#include "pro3d/cli/cli.h"
#include "pro3d/tools/synth/synth.h"

namespace p3d::cli {

void add_synth_cmd(CLI::App& app) {
    auto* sub = app.add_subcommand("synth", "render a synthetic roadside dataset (DAIR-V2X-I layout + KITTI conversion)");
    static synth::SynthOptions opt;
    static std::string size = "1920x1080";
    static int threads = 0;
    static bool quiet = false;
    sub->add_option("--out", opt.out, "output folder (DAIR-V2X-I single-infrastructure layout)")->required();
    sub->add_option("--cameras", opt.cameras, "number of fixed roadside cameras")->required();
    sub->add_option("--frames", opt.frames, "number of frames (frame i uses camera i % K)")->required();
    sub->add_option("--seed", opt.seed, "random seed (same seed -> same bytes)")->required();
    sub->add_option("--first", opt.first,
                    "index of the first frame (default 0): frame i is the same for any --first, so "
                    "--first beyond a training run's --frames gives unseen frames of its cameras");
    sub->add_option("--size", size, "image size WxH (intrinsics scale with it)");
    sub->add_option("--night", opt.night, "fraction of night frames in [0, 1] (default 0.25)");
    sub->add_option("--val", opt.val, "fraction of frames in the val split (default 0.3)");
    sub->add_option("--drift-deg", opt.drift_deg,
                    "drift tests: frames i >= N/2 from their camera tilted by D degrees (true calib written)");
    sub->add_flag("--static-bg", opt.static_bg,
                  "also write background/camKK_{day,night}_static.png (empty scene + parked vehicles)");
    sub->add_flag("-q,--quiet", quiet, "no progress bar");
    add_threads_option(sub, threads);
    sub->callback([] {
        apply_threads(threads);
        size_t x = size.find('x');
        int w = 0, h = 0;
        char tail = 0;
        if (x == std::string::npos || std::sscanf(size.c_str(), "%dx%d%c", &w, &h, &tail) != 2)
            throw_input("--size: expected WxH, e.g. 960x540 (got '", size, "')");
        opt.width = w;
        opt.height = h;
        if (!(opt.val >= 0 && opt.val <= 1)) throw_input("--val: must be a fraction in [0, 1]");
        opt.progress = !quiet;
        synth::SynthSummary s = synth::run_synth(opt);
        std::printf("wrote %d frames (%d labelled objects) to %s in %.2f s (%.1f frames/s)\n", s.frames, s.objects,
                    opt.out.c_str(), s.seconds, s.frames / std::max(1e-9, s.seconds));
        exit_code = 0;
    });
}

}  // namespace p3d::cli
