// pro3d detect2d --weights W --image I [--threads N] [--score-thresh T] [--profile] [--exif-rotate]
//                --out dets.json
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
#include "pro3d/api/pro3d.h"
#include "pro3d/models/dino/preprocess.h"
#include "weights_io/tensor_file.h"
#include "weights_io/atomic_file.h"

namespace p3d::cli {

void add_detect2d_cmd(CLI::App& app) {
    auto* sub = app.add_subcommand("detect2d", "2D detection with the DINO detector (weights from export.py --dino)");
    static std::string weights, image, out, precision;
    static int threads = 0;
    static double thresh = 0.0;
    static bool profile = false, exif_rotate = false;
    sub->add_option("--weights", weights, "DINO weights file (graph \"dino\")")->required();
    sub->add_option("--image", image, "input image (any format OpenCV decodes)")->required();
    sub->add_option("--out", out, "output JSON file")->required();
    sub->add_option("--score-thresh", thresh, "keep detections with score >= T (default 0)");
    sub->add_flag("--profile", profile, "print per-stage times to stderr");
    sub->add_flag("--exif-rotate", exif_rotate, "apply a JPEG's EXIF Orientation tag (default: pixels as stored, as PIL's Image.open)");
    add_threads_option(sub, threads);
    add_precision_option(sub, precision);
    sub->callback([] {
        apply_threads(threads);
        if (!std::isfinite(thresh) || thresh < 0 || thresh > 1)
            throw_input("--score-thresh ", thresh, ": must be a number in [0, 1]");
        {  // the graph first: a bevheight file would otherwise fail on its config, not its kind
            const std::string g = TensorFile::open(weights).meta("graph");
            if (g != "dino")
                throw_input(weights, ": metadata graph is '", g, "', expected 'dino' (weights from export.py --dino)");
        }
        pro3d::Options opt;
        const Precision prec = parse_precision(precision);
        opt.precision = prec == Precision::bf16 ? pro3d::Precision::bf16
                        : prec == Precision::fp16    ? pro3d::Precision::fp16
                        : prec == Precision::fp16fma ? pro3d::Precision::fp16fma
                                                     : pro3d::Precision::fp32;
        pro3d::Detector det = pro3d::Detector::open(weights, opt);
        if (det.kind() != pro3d::ModelKind::dino)
            throw_input(weights, ": not a 2D detector (metadata graph must be 'dino', from export.py --dino)");
        det.set_score_threshold_2d((float)thresh);  // the threshold as a float32 score
        det.set_profile(profile);
        const std::vector<std::string> names = det.class_names_2d();
        cv::Mat img = dino::read_image_quiet(image, exif_rotate);
        pro3d::Frame fr;
        fr.image = {img.data, img.cols, img.rows, img.step[0], pro3d::PixelFormat::bgr};
        fr.name = image;
        pro3d::Result r;
        det.run(fr, r);
        nlohmann::json j;
        j["image"] = image;
        j["width"] = img.cols;
        j["height"] = img.rows;
        j["detections"] = nlohmann::json::array();
        for (const pro3d::Box2D& d : r.detections2d)
            j["detections"].push_back({{"box", {d.x0, d.y0, d.x1, d.y1}}, {"class_id", d.class_id},
                                       {"class_name", names[(size_t)d.class_id]}, {"score", d.score}});
        write_file_atomic(out, j.dump(1) + "\n", "cannot write the output file");
        if (profile) std::fputs(det.profile_table().c_str(), stderr);
        std::printf("%s: %zu detections -> %s\n", image.c_str(), j["detections"].size(), out.c_str());
    });
}

}  // namespace p3d::cli
