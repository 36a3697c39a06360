// bench_layers: the machine's FMA peak, then the conv shapes of ResNet-101 at 864x1536.
// (placeholder main until the conv bench is written)
#include <cstdio>
#include "bench/common.h"
int main() {
    std::printf("fma peak 1 thread: %.1f GFLOP/s\n", p3d::bench::measure_fma_peak_gflops(1));
    return 0;
}
