// pro3d eval --gt DIR --pred DIR [--metric bev|3d|2d] [--set loose|strict] [--json OUT] [--plot DIR]
// KITTI R40 as BEVHeight runs it on DAIR-V2X-I, plus COCO 2D mAP (docs/eval.md).
#include <cstdio>
#include <fstream>
#include <string>

#include "engine/check.h"
#include "pro3d/cli/cli.h"
#include "pro3d/tools/eval/eval_io.h"
#include "weights_io/atomic_file.h"

namespace p3d::cli {

void add_eval_cmd(CLI::App& app) {
    auto* sub = app.add_subcommand("eval", "KITTI R40 (BEVHeight's DAIR-V2X-I protocol) and COCO 2D mAP");
    static std::string gt, pred, metric = "3d", set = "loose", json_out, plot_dir;
    static bool quiet = false;
    sub->add_option("--gt", gt, "GT: KITTI label folder, KITTI root (training/label_2) or DAIR-V2X-I folder")
        ->required();
    sub->add_option("--pred", pred, "prediction folder: NNNNNN.txt KITTI lines with a score column")->required();
    sub->add_option("--metric", metric, "metric of the summary table and plots")
        ->check(CLI::IsMember({"bev", "3d", "2d"}));
    sub->add_option("--set", set, "IoU threshold set of the summary table and plots")
        ->check(CLI::IsMember({"loose", "strict"}));
    sub->add_option("--json", json_out, "write all metrics as JSON (BEVHeight key names)");
    sub->add_option("--plot", plot_dir, "write one precision-recall PNG per class into this folder");
    sub->add_flag("-q,--quiet", quiet, "print only the summary table");
    sub->callback([] {
        std::string kind;
        auto frames = eval::load_eval_frames(gt, pred, &kind);
        eval::KittiResult r = eval::kitti_eval(frames);
        eval::CocoResult c = eval::coco_eval(frames);
        eval::Metric m = metric == "bev" ? eval::kBev : metric == "2d" ? eval::kBbox : eval::k3d;
        eval::Set s = set == "strict" ? eval::kStrict : eval::kLoose;
        std::printf("evaluated %zu frames (GT: %s)\n\n", frames.size(), kind.c_str());
        std::fputs(eval::format_summary(r, m, s).c_str(), stdout);
        if (!quiet) {
            std::printf("\n");
            std::fputs(eval::format_kitti_report(r).c_str(), stdout);
            std::printf("\n");
            std::fputs(eval::format_coco(c).c_str(), stdout);
        }
        if (!json_out.empty()) {
            write_file_atomic(json_out, eval::metrics_json(r, c).dump(2) + "\n", "cannot create JSON file");
        }
        if (!plot_dir.empty())
            for (const std::string& p : eval::plot_pr_curves(r, m, s, plot_dir)) std::printf("wrote %s\n", p.c_str());
        exit_code = 0;
    });
}

}  // namespace p3d::cli
