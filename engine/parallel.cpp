#include "engine/parallel.h"

#include <omp.h>

#include <cstdint>
#if defined(__SSE__)
#include <xmmintrin.h>
#endif

#include "engine/check.h"

namespace p3d {

namespace {
// Flush-to-zero + denormals-are-zero for this thread's SSE/AVX arithmetic (MXCSR bits 15 and 6);
// on aarch64 FPCR.FZ (bit 24), which flushes denormal inputs and results of fp32 arithmetic alike.
void flush_denormals_here() {
#if defined(__SSE__)
    _mm_setcsr(_mm_getcsr() | 0x8040u);
#elif defined(__aarch64__)
    uint64_t fpcr;
    __asm__ __volatile__("mrs %0, fpcr" : "=r"(fpcr));
    fpcr |= uint64_t{1} << 24;
    __asm__ __volatile__("msr fpcr, %0" : : "r"(fpcr));
#endif
}
}  // namespace

static thread_local int t_epoch = 0;
int thread_setting_epoch() { return t_epoch; }

void set_num_threads(int n) {
    P3D_CHECK(n >= 1, "thread count must be >= 1, got ", n);
    ++t_epoch;
    omp_set_num_threads(n);
    // Denormal floats (|x| < 1.2e-38) take a slow microcode path in FMA-heavy kernels; random
    // and trained weights produce them in deep layers. Every worker thread (libgomp keeps its
    // pool) and the calling thread treat them as zero. See docs/architecture.md.
    flush_denormals_here();
#pragma omp parallel num_threads(n)
    flush_denormals_here();
}
int num_threads() { return omp_get_max_threads(); }
bool run_serial() { return omp_get_max_threads() == 1 || omp_in_parallel(); }
int thread_index() { return omp_get_thread_num(); }

}  // namespace p3d
