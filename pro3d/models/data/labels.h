#pragma once
// Label files: KITTI-style text labels (15 columns, 16 with a score), DAIR-V2X-I label/camera
// JSON, the DAIR split JSON, and BEVHeight's dair2kitti conversion (docs/eval.md, "Inputs").
// Readers validate everything and throw InputError "<file>:<line>: <problem>" on bad input.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "pro3d/models/data/limits.h"

namespace p3d {

// One KITTI line: type trunc occ alpha x1 y1 x2 y2 h w l x y z ry [score].
// Location is the bottom centre in the camera frame (x right, y down, z forward).
struct KittiObject {
    std::string type;  // as written (e.g. "Car", "Pedestrian", "Trafficcone")
    double truncated = 0, occluded = 0, alpha = -10;
    std::array<double, 4> box2d{};  // x1 y1 x2 y2 (pixels)
    double h = 0, w = 0, l = 0;
    double x = 0, y = 0, z = 0, ry = 0;
    double score = 0;
    bool has_score = false;
};

// KITTI / DAIR / Rope3D / nuScenes-style type names the readers accept (case-insensitive).
bool is_known_type(const std::string& type);
// Evaluation class after BEVHeight's merging: "Car" (Car/Van/Truck/Bus and nuScenes car/truck/bus/
// trailer ...), "Pedestrian", "Cyclist" (Cyclist/Tricyclist/Motorcyclist/Barrowlist, bicycle,
// motorcycle), "DontCare", or "" for a known type that is never evaluated (Trafficcone, Misc ...).
std::string merged_class(const std::string& type);

// Reads one label file. Blank lines are skipped; every other line needs 15 or 16 columns of finite
// numbers after a known type. Errors name the file and the 1-based line.
std::vector<KittiObject> read_kitti_label(const std::string& path);
// The same from the file's text; `where` names it in errors.
std::vector<KittiObject> parse_kitti_label(const std::string& text, const std::string& where);
// Writes lines with shortest round-trip numbers; the score column only when `with_score`.
void write_kitti_label(const std::string& path, const std::vector<KittiObject>& objs, bool with_score);
std::string format_kitti_line(const KittiObject& o, bool with_score);

// One DAIR-V2X-I label/camera object; 3D box in the virtual-LiDAR frame (x fwd, y left, z up),
// location = geometric centre, rotation = yaw about +z with l along (cos r, sin r).
struct DairObject {
    std::string type;
    int truncated_state = 0, occluded_state = 0;  // 0/1/2 codes (DAIR integer states; docs/eval.md)
    double alpha = 0;
    std::array<double, 4> box2d{};  // xmin ymin xmax ymax
    double h = 0, w = 0, l = 0;
    double x = 0, y = 0, z = 0;
    double rotation = 0;
};

std::vector<DairObject> read_dair_label(const std::string& path);
std::vector<DairObject> parse_dair_label(const std::string& text, const std::string& where);
void write_dair_label(const std::string& path, const std::vector<DairObject>& objs);

// Rigid transform virtual-LiDAR -> camera: X_cam = R X_lidar + t.
struct Lidar2Cam {
    std::array<double, 9> r{};  // row-major 3x3
    std::array<double, 3> t{};
    std::array<double, 3> apply(const std::array<double, 3>& p) const;
};

// From a row-major 4x4 [R t; 0 1] (CameraModel::lidar2cam of pro3d/models/data/camera.h).
Lidar2Cam lidar2cam_from_mat4(const std::array<double, 16>& m);

// BEVHeight dair2kitti for one object (docs/eval.md): bottom centre to camera, alpha recomputed with
// normalize_angle, ry = -pi/2 - rotation, h w l order, type title-cased then merged
// (Truck/Van/Bus -> Car, Tricyclist/Motorcyclist/Barrowlist -> Cyclist).
KittiObject dair_to_kitti(const DairObject& o, const Lidar2Cam& l2c);
// The whole file: applies dair2kitti's label_filter (drops w <= 0).
std::vector<KittiObject> dair_to_kitti(const std::vector<DairObject>& objs, const Lidar2Cam& l2c);
// BEVHeight's normalize_angle: atan(tan a), +pi when cos a < 0 -> [-pi/2, 3pi/2).
double normalize_angle(double a);
// Alpha recipe of dair2kitti / result2kitti: heading of corner3 -> corner0 in camera x-z,
// minus the viewing ray angle of the camera-frame bottom centre `c`, wrapped, normalized.
double dair_alpha(double rotation, const Lidar2Cam& l2c, const std::array<double, 3>& c);

// DAIR split file {"train": [ids], "val": [ids], "test": [ids]} (ids as 6-digit strings).
struct Split {
    std::vector<std::string> train, val, test;
};
Split read_split(const std::string& path);
Split parse_split(const std::string& text, const std::string& where);
void write_split(const std::string& path, const Split& s);

// Shortest round-trip decimal text of a double (Python-like: "1.0", not "1").
std::string fmt_num(double v);
// Whole file into a string; InputError naming the file when it cannot be read or holds more than
// `max_bytes` (pro3d/models/data/limits.h; checked before the file is read into memory).
std::string read_text_file(const std::string& path, uint64_t max_bytes = kMaxTextFileBytes);
// Durable: temporary file in the same folder, fsync, rename into place (weights_io/atomic_file.h).
void write_text_file(const std::string& path, const std::string& text);

}  // namespace p3d
