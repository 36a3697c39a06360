// Label readers/writers and dair2kitti, with hand-computed conversions and malformed inputs.
#include <catch.hpp>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>

#include "engine/check.h"
#include "pro3d/models/data/labels.h"
#include "pro3d/tools/eval/eval_io.h"

using namespace p3d;
namespace fs = std::filesystem;

namespace {

std::string data(const std::string& rel) { return "tests/data/eval/" + rel; }

std::string error_of(const std::function<void()>& f) {
    try {
        f();
    } catch (const InputError& e) {
        return e.what();
    }
    return "";
}

}  // namespace

TEST_CASE("labels: KITTI lines parse, score column optional, write/read round trip", "[eval]") {
    auto gt = read_kitti_label(data("gt/000000.txt"));
    REQUIRE(gt.size() == 2);
    CHECK(gt[0].type == "Car");
    CHECK(!gt[0].has_score);
    CHECK(gt[0].box2d == std::array<double, 4>{100, 100, 140, 150});
    CHECK((gt[0].h == 1.5 && gt[0].w == 1.8 && gt[0].l == 4.0 && gt[0].z == 20.0 && gt[0].ry == 0.1));
    auto pr = read_kitti_label(data("pred/000001.txt"));  // trailing blank line is skipped
    REQUIRE(pr.size() == 1);
    CHECK(pr[0].has_score);
    CHECK(pr[0].score == 0.6);
    fs::path tmp = fs::temp_directory_path() / "p3d_eval_rt.txt";
    KittiObject o = pr[0];
    o.alpha = -1.4711276743037345;
    o.x = 0.1 + 0.2;  // 0.30000000000000004 must survive
    write_kitti_label(tmp.string(), {o}, true);
    auto back = read_kitti_label(tmp.string());
    REQUIRE(back.size() == 1);
    CHECK(back[0].alpha == o.alpha);
    CHECK(back[0].x == o.x);
    CHECK(back[0].score == o.score);
    CHECK(fmt_num(1.0) == "1.0");
    CHECK(fmt_num(0.1) == "0.1");
    fs::remove(tmp);
}

TEST_CASE("labels: malformed KITTI files name the file and the line", "[eval]") {
    // Line 2 lacks two numbers: 14 columns.
    std::string e = error_of([] { read_kitti_label(data("bad_cols/000000.txt")); });
    CHECK(e == data("bad_cols/000000.txt") + ":2: expected 15 or 16 columns (type + 14 numbers [+ score]), got 14");
    e = error_of([] { read_kitti_label(data("bad_num/000000.txt")); });
    CHECK(e == data("bad_num/000000.txt") + ":1: column 14 is not a finite number: '2O.0'");
    e = error_of([] { read_kitti_label(data("bad_class/000000.txt")); });
    CHECK(e == data("bad_class/000000.txt") + ":3: unknown object type 'Spaceship'");
    e = error_of([] { read_kitti_label(data("bad_dims/000000.txt")); });
    CHECK(e.find(data("bad_dims/000000.txt") + ":1: ") == 0);
    e = error_of([] { read_kitti_label("tests/data/eval/no_such_file.txt"); });
    CHECK(e == "tests/data/eval/no_such_file.txt: cannot open file");
}

TEST_CASE("dair2kitti: hand-computed conversion", "[eval]") {
    // R maps LiDAR x -> camera z, y -> -x, z -> -y; t = (0, 5, 0) (camera 5 m above z = 0).
    // Truck centre (20, 2, 0.75), h 1.5: bottom (20, 2, 0) -> camera (-2, 5, 20).
    // ry = -pi/2 - 0. Heading (1,0,0) -> camera (0,0,1): yaw = atan2(-1, 0) = -pi/2;
    // alpha = -pi/2 - atan2(-2, 20) = -1.5707963267948966 + 0.09966865249116204 = -1.4711276743037345.
    auto objs = read_dair_label(data("dair_ok/label/camera/000000.json"));
    REQUIRE(objs.size() == 1);
    CHECK(objs[0].occluded_state == 1);  // stored as the string "1"
    CHECK(objs[0].h == 1.5);             // stored as the string "1.5"
    Lidar2Cam l2c;
    l2c.r = {0, -1, 0, 0, 0, -1, 1, 0, 0};
    l2c.t = {0, 5, 0};
    KittiObject k = dair_to_kitti(objs[0], l2c);
    CHECK(k.type == "Car");
    CHECK(k.occluded == 1);
    CHECK(k.x == Approx(-2.0).margin(1e-12));
    CHECK(k.y == Approx(5.0).margin(1e-12));
    CHECK(k.z == Approx(20.0).margin(1e-12));
    CHECK(k.ry == Approx(-M_PI / 2).margin(1e-12));
    CHECK(k.alpha == Approx(-1.4711276743037345).margin(1e-12));
    CHECK((k.h == 1.5 && k.w == 1.8 && k.l == 4.0));
    CHECK(k.box2d == std::array<double, 4>{800, 500, 1000, 620});
    // normalize_angle maps into [-pi/2, 3pi/2): 2.0 stays (cos < 0 -> atan(tan 2) + pi = 2).
    CHECK(normalize_angle(2.0) == Approx(2.0).margin(1e-12));
    CHECK(normalize_angle(-2.0) == Approx(-2.0 + 2 * M_PI).margin(1e-12));
    // Merging and the w > 0 filter.
    DairObject d = objs[0];
    d.type = "barrowlist";
    CHECK(dair_to_kitti(d, l2c).type == "Cyclist");
    d.w = 0;
    CHECK(dair_to_kitti(std::vector<DairObject>{d}, l2c).empty());
}

TEST_CASE("DAIR GT folder: calib through the camera module, errors name the file", "[eval]") {
    std::string kind;
    auto frames = eval::load_eval_frames(data("dair_ok"), data("pred_one"), &kind);
    CHECK(kind == "dair");
    REQUIRE(frames.size() == 1);
    REQUIRE(frames[0].gt.size() == 1);
    CHECK(frames[0].gt[0].z == Approx(20.0));
    std::string e = error_of([] { eval::load_eval_frames(data("dair_bad"), data("pred_one")); });
    CHECK(e == data("dair_bad") + "/label/camera/000000.json: object 0: missing key '3d_location'");
    e = error_of([] { eval::load_eval_frames(data("gt"), data("dair_ok")); });
    CHECK(e == data("dair_ok") + ": no prediction files named NNNNNN.txt");
}

TEST_CASE("DAIR label JSON: malformed inputs are one-line errors naming the file", "[eval]") {
    fs::path p = fs::temp_directory_path() / "p3d_dair_bad.json";
    auto check = [&](const std::string& text, const std::string& want) {
        {
            std::ofstream f(p);
            f << text;
        }
        std::string e = error_of([&] { read_dair_label(p.string()); });
        INFO(text);
        CHECK(e.find(p.string() + ": ") == 0);
        CHECK(e.find(want) != std::string::npos);
        CHECK(e.find('\n') == std::string::npos);
    };
    const std::string ok_tail =
        R"("2d_box": {"xmin": 1, "ymin": 2, "xmax": 3, "ymax": 4}, "3d_dimensions": {"h": 1, "w": 1, "l": 1},
           "3d_location": {"x": 1, "y": 2, "z": 3}, "rotation": 0})";
    check("[{", "invalid JSON");
    check("{}", "expected a JSON list of objects");
    check(R"([{"type": "Car", "truncated_state": 3, "occluded_state": 0, )" + ok_tail + "]",
          "object 0.truncated_state: must be 0, 1 or 2");
    check(R"([{"type": "Car", "truncated_state": 0, "occluded_state": "x", )" + ok_tail + "]",
          "object 0.occluded_state: not a number: 'x'");
    check(R"([{"type": "Ufo", "truncated_state": 0, "occluded_state": 0, )" + ok_tail + "]",
          "object 0: unknown object type 'Ufo'");
    check(R"([{"type": "Car", "truncated_state": 0, "occluded_state": 0, "rotation": 0, "2d_box": [1, 2, 3, 4],
             "3d_dimensions": {"h": 1, "w": 1, "l": 1}, "3d_location": {"x": 1, "y": 2, "z": 3}}])",
          "2d_box/3d_dimensions/3d_location must be objects");
    fs::remove(p);
}

TEST_CASE("label and split JSON: number overflow and deep nesting are input errors", "[eval][limits]") {
    // found by tests/fuzz: nlohmann throws out_of_range (not parse_error) for 1e600, which escaped
    // the readers; and '[' nested a few thousand deep overflowed the stack in dump()
    auto err = [](const std::function<void()>& f) -> std::string {
        try {
            f();
        } catch (const InputError& e) {
            return e.what();
        }
        return "";
    };
    CHECK(err([] { parse_dair_label("[{\"type\": 1e600}]", "l.json"); }).find("l.json: invalid JSON") == 0);
    CHECK(err([] { parse_split("{\"train\": [1e999]}", "s.json"); }).find("s.json: invalid JSON") == 0);
    const std::string deep = std::string(65, '[') + std::string(65, ']');
    CHECK(err([&] { parse_dair_label(deep, "d.json"); }) == "d.json: JSON nested deeper than 64 levels");
    const std::string ok64 = std::string(64, '[') + std::string(64, ']');
    CHECK(err([&] { parse_dair_label(ok64, "d.json"); }).find("object 0: expected a JSON object") != std::string::npos);
    // brackets inside strings do not count
    CHECK(err([] { parse_split("{\"train\": [\"" + std::string(200, '[') + "\"]}", "s.json"); }) == "");
}
