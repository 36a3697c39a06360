#include "pro3d/tools/golden/golden.h"

#include <cmath>

#include "engine/check.h"
#include "layers/precision.h"
#include "weights_io/json_depth.h"
#include "weights_io/tensor_file.h"

namespace p3d {

const Tensor& GoldenCase::input(const std::string& name) const {
    auto it = inputs.find(name);
    if (it == inputs.end()) throw_input(file.path(), ": golden input 'in/", name, "' is missing");
    return it->second;
}

std::vector<GoldenGraph> all_golden_graphs() {
    std::vector<GoldenGraph> all;
    for (auto* f : {golden_graphs_layers, golden_graphs_attention, golden_graphs_dino, golden_graphs_bev, golden_graphs_bevgeom,
                    golden_graphs_pro3d})
        for (const GoldenGraph& g : f()) all.push_back(g);
    return all;
}

GoldenReport run_golden(const std::string& path, const GoldenOptions& opt) {
    TensorFile f = TensorFile::open(path);
    GoldenReport rep;
    rep.file = path;
    rep.graph = f.meta("graph");
    nlohmann::json tol_json;
    try {
        check_json_depth(f.meta("tolerance"), path + ": metadata 'tolerance'");
        tol_json = nlohmann::json::parse(f.meta("tolerance"));
    } catch (const nlohmann::json::exception& e) {
        throw_input(path, ": metadata 'tolerance' is not valid JSON");
    }
    check_precision(opt.precision);
    WeightStore ws(f);
    ws.precision = opt.precision;
    nlohmann::json cfg;
    try {
        check_json_depth(f.meta("config"), path + ": metadata 'config'");
        cfg = nlohmann::json::parse(f.meta("config"));
    } catch (const nlohmann::json::exception& e) {
        throw_input(path, ": metadata 'config' is not valid JSON");
    }
    GoldenCase c{f, ws, cfg, {}, opt.tie_align, opt.precision != Precision::fp32, {}};
    std::map<std::string, const TensorInfo*> expected;
    for (const TensorInfo& t : f.tensors()) {
        if (t.name.rfind("in/", 0) == 0) {
            if (t.dtype == DType::I32 || t.dtype == DType::I64) {
                std::vector<int64_t> v = f.read_i64(t);
                Tensor x = Tensor::empty(t.to_shape());
                for (size_t i = 0; i < v.size(); ++i) x.data()[i] = (float)v[i];
                c.inputs[t.name.substr(3)] = x;
            } else {
                c.inputs[t.name.substr(3)] = f.read_f32(t);
            }
        } else if (t.name.rfind("out/", 0) == 0) {
            expected[t.name.substr(4)] = &t;
        }
    }
    if (expected.empty()) throw_input(path, ": golden has no expected outputs (no 'out/' tensors)");
    GoldenFn fn = nullptr;
    for (const GoldenGraph& g : all_golden_graphs())
        if (rep.graph == g.name) fn = g.fn;
    if (!fn) throw_input(path, ": unknown graph '", rep.graph, "'");

    Ctx ctx;
    ctx.exact = opt.exact;
    std::map<std::string, Tensor> got;
    try {
        got = fn(c, ctx);
        rep.notes = c.notes;
        ws.check_all_used();
    } catch (const InputError&) {
        throw;
    } catch (const ShapeError& e) {
        // A layer boundary check: the golden's inputs or config do not fit its graph (e.g. an
        // input smaller than a kernel). That is a bad file, not a numeric mismatch.
        std::string msg = e.what();
        const size_t at = msg.find("' failed: ");
        if (at != std::string::npos) msg = msg.substr(at + 10);
        throw_input(path, ": graph '", rep.graph, "' cannot run these inputs: ", msg);
    } catch (const std::exception& e) {
        rep.error = e.what();
        return rep;
    }
    Tolerance base = Tolerance::from_json(tol_json, Tolerance{});
    rep.pass = true;
    for (auto& [name, info] : expected) {
        Tolerance tol = base;
        if (tol_json.contains("outputs") && tol_json["outputs"].contains(name))
            tol = Tolerance::from_json(tol_json["outputs"][name], base);
        Tensor e = info->dtype == DType::I64 || info->dtype == DType::I32 ? Tensor() : f.read_f32(*info);
        if (!e.defined()) {
            std::vector<int64_t> v = f.read_i64(*info);
            e = Tensor::empty(info->to_shape());
            for (size_t i = 0; i < v.size(); ++i) e.data()[i] = (float)v[i];
        }
        auto it = got.find(name);
        CompareResult r;
        if (it == got.end()) {
            r.name = name;
            r.detail = "  the engine produced no output '" + name + "'\n";
        } else {
            r = compare_tensors(name, it->second, e, tol);
            if (opt.precision != Precision::fp32) {  // the fp32 tolerance does not apply
                r.pass = std::isfinite(r.nmse) && r.nmse <= reduced_precision_nmse_bound(opt.precision);
                r.detail.clear();
            }
        }
        rep.pass = rep.pass && r.pass;
        rep.outputs.push_back(std::move(r));
    }
    if (!opt.dump.empty()) {
        TensorWriter w;
        for (auto& [name, info] : expected) {
            auto it = got.find(name);
            if (it != got.end()) w.add(name, it->second);
        }
        w.set_meta("golden", path);
        w.save(opt.dump);
    }
    return rep;
}

double reduced_precision_nmse_bound(Precision p) {
    // Rounding x to a format of unit roundoff u (bf16: 2^-8, fp16: 2^-11) leaves a relative error
    // of variance ~u^2/3 (uniform in +-u). A bf16 product rounds both operands: NMSE ~2u^2/3 per
    // GEMM layer (fp16 rounds the weights only: u^2/3). Over a chain of up to 100 GEMM layers whose
    // errors add in NMSE: bf16 100 * 2 * 2^-16 / 3 = 1.0e-3, fp16 100 * 2^-22 / 3 = 7.9e-6.
    // fp16fma (gemm_f16_packed) rounds both operands (2 u^2/3) and each of a chunk's 16 fp16
    // partial sums: the j-th (j = 1..16) of a sum of random-sign products of variance s^2 has
    // variance j s^2, its rounding error (u^2/3) j s^2; summed over j, 136 s^2 u^2/3 against the
    // chunk's 16 s^2: 8.5 u^2/3. Per layer 10.5 u^2/3; 100 layers: 100 * 10.5 * 2^-22 / 3 = 8.3e-5.
    const double u = p == Precision::bf16 ? std::ldexp(1.0, -8) : std::ldexp(1.0, -11);
    const double per_layer = p == Precision::bf16 ? 2.0 : p == Precision::fp16fma ? 10.5 : 1.0;
    return p == Precision::fp32 ? 0.0 : 100.0 * per_layer * u * u / 3.0;
}

}  // namespace p3d
