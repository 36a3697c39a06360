#pragma once
// Internal: the job grid shared by the implicit-GEMM convs (conv2d.cpp, conv2d_phased.cpp).
// Jobs cover (image, group, row block, column block). Blocks are balanced ranges of micro-panels
// (row panels of MR, column panels of NR), ~8 column panels per job; row blocks split first when
// there are too few jobs (each row block re-reads its B tiles), and the job count is made a
// multiple of the thread count so the static split gives every thread the same work. None of this
// changes any sum (k order is fixed by K alone): bit-identical for any thread count.
#include <algorithm>
#include <cstdint>

#include "engine/cache_info.h"

namespace p3d::gk {

struct ConvGrid {
    int64_t N = 0, P = 0, npan = 0, jm = 1, jn = 1;
    int MR = 1, NR = 1;
    // outer: images x groups; N: output columns; npan: row panels of MR; nt: threads
    ConvGrid(int64_t outer, int64_t N_, int64_t npan_, int MR_, int NR_, int64_t nt)
        : N(N_), P((N_ + NR_ - 1) / NR_), npan(npan_), MR(MR_), NR(NR_) {
        const int64_t want = 4 * nt;
        jn = (P + 7) / 8;
        while (outer * jm * jn < want && jm * 2 <= npan) jm *= 2;
        while (outer * jm * jn < want && jn < P) jn = std::min(P, jn * 2);
        while ((outer * jm * jn) % nt != 0 && jn < P) ++jn;
    }
    int64_t per_outer() const { return jm * jn; }
    int64_t pmax() const { return (P + jn - 1) / jn; }          // the widest column block, in panels
    int64_t rows_max() const { return (npan + jm - 1) / jm * MR; }  // the tallest row block
    int64_t col0(int64_t c) const { return std::min(N, c * P / jn * NR); }  // first column of block c
    int64_t row0(int64_t r, int64_t m_total) const { return std::min(m_total, r * npan / jm * MR); }
};

// Whether a job's prefetch stream also covers the weights of its next K-block: when the job's
// weight block (rows x K) is >= twice this CPU's L2, it is streamed from memory every block
// (measured with a 1 MB L2: layer4 1-3.5 % faster, layer3 neutral, smaller ones slower from the
// extra misses). Prefetch only: the sums are the same.
inline bool conv_prefetch_weights(int64_t rows, int64_t K) { return rows * K * 4 >= 2 * cache_info().l2; }

}  // namespace p3d::gk
