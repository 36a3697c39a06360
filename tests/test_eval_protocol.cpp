// KITTI R40 protocol rules on hand-made frames; every expected number is derived in a comment.
#include <catch.hpp>
#include <cmath>

#include "pro3d/tools/eval/coco_eval.h"
#include "pro3d/tools/eval/kitti_eval.h"

using namespace p3d;
using namespace p3d::eval;

namespace {

// A box at camera (x, 1.5, z) with 2D box [u, 100, u + 40, 100 + hpx].
KittiObject obj(const char* type, double x, double z, double score, double u = 0, double hpx = 50, double trunc = 0,
                double occ = 0) {
    KittiObject o;
    o.type = type;
    o.truncated = trunc;
    o.occluded = occ;
    o.alpha = 0;
    o.box2d = {u, 100, u + 40, 100 + hpx};
    o.h = 1.5, o.w = 1.8, o.l = 4.0;
    o.x = x, o.y = 1.5, o.z = z, o.ry = 0.1;
    o.score = score;
    o.has_score = true;
    return o;
}

const Curve& car(const KittiResult& r, Metric m, Set s, int d) { return r.at(0, m, s, d); }

}  // namespace

TEST_CASE("spec example: 2 valid cars, FP 0.95, TP 0.9, TP 0.6 -> AP_R40 = 1.6667", "[eval]") {
    // Pass 1 TP scores [0.9, 0.6]; n = 2 <= 41 -> both are thresholds. t = 0.9: TP 1, FP 1
    // -> 1/2; t = 0.6: TP 2, FP 1 -> 2/3; monotone [2/3, 2/3]; AP = 100 * (2/3) / 40.
    EvalFrame f;
    f.gt = {obj("Car", 0, 20, 0, 0), obj("Car", 5, 30, 0, 100)};
    f.dt = {obj("Car", -8, 50, 0.95, 300), obj("Car", 0, 20, 0.9, 0), obj("Car", 5, 30, 0.6, 100)};
    KittiResult r = kitti_eval({f});
    for (int m = 0; m < 3; ++m)
        for (int s = 0; s < 2; ++s)
            for (int d = 0; d < 3; ++d) CHECK(car(r, (Metric)m, (Set)s, d).ap == Approx(100.0 * (2.0 / 3) / 40));
    CHECK(car(r, k3d, kLoose, 1).thresholds == std::vector<double>{0.9, 0.6});
}

TEST_CASE("truncated GT is ignored at every level and absorbs its detection", "[eval]") {
    // 3 valid cars with TPs 0.9/0.8/0.7 and a truncated_state-1 car whose detection scores 0.95.
    // Absorbed: precision 1 at all 3 thresholds -> AP = 100 * (1 + 1) / 40 = 5.
    // (Were it an FP: 1/2, 2/3, 3/4 -> monotone 3/4 -> 3.75.)
    EvalFrame f;
    f.gt = {obj("Car", 0, 20, 0, 0), obj("Car", 5, 30, 0, 100), obj("Car", -5, 40, 0, 200),
            obj("Car", 10, 60, 0, 300, 50, 1)};
    f.dt = {obj("Car", 0, 20, 0.9, 0), obj("Car", 5, 30, 0.8, 100), obj("Car", -5, 40, 0.7, 200),
            obj("Car", 10, 60, 0.95, 300)};
    KittiResult r = kitti_eval({f});
    for (int d = 0; d < 3; ++d) {
        CHECK(car(r, k3d, kLoose, d).n_valid_gt == 3);
        CHECK(car(r, k3d, kLoose, d).ap == Approx(5.0));
        CHECK(car(r, kBbox, kStrict, d).ap == Approx(5.0));
    }
}

TEST_CASE("difficulty: height <= min is ignored, occlusion and truncation limits", "[eval]") {
    EvalFrame f;
    f.gt = {obj("Car", 0, 20, 0, 0, 41),       // valid E/M/H (41 > 40)
            obj("Car", 0, 20, 0, 0, 40),       // height 40 <= 40: ignored at Easy only
            obj("Car", 0, 20, 0, 0, 25),       // 25 <= 25: ignored everywhere
            obj("Car", 0, 20, 0, 0, 50, 0, 1),  // occluded 1: Moderate + Hard
            obj("Car", 0, 20, 0, 0, 50, 0, 2),  // occluded 2: Hard only
            obj("Car", 0, 20, 0, 0, 50, 1, 0),  // truncated 1 > 0.5: ignored everywhere
            obj("Pedestrian", 0, 20, 0, 0, 50)};  // other class: -1
    CleanData e = clean_data(f, "Car", 0), m = clean_data(f, "Car", 1), h = clean_data(f, "Car", 2);
    CHECK(e.n_valid_gt == 1);
    CHECK(m.n_valid_gt == 3);
    CHECK(h.n_valid_gt == 4);
    CHECK(e.ignored_gt == std::vector<int>{0, 1, 1, 1, 1, 1, -1});
    CHECK(m.ignored_gt == std::vector<int>{0, 0, 1, 0, 1, 1, -1});
    CHECK(h.ignored_gt == std::vector<int>{0, 0, 1, 0, 0, 1, -1});
}

TEST_CASE("detection height ignore comes before the class test and absorbs a GT", "[eval]") {
    // 3 valid cars (2D height 50). Two are detected (0.9, 0.8). The third has a Pedestrian
    // detection with the car's exact 3D box but a 30 px 2D box (score 0.95).
    // Easy (min 40): 30 < 40 -> ignored detection (1), absorbs GT 3 in 3D: no FN.
    //   thresholds [0.9, 0.8]; at t = 0.8: TP 2, FP 0, FN 0 -> recall 1.
    // Moderate (min 25): a valid-height detection of another class (-1) -> GT 3 is an FN:
    //   at t = 0.8 recall 2/3.
    EvalFrame f;
    f.gt = {obj("Car", 0, 20, 0, 0), obj("Car", 5, 30, 0, 100), obj("Car", -5, 40, 0, 200)};
    f.dt = {obj("Car", 0, 20, 0.9, 0), obj("Car", 5, 30, 0.8, 100), obj("Pedestrian", -5, 40, 0.95, 200, 30)};
    CleanData e = clean_data(f, "Car", 0), m = clean_data(f, "Car", 1);
    CHECK(e.ignored_dt == std::vector<int>{0, 0, 1});
    CHECK(m.ignored_dt == std::vector<int>{0, 0, -1});
    KittiResult r = kitti_eval({f});
    CHECK(car(r, k3d, kLoose, 0).recall[1] == Approx(1.0));
    CHECK(car(r, k3d, kLoose, 1).recall[1] == Approx(2.0 / 3));
    CHECK(car(r, k3d, kLoose, 0).ap == Approx(2.5));  // slots [1, 1] -> 100 * 1 / 40
}

TEST_CASE("a match needs IoU strictly greater than the threshold", "[eval]") {
    // Pedestrian, 2D, threshold 0.5. GT [0,100]x[40,100]... built directly: GT [0,0,60,100],
    // det [0,0,60,50]: inter 3000 / union 6000 = 0.5 exactly (not > 0.5) -> FP + FN.
    // det [0,0,60,51]: 3060 / 6000 = 0.51 -> TP.
    EvalFrame f;
    KittiObject g = obj("Pedestrian", 0, 20, 0), d = obj("Pedestrian", 0, 20, 0.9);
    g.box2d = {0, 0, 60, 100};
    d.box2d = {0, 0, 60, 50};
    f.gt = {g};
    f.dt = {d};
    CleanData cd = clean_data(f, "Pedestrian", 1);
    auto ov = frame_overlaps(f, kBbox);
    CHECK(ov[0] == 0.5);
    Stats st = compute_statistics(f, ov, cd, kBbox, 0.5, 0.0, true, false, nullptr);
    CHECK((st.tp == 0 && st.fp == 1 && st.fn == 1));
    f.dt[0].box2d = {0, 0, 60, 51};
    ov = frame_overlaps(f, kBbox);
    st = compute_statistics(f, ov, cd, kBbox, 0.5, 0.0, true, false, nullptr);
    CHECK((st.tp == 1 && st.fp == 0 && st.fn == 0));
    // Score threshold: a detection is dropped only when score < t (equal is kept).
    st = compute_statistics(f, ov, cd, kBbox, 0.5, 0.9, true, false, nullptr);
    CHECK(st.tp == 1);
}

TEST_CASE("class merging: Van/Truck/Bus are Car, Tricyclist/Motorcyclist/Barrowlist are Cyclist", "[eval]") {
    CHECK(merged_class("Van") == "Car");
    CHECK(merged_class("truck") == "Car");
    CHECK(merged_class("Bus") == "Car");
    CHECK(merged_class("Tricyclist") == "Cyclist");
    CHECK(merged_class("Motorcyclist") == "Cyclist");
    CHECK(merged_class("Barrowlist") == "Cyclist");
    CHECK(merged_class("Trafficcone") == "");
    EvalFrame f;
    f.gt = {obj("Truck", 0, 20, 0), obj("Van", 5, 30, 0, 100), obj("Motorcyclist", -5, 40, 0, 200),
            obj("Trafficcone", 9, 25, 0, 300)};
    CHECK(clean_data(f, "Car", 1).ignored_gt == std::vector<int>{0, 0, -1, -1});
    CHECK(clean_data(f, "Cyclist", 1).ignored_gt == std::vector<int>{-1, -1, 0, -1});
    // A "Car" detection matches the Truck GT.
    f.dt = {obj("Car", 0, 20, 0.9)};
    CleanData cd = clean_data(f, "Car", 1);
    Stats st = compute_statistics(f, frame_overlaps(f, k3d), cd, k3d, 0.5, 0.0, true, false, nullptr);
    CHECK((st.tp == 1 && st.fp == 0 && st.fn == 1));  // the Van stays unmatched
}

TEST_CASE("R40 thresholds: every TP when n <= 41, odd recall steps when n = 80", "[eval]") {
    std::vector<double> s10;
    for (int i = 0; i < 10; ++i) s10.push_back(0.1 + 0.05 * i);
    CHECK(r40_thresholds(s10, 10).size() == 10);
    std::vector<double> s41(41);
    for (int i = 0; i < 41; ++i) s41[i] = 1.0 - i / 100.0;
    CHECK(r40_thresholds(s41, 41).size() == 41);
    // n = 80, all TPs: recall steps 1/80 against targets k/40. Kept: i = 0 (r 0 -> 1/40), i = 1
    // (l = 2/80 = r), then i skipped when u - r < r - l, which alternates: kept i = 3, 5, ..., 79.
    std::vector<double> s80(80);
    for (int i = 0; i < 80; ++i) s80[i] = (80 - i) / 100.0;
    auto t = r40_thresholds(s80, 80);
    REQUIRE(t.size() == 41);
    CHECK(t[0] == s80[0]);
    for (int k = 1; k <= 40; ++k) CHECK(t[k] == s80[2 * k - 1]);
    // 10 valid GT all found: 10 thresholds, precision 1 in slots 0..9 -> AP = 100 * 9 / 40.
    EvalFrame f;
    for (int i = 0; i < 10; ++i) {
        f.gt.push_back(obj("Car", i * 6.0, 30, 0, i * 50.0));
        f.dt.push_back(obj("Car", i * 6.0, 30, 0.5 + 0.01 * i, i * 50.0));
    }
    CHECK(car(kitti_eval({f}), k3d, kLoose, 1).ap == Approx(22.5));
}

TEST_CASE("AOS: (1 + cos(delta)) / 2 summed over TPs", "[eval]") {
    // TPs 0.9 / 0.8 / 0.7 with alpha errors 0, 0, pi -> similarity 1, 1, 0.
    // aos per threshold: 1/1, 2/2, 2/3 -> monotone [1, 1, 2/3]; AOS = 100 * (1 + 2/3) / 40.
    EvalFrame f;
    f.gt = {obj("Car", 0, 20, 0, 0), obj("Car", 5, 30, 0, 100), obj("Car", -5, 40, 0, 200)};
    f.dt = {obj("Car", 0, 20, 0.9, 0), obj("Car", 5, 30, 0.8, 100), obj("Car", -5, 40, 0.7, 200)};
    f.dt[2].alpha = M_PI;
    KittiResult r = kitti_eval({f});
    REQUIRE(r.compute_aos);
    CHECK(car(r, kBbox, kStrict, 1).aos_ap == Approx(100.0 * (5.0 / 3) / 40));
    CHECK(car(r, kBbox, kStrict, 1).ap == Approx(5.0));
}

TEST_CASE("DontCare removes 2D false positives only", "[eval]") {
    // As the truncation case but the 0.95 detection sits inside a DontCare box: 2D -> 5.0;
    // its 3D box overlaps nothing -> FP in 3D -> 3/4 monotone -> 100 * 0.75 * 2 / 40 = 3.75.
    EvalFrame f;
    KittiObject dc = obj("DontCare", 0, 0, 0, 500, 60);
    dc.box2d = {495, 95, 560, 170};
    f.gt = {obj("Car", 0, 20, 0, 0), obj("Car", 5, 30, 0, 100), obj("Car", -5, 40, 0, 200), dc};
    f.dt = {obj("Car", 0, 20, 0.9, 0), obj("Car", 5, 30, 0.8, 100), obj("Car", -5, 40, 0.7, 200),
            obj("Car", 30, 80, 0.95, 500)};
    KittiResult r = kitti_eval({f});
    CHECK(car(r, kBbox, kStrict, 1).ap == Approx(5.0));
    CHECK(car(r, k3d, kLoose, 1).ap == Approx(3.75));
}

TEST_CASE("frames are pooled: thresholds come from all frames", "[eval]") {
    // The 1.6667 example above, split over two frames, gives the same 1.6667.
    EvalFrame a, b;
    a.gt = {obj("Car", 0, 20, 0, 0)};
    a.dt = {obj("Car", -8, 50, 0.95, 300), obj("Car", 0, 20, 0.9, 0)};
    b.gt = {obj("Car", 5, 30, 0, 100)};
    b.dt = {obj("Car", 5, 30, 0.6, 100)};
    CHECK(car(kitti_eval({a, b}), kBev, kStrict, 2).ap == Approx(100.0 * (2.0 / 3) / 40));
}

TEST_CASE("COCO 2D mAP", "[eval]") {
    // One GT [0,0,10,10], one detection [0,0,10,8.2]: IoU 0.82 >= t for t = 0.50..0.80 (7 of 10)
    // -> AP 100 there, 0 above -> mAP 70, AP50 100, AP75 100.
    EvalFrame f;
    KittiObject g = obj("Car", 0, 20, 0), d = obj("Car", 0, 20, 0.8);
    g.box2d = {0, 0, 10, 10};
    d.box2d = {0, 0, 10, 8.2};
    f.gt = {g};
    f.dt = {d};
    CocoResult c = coco_eval({f}, {"Car"});
    CHECK(c.classes[0].map == Approx(70.0));
    CHECK(c.classes[0].ap50 == Approx(100.0));
    CHECK(c.classes[0].ap75 == Approx(100.0));
    // A higher-scoring FP first: pooled precision [0, 1/2], recall [0, 1]; envelope 1/2 at every
    // recall point -> 50.
    KittiObject fp = obj("Car", 0, 20, 0.9);
    fp.box2d = {100, 100, 120, 120};
    f.dt.push_back(fp);
    CHECK(coco_eval({f}, {"Car"}).classes[0].ap50 == Approx(50.0));
    CHECK(coco_ap({}, {}, 0) == -1);
}
