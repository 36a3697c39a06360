// The public API's steady state makes no heap allocation (docs/reliability.md "Soak"): a Pro3D
// frame end to end (preprocessing, prompts, network in joint and per-prompt fusion, decode, export,
// the 2D <-> 3D link, the Result's boxes and strings) through Detector::run into a reused Result,
// after each frame size / prompt count has been seen once. Counted process-wide by interposing
// malloc (tests/alloc_counter.h), so this file is not part of the sanitizer builds.
#include <catch.hpp>

#include "alloc_counter.h"
#include "api_case.h"

using api_test::Case;

TEST_CASE("api: Pro3D frames through Detector::run make no heap allocation after the first", "[api][alloc]") {
    for (const char* stem : {"tiny_joint", "tiny_pp"}) {
        for (int threads : {1, 2}) {
            pro3d::Options o;
            o.threads = threads;
            pro3d::Detector det = pro3d::Detector::open(api_test::case_dir() + "/" + stem + ".safetensors", o);
            const Case c(det);
            std::vector<pro3d::Frame> frames(3);
            for (int i = 0; i < 3; ++i) {
                frames[(size_t)i].image = api_test::image_of(c.frames[(size_t)i]);
                frames[(size_t)i].calib = &c.cal;
                frames[(size_t)i].prompts = &c.prompts[(size_t)i];
                frames[(size_t)i].name = "a frame name longer than the small-string buffer " + std::to_string(i);
            }
            pro3d::Result r;
            std::vector<std::string> first(3);
            for (int i = 0; i < 3; ++i) {  // warm-up: each prompt count once
                det.run(frames[(size_t)i], r);
                first[(size_t)i] = api_test::digest(r);
            }
            size_t boxes = 0;
            const long n = count_allocations([&] {
                for (int j = 0; j < 6; ++j) {
                    det.run(frames[(size_t)(j % 3)], r);
                    boxes += r.boxes.size();
                }
            });
            INFO(stem << ", " << threads << " threads");
            CHECK(n == 0);
            CHECK(boxes > 0);
            CHECK(r.prompted);
            CHECK(api_test::digest(r) == first[2]);  // the last frame run was frame 2
        }
    }
    static int* volatile sink;  // the counter counts
    CHECK(count_allocations([] {
              sink = new int(3);
              delete sink;
          }) >= 1);
}
