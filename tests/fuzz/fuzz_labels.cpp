// Label readers: KITTI text, DAIR-V2X-I label JSON, DAIR split JSON (selector byte first).
// Accepted KITTI labels must survive format_kitti_line -> parse unchanged; accepted DAIR objects
// go through dair2kitti.
#include "engine/check.h"
#include "pro3d/models/data/labels.h"
#include "tests/fuzz/fuzz_util.h"

using namespace p3d;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    if (size < 1) return 0;
    const std::string text(reinterpret_cast<const char*>(data) + 1, size - 1);
    try {
        switch (data[0] % 3) {
            case 0: {
                std::vector<KittiObject> objs = parse_kitti_label(text, "label.txt");
                for (const KittiObject& o : objs) {
                    const std::string line = format_kitti_line(o, o.has_score);
                    std::vector<KittiObject> back = parse_kitti_label(line, "round-trip");
                    fuzz::check(back.size() == 1, "one object back");
                    const KittiObject& r = back[0];
                    fuzz::check(r.type == o.type && r.truncated == o.truncated && r.occluded == o.occluded &&
                                    r.alpha == o.alpha && r.box2d == o.box2d && r.h == o.h && r.w == o.w &&
                                    r.l == o.l && r.x == o.x && r.y == o.y && r.z == o.z && r.ry == o.ry &&
                                    r.has_score == o.has_score && (!o.has_score || r.score == o.score),
                                "KITTI label round trip");
                    (void)merged_class(o.type);
                }
                break;
            }
            case 1: {
                std::vector<DairObject> objs = parse_dair_label(text, "label.json");
                Lidar2Cam l2c;
                l2c.r = {0, -1, 0, 0, 0, -1, 1, 0, 0};
                l2c.t = {0, 5, 0};
                for (const KittiObject& k : dair_to_kitti(objs, l2c)) (void)format_kitti_line(k, false);
                break;
            }
            default: (void)parse_split(text, "split.json"); break;
        }
    } catch (const InputError&) {
    }
    return 0;
}
