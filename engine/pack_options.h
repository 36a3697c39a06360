#pragma once
// Load-time choice of how 3x3 convolution weights are kept (docs/perf.md, "Memory").
namespace p3d {

enum class WinoWeights {
    per_call,  // direct panels only; each Winograd call rebuilds U = G g G^T from them into arena
               // scratch (one conv's U at a time): least memory, a few % slower on small maps
    stored,    // U kept (4x the 3x3 weights), no direct panels for the convs that take Winograd:
               // fastest; such a model cannot run `exact`
    both,      // U and the direct panels (benchmarks and tests that compare the two paths)
    none,      // no Winograd weights: the direct (exact) path only
};

}  // namespace p3d
