#include "pro3d/tools/golden/golden.h"

#include "engine/check.h"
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
    WeightStore ws(f);
    nlohmann::json cfg;
    try {
        check_json_depth(f.meta("config"), path + ": metadata 'config'");
        cfg = nlohmann::json::parse(f.meta("config"));
    } catch (const nlohmann::json::exception& e) {
        throw_input(path, ": metadata 'config' is not valid JSON");
    }
    GoldenCase c{f, ws, cfg, {}, opt.tie_align, {}};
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

}  // namespace p3d
