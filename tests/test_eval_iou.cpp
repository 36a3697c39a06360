// Box overlaps with hand-computed expected values (each derivation in the comment).
#include <catch.hpp>
#include <cmath>

#include "pro3d/tools/eval/iou.h"

using namespace p3d::eval;

TEST_CASE("iou_2d: partial, touching, identical, contained", "[eval]") {
    // [0,10]x[0,10] vs [5,15]x[0,10]: inter 5*10 = 50, union 100 + 100 - 50 = 150 -> 1/3.
    CHECK(iou_2d({0, 0, 10, 10}, {5, 0, 15, 10}) == Approx(1.0 / 3).epsilon(1e-12));
    CHECK(iou_2d({0, 0, 10, 10}, {10, 0, 20, 10}) == 0.0);  // shared edge: no area
    CHECK(iou_2d({0, 0, 10, 10}, {0, 0, 10, 10}) == 1.0);
    // [2,4]x[2,4] inside: inter 4, union 100 -> 0.04; overlap over the small box = 1.
    CHECK(iou_2d({0, 0, 10, 10}, {2, 2, 4, 4}) == Approx(0.04));
    CHECK(overlap_over_first({2, 2, 4, 4}, {0, 0, 10, 10}) == 1.0);
}

TEST_CASE("bev: identical rotated boxes give exactly 1 (the original kernel's trap)", "[eval]") {
    for (double ry : {0.0, 0.3, -1.2, M_PI / 2, M_PI, 2.5}) {
        BevBox a{3.0, 20.0, 4.2, 1.8, ry};
        CHECK(iou_bev(a, a) == Approx(1.0).epsilon(1e-12));
    }
    // Same footprint with ry and ry + pi.
    CHECK(iou_bev({1, 2, 4, 2, 0.4}, {1, 2, 4, 2, 0.4 + M_PI}) == Approx(1.0).epsilon(1e-12));
}

TEST_CASE("bev: boxes sharing edges", "[eval]") {
    // 2x2 squares at x = 0 and x = 1 (same z, ry 0): inter 1*2 = 2, union 4 + 4 - 2 = 6 -> 1/3.
    CHECK(iou_bev({0, 0, 2, 2, 0}, {1, 0, 2, 2, 0}) == Approx(1.0 / 3).epsilon(1e-12));
    // Touching along a full edge (x = 0 and x = 2): area 0.
    CHECK(iou_bev({0, 0, 2, 2, 0}, {2, 0, 2, 2, 0}) == 0.0);
    // Same configuration rotated by 0.7 rad: the second centre moves 1 along the rotated l axis,
    // i.e. (x + cos, z - sin) by the corner formula -> still 1/3.
    double r = 0.7;
    CHECK(iou_bev({0, 0, 2, 2, r}, {std::cos(r), -std::sin(r), 2, 2, r}) == Approx(1.0 / 3).epsilon(1e-9));
    // Smaller box inside sharing two edges: [0,1]x[0,2] within [-1,1]x[-1,1]?  Use l=2,w=2 at 0
    // and l=1,w=2 at x=0.5: inter = 1*2 = 2, union = 4 + 2 - 2 = 4 -> 0.5.
    CHECK(iou_bev({0, 0, 2, 2, 0}, {0.5, 0, 1, 2, 0}) == Approx(0.5).epsilon(1e-12));
}

TEST_CASE("bev: 90 and 45 degree rotations", "[eval]") {
    // 4x2 box and the same box turned 90 deg about the same centre: inter 2x2 = 4,
    // union 8 + 8 - 4 = 12 -> 1/3.
    CHECK(iou_bev({5, 5, 4, 2, 0}, {5, 5, 4, 2, M_PI / 2}) == Approx(1.0 / 3).epsilon(1e-12));
    // Square of side a and the same square turned 45 deg: a regular octagon of area
    // 2 a^2 (sqrt2 - 1); IoU = 2(sqrt2-1) / (2 - 2(sqrt2-1)) = 1/sqrt2.
    CHECK(iou_bev({0, 0, 2, 2, 0}, {0, 0, 2, 2, M_PI / 4}) == Approx(1.0 / std::sqrt(2.0)).epsilon(1e-12));
    CHECK(bev_intersection({0, 0, 2, 2, 0}, {0, 0, 2, 2, M_PI / 4}) ==
          Approx(8 * (std::sqrt(2.0) - 1)).epsilon(1e-12));
    // Far apart and degenerate.
    CHECK(iou_bev({0, 0, 2, 2, 0.3}, {10, 0, 2, 2, 0.3}) == 0.0);
    CHECK(iou_bev({0, 0, 0, 2, 0}, {0, 0, 2, 2, 0}) == 0.0);
}

TEST_CASE("3d: vertical overlap along camera y (y = bottom, box spans [y - h, y])", "[eval]") {
    // Identical 2x2 footprints, h = 2; a spans y in [-2, 0], b in [-3, -1]: overlap 1,
    // inter volume 4 * 1 = 4, union 8 + 8 - 4 = 12 -> 1/3.
    Box3D a{0, 0, 10, 2, 2, 2, 0.2}, b{0, -1, 10, 2, 2, 2, 0.2};
    CHECK(iou_3d(a, b) == Approx(1.0 / 3).epsilon(1e-12));
    CHECK(iou_3d(a, a) == Approx(1.0).epsilon(1e-12));
    // b spans [-4, -2]: touches a at y = -2 -> 0.
    Box3D c{0, -2, 10, 2, 2, 2, 0.2};
    CHECK(iou_3d(a, c) == 0.0);
    // Half the footprint (x shifted by 1, inter area 2) and full height overlap: 4 / (8+8-4).
    Box3D d{1, 0, 10, 2, 2, 2, 0};
    Box3D e{0, 0, 10, 2, 2, 2, 0};
    CHECK(iou_3d(d, e) == Approx(1.0 / 3).epsilon(1e-12));
}
