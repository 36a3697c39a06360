#pragma once
// One internal camera model for every roadside dataset (DAIR-V2X-I, its KITTI-style conversion,
// Rope3D). Frames (docs/bevheight-io.md):
//   camera   x right, y down, z forward (optical axis); K maps it to ORIGINAL image pixels
//   ego      = "virtual LiDAR": x forward, y left, z up; BEV grids and predictions live here
//   virtual  camera rotated by R_v (no translation) so that +y is the ground normal, pointing down
// Everything is stored in double; the BEV geometry rounds to float32 where the reference does.
// Readers validate their input and throw InputError "<file>: <problem>" (missing file or key,
// wrong matrix size, non-finite numbers, singular intrinsics or rotation, a ground plane the
// camera does not look at).
#include <array>
#include <string>

#include "pro3d/models/data/mat.h"

namespace p3d {

enum class CalibFormat { dair, kitti, rope3d };
// "dair" | "kitti" | "rope3d"; anything else throws InputError naming `flag`.
CalibFormat parse_calib_format(const std::string& s, const std::string& flag = "--format");

struct CameraModel {
    std::string source;    // the calibration file(s) it was read from (for messages)
    Mat3 K{};              // intrinsics of the original (un-resized) image
    Mat4 lidar2cam{};      // T_l2c: ego (virtual LiDAR) -> camera
    Mat4 cam2lidar{};      // sensor2ego: camera -> ego (= inverse(lidar2cam))
    // Ground plane a*x + b*y + c*z + d = 0 in camera coordinates; (a, b, c) is the UP normal
    // (unit length), d > 0 the camera height above the plane (BEVHeight's "denorm").
    std::array<double, 4> denorm{};
    double ref_height = 0;  // |d| / ||(a, b, c)||: camera distance to the reference plane
    Mat3 sensor2virtual{};  // R_v: camera -> virtual camera (maps the down normal onto +y)
    int img_w = 1920, img_h = 1080;  // original image size (2D boxes are clipped to it)

    Vec3 down_normal() const;  // -denorm[:3] / ||.||, unit, camera frame
    // Pixel (original image) of a camera-frame point; false if it is not in front (z <= 1e-6).
    bool project(const Vec3& p_cam, double& u, double& v) const;
};

// Builds and validates the derived members (cam2lidar, denorm if `denorm` is null, ref_height,
// sensor2virtual) from K and T_l2c. `denorm` (camera frame, up normal, need not be unit) overrides
// the DAIR rule "ground = ego plane z = 0". `where` names the source in error messages.
CameraModel make_camera(const Mat3& K, const Mat4& lidar2cam, const std::array<double, 4>* denorm,
                        const std::string& where, int img_w = 1920, int img_h = 1080);

// DAIR-V2X-I: calib/camera_intrinsic/ID.json (cam_K, 9 numbers) + calib/virtuallidar_to_camera/ID.json
// (rotation 3x3, translation 3x1; optionally wrapped in "transform"). Numbers may be JSON strings.
CameraModel read_dair_camera(const std::string& intrinsic_json, const std::string& l2c_json);
// KITTI-style text calib (BEVHeight's dair2kitti output): "P2:" 12 numbers (3x4), optional
// "R0_rect:" 9, "Tr_velo_to_cam:" 12. P2 = K [I | t0] is split into K and a translation that is
// folded into T_l2c. The ground is the ego z = 0 plane unless `denorm_txt` is given.
CameraModel read_kitti_camera(const std::string& calib_txt, const std::string& denorm_txt = "");
// Rope3D: calib/NAME.txt ("P2:" 12 numbers) + denorm/NAME.txt ("a b c d"). The ego frame is
// synthesised from the ground plane exactly as BEVHeight's gen_info_rope3d.get_cam2lidar.
CameraModel read_rope3d_camera(const std::string& calib_txt, const std::string& denorm_txt);
// The Rope3D construction from K and a ground plane (camera frame, up normal); `where` for messages.
CameraModel make_rope3d_camera(const Mat3& K, const std::array<double, 4>& denorm, const std::string& where);
// Reads a 4-number ground plane file ("a b c d" on the first line).
std::array<double, 4> read_denorm_file(const std::string& path);

// The readers above from the files' text (`..._path` names each in errors; the fuzz harnesses and
// tests call these). A null `denorm_text` = no ground-plane file.
CameraModel parse_dair_camera(const std::string& intr_text, const std::string& intr_path, const std::string& l2c_text,
                              const std::string& l2c_path);
CameraModel parse_kitti_camera(const std::string& calib_text, const std::string& calib_path,
                               const std::string* denorm_text, const std::string& denorm_path);
CameraModel parse_rope3d_camera(const std::string& calib_text, const std::string& calib_path,
                                const std::string& denorm_text, const std::string& denorm_path);
std::array<double, 4> parse_denorm(const std::string& text, const std::string& path);

// CLI form of --calib (docs/bevheight-io.md):
//   dair:   "INTR.json,L2C.json", or the path of calib/camera_intrinsic/ID.json (the sibling
//           ../virtuallidar_to_camera/ID.json is used)
//   kitti:  "CALIB.txt" or "CALIB.txt,DENORM.txt"
//   rope3d: "CALIB.txt,DENORM.txt", or calib/NAME.txt with the sibling ../denorm/NAME.txt
CameraModel load_camera(const std::string& spec, CalibFormat fmt);

}  // namespace p3d
