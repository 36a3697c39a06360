// DINO per-frame path: after the first frame, forward + post_process make no heap allocation
// (activations and scratch come from the pooled arena). Checked with 2 threads: with 1 thread
// libgomp itself mallocs a team for every parallel region (engine/parallel.h runs OpenMP even
// for one thread; measured 1 allocation per region, outside this area).
#include <catch.hpp>

#include "alloc_counter.h"
#include "engine/parallel.h"
#include "pro3d/models/dino/dino_model.h"
#include "weights_io/weight_store.h"

using namespace p3d;

static void check_no_alloc(const char* path) {
    INFO(path);
    TensorFile f = TensorFile::open(path);
    WeightStore ws(f);
    dino::DinoModel m;
    m.load(ws, dino::DinoConfig::from_json(nlohmann::json::parse(f.meta("config")), f.path()));
    Tensor x = f.read_f32(*f.find("in/image"));
    for (int threads : {1, 2, 3}) {
        set_num_threads(threads);
        Ctx ctx;
        {  // frame 1 grows the arena (and the gemm's per-thread packing buffers)
            dino::DinoOutput o = m.forward(x, ctx);
            m.post_process(o, 96, 624, ctx);
        }
        alloc_count = 0;
        alloc_counting = true;
        for (int frame = 0; frame < 2; ++frame) {
            dino::DinoOutput o = m.forward(x, ctx);
            Tensor d = m.post_process(o, 96, 624, ctx);
            (void)d;
        }
        alloc_counting = false;
        INFO("threads " << threads);
        CHECK(alloc_count == 0);
    }
}

TEST_CASE("dino: no heap allocation after the first frame", "[dino][alloc]") {
    check_no_alloc("tests/golden/dino_small.safetensors");
}

TEST_CASE("dino ViT backbone: no heap allocation after the first frame", "[dino][vit][alloc]") {
    check_no_alloc("tests/golden/dino_vit_small.safetensors");
}
