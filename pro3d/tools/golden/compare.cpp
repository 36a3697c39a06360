#include "pro3d/tools/golden/compare.h"

#include <cmath>
#include <cstdio>

namespace p3d {

Tolerance Tolerance::from_json(const nlohmann::json& j, const Tolerance& base) {
    Tolerance t = base;
    if (!j.is_object()) return t;
    if (j.contains("atol")) t.atol = j["atol"].get<double>();
    if (j.contains("rtol")) t.rtol = j["rtol"].get<double>();
    if (j.contains("nmse")) t.nmse = j["nmse"].get<double>();
    if (j.contains("mode")) t.mode = j["mode"].get<std::string>();
    if (j.contains("row_atol")) t.row_atol = j["row_atol"].get<std::vector<double>>();
    return t;
}

static bool same_special(float a, float e) {
    if (std::isnan(e)) return std::isnan(a);
    if (std::isinf(e)) return a == e;
    return false;
}

static CompareResult compare_rows(const std::string& name, const Tensor& a, const Tensor& e, const Tolerance& tol) {
    CompareResult r;
    r.name = name;
    const int64_t D = e.ndim() >= 2 ? e.dim(-1) : 1;
    const int64_t Ka = D ? a.numel() / D : 0, Ke = D ? e.numel() / D : 0;
    if (Ka != Ke) {
        r.detail = "row count " + std::to_string(Ka) + " != expected " + std::to_string(Ke);
        return r;
    }
    std::vector<char> used((size_t)Ka, 0);
    double se = 0, sd = 0;
    char buf[256];
    for (int64_t i = 0; i < Ke; ++i) {
        const float* er = e.data() + i * D;
        int64_t best = -1;
        double best_d = 1e300;
        for (int64_t j = 0; j < Ka; ++j) {
            if (used[(size_t)j]) continue;
            const float* ar = a.data() + j * D;
            bool ok = true;
            double dist = 0;
            for (int64_t c = 0; c < D && ok; ++c) {
                double at = c < (int64_t)tol.row_atol.size() ? tol.row_atol[(size_t)c] : tol.atol;
                double d = std::fabs((double)ar[c] - er[c]);
                if (!(d <= at + tol.rtol * std::fabs((double)er[c])) && !same_special(ar[c], er[c])) ok = false;
                dist += d;
            }
            if (ok && dist < best_d) {
                best_d = dist;
                best = j;
            }
        }
        if (best < 0) {
            if (r.mismatches < 5) {
                std::string row;
                for (int64_t c = 0; c < D && c < 9; ++c) {
                    std::snprintf(buf, sizeof buf, "%s%.6g", c ? " " : "", er[c]);
                    row += buf;
                }
                r.detail += "  expected row " + std::to_string(i) + " [" + row + "] has no match\n";
            }
            ++r.mismatches;
            continue;
        }
        used[(size_t)best] = 1;
        const float* ar = a.data() + best * D;
        for (int64_t c = 0; c < D; ++c) {
            if (same_special(ar[c], er[c])) continue;
            double d = std::fabs((double)ar[c] - er[c]);
            r.max_abs = std::max(r.max_abs, d);
            r.max_rel = std::max(r.max_rel, d / std::max(1e-12, (double)std::fabs(er[c])));
            se += (double)er[c] * er[c];
            sd += d * d;
        }
    }
    r.nmse = sd / std::max(se, 1e-30);
    r.pass = r.mismatches == 0 && r.nmse <= tol.nmse;
    return r;
}

CompareResult compare_tensors(const std::string& name, const Tensor& a, const Tensor& e, const Tolerance& tol) {
    if (tol.mode == "rows") return compare_rows(name, a, e, tol);
    CompareResult r;
    r.name = name;
    if (a.shape() != e.shape()) {
        r.detail = "shape " + a.shape().to_string() + " != expected " + e.shape().to_string();
        return r;
    }
    double se = 0, sd = 0;
    char buf[256];
    const int64_t n = e.numel();
    for (int64_t i = 0; i < n; ++i) {
        const float av = a.data()[i], ev = e.data()[i];
        bool ok;
        double d = 0;
        if (!std::isfinite(ev) || !std::isfinite(av)) {
            ok = same_special(av, ev);
            if (!ok) d = INFINITY;
        } else {
            d = std::fabs((double)av - ev);
            ok = d <= tol.atol + tol.rtol * std::fabs((double)ev);
            se += (double)ev * ev;
            sd += d * d;
            r.max_abs = std::max(r.max_abs, d);
            r.max_rel = std::max(r.max_rel, d / std::max(1e-12, (double)std::fabs(ev)));
        }
        if (!ok) {
            if (r.mismatches < 5) {
                std::snprintf(buf, sizeof buf, "  [%lld] got %.9g expected %.9g (diff %.3g)\n", (long long)i, av, ev, d);
                r.detail += buf;
            }
            ++r.mismatches;
            if (std::isinf(d)) r.max_abs = INFINITY;
        }
    }
    r.nmse = sd / std::max(se, 1e-30);
    r.pass = r.mismatches == 0 && r.nmse <= tol.nmse;
    if (r.nmse > tol.nmse) {
        std::snprintf(buf, sizeof buf, "  NMSE %.3g above tolerance %.3g\n", r.nmse, tol.nmse);
        r.detail += buf;
    }
    return r;
}

}  // namespace p3d
