// DINO: the bundled goldens (whole detector + every stage tap, reference/p3d_ref/graphs/dino.py)
// and the thread-count determinism of the detector's outputs.
#include <catch.hpp>

#include <cstring>
#include <string>

#include "engine/parallel.h"
#include "pro3d/models/dino/dino_model.h"
#include "pro3d/tools/golden/golden.h"

using namespace p3d;

static void run_and_report(const std::string& path) {
    GoldenReport r = run_golden(path);
    INFO(path << " error: " << r.error);
    for (const CompareResult& o : r.outputs) {
        INFO(o.name << " max_abs " << o.max_abs << " max_rel " << o.max_rel << " nmse " << o.nmse << "\n" << o.detail);
        CHECK(o.pass);
    }
    CHECK(r.error.empty());
    CHECK(r.pass);
    CHECK(r.outputs.size() > 20);  // every stage is compared, not only the detections
}

TEST_CASE("dino golden: small R50 4-scale (border proposals selected)", "[golden][dino]") {
    run_and_report("tests/golden/dino_small.safetensors");
}

TEST_CASE("dino golden: R18, 5 levels (two extra levels), 2 heads", "[golden][dino]") {
    run_and_report("tests/golden/dino_r18_5lvl.safetensors");
}

TEST_CASE("dino golden: ViT backbone + SimpleFeaturePyramid (2, 1, 0.5) + max-pool p6", "[golden][dino][vit]") {
    run_and_report("tests/golden/dino_vit_small.safetensors");
}

static void run_backbone_golden(const std::string& path, size_t n_out) {
    GoldenReport r = run_golden(path);
    INFO(path << " error: " << r.error);
    for (const CompareResult& o : r.outputs) {
        INFO(o.name << " max_abs " << o.max_abs << " max_rel " << o.max_rel << " nmse " << o.nmse << "\n" << o.detail);
        CHECK(o.pass);
    }
    CHECK(r.error.empty());
    CHECK(r.pass);
    CHECK(r.outputs.size() == n_out);  // vit_pos, vit_out, every pyramid level
}

TEST_CASE("dino golden: ViT backbone alone (x4 branch, cls token, final norm, interpolated table)", "[golden][dino][vit]") {
    run_backbone_golden("tests/golden/dino_vit_backbone_x4_cls.safetensors", 6);
}

TEST_CASE("dino golden: ViT backbone alone (grid = pretrained table: no interpolation)", "[golden][dino][vit]") {
    run_backbone_golden("tests/golden/dino_vit_backbone_same_grid.safetensors", 6);
}

static void check_threads(const char* path) {
    INFO(path);
    TensorFile f = TensorFile::open(path);
    WeightStore ws(f);
    nlohmann::json cfg_json = nlohmann::json::parse(f.meta("config"));
    dino::DinoModel m;
    m.load(ws, dino::DinoConfig::from_json(cfg_json, f.path()));
    Tensor x = f.read_f32(*f.find("in/image"));
    Ctx ctx;
    set_num_threads(1);
    dino::DinoOutput a = m.forward(x, ctx);
    Tensor da = m.post_process(a, 96, 624, ctx).clone();
    Tensor la = a.logits.clone(), ba = a.boxes.clone();
    for (int threads : {2, 3}) {
        set_num_threads(threads);
        for (int frame = 0; frame < 2; ++frame) {
            INFO("threads " << threads << " frame " << frame);
            dino::DinoOutput b = m.forward(x, ctx);
            Tensor db = m.post_process(b, 96, 624, ctx);
            REQUIRE(b.logits.numel() == la.numel());
            CHECK(std::memcmp(b.logits.data(), la.data(), la.numel() * 4) == 0);
            CHECK(std::memcmp(b.boxes.data(), ba.data(), ba.numel() * 4) == 0);
            CHECK(std::memcmp(db.data(), da.data(), da.numel() * 4) == 0);
        }
    }
}

TEST_CASE("dino outputs are bit-identical for 1, 2 and 3 threads and across frames", "[dino]") {
    check_threads("tests/golden/dino_small.safetensors");
}

TEST_CASE("dino ViT outputs are bit-identical for 1, 2 and 3 threads and across frames", "[dino][vit]") {
    check_threads("tests/golden/dino_vit_small.safetensors");
}
