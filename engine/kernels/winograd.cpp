// Winograd F(4x4, 3x3). Per job (a block of T output tiles x a block of output channels):
//   1. input transform: V[xi][ci][t] = (B^T d_{ci,t} B)[xi], written straight into micro-kernel B
//      panels (tiles are the vector lanes: each 6x6 patch is gathered once, then transformed with
//      Vec arithmetic over W tiles at a time);
//   2. 36 GEMMs on the shared micro-kernel: M[xi][co][t] = sum_ci U[xi][co][ci] V[xi][ci][t];
//   3. output transform Y = A^T M A (+bias, +residual, act) scattered into the NCHW output.
#include "engine/kernels/winograd.h"

#include <cstring>

#include "engine/check.h"
#include "engine/parallel.h"

// GCC 12 false positive on _mm512_undefined_ps inside max_ps (inlined into the kernels).
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"

namespace p3d {

bool winograd_qualifies(const Conv2dGeom& g) {
    return g.kh == 3 && g.kw == 3 && g.sh == 1 && g.sw == 1 && g.dh == 1 && g.dw == 1 && g.groups == 1;
}

bool winograd_pays(const Conv2dShape& s) {
    // Measured (bench_layers, docs/perf.md): the transforms cost ~O(cin + cout) per tile against
    // the GEMM's 36*cin*cout/16 saved FMAs, so thin convs and tiny maps stay on the direct path.
    return winograd_pays_channels(s.g) && (int64_t)s.oh() * s.ow() >= 64;
}

bool winograd_pays_channels(const Conv2dGeom& g) { return g.cin >= 32 && g.cout >= 32; }

Tensor winograd_pack(const Conv2dGeom& g, const float* w, KernelIsa isa) {
    P3D_CHECK(winograd_qualifies(g), "winograd: geometry does not qualify");
    static const double G[6][3] = {{1.0 / 4, 0, 0},           {-1.0 / 6, -1.0 / 6, -1.0 / 6},
                                   {-1.0 / 6, 1.0 / 6, -1.0 / 6}, {1.0 / 24, 1.0 / 12, 1.0 / 6},
                                   {1.0 / 24, -1.0 / 12, 1.0 / 6}, {0, 0, 1}};
    Tensor out;
    gk::dispatch(resolve_isa(isa), [&]<class V>() {
        constexpr int MR = gk::Cfg<V>::MR;
        const int64_t npan = (g.cout + MR - 1) / MR, K = g.cin;
        out = Tensor::zeros({36, npan, K, MR});
        float* d = out.data();
        for (int co = 0; co < g.cout; ++co)
            for (int ci = 0; ci < g.cin; ++ci) {
                const float* k = w + ((int64_t)co * g.cin + ci) * 9;
                double t[6][3];  // G g
                for (int i = 0; i < 6; ++i)
                    for (int j = 0; j < 3; ++j)
                        t[i][j] = G[i][0] * k[0 * 3 + j] + G[i][1] * k[1 * 3 + j] + G[i][2] * k[2 * 3 + j];
                for (int i = 0; i < 6; ++i)
                    for (int j = 0; j < 6; ++j) {
                        const double u = t[i][0] * G[j][0] + t[i][1] * G[j][1] + t[i][2] * G[j][2];
                        d[(((int64_t)(i * 6 + j) * npan + co / MR) * K + ci) * MR + co % MR] = (float)u;
                    }
            }
    });
    return out;
}

// B^T applied along one axis of 6 values (in place on vectors).
template <class V>
static inline void bt6(const V* d, V* o) {
    const V c4 = V::set1(4.f), c5 = V::set1(5.f), c2 = V::set1(2.f);
    o[0] = fma(c4, d[0], d[4]) - c5 * d[2];
    o[1] = (d[3] + d[4]) - c4 * (d[1] + d[2]);
    o[2] = fma(c4, d[1] - d[2], d[4] - d[3]);
    o[3] = fma(c2, d[3] - d[1], d[4] - d[2]);
    o[4] = fma(c2, d[1] - d[3], d[4] - d[2]);
    o[5] = fma(c4, d[1], d[5]) - c5 * d[3];
}

// A^T applied along one axis of 6 values -> 4.
template <class V>
static inline void at6(const V* m, V* o) {
    const V c2 = V::set1(2.f), c4 = V::set1(4.f), c8 = V::set1(8.f);
    const V s12 = m[1] + m[2], d12 = m[1] - m[2], s34 = m[3] + m[4], d34 = m[3] - m[4];
    o[0] = m[0] + s12 + s34;
    o[1] = fma(c2, d34, d12);
    o[2] = fma(c4, s34, s12);
    o[3] = fma(c8, d34, d12) + m[5];
}

template <class V>
static void wino_run(const Conv2dShape& s, const float* x, const PackedConv& w, const float* bias,
                     const float* residual, Act act, float* y, Arena& scratch) {
    constexpr int MR = gk::Cfg<V>::MR, NR = gk::Cfg<V>::NV * V::W, W = V::W;
    const Conv2dGeom& g = s.g;
    const int H = s.h, Wd = s.w, OH = s.oh(), OW = s.ow(), TH = (OH + 3) / 4, TW = (OW + 3) / 4;
    const int64_t cin = g.cin, cout = g.cout, HW = (int64_t)H * Wd, OHW = (int64_t)OH * OW;
    const int64_t tiles = (int64_t)s.n * TH * TW, npan = (cout + MR - 1) / MR;
    // Job grid: T tiles (multiple of NR) x mb output channels, enough jobs for every thread.
    const int64_t want = 4 * (int64_t)num_threads();
    int64_t T = NR * 2, mb = npan * MR;
    if (tiles <= NR) T = NR;
    auto jobs = [&] { return ((tiles + T - 1) / T) * ((cout + mb - 1) / mb); };
    if (jobs() < want) T = NR;
    while (jobs() < want && mb > MR) mb = std::max<int64_t>(MR, (mb / 2 + MR - 1) / MR * MR);
    const int64_t jt = (tiles + T - 1) / T, jm = (cout + mb - 1) / mb;
    const int kcb = gk::kblock(cin);
    // Per thread: V [36][T*cin] (k-blocked panel layout), M [36][mb][T], gather buffer [36][W].
    const int64_t vfl = 36 * T * cin, mfl = 36 * mb * T, per = vfl + mfl + 36 * W + 16;
    const int64_t nt = num_threads();
    Tensor scr = scratch.alloc({nt * per});
    float* scr0 = scr.data();
    const float* U = w.wino.data();
    parallel_for_dynamic(jt * jm, [&](int64_t job) {
        const int64_t t0 = (job / jm) * T, c0 = (job % jm) * mb;
        const int nt_ = (int)std::min<int64_t>(T, tiles - t0);
        const int64_t c1 = std::min<int64_t>(cout, c0 + mb);
        float* Vb = scr0 + thread_index() * per;
        float* Mb = Vb + vfl;
        float* gb = Mb + mfl;
        // 1. input transform, W tiles at a time; padding tiles (>= nt_) become zeros.
        for (int64_t ci = 0; ci < cin; ++ci) {
            const int64_t k0 = ci / kcb * kcb, kc = std::min<int64_t>(kcb, cin - k0);
            for (int tw0 = 0; tw0 < T; tw0 += W) {
                for (int l = 0; l < W; ++l) {
                    const int64_t t = t0 + tw0 + l;
                    if (tw0 + l >= nt_) {
                        for (int e = 0; e < 36; ++e) gb[e * W + l] = 0.f;
                        continue;
                    }
                    const int n = (int)(t / (TH * TW)), r = (int)(t % (TH * TW));
                    const int ih0 = (r / TW) * 4 - g.ph, iw0 = (r % TW) * 4 - g.pw;
                    const float* xc = x + ((int64_t)n * cin + ci) * HW;
                    for (int i = 0; i < 6; ++i) {
                        const int ih = ih0 + i;
                        const bool rowok = ih >= 0 && ih < H;
                        for (int j = 0; j < 6; ++j) {
                            const int iw = iw0 + j;
                            gb[(i * 6 + j) * W + l] = rowok && iw >= 0 && iw < Wd ? xc[(int64_t)ih * Wd + iw] : 0.f;
                        }
                    }
                }
                V d[6][6], t1[6][6];
                for (int e = 0; e < 36; ++e) d[e / 6][e % 6] = V::load(gb + e * W);
                for (int j = 0; j < 6; ++j) {  // columns: B^T d
                    V col[6], o[6];
                    for (int i = 0; i < 6; ++i) col[i] = d[i][j];
                    bt6(col, o);
                    for (int i = 0; i < 6; ++i) t1[i][j] = o[i];
                }
                const int p = tw0 / NR, lane = tw0 % NR;
                for (int i = 0; i < 6; ++i) {  // rows: (B^T d) B
                    V o[6];
                    bt6(t1[i], o);
                    for (int j = 0; j < 6; ++j) {
                        float* dst = Vb + (i * 6 + j) * T * cin + k0 * T + ((int64_t)p * kc + (ci - k0)) * NR + lane;
                        o[j].store(dst);
                    }
                }
            }
        }
        // 2. 36 GEMMs: M[xi][c0:c1][0:T] (ldc T), all of cin per tile, fixed k order.
        gk::Epi e0;
        for (int xi = 0; xi < 36; ++xi) {
            const float* Ux = U + (int64_t)xi * npan * cin * MR;
            const float* Vx = Vb + (int64_t)xi * T * cin;
            float* Mx = Mb + (int64_t)xi * mb * T - c0 * T;
            auto get_a = [&](int64_t m, int, int64_t k0, int, float*) { return Ux + ((m / MR) * cin + k0) * MR; };
            auto get_b = [&](int64_t n, int, int64_t k0, int kc, float*) { return Vx + k0 * T + (n / NR) * kc * NR; };
            gk::macro_tile<V>(c0, c1, 0, T, cin, get_a, get_b, Mx, T, e0, nullptr, nullptr);
        }
        // 3. output transform, W tiles at a time, then scatter with bounds.
        for (int64_t co = c0; co < c1; ++co) {
            for (int tw0 = 0; tw0 < nt_; tw0 += W) {
                V m[6][6], t1[4][6], o[4][4];
                for (int e = 0; e < 36; ++e) m[e / 6][e % 6] = V::load(Mb + ((int64_t)e * mb + (co - c0)) * T + tw0);
                for (int j = 0; j < 6; ++j) {
                    V col[6], r4[4];
                    for (int i = 0; i < 6; ++i) col[i] = m[i][j];
                    at6(col, r4);
                    for (int i = 0; i < 4; ++i) t1[i][j] = r4[i];
                }
                for (int i = 0; i < 4; ++i) at6(t1[i], o[i]);
                alignas(64) float ob[16][W];
                for (int e = 0; e < 16; ++e) o[e / 4][e % 4].store(ob[e]);
                const float bv = bias ? bias[co] : 0.f;
                for (int l = 0; l < W && tw0 + l < nt_; ++l) {
                    const int64_t t = t0 + tw0 + l;
                    const int n = (int)(t / (TH * TW)), r = (int)(t % (TH * TW));
                    const int oh0 = (r / TW) * 4, ow0 = (r % TW) * 4;
                    const int64_t base = ((int64_t)n * cout + co) * OHW;
                    for (int i = 0; i < 4 && oh0 + i < OH; ++i)
                        for (int j = 0; j < 4 && ow0 + j < OW; ++j) {
                            const int64_t idx = base + (int64_t)(oh0 + i) * OW + ow0 + j;
                            float v = ob[i * 4 + j][l] + bv;
                            if (residual) v += residual[idx];
                            y[idx] = apply_act(v, act);
                        }
                }
            }
        }
    });
}

void conv2d_winograd_f43(const Conv2dShape& s, const float* x, const PackedConv& w, const float* bias,
                         const float* residual, Act act, float* y, Arena& scratch) {
    P3D_CHECK(w.wino.defined() && winograd_qualifies(s.g), "winograd: weights not packed for it");
    gk::dispatch(w.isa, [&]<class V>() { wino_run<V>(s, x, w, bias, residual, act, y, scratch); });
}

}  // namespace p3d
