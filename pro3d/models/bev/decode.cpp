#include "pro3d/models/bev/decode.h"

#include <algorithm>
#include <cmath>

#include "engine/check.h"
#include "pro3d/models/bev/nms.h"

namespace p3d {

static inline float opaque(float v) {
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
    asm volatile("" : "+x"(v));
#endif
    return v;
}

template <size_t N>
static void read_arr(const nlohmann::json& j, const char* key, std::array<double, N>& out, const std::string& where) {
    if (!j.contains(key)) return;
    const auto& v = j[key];
    if (!v.is_array() || v.size() != N) throw_input(where, ": '", key, "' must be an array of ", N, " numbers");
    for (size_t i = 0; i < N; ++i) {
        if (!v[i].is_number()) throw_input(where, ": '", key, "' must be an array of ", N, " numbers");
        out[i] = v[i].get<double>();
        if (!std::isfinite(out[i])) throw_input(where, ": '", key, "' has a non-finite value");
    }
}

DecodeConfig DecodeConfig::from_json(const nlohmann::json& j, const std::string& where) {
    DecodeConfig c;
    if (!j.is_object()) throw_input(where, ": decode config must be a JSON object");
    try {
        read_arr(j, "pc_range_xy", c.pc_range_xy, where);
        read_arr(j, "voxel_size", c.voxel_size, where);
        read_arr(j, "post_center_range", c.post_center_range, where);
        if (j.contains("out_size_factor")) c.out_size_factor = j["out_size_factor"].get<int>();
        if (j.contains("max_num")) c.max_num = j["max_num"].get<int>();
        if (j.contains("score_threshold")) c.score_threshold = j["score_threshold"].get<float>();
        if (j.contains("min_radius")) c.min_radius = j["min_radius"].get<std::vector<float>>();
        if (j.contains("post_max_size")) c.post_max_size = j["post_max_size"].get<int>();
        if (j.contains("task_classes")) c.task_classes = j["task_classes"].get<std::vector<int>>();
        if (j.contains("norm_bbox")) c.norm_bbox = j["norm_bbox"].get<bool>();
        if (j.contains("class_names")) c.class_names = j["class_names"].get<std::vector<std::string>>();
    } catch (const nlohmann::json::exception& e) {
        throw_input(where, ": decode config: ", e.what());
    }
    c.validate(where);
    return c;
}

nlohmann::json DecodeConfig::to_json() const {
    return {{"pc_range_xy", pc_range_xy}, {"voxel_size", voxel_size}, {"out_size_factor", out_size_factor},
            {"max_num", max_num}, {"score_threshold", score_threshold}, {"post_center_range", post_center_range},
            {"min_radius", min_radius}, {"post_max_size", post_max_size}, {"task_classes", task_classes},
            {"norm_bbox", norm_bbox}, {"class_names", class_names}};
}

void DecodeConfig::validate(const std::string& where) const {
    if (task_classes.empty()) throw_input(where, ": 'task_classes' is empty");
    int total = 0;
    for (int n : task_classes) {
        if (n < 1) throw_input(where, ": 'task_classes' entries must be >= 1");
        total += n;
    }
    if (min_radius.size() != task_classes.size())
        throw_input(where, ": 'min_radius' needs one value per task (", task_classes.size(), "), got ", min_radius.size());
    for (float r : min_radius)
        if (!std::isfinite(r) || r < 0) throw_input(where, ": 'min_radius' values must be finite and >= 0");
    if ((int)class_names.size() < total)
        throw_input(where, ": 'class_names' has ", class_names.size(), " names for ", total, " classes");
    if (max_num < 1 || post_max_size < 1 || out_size_factor < 1)
        throw_input(where, ": max_num, post_max_size and out_size_factor must be >= 1");
    if (!std::isfinite(score_threshold)) throw_input(where, ": 'score_threshold' must be finite");
}

BoxDecoder::BoxDecoder(const DecodeConfig& cfg) : cfg_(cfg) { cfg_.validate("decode config"); }

static void check_head(const Tensor& t, const char* name, int64_t k, const Tensor& ref) {
    P3D_CHECK(t.ndim() == 4 && t.dim(1) == k && t.dim(0) == ref.dim(0) && t.dim(2) == ref.dim(2) &&
                  t.dim(3) == ref.dim(3),
              "task head output '", name, "' must be [B, ", k, ", H, W] like the heatmap ", ref.shape().to_string(),
              ", got ", t.shape().to_string());
}

void BoxDecoder::decode_task(const TaskHeadOutputs& t, int task, int b, std::vector<Box3D>& out) {
    out.clear();
    P3D_CHECK(task >= 0 && task < (int)cfg_.task_classes.size(), "task ", task, " out of range");
    const int64_t ncls = cfg_.task_classes[task];
    P3D_CHECK(t.heatmap.ndim() == 4 && t.heatmap.dim(1) == ncls, "task ", task, " heatmap must be [B, ", ncls,
              ", H, W], got ", t.heatmap.shape().to_string());
    const Tensor& hm = t.heatmap;
    check_head(t.reg, "reg", 2, hm);
    check_head(t.height, "height", 1, hm);
    check_head(t.dim, "dim", 3, hm);
    check_head(t.rot, "rot", 2, hm);
    if (t.vel.defined()) check_head(t.vel, "vel", 2, hm);
    P3D_CHECK(b >= 0 && b < hm.dim(0), "batch index ", b, " out of range");
    const int64_t H = hm.dim(2), W = hm.dim(3), HW = H * W;
    const int64_t K = std::min<int64_t>(cfg_.max_num, HW);
    const auto plane = [&](const Tensor& x, int64_t c) { return x.data() + (b * x.dim(1) + c) * HW; };

    // sigmoid, then top-K per class (descending; ties -> lower index), then top-K overall
    score_.resize(ncls * HW);
    idx_.resize(HW);
    cand_.resize(ncls * K);
    for (int64_t c = 0; c < ncls; ++c) {
        const float* h = plane(hm, c);
        float* s = score_.data() + c * HW;
        for (int64_t i = 0; i < HW; ++i) s[i] = 1.f / (1.f + std::exp(-h[i]));
        for (int64_t i = 0; i < HW; ++i) idx_[i] = (int32_t)i;
        std::partial_sort(idx_.begin(), idx_.begin() + K, idx_.end(), [&](int32_t a, int32_t q) {
            return s[a] > s[q] || (s[a] == s[q] && a < q);
        });
        for (int64_t k = 0; k < K; ++k) cand_[c * K + k] = (int32_t)(c * HW + idx_[k]);
    }
    auto cmp = [&](int32_t a, int32_t q) {
        return score_[a] > score_[q] || (score_[a] == score_[q] && a < q);
    };
    if ((int64_t)cand_.size() > K) std::partial_sort(cand_.begin(), cand_.begin() + K, cand_.end(), cmp);
    else std::sort(cand_.begin(), cand_.end(), cmp);

    const float osf = (float)cfg_.out_size_factor;
    const float vsx = (float)cfg_.voxel_size[0], vsy = (float)cfg_.voxel_size[1];
    const float pcx = (float)cfg_.pc_range_xy[0], pcy = (float)cfg_.pc_range_xy[1];
    float lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
        lo[a] = (float)cfg_.post_center_range[a];
        hi[a] = (float)cfg_.post_center_range[3 + a];
    }
    for (int64_t k = 0; k < K; ++k) {
        const int32_t g = cand_[k];
        const int64_t cls = g / HW, ind = g % HW;
        const float score = score_[g];
        const float row = (float)(ind / W), col = (float)(ind % W);
        Box3D bx;
        // x = (col + reg0) * osf * vs + pc, each step rounded in float32 like the torch reference
        bx.x = opaque(opaque(opaque(col + plane(t.reg, 0)[ind]) * osf) * vsx) + pcx;
        bx.y = opaque(opaque(opaque(row + plane(t.reg, 1)[ind]) * osf) * vsy) + pcy;
        bx.z = plane(t.height, 0)[ind];
        float* dims[3] = {&bx.dx, &bx.dy, &bx.dz};
        for (int a = 0; a < 3; ++a) {
            const float v = plane(t.dim, a)[ind];
            *dims[a] = cfg_.norm_bbox ? std::exp(v) : v;
        }
        bx.yaw = std::atan2(plane(t.rot, 0)[ind], plane(t.rot, 1)[ind]);
        if (t.vel.defined()) {
            bx.vx = plane(t.vel, 0)[ind];
            bx.vy = plane(t.vel, 1)[ind];
        }
        bx.score = score;
        bx.label = (int)cls;
        const float c3[3] = {bx.x, bx.y, bx.z};
        bool keep = score > cfg_.score_threshold;
        for (int a = 0; a < 3; ++a) keep = keep && c3[a] >= lo[a] && c3[a] <= hi[a];
        if (keep) out.push_back(bx);
    }
}

void BoxDecoder::decode(const std::vector<TaskHeadOutputs>& tasks, int b, std::vector<Box3D>& out) {
    P3D_CHECK(tasks.size() == cfg_.task_classes.size(), "decoder expects ", cfg_.task_classes.size(),
              " task outputs, got ", tasks.size());
    out.clear();
    int offset = 0;
    for (size_t t = 0; t < tasks.size(); ++t) {
        decode_task(tasks[t], (int)t, b, task_boxes_);
        const int n = (int)task_boxes_.size();
        nms_x_.resize(n);
        nms_y_.resize(n);
        nms_s_.resize(n);
        for (int i = 0; i < n; ++i) {
            nms_x_[i] = task_boxes_[i].x;
            nms_y_[i] = task_boxes_[i].y;
            nms_s_[i] = task_boxes_[i].score;
        }
        circle_nms(nms_x_.data(), nms_y_.data(), nms_s_.data(), n, cfg_.min_radius[t], cfg_.post_max_size, order_,
                   suppressed_, keep_);
        for (int32_t i : keep_) {
            Box3D bx = task_boxes_[i];
            bx.label += offset;
            bx.z = bx.z - opaque(bx.dz * 0.5f);  // gravity centre -> bottom centre
            out.push_back(bx);
        }
        offset += cfg_.task_classes[t];
    }
}

}  // namespace p3d
