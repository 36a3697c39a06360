#pragma once
// Conversion of decoded boxes (ego frame, bottom centre) to BEVHeight's KITTI-format label lines
// (evaluators/result2kitti.py) and to JSON (docs/bevheight-io.md, "6. Outputs of pro3d detect").
//   keep score > score_threshold and a class in class_map; location = T_l2c * bottom centre;
//   h w l = dz, box[3] (width), box[4] (length along yaw); ry = pi/2 - yaw; alpha from the heading
//   in the camera frame; 2D box = projection of the 8 corners, min/max, clipped to the image;
//   every number rounded to 4 decimals and printed like Python's str(round(v, 4)).
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "pro3d/models/bev/decode.h"
#include "pro3d/models/data/camera.h"

namespace p3d {

struct LabelExportConfig {
    float score_threshold = 0.45f;  // strict >
    // model class name -> KITTI type; classes not listed are dropped (DAIR map by default)
    std::map<std::string, std::string> class_map{{"car", "Car"},          {"van", "Car"},
                                                 {"truck", "Car"},        {"bus", "Car"},
                                                 {"pedestrian", "Pedestrian"}, {"bicycle", "Cyclist"},
                                                 {"motorcycle", "Cyclist"}, {"trailer", "Cyclist"}};
    static LabelExportConfig dair();
    static LabelExportConfig rope3d();  // truck, bus -> Bus
    // keys absent from j keep base's values (e.g. a score_threshold alone keeps the graph's class map)
    static LabelExportConfig from_json(const nlohmann::json& j, const std::string& where,
                                       const LabelExportConfig& base);
    static LabelExportConfig from_json(const nlohmann::json& j, const std::string& where);  // base: DAIR
};

// One exported object with both frames' values.
struct ExportedBox {
    std::string type;                 // KITTI type
    float score = 0;
    Box3D ego;                        // as decoded (bottom centre)
    double alpha = 0, ry = 0;
    double cam_x = 0, cam_y = 0, cam_z = 0;  // bottom centre, camera frame
    double h = 0, w = 0, l = 0;       // physical height, width, length
    double x1 = 0, y1 = 0, x2 = 0, y2 = 0;   // clipped projected 2D box
};

// Python's str(round(v, 4)).
std::string py_round4(double v);

// Filters + converts; class names from decode config labels.
std::vector<ExportedBox> export_boxes(const std::vector<Box3D>& boxes, const std::vector<std::string>& class_names,
                                      const CameraModel& cam, const LabelExportConfig& cfg);
// The same into `out`, whose elements are reused (no allocation once it has the capacity).
void export_boxes(const std::vector<Box3D>& boxes, const std::vector<std::string>& class_names,
                  const CameraModel& cam, const LabelExportConfig& cfg, std::vector<ExportedBox>& out);
// "type 0 0 alpha x1 y1 x2 y2 h w l x y z ry score\n" per box.
std::string kitti_label_text(const std::vector<ExportedBox>& boxes);
// {"objects": [{class, score, ego: {x, y, z, w, h, l, yaw}, camera: {x, y, z, h, w, l, ry, alpha,
//  box2d}}]}  (ego z = bottom centre)
nlohmann::json detections_json(const std::vector<ExportedBox>& boxes);
// The 8 corners (ego frame) of a box: length box[4] along yaw, width box[3] across, z_bottom up.
// Order as result2kitti: (+l/2,+w/2,0) (+l/2,-w/2,0) (-l/2,-w/2,0) (-l/2,+w/2,0), then +h.
void box_corners_ego(const Box3D& b, double out[8][3]);
// The image rectangle (x1, y1, x2, y2) of a box as result2kitti's 2D box: its 8 corners (length
// box[4] along yaw, from z_bottom up) projected with [K | 0] T_l2c, min/max, clipped to
// [0, img_w] x [0, img_h]. Corners behind the camera are not handled (as the reference).
void box_image_rect(const Box3D& b, const Mat3& K, const Mat4& T_l2c, int img_w, int img_h, double out[4]);

}  // namespace p3d
