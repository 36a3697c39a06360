// pro3d preproc (hidden; for tests/preproc_pil_exact.sh and tests/bev_normalize.sh): runs one
// preprocessing step of the engine on an image file so a script can compare it byte for byte
// with Pillow / OpenCV in Python.
//   pro3d preproc resize --image IN --size W H --filter pil_bilinear|pil_bicubic|cv_linear --out OUT.png
//       decode (pixels as stored unless --exif-rotate), resize, write a PNG (channel order kept)
//   pro3d preproc decode --image IN --reader bev|dino --out OUT.png [--exif-rotate]
//       decode with the BEVHeight (read_image_bgr) or DINO (read_image_quiet) reader, write a PNG
//   pro3d preproc bev-normalize --image IN --out OUT.f32 [--mean M0 M1 M2] [--std S0 S1 S2] [--rgb]
//       BEVHeight's Preprocessor (pro3d/models/bev/preprocess.h) with src = final = the image's
//       size (no resize, no crop); writes the [3, H, W] float32 result (little-endian, raw)
#include <fstream>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "engine/check.h"
#include "pro3d/cli/cli.h"
#include "pro3d/models/bev/preprocess.h"
#include "pro3d/models/data/pil_resize.h"
#include "pro3d/models/dino/preprocess.h"

namespace p3d::cli {

void add_preproc_cmd(CLI::App& app) {
    auto* sub = app.add_subcommand("preproc", "preprocessing probe for the script tests");
    sub->group("");  // hidden from --help
    sub->require_subcommand(1);
    static std::string image, out, filter = "pil_bilinear", reader = "bev";
    static std::vector<int> size;
    static bool exif_rotate = false, rgb = false;
    static std::vector<float> mean{123.675f, 116.28f, 103.53f}, stdv{58.395f, 57.12f, 57.375f};

    auto* rs = sub->add_subcommand("resize", "resize an image with the engine's resizer");
    rs->add_option("--image", image, "input image")->required();
    rs->add_option("--size", size, "output W H")->expected(2)->required();
    rs->add_option("--filter", filter, "pil_bilinear | pil_bicubic | cv_linear");
    rs->add_option("--out", out, "output PNG")->required();
    rs->add_flag("--exif-rotate", exif_rotate, "apply the EXIF Orientation tag");
    rs->callback([] {
        cv::Mat img = read_image_bgr(image, exif_rotate);
        if (size[0] < 1 || size[1] < 1) throw_input("--size: W and H must be >= 1");
        cv::Mat r;
        if (filter == "pil_bilinear") r = pil_resize(img, size[0], size[1], PilFilter::Bilinear);
        else if (filter == "pil_bicubic") r = pil_resize(img, size[0], size[1], PilFilter::Bicubic);
        else if (filter == "cv_linear") cv::resize(img, r, cv::Size(size[0], size[1]), 0, 0, cv::INTER_LINEAR);
        else throw_input("--filter ", filter, ": expected pil_bilinear, pil_bicubic or cv_linear");
        if (!cv::imwrite(out, r)) throw_input(out, ": cannot write the output image");
    });

    auto* dc = sub->add_subcommand("decode", "decode an image with the engine's readers");
    dc->add_option("--image", image, "input image")->required();
    dc->add_option("--reader", reader, "bev | dino");
    dc->add_option("--out", out, "output PNG")->required();
    dc->add_flag("--exif-rotate", exif_rotate, "apply the EXIF Orientation tag");
    dc->callback([] {
        if (reader != "bev" && reader != "dino") throw_input("--reader ", reader, ": expected bev or dino");
        cv::Mat img = reader == "bev" ? read_image_bgr(image, exif_rotate) : dino::read_image_quiet(image, exif_rotate);
        if (!cv::imwrite(out, img)) throw_input(out, ": cannot write the output image");
    });

    auto* bn = sub->add_subcommand("bev-normalize", "BEVHeight normalisation of an image, raw float32 out");
    bn->add_option("--image", image, "input image")->required();
    bn->add_option("--out", out, "output file (raw float32 [3, H, W])")->required();
    bn->add_option("--mean", mean, "per-channel mean")->expected(3);
    bn->add_option("--std", stdv, "per-channel std")->expected(3);
    bn->add_flag("--rgb", rgb, "bgr_quirk off (network sees R, G, B)");
    bn->callback([] {
        cv::Mat img = read_image_bgr(image);
        PreprocessConfig cfg;
        cfg.src_w = cfg.final_w = img.cols;
        cfg.src_h = cfg.final_h = img.rows;
        for (int c = 0; c < 3; ++c) {
            cfg.mean[(size_t)c] = mean[(size_t)c];
            cfg.std[(size_t)c] = stdv[(size_t)c];
        }
        cfg.bgr_quirk = !rgb;
        Preprocessor pre(cfg);
        std::vector<float> x((size_t)3 * img.rows * img.cols);
        pre.run(img, x.data(), image);
        std::ofstream f(out, std::ios::binary);
        f.write(reinterpret_cast<const char*>(x.data()), (std::streamsize)(x.size() * sizeof(float)));
        if (!f) throw_input(out, ": cannot write the output file");
    });
}

}  // namespace p3d::cli
