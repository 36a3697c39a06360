// Attention-area kernels against their naive twins on awkward shapes, plus hand-computed checks of
// the deformable-attention sampling rule and thread-count determinism. Seeds are fixed and printed
// in the section names.
#include <catch.hpp>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include "engine/kernels/activations.h"
#include "engine/kernels/attention.h"
#include "engine/kernels/deform_attn.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/norm.h"
#include "engine/kernels/softmax.h"
#include "engine/parallel.h"
#include "test_shapes.h"

using namespace p3d;

namespace {

std::vector<float> randv(size_t n, uint32_t seed, float lo = -1.f, float hi = 1.f) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(lo, hi);
    std::vector<float> v(n);
    for (auto& x : v) x = u(rng);
    return v;
}

bool close(const std::vector<float>& a, const std::vector<float>& e, double atol, double rtol) {
    REQUIRE(a.size() == e.size());
    for (size_t i = 0; i < a.size(); ++i) {
        if (std::isnan(e[i]) && std::isnan(a[i])) continue;
        const double d = std::fabs((double)a[i] - (double)e[i]);
        if (!(d <= atol + rtol * std::fabs((double)e[i]))) {
            UNSCOPED_INFO("first mismatch at " << i << ": got " << a[i] << " expected " << e[i]);
            return false;
        }
    }
    return true;
}

bool bits_equal(const std::vector<float>& a, const std::vector<float>& b) {
    return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

const float kInf = std::numeric_limits<float>::infinity();

}  // namespace

TEST_CASE("layernorm_rows_f32 matches its twin", "[kernel][attention]") {
    uint32_t seed = 1;
    for (int64_t rows : {1, 3, 17})
        for (int64_t d : {1, 2, 15, 16, 17, 33, 256, 1001})
            for (int variant = 0; variant < 4; ++variant) {
                const bool res = variant & 1, affine = variant & 2;
                auto x = randv(rows * d, seed++, -3.f, 5.f), r = randv(rows * d, seed++);
                auto g = randv(d, seed++, 0.5f, 1.5f), b = randv(d, seed++);
                std::vector<float> y(rows * d), yr(rows * d);
                const float* rp = res ? r.data() : nullptr;
                layernorm_rows_f32(rows, d, x.data(), rp, affine ? g.data() : nullptr, affine ? b.data() : nullptr,
                                   1e-5f, y.data());
                layernorm_rows_f32_ref(rows, d, x.data(), rp, affine ? g.data() : nullptr,
                                       affine ? b.data() : nullptr, 1e-5f, yr.data());
                INFO("rows " << rows << " d " << d << " variant " << variant);
                CHECK(close(y, yr, 2e-5, 1e-5));
                // in place over x gives the same result
                std::vector<float> xi = x;
                layernorm_rows_f32(rows, d, xi.data(), rp, affine ? g.data() : nullptr, affine ? b.data() : nullptr,
                                   1e-5f, xi.data());
                CHECK(bits_equal(xi, y));
            }
}

TEST_CASE("groupnorm_nchw_f32 matches its twin", "[kernel][attention]") {
    struct S {
        int64_t n, c, hw, g;
    };
    uint32_t seed = 100;
    for (S s : {S{1, 1, 1, 1}, S{2, 6, 1, 3}, S{2, 32, 35, 8}, S{1, 12, 17, 4}, S{3, 5, 33, 5}, S{1, 64, 16, 32}})
        for (bool affine : {false, true}) {
            auto x = randv(s.n * s.c * s.hw, seed++, -2.f, 4.f);
            auto g = randv(s.c, seed++, 0.5f, 1.5f), b = randv(s.c, seed++);
            std::vector<float> y(x.size()), yr(x.size());
            groupnorm_nchw_f32(s.n, s.c, s.hw, s.g, x.data(), affine ? g.data() : nullptr, affine ? b.data() : nullptr,
                               1e-5f, y.data());
            groupnorm_nchw_f32_ref(s.n, s.c, s.hw, s.g, x.data(), affine ? g.data() : nullptr,
                                   affine ? b.data() : nullptr, 1e-5f, yr.data());
            INFO("n " << s.n << " c " << s.c << " hw " << s.hw << " groups " << s.g << " affine " << affine);
            CHECK(close(y, yr, 2e-5, 1e-5));
        }
}

TEST_CASE("exp_f32 is accurate and exact at the ends", "[kernel][attention]") {
    std::vector<float> x;
    for (float v = -87.f; v <= 88.f; v += 0.0137f) x.push_back(v);
    x.push_back(0.f);
    x.push_back(-kInf);
    x.push_back(-1000.f);
    x.push_back(-87.5f);
    std::vector<float> y(x.size());
    exp_f32((int64_t)x.size(), x.data(), y.data());
    double worst = 0;
    for (size_t i = 0; i + 4 < x.size(); ++i) {
        const double e = std::exp((double)x[i]);
        worst = std::max(worst, std::fabs(y[i] - e) / e);
    }
    CHECK(worst < 5e-7);  // a few ulp
    CHECK(y[x.size() - 4] == 1.f);
    CHECK(y[x.size() - 3] == 0.f);
    CHECK(y[x.size() - 2] == 0.f);
    CHECK(y[x.size() - 1] == 0.f);
}

TEST_CASE("softmax_rows_f32 matches its twin, with masks and fully masked rows", "[kernel][attention]") {
    uint32_t seed = 200;
    for (int64_t rows : {1, 4, 9})
        for (int64_t n : {1, 2, 3, 5, 15, 16, 17, 31, 33, 100, 1000})
            for (int mode = 0; mode < 3; ++mode) {
                auto x = randv(rows * n, seed++, -40.f, 40.f);
                std::vector<float> add;
                int64_t add_rows = mode == 2 ? rows : 1;
                if (mode) {
                    add = randv(add_rows * n, seed++, -2.f, 2.f);
                    auto pick = randv(add.size(), seed++, 0.f, 1.f);
                    for (size_t i = 0; i < add.size(); ++i)
                        if (pick[i] < 0.3f) add[i] = -kInf;
                    if (mode == 2)  // row 0 fully masked
                        for (int64_t j = 0; j < n; ++j) add[j] = -kInf;
                }
                std::vector<float> y(x.size()), yr(x.size());
                softmax_rows_f32(rows, n, x.data(), mode ? add.data() : nullptr, add_rows, y.data());
                softmax_rows_f32_ref(rows, n, x.data(), mode ? add.data() : nullptr, add_rows, yr.data());
                INFO("rows " << rows << " n " << n << " mode " << mode);
                CHECK(close(y, yr, 1e-7, 1e-5));
                if (mode == 2)
                    for (int64_t j = 0; j < n; ++j) CHECK(y[j] == 0.f);
                for (int64_t r = 0; r < rows; ++r) {  // rows sum to 1 unless fully masked
                    double s = 0;
                    bool all_masked = mode != 0;
                    for (int64_t j = 0; j < n; ++j) {
                        s += y[r * n + j];
                        if (mode && add[(r % add_rows) * n + j] != -kInf) all_masked = false;
                    }
                    CHECK(std::fabs(s - (all_masked ? 0.0 : 1.0)) < 1e-5);
                }
            }
}

TEST_CASE("relu_f32 and gelu_f32 match their twins", "[kernel][attention]") {
    for (int64_t n : {1, 7, 16, 17, 40000}) {
        auto x = randv(n, (uint32_t)n, -5.f, 5.f);
        x[0] = std::numeric_limits<float>::quiet_NaN();
        std::vector<float> y(n), yr(n);
        relu_f32(n, x.data(), y.data());
        relu_f32_ref(n, x.data(), yr.data());
        CHECK(std::isnan(y[0]));  // torch.relu keeps NaN
        CHECK(close(y, yr, 0, 0));
        gelu_f32(n, x.data(), y.data());
        gelu_f32_ref(n, x.data(), yr.data());
        CHECK(close(y, yr, 1e-6, 1e-6));
    }
    // gelu(1) = 0.5 (1 + erf(1/sqrt 2)) = 0.8413447460685429
    float one = 1.f, g = 0.f;
    gelu_f32(1, &one, &g);
    CHECK(std::fabs(g - 0.8413447460685429) < 1e-7);
}

namespace {

struct MhaCase {
    int64_t b, h, lq, lk, dh;
    bool seq_first, pad, bias;
};

void run_mha_case(const MhaCase& c, uint32_t seed) {
    const int64_t C = c.h * c.dh;
    MhaShape s;
    s.batch = c.b;
    s.heads = c.h;
    s.lq = c.lq;
    s.lk = c.lk;
    s.dh = c.dh;
    s.scale = 1.f / std::sqrt((float)c.dh);
    auto st = [&](int64_t L, int64_t& sb, int64_t& stt) {
        sb = c.seq_first ? C : L * C;
        stt = c.seq_first ? c.b * C : C;
    };
    st(c.lq, s.q_sb, s.q_st);
    st(c.lk, s.k_sb, s.k_st);
    st(c.lk, s.v_sb, s.v_st);
    st(c.lq, s.o_sb, s.o_st);
    auto q = randv(c.b * c.lq * C, seed, -2.f, 2.f), k = randv(c.b * c.lk * C, seed + 1, -2.f, 2.f),
         v = randv(c.b * c.lk * C, seed + 2);
    std::vector<float> pad(c.b * c.lk, 0.f), bias;
    for (int64_t b = 0; b < c.b; ++b)  // batch b pads its last b keys (batch 1+ may be fully padded when lk <= b)
        for (int64_t j = c.lk - b; j < c.lk; ++j)
            if (j >= 0) pad[b * c.lk + j] = 1.f;
    if (c.bias) {
        bias = randv(c.lq * c.lk, seed + 3, -1.f, 1.f);
        auto pick = randv(bias.size(), seed + 4, 0.f, 1.f);
        for (size_t i = 0; i < bias.size(); ++i)
            if (pick[i] < 0.2f) bias[i] = -kInf;
    }
    std::vector<float> o(c.b * c.lq * C, 7.f), orf(o.size(), 7.f);
    const int threads = num_threads();
    std::vector<float> scratch(mha_scratch_floats(s, threads));
    mha_f32(s, q.data(), k.data(), v.data(), c.pad ? pad.data() : nullptr, c.bias ? bias.data() : nullptr, o.data(),
            scratch.data(), threads);
    mha_f32_ref(s, q.data(), k.data(), v.data(), c.pad ? pad.data() : nullptr, c.bias ? bias.data() : nullptr,
                orf.data());
    INFO("B " << c.b << " H " << c.h << " lq " << c.lq << " lk " << c.lk << " dh " << c.dh << " seq_first "
              << c.seq_first << " pad " << c.pad << " bias " << c.bias << " seed " << seed);
    CHECK(close(o, orf, 2e-6, 2e-5));
}

}  // namespace

TEST_CASE("mha_f32 matches its twin on awkward shapes, layouts and masks", "[kernel][attention]") {
    uint32_t seed = 300;
    for (int64_t dh : {1, 5, 8, 16, 17, 32, 64, 80})
        for (int64_t lq : {1, 5, 13})
            for (int64_t lk : {1, 7, 16, 33}) {
                run_mha_case({1, 2, lq, lk, dh, false, false, false}, seed);
                run_mha_case({3, 3, lq, lk, dh, true, true, lk > 1}, seed + 10);
                seed += 20;
            }
    run_mha_case({2, 8, 37, 129, 32, false, true, true}, 999);
}

TEST_CASE("mha_f32: a fully masked query outputs zeros", "[kernel][attention]") {
    MhaShape s;
    s.batch = 1;
    s.heads = 1;
    s.lq = 2;
    s.lk = 3;
    s.dh = 4;
    s.q_sb = s.k_sb = s.v_sb = s.o_sb = 0;
    s.q_st = s.k_st = s.v_st = s.o_st = 4;
    auto q = randv(8, 1), k = randv(12, 2), v = randv(12, 3);
    std::vector<float> pad = {1.f, 1.f, 1.f}, o(8, 5.f), scratch(mha_scratch_floats(s, num_threads()));
    mha_f32(s, q.data(), k.data(), v.data(), pad.data(), nullptr, o.data(), scratch.data(), num_threads());
    for (float x : o) CHECK(x == 0.f);
}

TEST_CASE("mha_f32 with a single key returns that key's value", "[kernel][attention]") {
    // softmax over one key is exactly 1: o = v, whatever q and k are (independent oracle)
    MhaShape s;
    s.batch = 2;
    s.heads = 2;
    s.lq = 3;
    s.lk = 1;
    s.dh = 3;
    s.q_sb = 18;
    s.q_st = 6;
    s.k_sb = s.v_sb = 6;
    s.k_st = s.v_st = 6;
    s.o_sb = 18;
    s.o_st = 6;
    s.scale = 0.5f;
    auto q = randv(36, 4), k = randv(12, 5), v = randv(12, 6);
    std::vector<float> o(36), scratch(mha_scratch_floats(s, num_threads()));
    mha_f32(s, q.data(), k.data(), v.data(), nullptr, nullptr, o.data(), scratch.data(), num_threads());
    for (int b = 0; b < 2; ++b)
        for (int i = 0; i < 3; ++i)
            for (int c = 0; c < 6; ++c) CHECK(o[b * 18 + i * 6 + c] == v[b * 6 + c]);
}

namespace {

struct MsdaData {
    MsdaShape s;
    MsdaLevels lv;
    std::vector<float> value, ref, off, logits;
};

MsdaData make_msda(int64_t B, int64_t lq, int64_t M, int64_t P, int64_t dh, std::vector<int64_t> hw, int ref_dim,
                   bool seq_first, uint32_t seed) {
    MsdaData d;
    d.lv = MsdaLevels::from_hw(hw.data(), (int)hw.size() / 2);
    const int64_t L = d.lv.n, N = d.lv.tokens();
    d.s.batch = B;
    d.s.lq = lq;
    d.s.heads = M;
    d.s.points = P;
    d.s.dh = dh;
    d.s.ref_dim = ref_dim;
    d.s.q_sb = seq_first ? 1 : lq;
    d.s.q_st = seq_first ? B : 1;
    d.s.v_sb = seq_first ? 1 : N;
    d.s.v_st = seq_first ? B : 1;
    d.value = randv(B * N * M * dh, seed);
    d.ref = randv(B * lq * L * ref_dim, seed + 1, -0.1f, 1.1f);
    if (ref_dim == 4)
        for (int64_t i = 0; i < B * lq * L; ++i) {
            d.ref[i * 4 + 2] = std::fabs(d.ref[i * 4 + 2]) * 0.5f + 0.01f;
            d.ref[i * 4 + 3] = std::fabs(d.ref[i * 4 + 3]) * 0.5f + 0.01f;
        }
    d.off = randv(B * lq * M * L * P * 2, seed + 2, -4.f, 4.f);
    d.logits = randv(B * lq * M * L * P, seed + 3, -3.f, 3.f);
    return d;
}

std::vector<float> msda_out(const MsdaData& d, bool ref_impl) {
    std::vector<float> o(d.s.batch * d.s.lq * d.s.heads * d.s.dh, 9.f);
    (ref_impl ? ms_deform_attn_f32_ref : ms_deform_attn_f32)(d.s, d.lv, d.value.data(), d.ref.data(), d.off.data(),
                                                            d.logits.data(), o.data());
    return o;
}

std::vector<float> msda_plain(const MsdaData& d) {
    std::vector<float> o(d.s.batch * d.s.lq * d.s.heads * d.s.dh, 9.f);
    ms_deform_attn_f32_plain(d.s, d.lv, d.value.data(), d.ref.data(), d.off.data(), d.logits.data(), o.data());
    return o;
}

// The vector paths against the plain one: bit for bit, except the AVX-512 16-sample tap pass,
// which is held to the tolerance the naive twin gets (its equality is not promised).
void check_fast_vs_plain(const MsdaData& d) {
    const auto fast = msda_out(d, false), plain = msda_plain(d);
    const int64_t LP = d.lv.n * d.s.points;
#if defined(__x86_64__)
    if (LP == 16) {
        CHECK(close(fast, plain, 2e-6, 1e-5));
        return;
    }
#endif
    (void)LP;
    CHECK(bits_equal(fast, plain));
}

}  // namespace

TEST_CASE("ms_deform_attn_f32: the vector tap pass and gather give the plain path's bits", "[kernel][attention]") {
    // L*P = 1 .. 25 (every remainder mod 4: NEON's padded last group of samples), odd head dims
    uint32_t seed = 700;
    const std::vector<std::vector<int64_t>> levels = {{1, 1},
                                                      {5, 7, 1, 1},
                                                      {17, 23, 9, 12, 3, 1, 1, 1},
                                                      {2, 2, 4, 4, 8, 8, 16, 16, 1, 3},
                                                      {3, 2, 2, 5, 1, 1, 4, 3, 2, 2}};
    const bool reduced = testutil::reduced_shapes();
    for (const auto& hw : levels)
        for (int64_t P : {1, 2, 3, 4, 5})
            for (int64_t dh : {1, 3, 5, 17, 31, 32, 33, 150}) {
                if (reduced && (dh == 31 || dh == 150) && P != 3) continue;
                for (int ref_dim : {2, 4}) {
                    const bool sf = (seed & 1) != 0;
                    MsdaData d = make_msda(sf ? 2 : 1, 5, dh > 32 ? 2 : 3, P, dh, hw, ref_dim, sf, seed++);
                    INFO("levels " << hw.size() / 2 << " points " << P << " dh " << dh << " ref_dim " << ref_dim
                                   << " seq_first " << sf);
                    check_fast_vs_plain(d);
                }
            }
    // DINO's configuration with non-finite and huge offsets, and samples on pixel centres and
    // borders (integer and half-integer h_im, w_im: floor and the skip rule at their edges)
    for (int rd : {4, 2}) {
        MsdaData d = make_msda(2, 33, 8, 4, 32, {20, 36, 10, 18, 5, 9, 3, 5}, rd, rd == 2, 177 + rd);
        d.off[3] = std::numeric_limits<float>::quiet_NaN();
        d.off[40] = kInf;
        d.off[77] = -kInf;
        d.off[100] = 1e30f;
        d.off[101] = -1e30f;
        for (size_t i = 200; i < 1200; ++i) d.off[i] = std::round(d.off[i] * 2.f) * 0.5f;
        for (size_t i = 0; i < d.ref.size(); i += 7) d.ref[i] = std::round(d.ref[i] * 8.f) / 8.f;
        INFO("DINO config, ref_dim " << rd);
        check_fast_vs_plain(d);
        CHECK(close(msda_out(d, false), msda_out(d, true), 2e-6, 1e-5));
    }
}

TEST_CASE("ms_deform_attn_bf16v: ms_deform_attn_f32 on the widened values, bit for bit", "[kernel][attention][bf16]") {
    // the value tensor as bf16 bits: the fast and plain paths must equal the fp32 ones run on the
    // same values widened to fp32 (the widening is exact), for every tap path and slice tail
    uint32_t seed = 900;
    const std::vector<std::vector<int64_t>> levels = {
        {5, 7, 1, 1}, {20, 36, 10, 18, 5, 9, 3, 5}, {3, 2, 2, 5, 1, 1, 4, 3, 2, 2}};
    for (const auto& hw : levels)
        for (int64_t P : {1, 3, 4})
            for (int64_t dh : {1, 17, 32, 33, 150})
                for (int ref_dim : {2, 4}) {
                    const bool sf = (seed & 1) != 0;
                    MsdaData d = make_msda(sf ? 2 : 1, 9, dh > 32 ? 2 : 8, P, dh, hw, ref_dim, sf, seed++);
                    std::vector<uint16_t> vb(d.value.size());
                    for (size_t i = 0; i < vb.size(); ++i) {
                        vb[i] = bf16_bits(d.value[i]);
                        d.value[i] = bf16_to_f32(vb[i]);
                    }
                    const size_t n = (size_t)(d.s.batch * d.s.lq * d.s.heads * d.s.dh);
                    std::vector<float> fast(n, 9.f), plain(n, 9.f);
                    ms_deform_attn_bf16v(d.s, d.lv, vb.data(), d.ref.data(), d.off.data(), d.logits.data(), fast.data());
                    ms_deform_attn_bf16v_plain(d.s, d.lv, vb.data(), d.ref.data(), d.off.data(), d.logits.data(),
                                               plain.data());
                    INFO("levels " << hw.size() / 2 << " points " << P << " dh " << dh << " ref_dim " << ref_dim
                                   << " seq_first " << sf);
                    CHECK(bits_equal(fast, msda_out(d, false)));
                    CHECK(bits_equal(plain, msda_plain(d)));
                }
}

TEST_CASE("ms_deform_attn_f32 matches its twin", "[kernel][attention]") {
    uint32_t seed = 500;
    const std::vector<std::vector<int64_t>> levels = {
        {1, 1}, {5, 7, 1, 1}, {17, 23, 9, 12, 3, 1, 1, 1}, {2, 2, 4, 4, 8, 8, 16, 16, 1, 3}};
    for (const auto& hw : levels)
        for (int64_t dh : {1, 5, 16, 17, 32, 48, 150})
            for (int ref_dim : {2, 4})
                for (bool sf : {false, true}) {
                    MsdaData d = make_msda(sf ? 3 : 1, 7, dh > 32 ? 2 : 3, 3, dh, hw, ref_dim, sf, seed++);
                    INFO("levels " << hw.size() / 2 << " dh " << dh << " ref_dim " << ref_dim << " seq_first " << sf);
                    CHECK(close(msda_out(d, false), msda_out(d, true), 2e-6, 1e-5));
                }
    // DINO's configuration (L*P = 16: the AVX-512 tap path), boxes and points, with non-finite
    // offsets (NaN, +-inf, huge): those samples are skipped by both
    for (int rd : {4, 2}) {
        MsdaData d = make_msda(2, 33, 8, 4, 32, {20, 36, 10, 18, 5, 9, 3, 5}, rd, rd == 2, 77 + rd);
        d.off[3] = std::numeric_limits<float>::quiet_NaN();
        d.off[40] = kInf;
        d.off[77] = -kInf;
        d.off[100] = 1e30f;
        d.off[101] = -1e30f;
        INFO("DINO config, ref_dim " << rd);
        CHECK(close(msda_out(d, false), msda_out(d, true), 2e-6, 1e-5));
    }
}

TEST_CASE("ms_deform_attn_f32 sampling rule at the borders (hand-computed)", "[kernel][attention]") {
    // One level 4 x 4 (so every location below is exact in float), one head, one point, Dh 1,
    // value(y, x) = 1 + y * 4 + x. Logits of a single point give weight 1. With ref = 0 and
    // offsets in pixels: h_im = off_y - 0.5, w_im = off_x - 0.5.
    std::vector<int64_t> hw = {4, 4};
    MsdaData d = make_msda(1, 1, 1, 1, 1, hw, 2, false, 1);
    for (int i = 0; i < 16; ++i) d.value[i] = 1.f + (float)i;
    d.logits = {0.f};
    auto sample = [&](float rx, float ry, float ox, float oy) {
        d.ref = {rx, ry};
        d.off = {ox, oy};
        return msda_out(d, false)[0];
    };
    auto v = [](int y, int x) { return 1.f + (float)(y * 4 + x); };
    // pixel centre (1, 2): ref = ((2 + 0.5) / 4, (1 + 0.5) / 4)
    CHECK(sample(2.5f / 4, 1.5f / 4, 0, 0) == v(1, 2));
    // h_im exactly -1 (and w_im inside): skipped -> 0
    CHECK(sample(0.5f, 0.f, 0.f, -0.5f) == 0.f);
    // h_im = -0.5: half of row 0 (w_im = 1.5: between columns 1 and 2)
    CHECK(sample(0.f, 0.f, 2.f, 0.f) == Approx(0.5f * 0.5f * (v(0, 1) + v(0, 2))).epsilon(1e-6));
    // h_im = H - 1 = 3 exactly: the last row, full weight; w_im = 0
    CHECK(sample(0.f, 1.f, 0.5f, -0.5f) == v(3, 0));
    // h_im = 3.5 (between H-1 and H): half of the last row
    CHECK(sample(0.f, 1.f, 0.5f, 0.f) == Approx(0.5f * v(3, 0)).epsilon(1e-6));
    // h_im = H exactly: skipped
    CHECK(sample(0.f, 1.f, 0.5f, 0.5f) == 0.f);
    // w_im = -0.25 (between -1 and 0): 0.75 of column 0
    CHECK(sample(0.f, 0.f, 0.25f, 1.5f) == Approx(0.75f * v(1, 0)).epsilon(1e-6));
    // far outside
    CHECK(sample(0.f, 0.f, -30.f, 2.f) == 0.f);
    CHECK(sample(1.f, 1.f, 30.f, 30.f) == 0.f);
    // NaN location: skipped, no crash
    CHECK(sample(std::numeric_limits<float>::quiet_NaN(), 0.5f, 0.f, 0.f) == 0.f);
    // 4-d box reference: loc = c + off / P * wh * 0.5 with P = 1: off 1, w 0.5 -> +0.25
    d.s.ref_dim = 4;
    d.ref = {0.125f, 0.375f, 0.5f, 0.5f};  // centre pixel (1, 0) ... shifted by (0.25, 0.25) -> pixel (2, 1)
    d.off = {1.f, 1.f};
    CHECK(msda_out(d, false)[0] == v(2, 1));
}

TEST_CASE("attention kernels are bit-identical for 1 and 2 threads", "[kernel][attention]") {
    const int before = num_threads();
    MsdaData d = make_msda(2, 45, 8, 4, 32, {12, 20, 6, 10, 3, 5, 2, 3}, 2, false, 5);
    MhaShape s;
    s.batch = 2;
    s.heads = 4;
    s.lq = 29;
    s.lk = 41;
    s.dh = 16;
    s.scale = 0.25f;
    s.q_sb = 29 * 64;
    s.k_sb = s.v_sb = 41 * 64;
    s.o_sb = 29 * 64;
    s.q_st = s.k_st = s.v_st = s.o_st = 64;
    auto q = randv(2 * 29 * 64, 1), k = randv(2 * 41 * 64, 2), v = randv(2 * 41 * 64, 3);
    auto x = randv(37 * 256, 4);
    std::vector<std::vector<float>> outs;
    for (int t : {1, 2}) {
        set_num_threads(t);
        outs.push_back(msda_out(d, false));
        std::vector<float> o(2 * 29 * 64), scratch(mha_scratch_floats(s, t));
        mha_f32(s, q.data(), k.data(), v.data(), nullptr, nullptr, o.data(), scratch.data(), t);
        outs.push_back(o);
        std::vector<float> y(x.size());
        layernorm_rows_f32(37, 256, x.data(), nullptr, nullptr, nullptr, 1e-5f, y.data());
        outs.push_back(y);
        softmax_rows_f32(37, 256, x.data(), nullptr, 1, y.data());
        outs.push_back(y);
    }
    set_num_threads(before);
    for (size_t i = 0; i < 4; ++i) CHECK(bits_equal(outs[i], outs[i + 4]));
}
