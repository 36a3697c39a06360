#include "weights_io/weight_store.h"

#include "engine/check.h"
#include "weights_io/json_depth.h"

namespace p3d {

WeightStore::WeightStore(const TensorFile& f, std::vector<std::string> ignore_prefixes)
    : f_(f), ignore_(std::move(ignore_prefixes)) {}

bool WeightStore::ignored(const std::string& name) const {
    for (const auto& p : ignore_)
        if (name.compare(0, p.size(), p) == 0) return true;
    return false;
}

bool WeightStore::has(const std::string& name) const { return !ignored(name) && f_.find(name) != nullptr; }

const TensorInfo& WeightStore::info(const std::string& name) const {
    const TensorInfo* t = ignored(name) ? nullptr : f_.find(name);
    if (!t) throw_input(f_.path(), ": tensor '", name, "': missing (the model needs it)");
    return *t;
}

Tensor WeightStore::get(const std::string& name, const Shape& expected) {
    const TensorInfo& t = info(name);
    if (t.to_shape() != expected)
        throw_input(f_.path(), ": tensor '", name, "': shape ", t.to_shape().to_string(), ", the model expects ",
                    expected.to_string());
    used_.insert(name);
    Tensor out = f_.read_f32(t);
    f_.release_pages(t);
    return out;
}

Tensor WeightStore::get(const std::string& name) {
    const TensorInfo& t = info(name);
    used_.insert(name);
    Tensor out = f_.read_f32(t);
    f_.release_pages(t);
    return out;
}

std::vector<int64_t> WeightStore::get_i64(const std::string& name, const Shape& expected) {
    const TensorInfo& t = info(name);
    if (t.to_shape() != expected)
        throw_input(f_.path(), ": tensor '", name, "': shape ", t.to_shape().to_string(), ", the model expects ",
                    expected.to_string());
    used_.insert(name);
    return f_.read_i64(t);
}

void WeightStore::skip(const std::string& name) {
    if (f_.find(name)) used_.insert(name);
}

void WeightStore::check_all_used() const {
    std::string unused;
    int n = 0;
    for (const auto& t : f_.tensors()) {
        if (ignored(t.name) || used_.count(t.name)) continue;
        if (n < 5) unused += (n ? ", '" : "'") + t.name + "'";
        ++n;
    }
    if (n) throw_input(f_.path(), ": ", n, " tensor(s) in the file are not used by the model: ", unused, n > 5 ? ", ..." : "");
}

nlohmann::json WeightStore::config() const {
    const std::string& s = f_.meta("config");
    try {
        check_json_depth(s, f_.path() + ": metadata 'config'");
        return nlohmann::json::parse(s);
    } catch (const nlohmann::json::exception& e) {
        throw_input(f_.path(), ": metadata 'config' is not valid JSON (", e.what(), ")");
    }
}

}  // namespace p3d
