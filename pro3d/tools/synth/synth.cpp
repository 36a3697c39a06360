// SynRoad dataset writer. Frame i uses camera i % K; every frame depends only on (seed, i), so
// frames render in parallel and the bytes do not depend on the thread count.
#include "pro3d/tools/synth/synth.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "engine/check.h"
#include "engine/parallel.h"
#include "pro3d/models/data/labels.h"
#include "pro3d/tools/synth/frame.h"

#pragma GCC optimize("fp-contract=off")  // same bytes for any -march (docs/synroad.md)

namespace p3d::synth {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

std::string id6(int i) {
    char b[16];
    std::snprintf(b, sizeof b, "%06d", i);
    return b;
}

double r6(double v) {
    double r = std::round(v * 1e6) / 1e6;
    return r == 0 ? 0.0 : r;
}

void mkdirs(const fs::path& p) {
    std::error_code ec;
    fs::create_directories(p, ec);
    if (!fs::is_directory(p, ec)) throw_input(p.string(), ": cannot create folder");
}

void write_bytes(const fs::path& p, const std::vector<uchar>& buf) {
    write_text_file(p.string(), std::string(buf.begin(), buf.end()));
}

struct CamFiles {
    std::string intrinsic, l2c, kitti_calib, denorm;
};

CamFiles camera_files(const CameraScene& S) {
    const SynCam& c = S.cam;
    CamFiles f;
    json ji;
    ji["cam_K"] = {c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0};
    ji["cam_D"] = {0.0, 0.0, 0.0, 0.0, 0.0};
    ji["width"] = c.W;
    ji["height"] = c.H;
    f.intrinsic = ji.dump() + "\n";
    json jl;
    jl["rotation"] = {{c.R[0], c.R[1], c.R[2]}, {c.R[3], c.R[4], c.R[5]}, {c.R[6], c.R[7], c.R[8]}};
    jl["translation"] = {{c.t[0]}, {c.t[1]}, {c.t[2]}};
    f.l2c = jl.dump() + "\n";
    // KITTI calib of dair2kitti: P0..P3 = [K | 0], R0_rect = I, Tr_velo_to_cam = [R | t] (+ dummy copy).
    double P[12] = {c.fx, 0, c.cx, 0, 0, c.fy, c.cy, 0, 0, 0, 1, 0};
    double T[12] = {c.R[0], c.R[1], c.R[2], c.t[0], c.R[3], c.R[4], c.R[5], c.t[1], c.R[6], c.R[7], c.R[8], c.t[2]};
    auto line = [](const char* k, const double* v, int n) {
        std::string s = k;
        for (int i = 0; i < n; ++i) s.append(" ").append(fmt_num(v[i]));
        return s;
    };
    const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    f.kitti_calib.clear();
    for (const char* k : {"P0:", "P1:", "P2:", "P3:"}) f.kitti_calib.append(line(k, P, 12)).append("\n");
    f.kitti_calib.append(line("R0_rect:", I, 9)).append("\n");
    f.kitti_calib.append(line("Tr_velo_to_cam:", T, 12)).append("\n").append(line("Tr_imu_to_velo:", T, 12));
    // Ground plane = LiDAR z = 0 seen from the camera (BEVHeight's DAIR rule): normal = third
    // column of R (the LiDAR up axis in the camera), d = -normal . t (camera height). Computed
    // here (not by the camera module) so the bytes stay under this file's fp-contract rule.
    double n[3] = {c.R[2], c.R[5], c.R[8]};
    double d = -(n[0] * c.t[0] + n[1] * c.t[1] + n[2] * c.t[2]);
    f.denorm = fmt_num(n[0]) + " " + fmt_num(n[1]) + " " + fmt_num(n[2]) + " " + fmt_num(d) + "\n";
    return f;
}

void progress_bar(int done, int total, double secs) {
    const int width = 30;
    int filled = total ? done * width / total : width;
    std::string bar(filled, '#');
    bar += std::string(width - filled, '.');
    std::fprintf(stderr, "\rsynth [%s] %d/%d frames  %.1f frames/s", bar.c_str(), done, total,
                 secs > 0 ? done / secs : 0.0);
    if (done == total) std::fprintf(stderr, "\n");
    std::fflush(stderr);
}

}  // namespace

SynthSummary run_synth(const SynthOptions& opt) {
    if (opt.out.empty()) throw_input("--out: an output folder is required");
    if (opt.cameras < 1 || opt.cameras > 99) throw_input("--cameras: must be in 1..99 (got ", opt.cameras, ")");
    if (opt.frames < 1 || opt.frames > 999999) throw_input("--frames: must be in 1..999999 (got ", opt.frames, ")");
    if (opt.first < 0 || opt.first > 999999 - opt.frames + 1)
        throw_input("--first: frames ", opt.first, "..", (int64_t)opt.first + opt.frames - 1, " do not fit 6-digit ids (0..999999)");
    if (opt.width < 64 || opt.height < 64 || opt.width > 8192 || opt.height > 8192)
        throw_input("--size: width and height must be in 64..8192 (got ", opt.width, "x", opt.height, ")");
    if (!(opt.night >= 0 && opt.night <= 1)) throw_input("--night: must be a fraction in [0, 1]");
    if (!(std::fabs(opt.drift_deg) <= 10)) throw_input("--drift-deg: must be in [-10, 10] degrees");
    auto t0 = std::chrono::steady_clock::now();
    const fs::path out(opt.out);
    const fs::path kt = out / "kitti" / "training";
    for (const fs::path& p : {out / "image", out / "calib" / "camera_intrinsic", out / "calib" / "virtuallidar_to_camera",
                              out / "label" / "camera", out / "label" / "virtuallidar", out / "background",
                              kt / "image_2", kt / "calib", kt / "label_2", kt / "denorm", out / "kitti" / "ImageSets"})
        mkdirs(p);

    std::vector<CameraScene> scenes;
    std::vector<CamFiles> files;
    json cams = json::array();
    for (int k = 0; k < opt.cameras; ++k) {
        scenes.push_back(make_camera_scene(opt.seed, k, opt.width, opt.height));
        const CameraScene& S = scenes.back();
        files.push_back(camera_files(S));
        cv::Mat day(opt.height, opt.width, CV_8UC3, (void*)S.bg_day.data());
        cv::Mat night(opt.height, opt.width, CV_8UC3, (void*)S.bg_night.data());
        std::vector<uchar> buf;
        cv::imencode(".png", day, buf);
        write_bytes(out / "background" / ("cam" + id6(k).substr(4) + "_day.png"), buf);
        cv::imencode(".png", night, buf);
        write_bytes(out / "background" / ("cam" + id6(k).substr(4) + "_night.png"), buf);
        json jc;
        jc["camera"] = k;
        jc["height_m"] = r6(S.height);
        jc["pitch_deg"] = r6(S.pitch * 180 / M_PI);
        jc["roll_deg"] = r6(S.roll * 180 / M_PI);
        jc["yaw_deg"] = r6(S.yaw * 180 / M_PI);
        jc["position"] = {r6(S.cam.pos.x), r6(S.cam.pos.y), r6(S.cam.pos.z)};
        jc["main_road_y"] = r6(S.road.main_y);
        jc["main_lanes_per_direction"] = S.road.main_lanes;
        jc["crossing_road"] = S.road.cross;
        if (S.road.cross) jc["crossing_road_x"] = r6(S.road.cross_x);
        json pk = json::array();
        for (const auto& q : S.parked) pk.push_back({{"type", q.type}, {"x", r6(q.x)}, {"y", r6(q.y)}, {"yaw", r6(q.yaw)}});
        jc["parked"] = pk;
        jc["calib_camera_intrinsic"] = json::parse(files.back().intrinsic);
        jc["calib_virtuallidar_to_camera"] = json::parse(files.back().l2c);
        cams.push_back(jc);
    }
    write_text_file((out / "background" / "cameras.json").string(), cams.dump(2) + "\n");
    if (opt.static_bg) {
        FrameBuffers fb;
        for (const CameraScene& S : scenes)
            for (bool night : {false, true}) {
                render_objects(S, parked_objects(S), night, fb);
                cv::Mat img(opt.height, opt.width, CV_8UC3, fb.bgr.data());
                std::vector<uchar> buf;
                cv::imencode(".png", img, buf);
                write_bytes(out / "background" / ("cam" + id6(S.index).substr(4) + (night ? "_night" : "_day") + "_static.png"),
                            buf);
            }
    }
    std::vector<CameraScene> drifted;
    std::vector<CamFiles> drifted_files;
    if (opt.drift_deg != 0)
        for (const CameraScene& S : scenes) {
            drifted.push_back(drifted_scene(S, opt.seed, opt.drift_deg));
            drifted_files.push_back(camera_files(drifted.back()));
        }
    // k = position in this run (0 .. frames-1), i = opt.first + k = the frame's index and id.
    auto is_drifted = [&](int k) { return opt.drift_deg != 0 && k >= opt.frames / 2; };

    const int nt = num_threads();
    std::vector<FrameBuffers> fbs(nt);
    std::vector<int> n_objects(opt.frames, 0);
    std::vector<char> is_night(opt.frames, 0), is_val(opt.frames, 0);
    const int batch = std::max(1, nt * 2);
    if (opt.progress) progress_bar(0, opt.frames, 0);
    for (int b0 = 0; b0 < opt.frames; b0 += batch) {
        int b1 = std::min(opt.frames, b0 + batch);
        // An exception must not leave an OpenMP region: each frame records its error and the
        // first one (in frame order) is rethrown after the batch.
        std::vector<std::string> errors(b1 - b0);
        parallel_for_dynamic(b1 - b0, [&](int64_t j) {
          try {
            const int k = b0 + (int)j, i = opt.first + k;
            const CameraScene& S = is_drifted(k) ? drifted[i % opt.cameras] : scenes[i % opt.cameras];
            const CamFiles& cf = is_drifted(k) ? drifted_files[i % opt.cameras] : files[i % opt.cameras];
            FrameBuffers& fb = fbs[thread_index()];
            Rng frng(splitmix64(opt.seed * 0x9E3779B97F4A7C15ull + (uint64_t)i * 0x2545F4914F6CDD1Dull + 1));
            const bool night = frng.uniform() < opt.night;
            is_val[k] = frng.uniform() < opt.val;
            const int quality = 80 + frng.below(16);
            const uint64_t fseed = frng.next(), nseed = frng.next();
            FrameRender fr = render_frame(S, fseed, night, fb);
            sensor_effects(S, nseed, night, fb);
            cv::Mat img(S.cam.H, S.cam.W, CV_8UC3, fb.bgr.data());
            std::vector<uchar> jpg;
            cv::imencode(".jpg", img, jpg, {cv::IMWRITE_JPEG_QUALITY, quality});
            const std::string id = id6(i);
            write_bytes(out / "image" / (id + ".jpg"), jpg);
            write_bytes(kt / "image_2" / (id + ".jpg"), jpg);
            for (DairObject& d : fr.labels) {  // the files hold 1e-6 rounded values; convert those
                for (double* v : {&d.alpha, &d.h, &d.w, &d.l, &d.x, &d.y, &d.z, &d.rotation}) *v = r6(*v);
            }
            write_dair_label((out / "label" / "camera" / (id + ".json")).string(), fr.labels);
            write_dair_label((out / "label" / "virtuallidar" / (id + ".json")).string(), fr.labels);
            write_text_file((out / "calib" / "camera_intrinsic" / (id + ".json")).string(), cf.intrinsic);
            write_text_file((out / "calib" / "virtuallidar_to_camera" / (id + ".json")).string(), cf.l2c);
            Lidar2Cam l2c;
            for (int q = 0; q < 9; ++q) l2c.r[q] = S.cam.R[q];
            for (int q = 0; q < 3; ++q) l2c.t[q] = S.cam.t[q];
            write_kitti_label((kt / "label_2" / (id + ".txt")).string(), dair_to_kitti(fr.labels, l2c), false);
            write_text_file((kt / "calib" / (id + ".txt")).string(), cf.kitti_calib);
            write_text_file((kt / "denorm" / (id + ".txt")).string(), cf.denorm);
            n_objects[k] = (int)fr.labels.size();
            is_night[k] = night;
          } catch (const std::exception& e) {
            errors[j] = e.what();
          }
        });
        for (const std::string& e : errors)
            if (!e.empty()) throw InputError(e);
        if (opt.progress)
            progress_bar(b1, opt.frames,
                         std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }

    Split split;
    json info = json::array();
    std::string train_txt, val_txt, trainval_txt;
    SynthSummary sum;
    for (int k = 0; k < opt.frames; ++k) {
        const int i = opt.first + k;
        const std::string id = id6(i);
        (is_val[k] ? split.val : split.train).push_back(id);
        (is_val[k] ? val_txt : train_txt) += id + "\n";
        trainval_txt += id + "\n";
        json e;
        e["image_path"] = "image/" + id + ".jpg";
        e["pointcloud_path"] = "velodyne/" + id + ".pcd";
        e["calib_camera_intrinsic_path"] = "calib/camera_intrinsic/" + id + ".json";
        e["calib_virtuallidar_to_camera_path"] = "calib/virtuallidar_to_camera/" + id + ".json";
        e["label_camera_std_path"] = "label/camera/" + id + ".json";
        e["label_lidar_std_path"] = "label/virtuallidar/" + id + ".json";
        e["camera_id"] = i % opt.cameras;
        e["night"] = (bool)is_night[k];
        if (opt.drift_deg != 0) e["drift_deg"] = is_drifted(k) ? opt.drift_deg : 0.0;
        info.push_back(e);
        sum.objects += n_objects[k];
    }
    write_split((out / "single-infrastructure-split-data.json").string(), split);
    write_text_file((out / "data_info.json").string(), info.dump() + "\n");
    write_text_file((out / "kitti" / "ImageSets" / "train.txt").string(), train_txt);
    write_text_file((out / "kitti" / "ImageSets" / "val.txt").string(), val_txt);
    write_text_file((out / "kitti" / "ImageSets" / "trainval.txt").string(), trainval_txt);
    write_text_file((out / "kitti" / "ImageSets" / "test.txt").string(), "");
    sum.frames = opt.frames;
    sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return sum;
}

}  // namespace p3d::synth
