// Winograd F(TM x TM, 3x3), TM = 4 or 6 (N = TM + 2, NN = N^2). Per job (a block of T output
// tiles x a block of output channels):
//   1. input transform: V[xi][ci][t] = (B^T d_{ci,t} B)[xi], written straight into micro-kernel B
//      panels (tiles are the vector lanes: W side-by-side tiles load their NxN patches from N
//      contiguous input rows and deinterleave them, other groups gather; then Vec arithmetic);
//   2. NN GEMMs on the shared micro-kernel: M[xi][co][t] = sum_ci U[xi][co][ci] V[xi][ci][t];
//   3. output transform Y = A^T M A, transposed back to pixel order, +bias, +residual, act, stored
//      as vector runs of output pixels (scalar at ragged edges and for dilated tiles).

#include "engine/kernels/winograd.h"

#include <algorithm>
#include <cstring>
#include <numeric>

#include "engine/check.h"
#include "engine/kernels/winograd_simd.h"
#include "engine/parallel.h"

namespace p3d {

bool winograd_qualifies(const Conv2dGeom& g) {
    return g.kh == 3 && g.kw == 3 && g.sh == 1 && g.sw == 1 && g.dh == g.dw && g.dh >= 1 && g.groups == 1;
}

bool winograd_pays(const Conv2dShape& s, int tile) {
    // Measured (bench_layers, docs/perf.md): the transforms cost ~O(cin + cout) per tile against
    // the GEMM's saved FMAs, so thin convs and tiny maps stay on the direct path.
    // Dilated: a tile holds TMxTM outputs of one phase, so sparse phases leave tiles part empty; it
    // pays down to ~6/16 of a tile filled (F(4x4) on ASPP's dilations 6-18 on 54x96: 0.57-0.75x
    // the direct time; dilation 40 there, 3 per tile: 1.55x).
    const int64_t d = s.g.dh, th = ((s.oh() + d - 1) / d + tile - 1) / tile, tw = ((s.ow() + d - 1) / d + tile - 1) / tile;
    const int64_t ohw = (int64_t)s.oh() * s.ow();
    return winograd_pays_channels(s.g) && ohw >= 64 && 16 * ohw >= 6 * d * d * th * tw * tile * tile;
}

int winograd_choose_tile(const Conv2dGeom& g) {
    // F(6x6, 3x3): 64 GEMM columns per 36 outputs instead of 36 per 16 (0.79x the multiplies and
    // transform traffic), but U is (8/6)^2 = 1.78x larger. Measured (2 threads, ResNet-101 shapes,
    // docs/perf.md): 0.70-0.90x the F(4x4) time from 64 to 256 channels, per-call U or stored;
    // at 512x512 channels U is 67 MB and its per-call build loses (27x48: 1.24x), so F(4x4) there.
    // Dilated convs keep F(4x4): a phase's 6x6 tiles would be emptier still.
    return g.dh == 1 && (int64_t)g.cin * g.cout <= 256 * 512 ? 6 : 4;
}

bool winograd_pays_channels(const Conv2dGeom& g) { return g.cin >= 32 && g.cout >= 32; }

// Floats between U's 36 per-xi slices: the panels plus one cache line, so the 36 stores that
// build_u issues per (panel, channel) do not share one cache set (slices of npan*cin*MR floats
// are a multiple of 4 KiB whenever npan*cin is a multiple of 512, as at 512 channels: 2x slower).
static int64_t u_slice(int64_t npan, int64_t cin, int MR) { return npan * cin * MR + 16; }

// Transform constants of F(TM x TM, 3x3), TM = 4 (points 0, +-1, +-2) or 6 (0, +-1, +-2, +-1/2).
template <int TM>
struct WinoTile;
template <>
struct WinoTile<4> {
    static constexpr int N = 6;
    static constexpr float G[6][3] = {{1.f / 4, 0, 0},           {-1.f / 6, -1.f / 6, -1.f / 6},
                                      {-1.f / 6, 1.f / 6, -1.f / 6}, {1.f / 24, 1.f / 12, 1.f / 6},
                                      {1.f / 24, -1.f / 12, 1.f / 6}, {0, 0, 1}};
};
template <>
struct WinoTile<6> {
    static constexpr int N = 8;
    static constexpr float G[8][3] = {{1, 0, 0},
                                      {-2.f / 9, -2.f / 9, -2.f / 9},
                                      {-2.f / 9, 2.f / 9, -2.f / 9},
                                      {1.f / 90, 1.f / 45, 2.f / 45},
                                      {1.f / 90, -1.f / 45, 2.f / 45},
                                      {32.f / 45, 16.f / 45, 8.f / 45},
                                      {32.f / 45, -16.f / 45, 8.f / 45},
                                      {0, 0, 1}};
};

template <class V, int TM>
static void build_u(const PackedConv& w, float* u) {
    constexpr int MR = gk::Cfg<V>::MR, W = V::W, N = WinoTile<TM>::N, NN = N * N;
    // Channels transformed per staged group: CB * MR floats are whole vectors (AVX-512 8 x 14,
    // AVX2 4 x 6), so each group goes out to its NN slices in aligned streamed stores. U is far
    // larger than the caches (16.7 MB at 256x256 channels, built per call) and is next read by
    // the GEMMs from memory anyway: streaming skips the read-for-ownership of every line (per
    // call: layer3 0.93x, layer4 0.95x the conv's time, measured in-process).
    constexpr int CB = W / std::gcd(MR, W);
    // U[i*N+j] = sum_{a,b} G[i][a] g[a][b] G[j][b], lanes = output channels.
    constexpr auto& G = WinoTile<TM>::G;
    const int64_t cin = w.g.cin, npan = (w.g.cout + MR - 1) / MR, xs = u_slice(npan, cin, MR);
    const float* src = w.packed.data();  // [npan][cin*9][MR]
    for (int xi = 0; xi < NN; ++xi) std::fill(u + xi * xs + npan * cin * MR, u + (xi + 1) * xs, 0.f);  // the gaps
    const bool aligned = cin % CB == 0 && xs % W == 0 && reinterpret_cast<uintptr_t>(u) % (W * sizeof(float)) == 0;
    parallel_for(npan, [&](int64_t p) {
        alignas(64) float st[NN][CB * MR];  // one group: [xi][channel][lane]
        for (int64_t c0 = 0; c0 < cin; c0 += CB) {
            const int cb = (int)std::min<int64_t>(CB, cin - c0);
            for (int cc = 0; cc < cb; ++cc) {
                const float* g = src + (p * cin * 9 + (c0 + cc) * 9) * MR;  // [tap = a*3 + b][MR]
                for (int l0 = 0; l0 < MR; l0 += W) {
                    const int n = std::min(W, MR - l0);
                    V gv[9], t[N][3];
                    for (int k = 0; k < 9; ++k) gv[k] = n == W ? V::load(g + k * MR + l0) : V::load_n(g + k * MR + l0, n);
                    for (int i = 0; i < N; ++i)
                        for (int b = 0; b < 3; ++b)
                            t[i][b] = V::set1(G[i][0]) * gv[b] + V::set1(G[i][1]) * gv[3 + b] + V::set1(G[i][2]) * gv[6 + b];
                    for (int i = 0; i < N; ++i)
                        for (int j = 0; j < N; ++j) {
                            const V r = t[i][0] * V::set1(G[j][0]) + t[i][1] * V::set1(G[j][1]) + t[i][2] * V::set1(G[j][2]);
                            float* o = st[i * N + j] + cc * MR + l0;
                            if (n == W)
                                r.store(o);
                            else
                                r.store_n(o, n);
                        }
                }
            }
            float* d = u + (p * cin + c0) * MR;
            if (aligned) {  // cb == CB
                for (int xi = 0; xi < NN; ++xi)
                    for (int v = 0; v < CB * MR; v += W) V::load(st[xi] + v).stream(d + xi * xs + v);
            } else {
                for (int xi = 0; xi < NN; ++xi) std::memcpy(d + xi * xs, st[xi], sizeof(float) * cb * MR);
            }
        }
        simd::stream_fence();  // before the region's barrier: the GEMMs of other threads read U next
    });
}

int64_t winograd_u_floats(const PackedConv& w) {
    int64_t n = 0;
    const int N = w.wino_tile + 2;
    gk::dispatch(w.isa, [&]<class V>() {
        constexpr int MR = gk::Cfg<V>::MR;
        n = N * N * u_slice((w.g.cout + MR - 1) / MR, w.g.cin, MR);
    });
    return n;
}

void winograd_build_u(const PackedConv& w, float* u) {
    P3D_CHECK(winograd_qualifies(w.g) && w.packed.defined(), "winograd: no direct panels to derive U from");
    gk::dispatch(w.isa, [&]<class V>() {
        if (w.wino_tile == 6)
            build_u<V, 6>(w, u);
        else
            build_u<V, 4>(w, u);
    });
}

Tensor winograd_pack(const PackedConv& w) {
    Tensor out = Tensor::empty({winograd_u_floats(w)});
    winograd_build_u(w, out.data());
    return out;
}

// B^T of F(4x4, 3x3) applied along one axis of 6 values.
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

// A^T of F(4x4, 3x3) applied along one axis of 6 values -> 4.
template <class V>
static inline void at6(const V* m, V* o) {
    const V c2 = V::set1(2.f), c4 = V::set1(4.f), c8 = V::set1(8.f);
    const V s12 = m[1] + m[2], d12 = m[1] - m[2], s34 = m[3] + m[4], d34 = m[3] - m[4];
    o[0] = m[0] + s12 + s34;
    o[1] = fma(c2, d34, d12);
    o[2] = fma(c4, s34, s12);
    o[3] = fma(c8, d34, d12) + m[5];
}

// B^T of F(6x6, 3x3) along one axis of 8 values: rows (1, 0, -21/4, 0, 21/4, 0, -1, 0),
// (0, +-1, 1, -+17/4, -17/4, +-1, 1, 0), (0, +-1/2, 1/4, -+5/2, -5/4, +-2, 1, 0),
// (0, +-2, 4, -+5/2, -5, +-1/2, 1, 0), (0, -1, 0, 21/4, 0, -21/4, 0, 1).
template <class V>
static inline void bt8(const V* d, V* o) {
    const V c525 = V::set1(5.25f), m425 = V::set1(-4.25f), c025 = V::set1(0.25f), m125 = V::set1(-1.25f),
            c05 = V::set1(0.5f), m25 = V::set1(-2.5f), c2 = V::set1(2.f), c4 = V::set1(4.f);
    o[0] = fma(c525, d[4] - d[2], d[0] - d[6]);
    o[7] = fma(c525, d[3] - d[5], d[7] - d[1]);
    const V t1 = fma(m425, d[4], d[2] + d[6]), t2 = fma(m425, d[3], d[1] + d[5]);
    o[1] = t1 + t2;
    o[2] = t1 - t2;
    const V t3 = fma(m125, d[4], fma(c025, d[2], d[6])), t4 = fma(c2, d[5], fma(m25, d[3], c05 * d[1]));
    o[3] = t3 + t4;
    o[4] = t3 - t4;
    const V t5 = fma(c4, fma(m125, d[4], d[2]), d[6]), t6 = fma(c05, d[5], fma(m25, d[3], c2 * d[1]));
    o[5] = t5 + t6;
    o[6] = t5 - t6;
}

// A^T of F(6x6, 3x3) along one axis of 8 values -> 6: row i = (i==0, 1, (-1)^i, 2^i, (-2)^i,
// 2^-i, (-1/2)^i, i==5).
template <class V>
static inline void at8(const V* m, V* o) {
    const V s12 = m[1] + m[2], d12 = m[1] - m[2], s34 = m[3] + m[4], d34 = m[3] - m[4], s56 = m[5] + m[6],
            d56 = m[5] - m[6];
    o[0] = m[0] + s12 + s34 + s56;
    o[1] = fma(V::set1(0.5f), d56, fma(V::set1(2.f), d34, d12));
    o[2] = fma(V::set1(0.25f), s56, fma(V::set1(4.f), s34, s12));
    o[3] = fma(V::set1(0.125f), d56, fma(V::set1(8.f), d34, d12));
    o[4] = fma(V::set1(0.0625f), s56, fma(V::set1(16.f), s34, s12));
    o[5] = fma(V::set1(0.03125f), d56, fma(V::set1(32.f), d34, d12)) + m[7];
}

template <int TM, class V>
static inline void bt(const V* d, V* o) {
    if constexpr (TM == 4)
        bt6(d, o);
    else
        bt8(d, o);
}
template <int TM, class V>
static inline void at(const V* m, V* o) {
    if constexpr (TM == 4)
        at6(m, o);
    else
        at8(m, o);
}

template <class V, int TM>
static void wino_run(const Conv2dShape& s, const float* x, const PackedConv& w, const float* U, const float* bias,
                     const float* residual, Act act, float* y, Arena& scratch) {
    constexpr int MR = gk::Cfg<V>::MR, NR = gk::Cfg<V>::NV * V::W, W = V::W, N = TM + 2, NN = N * N;
    const Conv2dGeom& g = s.g;
    // Dilation D: output pixel (oh, ow) reads input (oh - ph + D*ki, ow - pw + D*kj), so the outputs
    // of one phase (oh % D, ow % D) form an undilated 3x3 conv over the input samples D apart.
    // Tiles are TMxTM outputs of one phase (D apart), fed by NxN input samples D apart; every phase
    // gets TH x TW tiles of the largest phase plane (outputs past the map are never stored).
    const int D = g.dh, H = s.h, Wd = s.w, OH = s.oh(), OW = s.ow();
    const int TH = ((OH + D - 1) / D + TM - 1) / TM, TW = ((OW + D - 1) / D + TM - 1) / TM;
    const int64_t cin = g.cin, cout = g.cout, HW = (int64_t)H * Wd, OHW = (int64_t)OH * OW;
    const int64_t ptiles = (int64_t)D * D * TH * TW;  // tiles per image
    const int64_t tiles = (int64_t)s.n * ptiles, npan = (cout + MR - 1) / MR;
    // tile t -> image n and its first output pixel (oh0, ow0); tile pixel (a, b) is at
    // (oh0 + D*a, ow0 + D*b)
    auto tile_at = [&](int64_t t, int& n, int& oh0, int& ow0) {
        n = (int)(t / ptiles);
        const int64_t r = t % ptiles, ph = r / (TH * TW), q = r % (TH * TW);
        oh0 = (int)(ph / D) + TM * D * (int)(q / TW);
        ow0 = (int)(ph % D) + TM * D * (int)(q % TW);
    };
    // Job grid: jt balanced tile ranges (at most T tiles, T a multiple of NR) x jm balanced ranges
    // of output-channel panels. A job transforms its tiles' input once and streams U for its
    // channels once (measured trade-offs, docs/perf.md):
    //  - all channels per job where the tiles balance: T minimises the per-thread makespan,
    //    rounds x (GEMM columns + ~8 tiles of per-job overhead), with T <= 128 on large maps and
    //    T <= 256 when there are at most 256 tiles per thread (54x96 maps: one job per thread,
    //    0.80-0.85x the time of four channel-split jobs at 256 channels, 0.90-0.92x at 512);
    //  - a U over 16 MB (from DRAM) whose tiles do not balance (makespan > 1.25x the ideal, e.g.
    //    the 84 tiles of a 27x48 map): few tile ranges of up to 256 tiles, channels split until
    //    there are 2 jobs per thread (each split repeats the cheaper input transform).
    // Dynamic scheduling; every output's sums are fixed: bit-identical for any thread count.
    const int64_t nthr = num_threads();
    int64_t jt = 1, jm = 1, T = NR, best = INT64_MAX;
    const int64_t tmax = tiles <= 256 * nthr ? 256 : 128;
    for (int64_t tc = NR; tc <= tmax; tc += NR) {
        // a job's GEMMs run its tiles rounded up to W (a last panel of <= W columns runs the
        // one-vector kernel at about half the cost); V holds whole panels (T a multiple of NR)
        const int64_t j = (tiles + tc - 1) / tc, per_job = (tiles + j - 1) / j;
        const int64_t cost = (j + nthr - 1) / nthr * ((per_job + W - 1) / W * W + 8);
        if (cost < best) best = cost, jt = j, T = (per_job + NR - 1) / NR * NR;
        if (j == 1) break;
    }
    const int64_t ideal = (tiles + nthr - 1) / nthr + 8;
    if (NN * cout * cin * 4 > (16 << 20) && 4 * best > 5 * ideal) {
        jt = (tiles + 255) / 256;
        T = ((tiles + jt - 1) / jt + NR - 1) / NR * NR;
        while (jt * jm < 2 * nthr && npan / (jm * 2) >= 4) jm *= 2;
        while (jt * jm < 2 * nthr && T > NR) {
            ++jt;
            T = ((tiles + jt - 1) / jt + NR - 1) / NR * NR;
        }
    }
    // Tail sharing: where each thread's one job would end in a one-vector panel only
    // partly filled (e.g. 72 = 2 x 32 + 8 tiles of a 54x96 map, F(6x6), 2 threads; that panel
    // costs ~2/3 of a full one), job j instead takes mt tiles (whole panels) with all channels
    // plus every tail tile [nthr*mt, tiles) for its 1/nthr of the channels, right after them on
    // the same hot U slice: the tail's GEMMs run filled panels, U is still streamed once per job,
    // and only the tail's input transform is repeated in each job.
    int64_t mt = 0, tl = 0;
    if (nthr > 1 && jt == nthr && jm == 1) {
        const int64_t m = tiles / nthr / NR * NR, t = tiles - nthr * m;
        if (m >= NR && t > 0 && t <= nthr * W) mt = m, tl = t, T = mt + (tl + NR - 1) / NR * NR;
    }
    const int kcb = gk::kblock(cin);
    // Per thread: V [NN][T*cin] (k-blocked panel layout), M [NN][mb][T], per-group gather
    // offsets [T], lane masks [T/W][2N] and row runs [T/W][2].
    // The NN per-xi slices are padded by 48 floats (192 B) so the transforms' 36 loads/stores
    // per tile group do not all fall into one cache set (slice sizes are multiples of 4 KiB).
    const int64_t mb = (npan + jm - 1) / jm * MR;  // the widest channel range
    const int64_t vxs = T * cin + 48, mxs = mb * T + 48;
    const int64_t ng = T / W, runfl = (ng * 2 * (int64_t)sizeof(WinoRun) + ng * 4 + 3) / 4;
    const int64_t vfl = NN * vxs, mfl = NN * mxs, per = (vfl + mfl + T + 2 * N * ng + runfl + 16 + 15) / 16 * 16;
    Tensor scr = scratch.alloc({nthr * per});
    float* scr0 = scr.data();
    const bool idx32 = (int64_t)s.n * cin * HW < (int64_t(1) << 31);
    parallel_for_dynamic(jt * jm, [&](int64_t job) {
        const int64_t ti = job / jm, mi = job % jm;
        const int64_t t0 = mt ? job * mt : ti * tiles / jt, c0 = mt ? 0 : mi * npan / jm * MR;
        const int nt_ = (int)(mt ? mt + tl : (ti + 1) * tiles / jt - t0);
        const int64_t c1 = mt ? cout : std::min<int64_t>(cout, (mi + 1) * npan / jm * MR);
        // the job's tile i (lanes past mt: the shared tail) and the channels that run the tail
        auto tile_of = [&](int64_t i) { return mt && i >= mt ? nthr * mt + (i - mt) : t0 + i; };
        const int64_t q0 = mt ? job * npan / nthr * MR : 0, q1 = mt ? std::min<int64_t>(cout, (job + 1) * npan / nthr * MR) : 0;
        const int ntp = (nt_ + W - 1) / W * W;  // columns the GEMMs run (the last job is short)
        // V columns the kernels read: ntp, unless the last panel is wider than one vector (then the
        // full-width kernel reads the whole panel; only the scalar build, W = 1 < NR = 4)
        const int ntv = ntp % NR <= W ? ntp : (ntp + NR - 1) / NR * NR;
        float* Vb = scr0 + thread_index() * per;
        float* Mb = Vb + vfl;
        int32_t* offs = reinterpret_cast<int32_t*>(Mb + mfl);
        uint32_t* masks = reinterpret_cast<uint32_t*>(offs + T);  // [group][rows 0..N-1, cols 0..N-1]
        int32_t* nruns = reinterpret_cast<int32_t*>(masks + 2 * N * ng);  // per group: 1 or 2 runs, 0 = gather
        WinoRun* runs = reinterpret_cast<WinoRun*>(nruns + ng + (ng & 1));  // [group][2]
        // Lane geometry, shared by every input channel: tile -> offset of its top-left input
        // pixel (may be negative: padding) and which of its N rows / N columns exist.
        for (int tw0 = 0; tw0 < T; tw0 += W) {
            uint32_t* m = masks + (tw0 / W) * 2 * N;
            for (int e = 0; e < 2 * N; ++e) m[e] = 0;
            for (int l = 0; l < W; ++l) {
                offs[tw0 + l] = 0;
                if (tw0 + l >= nt_) continue;  // padding lane: all masks off -> zeros
                int n, oh0, ow0;
                tile_at(tile_of(tw0 + l), n, oh0, ow0);
                const int ih0 = oh0 - g.ph, iw0 = ow0 - g.pw;
                offs[tw0 + l] = idx32 ? (int32_t)((int64_t)n * cin * HW + (int64_t)ih0 * Wd + iw0) : 0;
                for (int i = 0; i < N; ++i) {
                    if (ih0 + D * i >= 0 && ih0 + D * i < H) m[i] |= 1u << l;
                    if (iw0 + D * i >= 0 && iw0 + D * i < Wd) m[N + i] |= 1u << l;
                }
            }
        }
        // Runs of side-by-side tiles per group (vector row loads instead of gathers; undilated only).
        for (int gi = 0; gi < ng; ++gi) {
            if (D > 1 || !wino_row_loads<TM, V>()) {
                nruns[gi] = 0;
                continue;
            }
            int cnt = 0;
            const int lend = std::min(W, nt_ - gi * W);
            for (int l = 0; l < lend && cnt <= 2;) {
                int n, oh0, ow0;
                tile_at(tile_of(gi * W + l), n, oh0, ow0);
                const int len = std::min(lend - l, TW - ow0 / TM);
                if (cnt < 2) {
                    WinoRun& u = runs[gi * 2 + cnt];
                    const int ih0 = oh0 - g.ph, iw0 = ow0 - g.pw;
                    u.a0 = l, u.a1 = l + len, u.ih0 = ih0;
                    u.off = (int64_t)n * cin * HW + (int64_t)ih0 * Wd + iw0 - TM * l;
                    u.lo = std::max(TM * l, TM * l - iw0);
                    u.hi = std::min(TM * (l + len) + 2, TM * l + Wd - iw0);
                }
                ++cnt;
                l += len;
            }
            nruns[gi] = cnt <= 2 ? cnt : 0;
        }
        // 1. input transform, W tiles at a time (masked gathers; padding reads as zero).
        for (int64_t ci = 0; ci < cin; ++ci) {
            const int64_t k0 = ci / kcb * kcb, kc = std::min<int64_t>(kcb, cin - k0);
            const float* xc = x + ci * HW;
            for (int tw0 = 0; tw0 < ntv; tw0 += W) {
                const uint32_t* m = masks + (tw0 / W) * 2 * N;
                V d[N][N], t1[N][N];
                const int nr = nruns[tw0 / W];
                if (nr > 0) {
                    const WinoRun* ru = runs + (tw0 / W) * 2;
                    const float* xc0 = x + ci * HW;
                    if (ci + 1 < cin)  // next channel's rows (hardware prefetchers miss the plane jumps)
                        for (int q = 0; q < nr; ++q)
                            for (int i = 0; i < N; ++i)
                                for (int e = ru[q].lo; e < ru[q].hi; e += 16)
                                    __builtin_prefetch(xc0 + HW + ru[q].off + (int64_t)i * Wd + e, 0, 3);
                    for (int i = 0; i < N; ++i) {
                        const int ih = ru[0].ih0 + i;
                        if (ih >= 0 && ih < H)
                            wino_load_row<TM, V>(xc0 + ru[0].off + (int64_t)i * Wd, ru[0].lo, ru[0].hi, d[i]);
                        else
                            for (int j = 0; j < N; ++j) d[i][j] = V::zero();
                        const uint32_t keep0 = (1u << ru[0].a1) - 1;  // lanes of run 0
                        if (nr == 2) {
                            V d2[N];
                            const int ih2 = ru[1].ih0 + i;
                            if (ih2 >= 0 && ih2 < H)
                                wino_load_row<TM, V>(xc0 + ru[1].off + (int64_t)i * Wd, ru[1].lo, ru[1].hi, d2);
                            else
                                for (int j = 0; j < N; ++j) d2[j] = V::zero();
                            const uint32_t m2 = ((1u << ru[1].a1) - 1) & ~keep0;
                            for (int j = 0; j < N; ++j) d[i][j] = wino_blend<V>(m2, wino_blend<V>(keep0, V::zero(), d[i][j]), d2[j]);
                        } else if (ru[0].a1 < W) {
                            for (int j = 0; j < N; ++j) d[i][j] = wino_blend<V>(keep0, V::zero(), d[i][j]);
                        }
                    }
                } else if (idx32) {
                    // Prefetch this group's N input rows of the next channel (gathers are not
                    // followed by the hardware prefetchers; each channel plane is a new stream).
                    if (ci + 1 < cin) {
                        const int32_t lo = offs[tw0], hi = offs[tw0 + std::min(W, nt_ - tw0 > 0 ? nt_ - tw0 : 1) - 1];
                        const float* xn = xc + HW;
                        for (int i = 0; i < N; ++i) {
                            const int64_t r = (int64_t)D * i * Wd;
                            if (hi - lo < 256) {
                                for (int32_t o = lo; o <= hi + (N - 1) * D; o += 16)
                                    if (o + r >= 0) __builtin_prefetch(xn + o + r, 0, 3);
                            } else {
                                if (lo + r >= 0) __builtin_prefetch(xn + lo + r, 0, 3);
                                if (hi + r >= 0) __builtin_prefetch(xn + hi + r, 0, 3);
                            }
                        }
                    }
                    for (int i = 0; i < N; ++i)
                        for (int j = 0; j < N; ++j)
                            d[i][j] = wino_gather<V>(xc + (int64_t)D * (i * Wd + j), offs + tw0, m[i] & m[N + j]);
                } else {
                    alignas(64) float gb[NN][W];
                    for (int l = 0; l < W; ++l) {
                        int n = 0, oh0 = 0, ow0 = 0;
                        if (tw0 + l < nt_) tile_at(tile_of(tw0 + l), n, oh0, ow0);
                        const int ih0 = oh0 - g.ph, iw0 = ow0 - g.pw;
                        const float* xl = xc + (int64_t)n * cin * HW;
                        for (int i = 0; i < N; ++i)
                            for (int j = 0; j < N; ++j)
                                gb[i * N + j][l] = (m[i] & m[N + j] & (1u << l))
                                                       ? xl[(int64_t)(ih0 + D * i) * Wd + iw0 + D * j]
                                                       : 0.f;
                    }
                    for (int e = 0; e < NN; ++e) d[e / N][e % N] = V::load(gb[e]);
                }
                for (int j = 0; j < N; ++j) {  // columns: B^T d
                    V col[N], o[N];
                    for (int i = 0; i < N; ++i) col[i] = d[i][j];
                    bt<TM>(col, o);
                    for (int i = 0; i < N; ++i) t1[i][j] = o[i];
                }
                const int p = tw0 / NR, lane = tw0 % NR;
                for (int i = 0; i < N; ++i) {  // rows: (B^T d) B
                    V o[N];
                    bt<TM>(t1[i], o);
                    for (int j = 0; j < N; ++j) {
                        float* dst = Vb + (i * N + j) * vxs + k0 * T + ((int64_t)p * kc + (ci - k0)) * NR + lane;
                        o[j].store(dst);
                    }
                }
            }
        }
        // 2. NN GEMMs: M[xi][c0:c1][0:T] (ldc T), all of cin per tile, fixed k order.
        gk::Epi e0;
        gk::PfWalk pw;
        for (int xi = 0; xi < NN; ++xi) {
            const float* Ux = U + (int64_t)xi * u_slice(npan, cin, MR);
            const float* Vx = Vb + (int64_t)xi * vxs;
            float* Mx = Mb + (int64_t)xi * mxs - c0 * T;
            auto get_a = [&](int64_t m, int, int64_t k0, int, float*) { return Ux + ((m / MR) * cin + k0) * MR; };
            auto get_b = [&](int64_t n, int, int64_t k0, int kc, float*) { return Vx + k0 * T + (n / NR) * kc * NR; };
            // the next GEMM's weights (this job's rows of U for xi + 1: one contiguous run)
            if (xi + 1 < NN)
                pw.set(Ux + u_slice(npan, cin, MR) + (c0 / MR) * cin * MR, nullptr, 0, 1, (int)((c1 - c0 + MR - 1) / MR * cin * MR));
            else
                pw.set(nullptr, nullptr, 0, 0, 0);
            if (mt) {  // the job's own panels, then the shared tail for its channels
                gk::macro_tile<V>(c0, c1, 0, mt, cin, kcb, get_a, get_b, Mx, T, e0, nullptr, nullptr, &pw);
                gk::macro_tile<V>(q0, q1, mt, ntp, cin, kcb, get_a, get_b, Mx, T, e0, nullptr, nullptr, &pw);
            } else {
                gk::macro_tile<V>(c0, c1, 0, ntp, cin, kcb, get_a, get_b, Mx, T, e0, nullptr, nullptr, &pw);
            }
        }
        // 3. output transform, W tiles at a time. Each output row i of a group is transposed into
        // pixel order (tr[i][TM*l + j] = tile l's column j), so tiles side by side in one tile row
        // make consecutive output pixels: bias, residual, act and the store run on vectors (F(4x4):
        // quads of 4 tiles = 16 pixels; F(6x6): each run of tiles in one row). Tiles that straddle
        // a tile row, an image or the end, and dilated tiles, take the scalar path.
        for (int64_t co = c0; co < c1; ++co) {
            const float bv = bias ? bias[co] : 0.f;
            const int ntc = mt && (co < q0 || co >= q1) ? (int)mt : nt_;  // this channel's tiles
            for (int tw0 = 0; tw0 < ntc; tw0 += W) {
                if (D == 1 && tw0 + W < ntc) {  // the next group's output (and residual) rows, requested now
                    int n, oh0, ow0;
                    tile_at(tile_of(tw0 + W), n, oh0, ow0);
                    const int64_t o0 = ((int64_t)n * cout + co) * OHW + (int64_t)oh0 * OW + ow0;
                    for (int i = 0; i < TM; ++i)
                        for (int c = 0; c < TM * W; c += 16) {
                            const int64_t o = o0 + (int64_t)i * OW + c;
                            if (o >= (int64_t)s.n * cout * OHW) break;
                            __builtin_prefetch(y + o, 1, 3);
                            if (residual) __builtin_prefetch(residual + o, 0, 3);
                        }
                }
                V m[N][N], t1[TM][N], o[TM][TM];
                for (int e = 0; e < NN; ++e) {
                    const float* mp = Mb + (int64_t)e * mxs + (co - c0) * T + tw0;
                    __builtin_prefetch(mp + T, 0, 3);  // next channel's line of the same slice
                    m[e / N][e % N] = V::load(mp);
                }
                for (int j = 0; j < N; ++j) {
                    V col[N], r[TM];
                    for (int i = 0; i < N; ++i) col[i] = m[i][j];
                    at<TM>(col, r);
                    for (int i = 0; i < TM; ++i) t1[i][j] = r[i];
                }
                for (int i = 0; i < TM; ++i) at<TM>(t1[i], o[i]);
                alignas(64) float tr[TM][TM * W];
                for (int i = 0; i < TM; ++i) wino_rows_to_pixels<TM>(o[i], tr[i]);
                // scalar stores of lanes [l0, l1) of this group
                auto store_scalar = [&](int l0, int l1) {
                    for (int l = l0; l < l1; ++l) {
                        int nl, lh0, lw0;
                        tile_at(tile_of(tw0 + l), nl, lh0, lw0);
                        const int64_t lbase = ((int64_t)nl * cout + co) * OHW;
                        for (int i = 0; i < TM && lh0 + D * i < OH; ++i)
                            for (int j = 0; j < TM && lw0 + D * j < OW; ++j) {
                                const int64_t idx = lbase + (int64_t)(lh0 + D * i) * OW + lw0 + D * j;
                                float v = tr[i][TM * l + j] + bv;
                                if (residual) v += residual[idx];
                                y[idx] = apply_act(v, act);
                            }
                    }
                };
                const int lend = std::min(W, ntc - tw0);
                if constexpr (TM == 4) {
                    for (int q = 0; q * 4 < lend; ++q) {
                        int n, oh0, ow0;
                        tile_at(tile_of(tw0 + q * 4), n, oh0, ow0);
                        const int64_t base = ((int64_t)n * cout + co) * OHW;
                        if (D == 1 && W >= 4 && q * 4 + 4 <= lend && ow0 / 4 + 4 <= TW) {  // 4 tiles in one row
                            const int ncol = std::min(16, OW - ow0);
                            for (int i = 0; i < 4 && oh0 + i < OH; ++i) {
                                const int64_t idx = base + (int64_t)(oh0 + i) * OW + ow0;
                                wino_store_run<V>(tr[i] + q * 16, ncol, bv, residual ? residual + idx : nullptr, act, y + idx);
                            }
                            continue;
                        }
                        store_scalar(q * 4, std::min(lend, q * 4 + 4));
                    }
                } else if (D > 1) {
                    store_scalar(0, lend);
                } else {
                    for (int l = 0; l < lend;) {
                        int n, oh0, ow0;
                        tile_at(tile_of(tw0 + l), n, oh0, ow0);
                        const int len = std::min(lend - l, TW - ow0 / TM);  // tiles left in this tile row
                        const int64_t base = ((int64_t)n * cout + co) * OHW;
                        const int ncol = std::min(TM * len, OW - ow0);
                        for (int i = 0; i < TM && oh0 + i < OH; ++i) {
                            const int64_t idx = base + (int64_t)(oh0 + i) * OW + ow0;
                            for (int c = 0; c < ncol; c += 16)
                                wino_store_run<V>(tr[i] + TM * l + c, std::min(16, ncol - c), bv,
                                                  residual ? residual + idx + c : nullptr, act, y + idx + c);
                        }
                        l += len;
                    }
                }
            }
        }
    });
}

void conv2d_winograd(const Conv2dShape& s, const float* x, const PackedConv& w, const float* u, const float* bias,
                     const float* residual, Act act, float* y, Arena& scratch) {
    P3D_CHECK(u && winograd_qualifies(s.g) && (w.wino_tile == 4 || w.wino_tile == 6), "winograd: weights not packed for it");
    gk::dispatch(w.isa, [&]<class V>() {
        if (w.wino_tile == 6)
            wino_run<V, 6>(s, x, w, u, bias, residual, act, y, scratch);
        else
            wino_run<V, 4>(s, x, w, u, bias, residual, act, y, scratch);
    });
}

}  // namespace p3d
