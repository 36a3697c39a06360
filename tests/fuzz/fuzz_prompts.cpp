// Prompts JSON (pro3d detect --prompts, the detect2d output). The first two bytes pick the
// image size; accepted prompts must be clipped boxes of positive area inside the image.
#include "engine/check.h"
#include "pro3d/models/pro3d/prompts.h"
#include "tests/fuzz/fuzz_util.h"

using namespace p3d;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    if (size < 2) return 0;
    static const int sizes[4][2] = {{1920, 1080}, {1, 1}, {640, 480}, {16384, 16384}};
    const int w = sizes[data[0] % 4][0], h = sizes[data[1] % 4][1];
    static const std::vector<std::string> classes = {"car", "truck", "pedestrian", "cyclist"};
    try {
        std::vector<Prompt2D> ps =
            parse_prompts_json(std::string(reinterpret_cast<const char*>(data) + 2, size - 2), "prompts.json", classes, w, h);
        fuzz::check(ps.size() <= (size_t)kMaxPrompts, "prompt count within the limit");
        for (const Prompt2D& p : ps) {
            fuzz::check(p.x0 >= 0 && p.y0 >= 0 && p.x1 <= w && p.y1 <= h, "prompt clipped to the image");
            fuzz::check(p.x1 > p.x0 && p.y1 > p.y0, "prompt has positive area");
            fuzz::check(p.class_id >= 0 && p.class_id < (int)classes.size(), "prompt class in range");
            fuzz::check(p.score >= 0 && p.score <= 1, "prompt score in [0, 1]");
        }
    } catch (const InputError&) {
    }
    return 0;
}
