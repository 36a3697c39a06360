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

TEST_CASE("dino outputs are bit-identical for 1 and 2 threads and across frames", "[dino]") {
    TensorFile f = TensorFile::open("tests/golden/dino_small.safetensors");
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
    set_num_threads(2);
    for (int frame = 0; frame < 2; ++frame) {
        dino::DinoOutput b = m.forward(x, ctx);
        Tensor db = m.post_process(b, 96, 624, ctx);
        REQUIRE(b.logits.numel() == la.numel());
        CHECK(std::memcmp(b.logits.data(), la.data(), la.numel() * 4) == 0);
        CHECK(std::memcmp(b.boxes.data(), ba.data(), ba.numel() * 4) == 0);
        CHECK(std::memcmp(db.data(), da.data(), da.numel() * 4) == 0);
    }
}
