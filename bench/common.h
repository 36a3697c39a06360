#pragma once
// Shared bench helpers: FMA peak measurement, medians, peak RSS.
#include <functional>
#include <vector>

namespace p3d::bench {

// Measured fp32 FMA peak in GFLOP/s for `threads` threads (independent FMA chains, registers only).
double measure_fma_peak_gflops(int threads);
// Runs fn `warmup` times, then `reps` times; returns the median wall time in ms.
double median_ms(const std::function<void()>& fn, int warmup, int reps);
double peak_rss_mb();

}  // namespace p3d::bench
