#include "pro3d/models/bev/geometry.h"

#include <cmath>
#include <limits>

#include "engine/check.h"
#include "engine/parallel.h"

namespace p3d {

static std::array<double, 3> read3(const nlohmann::json& j, const char* key, const std::array<double, 3>& def,
                                   const std::string& where) {
    if (!j.contains(key)) return def;
    const auto& v = j[key];
    if (!v.is_array() || v.size() != 3) throw_input(where, ": '", key, "' must be an array of 3 numbers");
    std::array<double, 3> r;
    for (int i = 0; i < 3; ++i) {
        if (!v[i].is_number()) throw_input(where, ": '", key, "' must be an array of 3 numbers");
        r[i] = v[i].get<double>();
        if (!std::isfinite(r[i])) throw_input(where, ": '", key, "' has a non-finite value");
    }
    return r;
}

BevGridConfig BevGridConfig::from_json(const nlohmann::json& j, const std::string& where) {
    BevGridConfig g;
    if (!j.is_object()) throw_input(where, ": grid config must be a JSON object");
    g.x_bound = read3(j, "x_bound", g.x_bound, where);
    g.y_bound = read3(j, "y_bound", g.y_bound, where);
    g.z_bound = read3(j, "z_bound", g.z_bound, where);
    g.d_bound = read3(j, "d_bound", g.d_bound, where);
    if (j.contains("final_dim")) {
        const auto& v = j["final_dim"];
        if (!v.is_array() || v.size() != 2 || !v[0].is_number_integer() || !v[1].is_number_integer())
            throw_input(where, ": 'final_dim' must be [H, W] integers");
        g.final_h = v[0].get<int>();
        g.final_w = v[1].get<int>();
    }
    if (j.contains("downsample_factor")) {
        if (!j["downsample_factor"].is_number_integer()) throw_input(where, ": 'downsample_factor' must be an integer");
        g.downsample = j["downsample_factor"].get<int>();
    }
    g.validate(where);
    return g;
}

nlohmann::json BevGridConfig::to_json() const {
    return {{"x_bound", x_bound}, {"y_bound", y_bound}, {"z_bound", z_bound}, {"d_bound", d_bound},
            {"final_dim", {final_h, final_w}}, {"downsample_factor", downsample}};
}

void BevGridConfig::validate(const std::string& where) const {
    for (auto [name, b] : {std::pair{"x_bound", x_bound}, {"y_bound", y_bound}, {"z_bound", z_bound}})
        if (!(b[2] > 0) || !(b[1] > b[0])) throw_input(where, ": '", name, "' needs lo < hi and step > 0");
    if (nx() < 1 || ny() < 1 || nz() < 1 || (int64_t)nx() * ny() > (1 << 26))
        throw_input(where, ": BEV grid ", nx(), "x", ny(), "x", nz(), " is empty or too large");
    if (d_bound[2] < 1 || d_bound[2] != std::floor(d_bound[2]) || d_bound[2] > 4096)
        throw_input(where, ": 'd_bound' count must be an integer in [1, 4096]");
    if (!(d_bound[1] > d_bound[0])) throw_input(where, ": 'd_bound' needs dmin < dmax");
    if (downsample < 1 || final_h < downsample || final_w < downsample)
        throw_input(where, ": final_dim ", final_h, "x", final_w, " must be at least downsample_factor ", downsample);
    if ((int64_t)fh() * fw() * depth() > (int64_t)1 << 30) throw_input(where, ": frustum too large");
}

std::vector<float> height_bins(const BevGridConfig& g) {
    const int D = g.depth();
    std::vector<float> d(D);
    for (int k = 0; k < D; ++k)
        d[k] = (float)(g.d_bound[0] + (g.d_bound[1] - g.d_bound[0]) * std::pow((double)k / D, 1.5));
    return d;
}

static inline float opaque(float v) {
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
    asm volatile("" : "+x"(v));
#endif
    return v;
}

void linspace_f32(float start, float end, int64_t n, float* out) {
    if (n == 1) {
        out[0] = start;
        return;
    }
    // ATen linspace_kernel: step = (end - start) / (n - 1); the first half counts up from start,
    // the second half down from end; contiguous output goes through cpu_serial_kernel_vec, which
    // fills two 8-lane vectors at a time as arange(base, step) = base + k*step (k*step rounded,
    // then added), and the tail element by element. GCC fused the scalar a + b*c into an fma.
    const float step = (end - start) / (float)(n - 1);
    const int64_t half = n / 2;
    auto scalar = [&](int64_t i) {
        return i < half ? std::fma(step, (float)i, start) : std::fma(-step, (float)(n - 1 - i), end);
    };
    constexpr int64_t kLanes = 8;
    int64_t i = 0;
    for (; i + 2 * kLanes <= n; i += 2 * kLanes)
        for (int64_t c = i; c < i + 2 * kLanes; c += kLanes) {
            const float base = scalar(c);
            for (int64_t k = 0; k < kLanes; ++k) out[c + k] = base + opaque((float)k * step);
        }
    for (; i < n; ++i) out[i] = scalar(i);
}

Tensor create_frustum(const BevGridConfig& g) {
    const int D = g.depth(), H = g.fh(), W = g.fw();
    std::vector<float> d = height_bins(g);
    std::vector<float> us(W), vs(H);
    linspace_f32(0.f, (float)(g.final_w - 1), W, us.data());
    linspace_f32(0.f, (float)(g.final_h - 1), H, vs.data());
    Tensor f = Tensor::empty({D, H, W, 4});
    float* p = f.data();
    for (int k = 0; k < D; ++k)
        for (int i = 0; i < H; ++i)
            for (int j = 0; j < W; ++j, p += 4) {
                p[0] = us[j];
                p[1] = vs[i];
                p[2] = d[k];
                p[3] = 1.f;
            }
    return f;
}

template <class M>
static M round_f32(M m) {
    for (double& v : m) v = (double)(float)v;
    return m;
}

void compute_geometry(const CameraModel& cam, const Mat4& ida_in, const Mat4& bda_in, const BevGridConfig& g,
                      float* out) {
    const int D = g.depth(), H = g.fh(), W = g.fw();
    // The reference holds every matrix in float32; use those values, then exact (double) math.
    const Mat4 ida_inv = mat4_inverse(round_f32(ida_in));
    const Mat4 bda = round_f32(bda_in);
    const Mat3 Kinv = mat3_inverse(round_f32(cam.K));
    const Mat3 Rv = round_f32(cam.sensor2virtual);
    const Mat4 c2e = mat4_mul(bda, round_f32(cam.cam2lidar));
    const double href = (double)(float)cam.ref_height;
    std::vector<float> d = height_bins(g), us(W), vs(H);
    linspace_f32(0.f, (float)(g.final_w - 1), W, us.data());
    linspace_f32(0.f, (float)(g.final_h - 1), H, vs.data());
    parallel_for(D, [&](int64_t k) {
        float* o = out + k * (int64_t)H * W * 3;
        for (int i = 0; i < H; ++i)
            for (int j = 0; j < W; ++j, o += 3) {
                Vec3 f{us[j], vs[i], d[k]};
                Vec3 uvd = mat4_apply_point(ida_inv, f);
                Vec3 r = mat3_apply(Kinv, {uvd[0], uvd[1], 1.0});
                Vec3 q = mat3_apply(Rv, r);
                // lambda = (h_ref - d) / q_y; q_y == 0 (a ray parallel to the ground) -> inf/NaN
                double lam = (href - uvd[2]) / q[1];
                Vec3 pc{lam * r[0], lam * r[1], lam * r[2]};
                Vec3 pe = mat4_apply_point(c2e, pc);
                o[0] = (float)pe[0];
                o[1] = (float)pe[1];
                o[2] = (float)pe[2];
            }
    });
}

Vec3 lift_pixel(const CameraModel& cam, const Mat4& ida, const Mat4& bda, double u_aug, double v_aug, double d) {
    Vec3 uvd = mat4_apply_point(mat4_inverse(ida), {u_aug, v_aug, d});
    Vec3 r = mat3_apply(mat3_inverse(cam.K), {uvd[0], uvd[1], 1.0});
    Vec3 q = mat3_apply(cam.sensor2virtual, r);
    double lam = (cam.ref_height - uvd[2]) / q[1];
    return mat4_apply_point(mat4_mul(bda, cam.cam2lidar), {lam * r[0], lam * r[1], lam * r[2]});
}

std::array<float, 27> camera_mlp_input(const CameraModel& cam, const Mat4& ida, const Mat4& bda) {
    const Mat3& K = cam.K;
    const Mat4& s = cam.cam2lidar;
    std::array<double, 27> v = {K[0],    K[4],    K[2],    K[5],    ida[0],  ida[1],  ida[3],
                                ida[4],  ida[5],  ida[7],  bda[0],  bda[1],  bda[4],  bda[5],
                                bda[10], s[0],    s[1],    s[2],    s[3],    s[4],    s[5],
                                s[6],    s[7],    s[8],    s[9],    s[10],   s[11]};
    std::array<float, 27> f;
    for (int i = 0; i < 27; ++i) f[i] = (float)v[i];
    return f;
}

VoxelIndexer::VoxelIndexer(const BevGridConfig& g) {
    const std::array<double, 3>* b[3] = {&g.x_bound, &g.y_bound, &g.z_bound};
    const int nn[3] = {g.nx(), g.ny(), g.nz()};
    for (int a = 0; a < 3; ++a) {
        // buffers: voxel_size = Tensor(step), voxel_coord = Tensor(lo + step / 2) (double -> float)
        size[a] = (float)(*b[a])[2];
        float coord = (float)((*b[a])[0] + (*b[a])[2] / 2.0);
        lo[a] = coord - size[a] / 2.0f;  // float32 arithmetic, like the reference
        n[a] = nn[a];
    }
}

static inline int32_t trunc_index(float x, float lo, float size) {
    float t = (x - lo) / size;
    // .int() truncates toward zero; non-finite or huge values are out of range (-1 marks "drop")
    if (!(t > -2147483520.f && t < 2147483520.f)) return std::numeric_limits<int32_t>::min();
    return (int32_t)t;
}

int32_t VoxelIndexer::operator()(const float* p) const {
    int32_t ix = trunc_index(p[0], lo[0], size[0]);
    int32_t iy = trunc_index(p[1], lo[1], size[1]);
    int32_t iz = trunc_index(p[2], lo[2], size[2]);
    if (ix < 0 || ix >= n[0] || iy < 0 || iy >= n[1] || iz < 0 || iz >= n[2]) return -1;
    return iy * n[0] + ix;
}

void VoxelIndexer::ids(const float* xyz, int64_t npts, int32_t* out) const {
    for (int64_t i = 0; i < npts; ++i)
        for (int a = 0; a < 3; ++a) out[i * 3 + a] = trunc_index(xyz[i * 3 + a], lo[a], size[a]);
}

}  // namespace p3d
