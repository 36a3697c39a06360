// pro3d detect2d --weights W --image I [--threads N] [--score-thresh T] [--profile] --out dets.json
// Runs the DINO 2D detector (pro3d/dino) on one image and writes
//   {"image": I, "width": w, "height": h, "detections": [{"box": [x0, y0, x1, y1], "class_id": c,
//    "class_name": "...", "score": s}, ...]}
// boxes in original-image pixels, sorted by descending score; only scores >= T are kept.
#include <cmath>
#include <cstdio>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "engine/check.h"
#include "pro3d/cli/cli.h"
#include "pro3d/dino/dino_model.h"
#include "pro3d/dino/preprocess.h"

namespace p3d::cli {

void add_detect2d_cmd(CLI::App& app) {
    auto* sub = app.add_subcommand("detect2d", "2D detection with the DINO detector (weights from export.py --dino)");
    static std::string weights, image, out;
    static int threads = 0;
    static double thresh = 0.0;
    static bool profile = false;
    sub->add_option("--weights", weights, "DINO weights file (graph \"dino\")")->required();
    sub->add_option("--image", image, "input image (any format OpenCV decodes)")->required();
    sub->add_option("--out", out, "output JSON file")->required();
    sub->add_option("--score-thresh", thresh, "keep detections with score >= T (default 0)");
    sub->add_flag("--profile", profile, "print per-stage times to stderr");
    add_threads_option(sub, threads);
    sub->callback([] {
        apply_threads(threads);
        if (!std::isfinite(thresh) || thresh < 0 || thresh > 1)
            throw_input("--score-thresh ", thresh, ": must be a number in [0, 1]");
        TensorFile f = TensorFile::open(weights);
        if (f.meta("graph") != "dino")
            throw_input(weights, ": metadata graph is '", f.meta("graph"), "', expected 'dino' (export.py --dino)");
        WeightStore ws(f);
        dino::DinoConfig cfg = dino::DinoConfig::from_json(ws.config(), weights);
        dino::DinoModel model;
        model.load(ws, cfg);
        ws.check_all_used();
        Ctx ctx;
        ctx.prof.enabled = profile;
        dino::DinoImage img = dino::load_dino_image(image, cfg, ctx);
        dino::DinoOutput o = model.forward(img.x, ctx);
        Tensor dets = model.post_process(o, (float)img.orig_h, (float)img.orig_w, ctx);
        nlohmann::json j;
        j["image"] = image;
        j["width"] = img.orig_w;
        j["height"] = img.orig_h;
        j["detections"] = nlohmann::json::array();
        for (int64_t r = 0; r < dets.dim(0); ++r) {
            const float* d = dets.data() + r * 6;
            if (d[4] < (float)thresh) continue;  // the threshold as a float32 score
            const int c = (int)d[5];
            j["detections"].push_back({{"box", {d[0], d[1], d[2], d[3]}}, {"class_id", c},
                                       {"class_name", cfg.class_name(c)}, {"score", d[4]}});
        }
        std::ofstream os(out);
        if (!os) throw_input(out, ": cannot write the output file");
        os << j.dump(1) << "\n";
        if (!os) throw_input(out, ": write failed");
        if (profile) std::fputs(ctx.prof.table().c_str(), stderr);
        std::printf("%s: %zu detections -> %s\n", image.c_str(), j["detections"].size(), out.c_str());
    });
}

}  // namespace p3d::cli
