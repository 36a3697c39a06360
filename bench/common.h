#pragma once
// Shared bench helpers: FMA peak measurement, medians, peak RSS, the ResNet conv shape table.
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "engine/kernels/conv2d.h"
#include "engine/tensor.h"

namespace p3d::bench {

// Measured fp32 FMA peak in GFLOP/s for `threads` threads with `isa`'s vectors (best: the widest
// this CPU runs; an AVX2 kernel's peak on an AVX-512 machine is half the width): independent FMA
// chains in registers only, 8 to 24 of them (as many as the register file holds), after a warm-up
// until the clock settles; the best ~50 ms block. Never below the 1-thread figure. Measured once
// per (threads, isa) per process (~0.5-0.8 s each), then cached.
double measure_fma_peak_gflops(int threads, KernelIsa isa = KernelIsa::best);
struct FmaPeak {
    double gflops = 0;    // what measure_fma_peak_gflops returns
    double measured = 0;  // the best block at this thread count (gflops may be the 1-thread figure)
    int chains = 0;       // the chain count of the best block
    std::vector<std::pair<int, double>> by_chains;  // best GFLOP/s per chain count
    int warmup_blocks = 0;
    double seconds = 0;  // the probe's own run time
    // threads x the 1-thread figure where no SMT siblings share a core and threads <= cpus (what
    // free cpus reach, at most), else 0; describe() flags a measured figure below 90 % of it.
    double scaled_1t = 0;
    std::string describe() const;  // "chains 8:.. 12:.. 16:.. 24:..; N warm-up blocks, T s"
};
const FmaPeak& fma_peak_probe(int threads, KernelIsa isa = KernelIsa::best);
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
// "<cpu model>, <n> cpus, <k> threads/core, L1d <..> L2 <..> L3 <..>, kernels <isa>": the CPU
// (/proc/cpuinfo), whether SMT siblings share a core (cpu0's thread_siblings_list), the cache
// sizes (sysfs cpu0/cache, else sysconf, marked "(sysconf)") and the micro-kernel ISA that runs
// (isa_name(resolve_isa(KernelIsa::best))).
std::string machine_desc();
// "machine: <machine_desc()>, 1-min load <x>" (other engineers share the box).
std::string machine_line();
std::string cpu_model();   // the model name from /proc/cpuinfo
const char* kernel_isa();  // the micro-kernel ISA that runs: isa_name(resolve_isa(KernelIsa::best))
// "\"cpu\":\"<cpu_model()>\",\"isa\":\"<kernel isa>\"" for a bench's JSON summary.
std::string machine_json_fields();
// The source tree: $P3D_SOURCE_DIR, else the checkout this bench was configured from.
std::string source_root();
// The command prefix that runs the Python reference: "PYTHONPATH=<root>/reference /usr/bin/python3".
std::string reference_python();
// The value of --wino-weights ("per-call" or "stored"); false for anything else.
bool parse_wino_weights(const std::string& v, WinoWeights& out);
// Writes t's values (contiguous, row-major) as raw float32 to path (bench/compare's tensor files);
// exits with status 1 naming the path if it cannot be written.
void write_f32(const std::string& path, const Tensor& t);
// The value of --precision ("fp32", "bf16", "fp16", "fp16fma"): exits 2 on anything else, and 4 (one line)
// when this build / CPU cannot run it (layers/precision.h check_precision).
Precision parse_precision_or_exit(const std::string& v, const char* bench);

// One conv of a torchvision ResNet (v1.5: stride on the 3x3) and how often it occurs.
struct ConvCase {
    std::string name;
    Conv2dGeom g;
    int h = 0, w = 0;  // input size
    int count = 1;     // occurrences in the network
    double gflop() const;  // the direct conv's FLOPs
    // The FLOPs the engine executes for it: winograd_exec_gflop where its auto rule picks Winograd
    // (winograd_qualifies, winograd_pays_channels, winograd_pays: layers/conv.cpp's packing), else
    // gflop(). exact: gflop().
    double exec_gflop(bool exact) const;
};
// GFLOP that Winograd F(tile x tile, 3x3) executes in its N^2 GEMMs (N = tile + 2): 2 N^2 cin
// cout per tile of tile x tile outputs (engine/kernels/winograd.cpp's tiling). The transforms
// (mostly adds) are not counted, so a rate from it is a lower bound of the executed rate.
double winograd_exec_gflop(const Conv2dShape& s, int tile);
// Every distinct conv shape of ResNet-{18,34,50,101,152} (depth) at input h x w, batch 1.
std::vector<ConvCase> resnet_conv_cases(int depth, int h, int w);

}  // namespace p3d::bench
