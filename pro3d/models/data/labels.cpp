// Label readers/writers and BEVHeight's dair2kitti conversion. See labels.h.
#include "pro3d/models/data/labels.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "engine/check.h"
#include "weights_io/atomic_file.h"
#include "weights_io/json_depth.h"

// No fused multiply-add: SynRoad writes these numbers and promises the same bytes for any -march.
#pragma GCC optimize("fp-contract=off")

namespace p3d {

using json = nlohmann::json;

namespace {

std::string lower(std::string s) {
    for (char& c : s) c = (char)std::tolower((unsigned char)c);
    return s;
}

const char* const kKnown[] = {"car", "van", "truck", "bus", "pedestrian", "person_sitting", "cyclist", "tram",
                              "misc", "dontcare", "tricyclist", "motorcyclist", "barrowlist", "barrow",
                              "trafficcone", "bicycle", "motorcycle", "trailer", "construction_vehicle",
                              "barrier", "traffic_cone", "unknown_unmovable", "unknown_movable"};

// Strict number parse of a whole token (no trailing junk), finite only.
bool parse_double(const std::string& tok, double& v) {
    const char* b = tok.data();
    const char* e = b + tok.size();
    if (b != e && *b == '+') ++b;
    auto r = std::from_chars(b, e, v);
    return r.ec == std::errc() && r.ptr == e && std::isfinite(v);
}

}  // namespace

bool is_known_type(const std::string& type) {
    std::string t = lower(type);
    for (const char* k : kKnown)
        if (t == k) return true;
    return false;
}

std::string merged_class(const std::string& type) {
    std::string t = lower(type);
    if (t == "car" || t == "van" || t == "truck" || t == "bus") return "Car";
    if (t == "pedestrian") return "Pedestrian";
    if (t == "cyclist" || t == "tricyclist" || t == "motorcyclist" || t == "barrowlist" || t == "bicycle" ||
        t == "motorcycle" || t == "trailer")
        return "Cyclist";
    if (t == "dontcare") return "DontCare";
    return "";
}

std::string fmt_num(double v) {
    char buf[64];
    auto r = std::to_chars(buf, buf + sizeof buf, v);
    std::string s(buf, r.ptr);
    if (s.find_first_of(".eEn") == std::string::npos) s += ".0";  // Python str(float) style
    return s;
}

std::string read_text_file(const std::string& path, uint64_t max_bytes) {
    std::ifstream f(path, std::ios::binary);
    if (!f) throw_input(path, ": cannot open file");
    std::error_code ec;
    const std::uintmax_t size = std::filesystem::file_size(path, ec);  // fails for pipes: read with the cap
    if (!ec && size > max_bytes)
        throw_input(path, ": file is ", size, " bytes, more than the limit of ", max_bytes, " bytes");
    std::string out;
    if (!ec) out.reserve((size_t)size);
    char buf[65536];
    while (f) {
        f.read(buf, sizeof buf);
        out.append(buf, (size_t)f.gcount());
        if (out.size() > max_bytes) throw_input(path, ": more than the limit of ", max_bytes, " bytes");
    }
    if (f.bad()) throw_input(path, ": read error");
    return out;
}

void write_text_file(const std::string& path, const std::string& text) { write_file_atomic(path, text); }

// ---------------------------------------------------------------------------------------------
// KITTI text labels

std::vector<KittiObject> read_kitti_label(const std::string& path) { return parse_kitti_label(read_text_file(path), path); }

std::vector<KittiObject> parse_kitti_label(const std::string& text, const std::string& path) {
    std::vector<KittiObject> out;
    std::istringstream is(text);
    std::string line;
    int lineno = 0;
    std::vector<std::string> tok;
    while (std::getline(is, line)) {
        ++lineno;
        if (!line.empty() && line.back() == '\r') line.pop_back();
        tok.clear();
        std::istringstream ls(line);
        for (std::string t; ls >> t;) tok.push_back(t);
        if (tok.empty()) continue;
        if (tok.size() != 15 && tok.size() != 16)
            throw_input(path, ":", lineno, ": expected 15 or 16 columns (type + 14 numbers [+ score]), got ",
                        tok.size());
        if (!is_known_type(tok[0])) throw_input(path, ":", lineno, ": unknown object type '", tok[0], "'");
        double v[15];
        for (size_t i = 1; i < tok.size(); ++i)
            if (!parse_double(tok[i], v[i - 1]))
                throw_input(path, ":", lineno, ": column ", i + 1, " is not a finite number: '", tok[i], "'");
        KittiObject o;
        o.type = tok[0];
        o.truncated = v[0];
        o.occluded = v[1];
        o.alpha = v[2];
        o.box2d = {v[3], v[4], v[5], v[6]};
        o.h = v[7];
        o.w = v[8];
        o.l = v[9];
        o.x = v[10];
        o.y = v[11];
        o.z = v[12];
        o.ry = v[13];
        if (tok.size() == 16) {
            o.score = v[14];
            o.has_score = true;
        }
        if (o.h < 0 || o.w < 0 || o.l < 0) throw_input(path, ":", lineno, ": negative box dimension");
        out.push_back(std::move(o));
    }
    return out;
}

std::string format_kitti_line(const KittiObject& o, bool with_score) {
    std::string s = o.type;
    auto add = [&](double v) {
        s += ' ';
        s += fmt_num(v);
    };
    // truncated/occluded are integer codes in DAIR-derived labels: keep them integral when they are.
    auto add_code = [&](double v) {
        s += ' ';
        if (v == std::floor(v) && std::fabs(v) < 1e9)
            s += std::to_string((long long)v);
        else
            s += fmt_num(v);
    };
    add_code(o.truncated);
    add_code(o.occluded);
    add(o.alpha);
    for (double b : o.box2d) add(b);
    add(o.h);
    add(o.w);
    add(o.l);
    add(o.x);
    add(o.y);
    add(o.z);
    add(o.ry);
    if (with_score) add(o.score);
    return s;
}

void write_kitti_label(const std::string& path, const std::vector<KittiObject>& objs, bool with_score) {
    std::string text;
    for (const KittiObject& o : objs) {
        text += format_kitti_line(o, with_score);
        text += '\n';
    }
    write_text_file(path, text);
}

// ---------------------------------------------------------------------------------------------
// DAIR JSON

namespace {

json parse_json_text(const std::string& text, const std::string& path) {
    try {
        check_json_depth(text, path);
        return json::parse(text);
    } catch (const json::exception& e) {
        throw_input(path, ": invalid JSON (", e.what(), ")");
    }
}

// A number stored as a JSON number or as a string (DAIR stores both).
double num_of(const json& v, const std::string& path, const std::string& where) {
    double d = 0;
    if (v.is_number()) {
        d = v.get<double>();
    } else if (v.is_string()) {
        std::string s = v.get<std::string>();
        size_t b = s.find_first_not_of(" \t"), e = s.find_last_not_of(" \t");
        if (b == std::string::npos || !parse_double(s.substr(b, e - b + 1), d))
            throw_input(path, ": ", where, ": not a number: '", s, "'");
    } else {
        throw_input(path, ": ", where, ": expected a number");
    }
    if (!std::isfinite(d)) throw_input(path, ": ", where, ": not a finite number");
    return d;
}

const json& key_of(const json& obj, const char* key, const std::string& path, const std::string& where) {
    auto it = obj.find(key);
    if (it == obj.end()) throw_input(path, ": ", where, ": missing key '", key, "'");
    return *it;
}

double num_key(const json& obj, const char* key, const std::string& path, const std::string& where) {
    return num_of(key_of(obj, key, path, where), path, where + "." + key);
}

int state_key(const json& obj, const char* key, const std::string& path, const std::string& where) {
    double d = num_key(obj, key, path, where);
    if (d != 0 && d != 1 && d != 2) throw_input(path, ": ", where, ".", key, ": must be 0, 1 or 2");
    return (int)d;
}

json jnum(double v) {
    // Round to 1e-6 so files are short and stable; the value printed is the shortest round trip.
    double r = std::round(v * 1e6) / 1e6;
    if (r == 0) r = 0;  // no "-0.0"
    return json(r);
}

}  // namespace

std::vector<DairObject> read_dair_label(const std::string& path) { return parse_dair_label(read_text_file(path), path); }

std::vector<DairObject> parse_dair_label(const std::string& text, const std::string& path) {
    json j = parse_json_text(text, path);
    if (!j.is_array()) throw_input(path, ": expected a JSON list of objects");
    std::vector<DairObject> out;
    for (size_t i = 0; i < j.size(); ++i) {
        const json& o = j[i];
        std::string where = "object " + std::to_string(i);
        if (!o.is_object()) throw_input(path, ": ", where, ": expected a JSON object");
        DairObject d;
        const json& ty = key_of(o, "type", path, where);
        if (!ty.is_string()) throw_input(path, ": ", where, ".type: expected a string");
        d.type = ty.get<std::string>();
        if (!is_known_type(d.type)) throw_input(path, ": ", where, ": unknown object type '", d.type, "'");
        d.truncated_state = state_key(o, "truncated_state", path, where);
        d.occluded_state = state_key(o, "occluded_state", path, where);
        d.alpha = o.contains("alpha") ? num_key(o, "alpha", path, where) : 0.0;
        const json& b = key_of(o, "2d_box", path, where);
        const json& dm = key_of(o, "3d_dimensions", path, where);
        const json& lc = key_of(o, "3d_location", path, where);
        for (const json* sub : {&b, &dm, &lc})
            if (!sub->is_object()) throw_input(path, ": ", where, ": 2d_box/3d_dimensions/3d_location must be objects");
        d.box2d = {num_key(b, "xmin", path, where + ".2d_box"), num_key(b, "ymin", path, where + ".2d_box"),
                   num_key(b, "xmax", path, where + ".2d_box"), num_key(b, "ymax", path, where + ".2d_box")};
        d.h = num_key(dm, "h", path, where + ".3d_dimensions");
        d.w = num_key(dm, "w", path, where + ".3d_dimensions");
        d.l = num_key(dm, "l", path, where + ".3d_dimensions");
        if (d.h < 0 || d.w < 0 || d.l < 0) throw_input(path, ": ", where, ": negative 3d_dimensions");
        d.x = num_key(lc, "x", path, where + ".3d_location");
        d.y = num_key(lc, "y", path, where + ".3d_location");
        d.z = num_key(lc, "z", path, where + ".3d_location");
        d.rotation = num_key(o, "rotation", path, where);
        out.push_back(std::move(d));
    }
    return out;
}

void write_dair_label(const std::string& path, const std::vector<DairObject>& objs) {
    json j = json::array();
    for (const DairObject& d : objs) {
        json o;
        o["type"] = d.type;
        o["truncated_state"] = d.truncated_state;
        o["occluded_state"] = d.occluded_state;
        o["alpha"] = jnum(d.alpha);
        o["2d_box"] = {{"xmin", jnum(d.box2d[0])}, {"ymin", jnum(d.box2d[1])}, {"xmax", jnum(d.box2d[2])},
                       {"ymax", jnum(d.box2d[3])}};
        o["3d_dimensions"] = {{"h", jnum(d.h)}, {"w", jnum(d.w)}, {"l", jnum(d.l)}};
        o["3d_location"] = {{"x", jnum(d.x)}, {"y", jnum(d.y)}, {"z", jnum(d.z)}};
        o["rotation"] = jnum(d.rotation);
        j.push_back(std::move(o));
    }
    write_text_file(path, j.dump() + "\n");
}

std::array<double, 3> Lidar2Cam::apply(const std::array<double, 3>& p) const {
    return {r[0] * p[0] + r[1] * p[1] + r[2] * p[2] + t[0], r[3] * p[0] + r[4] * p[1] + r[5] * p[2] + t[1],
            r[6] * p[0] + r[7] * p[1] + r[8] * p[2] + t[2]};
}

Lidar2Cam lidar2cam_from_mat4(const std::array<double, 16>& m) {
    Lidar2Cam c;
    for (int i = 0; i < 3; ++i) {
        for (int k = 0; k < 3; ++k) c.r[i * 3 + k] = m[i * 4 + k];
        c.t[i] = m[i * 4 + 3];
    }
    return c;
}

// ---------------------------------------------------------------------------------------------
// dair2kitti

double normalize_angle(double a) {
    double r = std::atan(std::tan(a));
    if (std::cos(a) < 0) r += M_PI;
    return r;
}

double dair_alpha(double rotation, const Lidar2Cam& l2c, const std::array<double, 3>& c) {
    // Corner 0 = (l/2, w/2), corner 3 = (-l/2, w/2): their difference is l along the heading, so
    // only the rotated heading matters (translation and size cancel).
    std::array<double, 3> dir{std::cos(rotation), std::sin(rotation), 0.0};
    double dx = l2c.r[0] * dir[0] + l2c.r[1] * dir[1] + l2c.r[2] * dir[2];
    double dz = l2c.r[6] * dir[0] + l2c.r[7] * dir[1] + l2c.r[8] * dir[2];
    double yaw = std::atan2(-dz, dx);
    double alpha = yaw - std::atan2(c[0], c[2]);
    if (alpha > M_PI) alpha -= 2.0 * M_PI;
    if (alpha <= -M_PI) alpha += 2.0 * M_PI;
    return normalize_angle(alpha);
}

KittiObject dair_to_kitti(const DairObject& d, const Lidar2Cam& l2c) {
    KittiObject k;
    std::string t = lower(d.type);
    if (!t.empty()) t[0] = (char)std::toupper((unsigned char)t[0]);
    if (t == "Truck" || t == "Van" || t == "Bus") t = "Car";
    if (t == "Tricyclist" || t == "Motorcyclist" || t == "Barrowlist") t = "Cyclist";
    k.type = t;
    k.truncated = d.truncated_state;
    k.occluded = d.occluded_state;
    std::array<double, 3> c = l2c.apply({d.x, d.y, d.z - d.h / 2});
    k.alpha = dair_alpha(d.rotation, l2c, c);
    k.box2d = d.box2d;
    k.h = d.h;
    k.w = d.w;
    k.l = d.l;
    k.x = c[0];
    k.y = c[1];
    k.z = c[2];
    k.ry = -M_PI / 2 - d.rotation;
    return k;
}

std::vector<KittiObject> dair_to_kitti(const std::vector<DairObject>& objs, const Lidar2Cam& l2c) {
    std::vector<KittiObject> out;
    for (const DairObject& d : objs)
        if (d.w > 0) out.push_back(dair_to_kitti(d, l2c));
    return out;
}

// ---------------------------------------------------------------------------------------------
// split

Split read_split(const std::string& path) { return parse_split(read_text_file(path), path); }

Split parse_split(const std::string& text, const std::string& path) {
    json j = parse_json_text(text, path);
    if (!j.is_object()) throw_input(path, ": expected a JSON object with train/val/test lists");
    Split s;
    auto get = [&](const char* key, std::vector<std::string>& dst) {
        auto it = j.find(key);
        if (it == j.end()) return;
        if (!it->is_array()) throw_input(path, ": '", key, "' must be a list of ids");
        for (const json& e : *it) {
            std::string id;
            if (e.is_string())
                id = e.get<std::string>();
            else if (e.is_number_integer() && e.get<long long>() >= 0) {
                char b[32];
                std::snprintf(b, sizeof b, "%06lld", e.get<long long>());
                id = b;
            } else
                throw_input(path, ": '", key, "': ids must be strings or non-negative integers");
            dst.push_back(id);
        }
    };
    get("train", s.train);
    get("val", s.val);
    get("test", s.test);
    if (!j.contains("train") && !j.contains("val") && !j.contains("test"))
        throw_input(path, ": none of the keys train/val/test present");
    return s;
}

void write_split(const std::string& path, const Split& s) {
    json j;
    j["train"] = s.train;
    j["val"] = s.val;
    j["test"] = s.test;
    write_text_file(path, j.dump() + "\n");
}

}  // namespace p3d
