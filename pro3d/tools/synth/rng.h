#pragma once
// Deterministic random numbers for SynRoad: splitmix64 only (no std:: distributions, whose output
// is implementation-defined), so the same seed gives the same bytes with any standard library.
#include <cmath>
#include <cstdint>

// Same rounding for any -march: no fused multiply-add in SynRoad code (docs/synroad.md).
#pragma GCC push_options
#pragma GCC optimize("fp-contract=off")

namespace p3d::synth {

inline uint64_t splitmix64(uint64_t x) {
    x += 0x9E3779B97F4A7C15ull;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
    return x ^ (x >> 31);
}

// Stateless hash of up to three integers (textures, per-pixel noise).
inline uint64_t hash3(uint64_t a, uint64_t b, uint64_t c) {
    return splitmix64(a * 0x9E3779B97F4A7C15ull ^ splitmix64(b + 0x632BE59BD9B4E019ull) ^ (c << 17 | c >> 47));
}
inline float hash_unit(uint64_t h) { return (float)(h >> 40) * (1.0f / 16777216.0f); }  // [0, 1)

struct Rng {
    uint64_t s;
    explicit Rng(uint64_t seed) : s(splitmix64(seed ^ 0xD1B54A32D192ED03ull)) {}
    uint64_t next() {
        s += 0x9E3779B97F4A7C15ull;
        uint64_t z = s;
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        return z ^ (z >> 31);
    }
    double uniform() { return (double)(next() >> 11) * (1.0 / 9007199254740992.0); }  // [0, 1)
    double range(double a, double b) { return a + (b - a) * uniform(); }
    int below(int n) { return (int)((next() >> 33) % (uint64_t)n); }  // [0, n)
    bool chance(double p) { return uniform() < p; }
    // Normal via Box-Muller (one value per call; deterministic given IEEE log/sqrt/cos).
    double normal(double mean, double sd) {
        double u1 = uniform(), u2 = uniform();
        if (u1 < 1e-300) u1 = 1e-300;
        return mean + sd * std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
    }
    // Index drawn with the given non-negative weights.
    int weighted(const double* w, int n) {
        double tot = 0;
        for (int i = 0; i < n; ++i) tot += w[i];
        double r = uniform() * tot;
        for (int i = 0; i < n; ++i) {
            if (r < w[i]) return i;
            r -= w[i];
        }
        return n - 1;
    }
};

}  // namespace p3d::synth

#pragma GCC pop_options
