// Phased direct convolution (see conv2d_phased.h): phase split of the padded input, B read in
// place through a per-k offset table, widened output compacted into y with the epilogue.
#include "engine/kernels/conv2d_phased.h"

#include <algorithm>
#include <cstring>

#include "engine/check.h"
#include "engine/kernels/conv2d_grid.h"
#include "engine/kernels/gemm_kernel.h"
#include "engine/parallel.h"


namespace p3d {
namespace {

struct PhaseGeom {
    int OH = 0, OW = 0, Hq = 0, Wq = 0, nph = 0;
    int pidx[64] = {};  // phase (a, c) -> plane index within a channel (a*sw + c), -1 = unused
    int64_t PS = 0;     // floats per plane
    int64_t N = 0;      // widened output columns OH*Wq
};

bool phase_geom(const Conv2dShape& s, PhaseGeom& p) {
    const Conv2dGeom& g = s.g;
    if (g.sh * g.sw > 64) return false;
    p.OH = s.oh(), p.OW = s.ow();
    p.Hq = p.OH + (g.kh - 1) * g.dh / g.sh;
    p.Wq = p.OW + (g.kw - 1) * g.dw / g.sw;
    std::fill(std::begin(p.pidx), std::end(p.pidx), -1);
    for (int ki = 0; ki < g.kh; ++ki)
        for (int kj = 0; kj < g.kw; ++kj) {
            int& id = p.pidx[(ki * g.dh % g.sh) * g.sw + kj * g.dw % g.sw];
            if (id < 0) id = 0;
        }
    p.nph = 0;
    for (int& id : p.pidx)
        if (id >= 0) id = p.nph++;
    p.PS = (int64_t)p.Hq * p.Wq;
    p.N = (int64_t)p.OH * p.Wq;
    return true;
}

// d[t] = src[t * st] for t in [lo, hi): the phase's columns of one input row.
void gather_strided(const float* src, int st, int lo, int hi, float* d) {
    int t = lo;
#ifdef P3D_HAVE_VEC512
    if (st == 2) {  // 16 even lanes of src[2t .. 2t+31] per step; the last load is masked to 15
                    // lanes, so nothing past src[2(t+15)] is read
        const __m512i ev = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
        for (; t + 16 <= hi; t += 16) {
            const float* s2 = src + 2 * (int64_t)t;
            const __m512 a0 = _mm512_loadu_ps(s2), a1 = _mm512_maskz_loadu_ps(0x7fff, s2 + 16);
            _mm512_storeu_ps(d + t, _mm512_permutex2var_ps(a0, ev, a1));
        }
    }
#endif
    for (; t < hi; ++t) d[t] = src[(int64_t)t * st];
}

// Rows [r0, r1) of one plane: Q[s][q] = x[s*sh + a - ph][q*sw + c - pw], zero outside the input.
void build_plane(const Conv2dShape& s, const float* xc, int a, int c, const PhaseGeom& p, int r0, int r1, float* q) {
    const Conv2dGeom& g = s.g;
    // valid q: 0 <= q*sw + c - pw < W
    const int c0 = c - g.pw;
    const int lo = std::min(p.Wq, c0 >= 0 ? 0 : (-c0 + g.sw - 1) / g.sw);
    const int hi = std::clamp(c0 >= s.w ? 0 : (s.w - c0 + g.sw - 1) / g.sw, lo, p.Wq);
    for (int r = r0; r < r1; ++r) {
        float* d = q + (int64_t)r * p.Wq;
        const int ih = r * g.sh + a - g.ph;
        if (ih < 0 || ih >= s.h) {
            std::memset(d, 0, sizeof(float) * p.Wq);
            continue;
        }
        const float* src = xc + (int64_t)ih * s.w + c0;
        std::memset(d, 0, sizeof(float) * lo);
        if (g.sw == 1) {
            std::memcpy(d + lo, src + lo, sizeof(float) * (hi - lo));
        } else {
            gather_strided(src, g.sw, lo, hi, d);
        }
        std::memset(d + hi, 0, sizeof(float) * (p.Wq - hi));
    }
}

// Micro-panel width of the kernels for `isa`.
int isa_nr(KernelIsa isa) {
    int nr = 1;
    gk::dispatch(resolve_isa(isa), [&]<class V>() { nr = gk::Cfg<V>::NV * V::W; });
    return nr;
}

// Whether the kernel writes y directly (panels per output row), rather than computing the widened
// grid into scratch and compacting it: when rounding each row up to whole panels wastes <= 1/16.
bool direct_out(const PhaseGeom& p, int NR) {
    const int64_t RW = (p.OW + NR - 1) / NR * NR;
    return (RW - p.OW) * 16 <= p.OW;
}

// y rows [co0, co0+rows) for widened columns [n0, n1) = act(cs + bias + residual); the extra
// columns (ow >= OW) are dropped. Same arithmetic, in the same order, as the ukernel epilogue.
template <class V>
void compact(const PhaseGeom& p, const float* cs, int64_t ldc, int rows, int64_t n0, int64_t n1, const float* bias,
             const float* res, Act act, float* y) {
    constexpr int W = V::W;
    const int64_t Ny = (int64_t)p.OH * p.OW;
    for (int i = 0; i < rows; ++i) {
        const V bm = V::set1(bias ? bias[i] : 0.f);
        const float* src = cs + i * ldc;
        for (int64_t oh = n0 / p.Wq; oh * p.Wq < n1; ++oh) {
            const int64_t a = std::max(n0, oh * p.Wq), b = std::min(n1, oh * p.Wq + p.OW);
            if (b <= a) continue;
            const int64_t d0 = i * Ny + oh * p.OW + (a - oh * p.Wq);
            const float* sp = src + (a - n0);
            const int len = (int)(b - a);
            for (int j = 0; j < len; j += W) {
                const int l = std::min(W, len - j);
                V v = l == W ? V::load(sp + j) : V::load_n(sp + j, l);
                if (bias) v = v + bm;
                if (res) v = v + (l == W ? V::load(res + d0 + j) : V::load_n(res + d0 + j, l));
                if (act == Act::relu) v = max(v, V::zero());
                if (l == W)
                    v.store(y + d0 + j);
                else
                    v.store_n(y + d0 + j, l);
            }
        }
    }
}

template <class V>
void phased(const Conv2dShape& s, const PhaseGeom& p, const float* x, const PackedConv& w, const float* bias,
            const float* residual, Act act, float* y, Arena& scratch) {
    constexpr int MR = gk::Cfg<V>::MR, NR = gk::Cfg<V>::NV * V::W;
    const Conv2dGeom& g = s.g;
    const int opg = g.cout / g.groups, cpg = g.cin / g.groups;
    const int64_t K = (int64_t)cpg * g.kh * g.kw, HW = (int64_t)s.h * s.w, Ny = (int64_t)p.OH * p.OW;
    const int64_t npan = (opg + MR - 1) / MR, nt = num_threads();
    const int64_t planes = (int64_t)s.n * g.cin * p.nph;
    // the last plane's widened reads run up to Wq + NR floats past its end
    const int64_t qfl = planes * p.PS + p.Wq + NR;
    Tensor qt = scratch.alloc({qfl});
    float* Q = qt.data();
    std::memset(Q + planes * p.PS, 0, sizeof(float) * (p.Wq + NR));
    // Built in row bands per image, in the order the jobs below run (both splits are static and
    // contiguous), so each thread mostly reads back the rows it wrote itself (reads of the other
    // core's cache are ~2x slower).
    const int64_t bands = std::min<int64_t>(p.Hq, 4 * nt);
    parallel_for((int64_t)s.n * bands, [&](int64_t job) {
        const int64_t n = job / bands, b = job % bands;
        const int r0 = (int)(b * p.Hq / bands), r1 = (int)((b + 1) * p.Hq / bands);
        for (int64_t ci = 0; ci < g.cin; ++ci)
            for (int a = 0; a < g.sh; ++a)
                for (int c = 0; c < g.sw; ++c) {
                    const int ph = p.pidx[a * g.sw + c];
                    if (ph < 0) continue;
                    const int64_t pl = (n * g.cin + ci) * p.nph + ph;
                    build_plane(s, x + (n * g.cin + ci) * HW, a, c, p, r0, r1, Q + pl * p.PS);
                }
    });
    Tensor ot = scratch.alloc({2 * std::max<int64_t>(K, 1)});  // int64 row offsets
    int64_t* koff = reinterpret_cast<int64_t*>(ot.data());
    for (int64_t k = 0; k < K; ++k) {
        const int ci = (int)(k / (g.kh * g.kw)), ki = (int)(k / g.kw % g.kh), kj = (int)(k % g.kw);
        const int ph = p.pidx[(ki * g.dh % g.sh) * g.sw + kj * g.dw % g.sw];
        koff[k] = ((int64_t)ci * p.nph + ph) * p.PS + (int64_t)(ki * g.dh / g.sh) * p.Wq + kj * g.dw / g.sw;
    }
    // The rows to prefetch: one per (channel, phase, tap row), as the taps of a row share lines.
    // uoff[j]: row offset of the j-th such k; ucnt[k]: how many come before k.
    Tensor ut = scratch.alloc({4 * std::max<int64_t>(K, 1) + 2});
    int64_t* uoff = reinterpret_cast<int64_t*>(ut.data());
    int64_t* ucnt = uoff + K;
    int64_t nu = 0;
    for (int64_t k = 0; k < K; ++k) {
        ucnt[k] = nu;
        if (k % g.kw == 0 || koff[k] - koff[k - 1] >= 16) uoff[nu++] = koff[k];
    }
    ucnt[K] = nu;
    const float* apk = w.packed.data();
    const int64_t cpl = (int64_t)cpg * p.nph * p.PS;  // floats of one group's planes
    const int kcb = conv2d_kblock(s), tapw = (g.kw - 1) * g.dw / g.sw + 1;
    // One job: (image, group, row block, column block) of the grid; nn0..nn1: the next column
    // block (the block this thread's prefetch stream covers after its last K-block).
    struct Job {
        int n, gr;
        int64_t m0, m1, n0, n1, nn0, nn1;
        const float *qg, *ag;
    };
    auto decode = [&](const gk::ConvGrid& grid, int64_t job) {
        const int64_t ng = job / grid.per_outer(), rest = job % grid.per_outer();
        const int64_t mi = rest / grid.jn, cj = rest % grid.jn;
        Job j;
        j.n = (int)(ng / g.groups), j.gr = (int)(ng % g.groups);
        j.m0 = grid.row0(mi, opg), j.m1 = grid.row0(mi + 1, opg);
        j.n0 = grid.col0(cj), j.n1 = grid.col0(cj + 1);
        j.nn0 = j.n1, j.nn1 = cj + 1 < grid.jn ? grid.col0(cj + 2) : j.nn0;
        j.qg = Q + ((int64_t)j.n * g.cin * p.nph) * p.PS + j.gr * cpl;
        j.ag = apk + (int64_t)j.gr * npan * K * MR;
        return j;
    };
    if (direct_out(p, NR)) {
        // Panels per output row, written straight into y by the kernel's epilogue: virtual column
        // n = oh*RW + ow (RW = NR * panels per row) is y column oh*OW + ow and Q column oh*Wq + ow.
        const int64_t RW = (p.OW + NR - 1) / NR * NR;
        struct RowCols {
            int64_t RW, OW, Wq;
            int64_t c(int64_t n) const { return n / RW * OW + n % RW; }
            int64_t b(int64_t n) const { return n / RW * Wq + n % RW; }
            int valid(int64_t n, int64_t n1, int nr) const {
                return (int)std::min({(int64_t)nr, n1 - n, OW - n % RW});
            }
        } const cm{RW, p.OW, p.Wq};
        const gk::ConvGrid grid((int64_t)s.n * g.groups, p.OH * RW, npan, MR, NR, nt);
        const bool b_outer = gk::b_outer_pays(kcb, grid.rows_max());
        parallel_for((int64_t)s.n * g.groups * grid.per_outer(), [&](int64_t job) {
            const Job j = decode(grid, job);
            if (j.m1 <= j.m0 || j.n1 <= j.n0) return;
            const int64_t m0 = j.m0, m1 = j.m1, n0 = j.n0, n1 = j.n1, nn0 = j.nn0, nn1 = j.nn1;
            const int gr = j.gr;
            const float *qg = j.qg, *ag = j.ag;
            const int64_t co = (int64_t)j.n * g.cout + (int64_t)gr * opg;
            gk::Epi e;
            e.bias_m = bias ? bias + gr * opg : nullptr;
            e.res = residual ? residual + co * Ny : nullptr;
            e.ldr = Ny;
            e.act = act;
            auto get_a = [&](int64_t m, int, int64_t k0, int, float*) { return ag + ((m / MR) * K + k0) * MR; };
            // prefetch: as below, over the Q columns the next block's panels span
            gk::PfWalk pw;
            const bool pf_weights = gk::conv_prefetch_weights(m1 - m0, K);
            auto get_b = [&](int64_t nn, int nbb, int64_t k0, int kc, float*) {
                int64_t pk0 = k0 + kc, pa = nn, pz = nn + nbb;
                if (pk0 >= K) pk0 = 0, pa = nn0, pz = nn1;
                const int64_t pk1 = std::min<int64_t>(K, pk0 + kcb);
                const int64_t plen = pz > pa ? cm.b(pz - 1) + 1 - cm.b(pa) : 0;
                pw.set(qg + cm.b(pa), uoff + ucnt[pk0], 0, (int)(ucnt[pk1] - ucnt[pk0]), plen > 0 ? (int)(plen + tapw) : 0);
                if (pf_weights && plen > 0) pw.then(ag + ((m0 / MR) * K + pk0) * MR, K * MR, (int)((m1 - m0 + MR - 1) / MR), (int)(pk1 - pk0) * MR);
                return gk::BOffs{qg + cm.b(nn), koff + k0};
            };
            gk::macro_tile_ordered<V>(b_outer, m0, m1, n0, n1, K, kcb, get_a, get_b, y + co * Ny, Ny, e, nullptr,
                                      nullptr, &pw, cm);
        });
        return;
    }
    const gk::ConvGrid grid((int64_t)s.n * g.groups, p.N, npan, MR, NR, nt);
    const int64_t ldc = grid.pmax() * NR, cfl = grid.rows_max() * ldc;
    Tensor ct = scratch.alloc({nt * cfl});
    float* C0 = ct.data();
    const bool b_outer = gk::b_outer_pays(kcb, grid.rows_max());
    parallel_for((int64_t)s.n * g.groups * grid.per_outer(), [&](int64_t job) {
        const Job j = decode(grid, job);
        if (j.m1 <= j.m0 || j.n1 <= j.n0) return;
        const int64_t m0 = j.m0, m1 = j.m1, n0 = j.n0, n1 = j.n1, nn0 = j.nn0, nn1 = j.nn1;
        const int n = j.n, gr = j.gr;
        const float *qg = j.qg, *ag = j.ag;
        float* cs = C0 + thread_index() * cfl;
        auto get_a = [&](int64_t m, int, int64_t k0, int, float*) { return ag + (((m0 + m) / MR) * K + k0) * MR; };
        // B rows are read in place, one demand miss per new line: the kernel calls of each block
        // prefetch, a line per k, the block this thread reads next (the next K-block, else the
        // next job's first one).
        gk::PfWalk pw;
        const bool pf_weights = gk::conv_prefetch_weights(m1 - m0, K);
        auto get_b = [&](int64_t nn, int nbb, int64_t k0, int kc, float*) {
            int64_t pk0 = k0 + kc, pb = n0 + nn, plen = nbb;
            if (pk0 >= K) pk0 = 0, pb = nn0, plen = nn1 - nn0;
            const int64_t pk1 = std::min<int64_t>(K, pk0 + kcb);
            pw.set(qg + pb, uoff + ucnt[pk0], 0, (int)(ucnt[pk1] - ucnt[pk0]), plen > 0 ? (int)(plen + tapw) : 0);
            if (pf_weights && plen > 0) pw.then(ag + ((m0 / MR) * K + pk0) * MR, K * MR, (int)((m1 - m0 + MR - 1) / MR), (int)(pk1 - pk0) * MR);
            return gk::BOffs{qg + n0 + nn, koff + k0};
        };
        gk::macro_tile_ordered<V>(b_outer, 0, m1 - m0, 0, n1 - n0, K, kcb, get_a, get_b, cs, ldc, gk::Epi{}, nullptr,
                                  nullptr, &pw);
        const int64_t co = (int64_t)n * g.cout + (int64_t)gr * opg + m0;
        compact<V>(p, cs, ldc, (int)(m1 - m0), n0, n1, bias ? bias + gr * opg + m0 : nullptr,
                   residual ? residual + co * Ny : nullptr, act, y + co * Ny);
    });
}

}  // namespace

int64_t conv2d_phased_bytes(const Conv2dShape& s) {
    PhaseGeom p;
    if (!phase_geom(s, p)) return -1;
    return 4 * ((int64_t)s.n * s.g.cin * p.nph * p.PS + p.Wq + 64);
}

bool conv2d_phased_applies(const Conv2dShape& s) {
    const Conv2dGeom& g = s.g;
    if (g.kh == 1 && g.kw == 1 && g.sh == 1 && g.sw == 1 && g.ph == 0 && g.pw == 0) return false;
    PhaseGeom p;
    if (!phase_geom(s, p) || p.OH <= 0 || p.OW <= 0) return false;
    if ((int64_t)(p.Wq - p.OW) * 8 > p.OW) return false;  // the widened grid would waste > 1/8
    const int64_t qb = conv2d_phased_bytes(s);
    // Cost rule (docs/perf.md, measured in-process A/B on ResNet-18/50/101's convs): the copy is
    // one more pass over the input, paid back by not packing im2col tiles. Stride 1: always pays
    // (9x fewer floats than im2col tiles) up to a size kept for peak memory. Strided: pays when
    // im2col would duplicate a lot (kh*kw >= 4*sh*sw: the stem), when the output rows are whole
    // micro-panels so the kernel writes y directly (0.87-0.97x the packed time for ResNet's
    // 3x3/2 and 1x1/2 convs at OW 96-192, up to a 48 MB copy), or for a 1x1 whose copy stays in
    // cache (<= 6 MB) and is reused by many output channels (cin >= 256). The rest (3x3/2 convs
    // with a widened output, thin or large strided 1x1s) is faster packed.
    if (g.sh == 1 && g.sw == 1) return qb <= (32ll << 20);
    if (g.kh * g.kw >= 4 * g.sh * g.sw) return qb <= (32ll << 20);
    if (direct_out(p, isa_nr(KernelIsa::best))) return qb <= (48ll << 20);
    return g.kh == 1 && g.kw == 1 && g.cin / g.groups >= 256 && qb <= (6ll << 20);
}

bool conv2d_phased_in_place_ok(const Conv2dShape& s, KernelIsa isa) {
    PhaseGeom p;
    if (!phase_geom(s, p)) return false;
    const int64_t K = (int64_t)(s.g.cin / s.g.groups) * s.g.kh * s.g.kw;
    // y written only by the compaction, each element after its residual; written directly,
    // y holds partial sums between K-blocks
    return !direct_out(p, isa_nr(isa)) || conv2d_kblock(s) >= K;
}

void conv2d_phased_f32(const Conv2dShape& s, const float* x, const PackedConv& w, const float* bias,
                       const float* residual, Act act, float* y, Arena& scratch) {
    if (s.n <= 0 || s.oh() <= 0 || s.ow() <= 0) return;
    P3D_CHECK(w.packed.defined(), "conv: no direct panels (Winograd-only weights)");
    PhaseGeom p;
    P3D_CHECK(phase_geom(s, p), "phased conv: stride ", s.g.sh, "x", s.g.sw, " too large");
    gk::dispatch(w.isa, [&]<class V>() { phased<V>(s, p, x, w, bias, residual, act, y, scratch); });
}

}  // namespace p3d
