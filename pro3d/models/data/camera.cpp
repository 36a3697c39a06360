#include "pro3d/models/data/camera.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/check.h"
#include "pro3d/models/data/labels.h"
#include "pro3d/models/data/mat_f32.h"
#include "weights_io/json_depth.h"

namespace p3d {

CalibFormat parse_calib_format(const std::string& s, const std::string& flag) {
    if (s == "dair") return CalibFormat::dair;
    if (s == "kitti") return CalibFormat::kitti;
    if (s == "rope3d") return CalibFormat::rope3d;
    throw_input(flag, ": unknown calibration format '", s, "' (expected dair, kitti or rope3d)");
}

Vec3 CameraModel::down_normal() const {
    Vec3 n{-denorm[0], -denorm[1], -denorm[2]};
    double l = vec3_norm(n);
    return {n[0] / l, n[1] / l, n[2] / l};
}

bool CameraModel::project(const Vec3& p, double& u, double& v) const {
    if (!(p[2] > 1e-6)) return false;
    Vec3 q = mat3_apply(K, p);
    u = q[0] / q[2];
    v = q[1] / q[2];
    return true;
}

// ---- building and validating the model ----

static void check_finite(const double* v, int n, const std::string& where, const char* what) {
    for (int i = 0; i < n; ++i)
        if (!std::isfinite(v[i])) throw_input(where, ": ", what, " has a non-finite value");
}

CameraModel make_camera(const Mat3& K, const Mat4& l2c, const std::array<double, 4>* denorm_in,
                        const std::string& where, int img_w, int img_h) {
    check_finite(K.data(), 9, where, "intrinsic matrix");
    check_finite(l2c.data(), 16, where, "extrinsic matrix");
    if (img_w <= 0 || img_h <= 0) throw_input(where, ": image size must be positive");
    if (!(K[0] > 0 && K[4] > 0) || std::fabs(mat3_det(K)) < 1e-9)
        throw_input(where, ": singular intrinsics (need fx > 0, fy > 0, det(K) != 0)");
    if (K[6] != 0.0 || K[7] != 0.0 || K[8] != 1.0)
        throw_input(where, ": intrinsic matrix last row must be 0 0 1");
    Mat3 R = mat4_rotation(l2c);
    Mat3 rtr = mat3_mul(mat3_transpose(R), R);
    double err = 0;
    for (int i = 0; i < 9; ++i) err = std::max(err, std::fabs(rtr[i] - (i % 4 == 0 ? 1.0 : 0.0)));
    if (err > 1e-2 || mat3_det(R) < 0.5)
        throw_input(where, ": extrinsic rotation is not a rotation matrix (|R^T R - I| = ", err,
                    ", det = ", mat3_det(R), ")");
    if (l2c[12] != 0.0 || l2c[13] != 0.0 || l2c[14] != 0.0 || l2c[15] != 1.0)
        throw_input(where, ": extrinsic matrix last row must be 0 0 0 1");

    CameraModel c;
    c.source = where;
    c.K = K;
    c.lidar2cam = l2c;
    c.cam2lidar = mat4_inverse(l2c);
    c.img_w = img_w;
    c.img_h = img_h;
    if (denorm_in) {
        check_finite(denorm_in->data(), 4, where, "ground plane");
        Vec3 n{(*denorm_in)[0], (*denorm_in)[1], (*denorm_in)[2]};
        double l = vec3_norm(n);
        if (!(l > 1e-9)) throw_input(where, ": ground plane normal is zero");
        c.denorm = {n[0] / l, n[1] / l, n[2] / l, (*denorm_in)[3] / l};
    } else {
        // DAIR rule: ground = ego plane z = 0 in the camera frame. As BEVHeight's dataset (and the
        // reference, bev_geom.camera_mats / get_denorm) computes it: through the float32
        // sensor2ego and its float32 torch inverse, then the plane through the ego points
        // (0,0,0), (0,1,0), (1,1,0) in double. The float32 round trip moves the plane by ~1e-6 m;
        // a frustum point on a voxel-cell border sees that (docs/models.md "Engine vs reference").
        const Mat4 e2s = mat4_inverse_f32_torch(mat4_round_f32(c.cam2lidar));
        Vec3 p0, p1, p2;
        for (int r = 0; r < 3; ++r) {
            const double* row = e2s.data() + r * 4;
            p0[r] = row[3];
            p1[r] = row[1] + row[3];
            p2[r] = (row[0] + row[1]) + row[3];
        }
        const Vec3 n = vec3_cross({p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]},
                                  {p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]});
        const Vec3 up{-n[0], -n[1], -n[2]};
        const double l = vec3_norm(up);
        c.denorm = {up[0] / l, up[1] / l, up[2] / l, vec3_dot(n, p0) / l};  // d = -(-n . p0)
    }
    c.ref_height = std::fabs(c.denorm[3]);
    if (!(c.denorm[3] > 1e-6))
        throw_input(where, ": ground plane the camera does not look at (camera is not above it: height ",
                    c.denorm[3], ")");
    Vec3 down = c.down_normal();
    // The ray through the bottom-centre pixel must go down towards the plane.
    Mat3 Ki = mat3_inverse(K);
    Vec3 r = mat3_apply(Ki, {img_w * 0.5, img_h - 1.0, 1.0});
    if (!(vec3_dot(down, r) > 0))
        throw_input(where, ": ground plane the camera does not look at (the image bottom sees no ground)");
    c.sensor2virtual = rotation_between(down, {0.0, 1.0, 0.0});
    return c;
}

// ---- file readers ----

static std::string read_text(const std::string& path) {
    std::error_code ec;
    if (!std::filesystem::exists(path, ec)) throw_input(path, ": file not found");
    if (std::filesystem::is_directory(path, ec)) throw_input(path, ": is a directory, expected a file");
    return read_text_file(path);  // size-capped (limits.h)
}

static nlohmann::json parse_json(const std::string& s, const std::string& path) {
    try {
        check_json_depth(s, path);
        return nlohmann::json::parse(s);
    } catch (const nlohmann::json::exception& e) {
        throw_input(path, ": invalid JSON (", e.what(), ")");
    }
}

static double json_number(const nlohmann::json& v, const std::string& path, const std::string& key) {
    double x;
    if (v.is_number()) {
        x = v.get<double>();
    } else if (v.is_string()) {
        const std::string& s = v.get_ref<const std::string&>();
        char* end = nullptr;
        x = std::strtod(s.c_str(), &end);
        if (s.empty() || end == s.c_str()) throw_input(path, ": '", key, "' holds a non-numeric string '", s, "'");
        while (*end == ' ') ++end;
        if (*end) throw_input(path, ": '", key, "' holds a non-numeric string '", s, "'");
    } else {
        throw_input(path, ": '", key, "' must contain numbers");
    }
    if (!std::isfinite(x)) throw_input(path, ": '", key, "' has a non-finite value");
    return x;
}

// Flattens nested arrays of numbers (numbers may be strings, as in some DAIR files; a whole
// array may also be a string like "[[1, 2], ...]").
static void flatten(const nlohmann::json& v, const std::string& path, const std::string& key, std::vector<double>& out,
                    int depth = 0) {
    if (depth > 4) throw_input(path, ": '", key, "' is nested too deeply");
    if (v.is_array()) {
        for (const auto& e : v) flatten(e, path, key, out, depth + 1);
    } else if (v.is_string() && !v.get_ref<const std::string&>().empty() &&
               v.get_ref<const std::string&>().find('[') != std::string::npos) {
        nlohmann::json inner;
        try {
            check_json_depth(v.get_ref<const std::string&>(), path + ": '" + key + "'");
            inner = nlohmann::json::parse(v.get<std::string>());
        } catch (const nlohmann::json::exception&) {
            throw_input(path, ": '", key, "' holds an unparsable string");
        }
        flatten(inner, path, key, out, depth + 1);
    } else {
        out.push_back(json_number(v, path, key));
    }
}

static std::vector<double> json_matrix(const nlohmann::json& obj, const std::string& path, const std::string& key,
                                       size_t n, const char* shape) {
    if (!obj.is_object()) throw_input(path, ": expected a JSON object");
    if (!obj.contains(key)) throw_input(path, ": missing key '", key, "'");
    std::vector<double> v;
    flatten(obj[key], path, key, v);
    if (v.size() != n) throw_input(path, ": '", key, "' must be ", shape, " (", n, " numbers), got ", v.size());
    return v;
}

CameraModel read_dair_camera(const std::string& intr_path, const std::string& l2c_path) {
    const std::string intr = read_text(intr_path);
    return parse_dair_camera(intr, intr_path, read_text(l2c_path), l2c_path);
}

CameraModel parse_dair_camera(const std::string& intr_text, const std::string& intr_path, const std::string& l2c_text,
                              const std::string& l2c_path) {
    nlohmann::json ji = parse_json(intr_text, intr_path);
    std::vector<double> k = json_matrix(ji, intr_path, "cam_K", 9, "3x3");
    Mat3 K;
    std::copy(k.begin(), k.end(), K.begin());
    nlohmann::json je = parse_json(l2c_text, l2c_path);
    if (je.is_object() && !je.contains("rotation") && je.contains("transform")) je = je["transform"];
    std::vector<double> r = json_matrix(je, l2c_path, "rotation", 9, "3x3");
    std::vector<double> t = json_matrix(je, l2c_path, "translation", 3, "3x1");
    Mat3 R;
    std::copy(r.begin(), r.end(), R.begin());
    Mat4 l2c = mat4_from_rt(R, {t[0], t[1], t[2]});
    // Errors about K name the intrinsic file, errors about the extrinsics the other one.
    if (!(K[0] > 0 && K[4] > 0) || std::fabs(mat3_det(K)) < 1e-9 || K[6] != 0 || K[7] != 0 || K[8] != 1)
        make_camera(K, mat4_identity(), nullptr, intr_path);  // throws the K message
    return make_camera(K, l2c, nullptr, l2c_path);
}

// "KEY: n n n ..." lines -> map (numbers validated on use).
static std::map<std::string, std::vector<double>> parse_kv_numbers(const std::string& text, const std::string& path) {
    std::map<std::string, std::vector<double>> kv;
    std::istringstream in(text);
    std::string line;
    int lineno = 0;
    while (std::getline(in, line)) {
        ++lineno;
        if (!line.empty() && line.back() == '\r') line.pop_back();
        size_t colon = line.find(':');
        if (line.find_first_not_of(" \t") == std::string::npos) continue;
        if (colon == std::string::npos) throw_input(path, ":", lineno, ": expected 'KEY: numbers'");
        std::string key = line.substr(0, colon);
        key.erase(0, key.find_first_not_of(" \t"));
        std::istringstream ns(line.substr(colon + 1));
        std::vector<double> v;
        std::string tok;
        while (ns >> tok) {
            char* end = nullptr;
            double x = std::strtod(tok.c_str(), &end);
            if (end == tok.c_str() || *end) throw_input(path, ":", lineno, ": '", key, "' has a non-numeric value '", tok, "'");
            if (!std::isfinite(x)) throw_input(path, ":", lineno, ": '", key, "' has a non-finite value");
            v.push_back(x);
        }
        kv[key] = v;
    }
    return kv;
}

static const std::vector<double>& kv_get(const std::map<std::string, std::vector<double>>& kv, const std::string& path,
                                         const std::string& key, size_t n, const char* shape) {
    auto it = kv.find(key);
    if (it == kv.end()) throw_input(path, ": missing '", key, ":' line");
    if (it->second.size() != n)
        throw_input(path, ": '", key, "' must be ", shape, " (", n, " numbers), got ", it->second.size());
    return it->second;
}

std::array<double, 4> read_denorm_file(const std::string& path) { return parse_denorm(read_text(path), path); }

std::array<double, 4> parse_denorm(const std::string& text, const std::string& path) {
    std::istringstream in(text);
    std::string line;
    while (std::getline(in, line) && line.find_first_not_of(" \t\r") == std::string::npos) {
    }
    std::istringstream ns(line);
    std::vector<double> v;
    std::string tok;
    while (ns >> tok) {
        char* end = nullptr;
        double x = std::strtod(tok.c_str(), &end);
        if (end == tok.c_str() || *end) throw_input(path, ": ground plane has a non-numeric value '", tok, "'");
        if (!std::isfinite(x)) throw_input(path, ": ground plane has a non-finite value");
        v.push_back(x);
    }
    if (v.size() != 4) throw_input(path, ": ground plane must be 4 numbers 'a b c d', got ", v.size());
    return {v[0], v[1], v[2], v[3]};
}

static Mat3 k_from_p2(const std::vector<double>& p) {
    return {p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10]};
}

CameraModel read_kitti_camera(const std::string& calib, const std::string& denorm_path) {
    const std::string text = read_text(calib);
    if (denorm_path.empty()) return parse_kitti_camera(text, calib, nullptr, "");
    const std::string dn = read_text(denorm_path);
    return parse_kitti_camera(text, calib, &dn, denorm_path);
}

CameraModel parse_kitti_camera(const std::string& calib_text, const std::string& calib, const std::string* denorm_text,
                               const std::string& denorm_path) {
    auto kv = parse_kv_numbers(calib_text, calib);
    const auto& p2 = kv_get(kv, calib, "P2", 12, "3x4");
    const auto& tr = kv_get(kv, calib, "Tr_velo_to_cam", 12, "3x4");
    Mat3 K = k_from_p2(p2);
    if (!(K[0] > 0 && K[4] > 0) || std::fabs(mat3_det(K)) < 1e-9 || K[6] != 0 || K[7] != 0 || K[8] != 1)
        make_camera(K, mat4_identity(), nullptr, calib);  // throws the K message
    // P2 = K [I | t0]  ->  t0 = K^-1 P2[:, 3]  (zero for BEVHeight's DAIR conversion)
    Vec3 t0 = mat3_apply(mat3_inverse(K), {p2[3], p2[7], p2[11]});
    Mat4 T = {tr[0], tr[1], tr[2], tr[3], tr[4], tr[5], tr[6], tr[7], tr[8], tr[9], tr[10], tr[11], 0, 0, 0, 1};
    Mat4 R0 = mat4_identity();
    if (kv.count("R0_rect")) {
        const auto& r0 = kv_get(kv, calib, "R0_rect", 9, "3x3");
        R0 = mat4_from_rt({r0[0], r0[1], r0[2], r0[3], r0[4], r0[5], r0[6], r0[7], r0[8]}, {0, 0, 0});
    }
    Mat4 l2c = mat4_mul(mat4_from_rt(mat3_identity(), t0), mat4_mul(R0, T));
    if (!denorm_text) return make_camera(K, l2c, nullptr, calib);
    std::array<double, 4> dn = parse_denorm(*denorm_text, denorm_path);
    return make_camera(K, l2c, &dn, denorm_path);
}

CameraModel make_rope3d_camera(const Mat3& K, const std::array<double, 4>& dn, const std::string& where) {
    check_finite(dn.data(), 4, where, "ground plane");
    Vec3 n{dn[0], dn[1], dn[2]};
    double l = vec3_norm(n);
    if (!(l > 1e-9)) throw_input(where, ": ground plane normal is zero");
    // gen_info_rope3d.get_cam2lidar: R = Rz * Rx * Rodrigues(n_down -> e_y), t = (0, 0, |d| / |n|)
    Vec3 down{-n[0] / l, -n[1] / l, -n[2] / l};
    Mat3 rv = rotation_between(down, {0.0, 1.0, 0.0});
    const Mat3 Rx{1, 0, 0, 0, 0, 1, 0, -1, 0}, Rz{0, 1, 0, -1, 0, 0, 0, 0, 1};
    Mat3 c2l_r = mat3_mul(Rz, mat3_mul(Rx, rv));
    Mat4 c2l = mat4_from_rt(c2l_r, {0.0, 0.0, std::fabs(dn[3]) / l});
    return make_camera(K, mat4_inverse(c2l), &dn, where);
}

CameraModel read_rope3d_camera(const std::string& calib, const std::string& denorm_path) {
    const std::string text = read_text(calib);
    return parse_rope3d_camera(text, calib, read_text(denorm_path), denorm_path);
}

CameraModel parse_rope3d_camera(const std::string& calib_text, const std::string& calib, const std::string& denorm_text,
                                const std::string& denorm_path) {
    auto kv = parse_kv_numbers(calib_text, calib);
    const auto& p2 = kv_get(kv, calib, "P2", 12, "3x4");
    Mat3 K = k_from_p2(p2);  // BEVHeight's load_calib keeps P2[:3, :3] only
    if (!(K[0] > 0 && K[4] > 0) || std::fabs(mat3_det(K)) < 1e-9 || K[6] != 0 || K[7] != 0 || K[8] != 1)
        make_camera(K, mat4_identity(), nullptr, calib);
    return make_rope3d_camera(K, parse_denorm(denorm_text, denorm_path), denorm_path);
}

static std::vector<std::string> split_commas(const std::string& s) {
    std::vector<std::string> out;
    size_t b = 0;
    while (true) {
        size_t e = s.find(',', b);
        out.push_back(s.substr(b, e == std::string::npos ? std::string::npos : e - b));
        if (e == std::string::npos) break;
        b = e + 1;
    }
    return out;
}

CameraModel load_camera(const std::string& spec, CalibFormat fmt) {
    namespace fs = std::filesystem;
    std::vector<std::string> parts = split_commas(spec);
    if (spec.empty() || parts.size() > 2)
        throw_input("--calib '", spec, "': expected FILE or FILE,FILE");
    for (const std::string& p : parts)
        if (p.empty()) throw_input("--calib '", spec, "': empty file name");
    fs::path first(parts[0]);
    switch (fmt) {
    case CalibFormat::dair:
        if (parts.size() == 2) return read_dair_camera(parts[0], parts[1]);
        return read_dair_camera(parts[0],
                                (first.parent_path().parent_path() / "virtuallidar_to_camera" / first.filename()).string());
    case CalibFormat::kitti:
        return read_kitti_camera(parts[0], parts.size() == 2 ? parts[1] : "");
    case CalibFormat::rope3d:
        if (parts.size() == 2) return read_rope3d_camera(parts[0], parts[1]);
        return read_rope3d_camera(parts[0], (first.parent_path().parent_path() / "denorm" / first.filename()).string());
    }
    throw_input("--calib: unknown format");
}

}  // namespace p3d
