#pragma once
// Shared bench helpers: FMA peak measurement, medians, peak RSS, the ResNet conv shape table.
#include <functional>
#include <string>
#include <vector>

#include "engine/kernels/conv2d.h"

namespace p3d::bench {

// Measured fp32 FMA peak in GFLOP/s for `threads` threads (independent FMA chains, registers only)
// with `isa`'s vectors (best: the widest this CPU runs; an AVX2 kernel's peak on an AVX-512
// machine is half the width).
double measure_fma_peak_gflops(int threads, KernelIsa isa = KernelIsa::best);
// Measured DRAM bandwidth in GB/s for `threads` threads over a 256 MB buffer in an Arena (huge
// pages, as activations): `read` sums it with vector loads, `write` fills it with plain stores (the
// kind the conv epilogues issue: each line is read for ownership first). Best of 3 passes.
struct MemBw {
    double read = 0, write = 0;
};
MemBw measure_mem_bandwidth(int threads);
// Runs fn `warmup` times, then `reps` times; returns the median wall time in ms.
double median_ms(const std::function<void()>& fn, int warmup, int reps);
double peak_rss_mb();
// Prints "machine: <cpu model>, <n> cpus, load <1-min load>" (other engineers share the box).
std::string machine_line();
// The source tree: $P3D_SOURCE_DIR, else the checkout this bench was configured from.
std::string source_root();
// The command prefix that runs the Python reference: "PYTHONPATH=<root>/reference /usr/bin/python3".
std::string reference_python();
// The value of --wino-weights ("per-call" or "stored"); false for anything else.
bool parse_wino_weights(const std::string& v, WinoWeights& out);

// One conv of a torchvision ResNet (v1.5: stride on the 3x3) and how often it occurs.
struct ConvCase {
    std::string name;
    Conv2dGeom g;
    int h = 0, w = 0;  // input size
    int count = 1;     // occurrences in the network
    double gflop() const;
};
// Every distinct conv shape of ResNet-{18,34,50,101,152} (depth) at input h x w, batch 1.
std::vector<ConvCase> resnet_conv_cases(int depth, int h, int w);

}  // namespace p3d::bench
