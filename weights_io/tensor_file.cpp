#include "weights_io/tensor_file.h"

#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>
#include <fstream>
#include <limits>
#include <set>

#include <nlohmann/json.hpp>

#include "engine/check.h"
#include "weights_io/atomic_file.h"
#include "weights_io/mapped_file.h"
#include "weights_io/json_depth.h"

namespace p3d {

using json = nlohmann::json;

const char* dtype_name(DType d) {
    switch (d) {
        case DType::F32: return "F32";
        case DType::F16: return "F16";
        case DType::BF16: return "BF16";
        case DType::I32: return "I32";
        case DType::I64: return "I64";
    }
    return "?";
}
size_t dtype_size(DType d) {
    switch (d) {
        case DType::F32: return 4;
        case DType::F16: return 2;
        case DType::BF16: return 2;
        case DType::I32: return 4;
        case DType::I64: return 8;
    }
    return 0;
}

int64_t TensorInfo::numel() const {
    int64_t n = 1;
    for (int64_t d : shape) n *= d;
    return n;
}

namespace {

bool parse_dtype(const std::string& s, DType& d) {
    static const std::pair<const char*, DType> tab[] = {
        {"F32", DType::F32}, {"F16", DType::F16}, {"BF16", DType::BF16}, {"I32", DType::I32}, {"I64", DType::I64}};
    for (auto& [n, v] : tab)
        if (s == n) {
            d = v;
            return true;
        }
    return false;
}

uint64_t read_u64le(const uint8_t* p) {
    uint64_t v = 0;
    for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
    return v;
}

float half_to_float(uint16_t h) {
    uint32_t sign = (uint32_t)(h & 0x8000) << 16, exp = (h >> 10) & 0x1f, man = h & 0x3ff, bits;
    if (exp == 0) {
        if (man == 0) {
            bits = sign;
        } else {  // subnormal: normalise
            int e = -1;
            do {
                ++e;
                man <<= 1;
            } while (!(man & 0x400));
            bits = sign | ((uint32_t)(127 - 15 - e) << 23) | ((man & 0x3ff) << 13);
        }
    } else if (exp == 31) {
        bits = sign | 0x7f800000u | (man << 13);
    } else {
        bits = sign | ((exp + 127 - 15) << 23) | (man << 13);
    }
    float f;
    std::memcpy(&f, &bits, 4);
    return f;
}

}  // namespace

TensorFile TensorFile::open(const std::string& path) {
    TensorFile f;
    f.path_ = path;
    f.map_ = std::make_shared<MappedFile>(path);
    f.parse(f.map_->data(), f.map_->size());
    return f;
}

TensorFile TensorFile::from_bytes(const std::string& where, const uint8_t* data, size_t size) {
    TensorFile f;
    f.path_ = where;
    f.mem_ = std::make_shared<std::vector<uint8_t>>(data, data + size);
    f.parse(f.mem_->data(), f.mem_->size());
    return f;
}

void TensorFile::parse(const uint8_t* p, const uint64_t size) {
    TensorFile& f = *this;
    const std::string& path = path_;
    if (size < 8) throw_input(path, ": file is ", size, " bytes, shorter than the 8-byte header length");
    const uint64_t hlen = read_u64le(p);
    if (hlen > kMaxHeaderBytes)
        throw_input(path, ": header length ", hlen, " exceeds the cap of ", kMaxHeaderBytes, " bytes");
    if (hlen > size - 8)
        throw_input(path, ": header length ", hlen, " runs past the end of the file (", size, " bytes)");
    if (hlen < 2) throw_input(path, ": header of ", hlen, " bytes cannot hold a JSON object");
    // One parse; the callback sees every top-level key, because nlohmann's object silently keeps
    // only the last of duplicate keys.
    json h;
    std::set<std::string> seen;
    std::string dup;
    json::parser_callback_t cb = [&](int depth, json::parse_event_t ev, json& parsed) {
        if (ev == json::parse_event_t::key && depth == 1 && dup.empty()) {
            std::string k = parsed.get<std::string>();
            if (!seen.insert(k).second) dup = k;
        }
        return true;
    };
    try {
        check_json_depth(reinterpret_cast<const char*>(p + 8), reinterpret_cast<const char*>(p + 8 + hlen), path + ": header");
        h = json::parse(p + 8, p + 8 + hlen, cb);
    } catch (const json::exception& e) {
        throw_input(path, ": header is not valid JSON (", e.what(), ")");
    }
    if (!dup.empty()) throw_input(path, ": tensor '", dup, "': duplicate name");
    if (!h.is_object()) throw_input(path, ": header is not a JSON object");
    const uint64_t data_size = size - 8 - hlen;
    f.data_section_ = p + 8 + hlen;

    for (auto it = h.begin(); it != h.end(); ++it) {
        const std::string& name = it.key();
        const json& v = it.value();
        if (name == "__metadata__") {
            if (!v.is_object()) throw_input(path, ": __metadata__ is not an object");
            for (auto m = v.begin(); m != v.end(); ++m) {
                if (!m.value().is_string())
                    throw_input(path, ": __metadata__ key '", m.key(), "' is not a string");
                f.meta_[m.key()] = m.value().get<std::string>();
            }
            continue;
        }
        auto bad = [&](const auto&... a) { throw_input(path, ": tensor '", name, "': ", a...); };
        if (!v.is_object()) bad("entry is not an object");
        for (auto k = v.begin(); k != v.end(); ++k)
            if (k.key() != "dtype" && k.key() != "shape" && k.key() != "data_offsets")
                bad("unexpected field '", k.key(), "'");
        if (!v.contains("dtype")) bad("missing field 'dtype'");
        if (!v.contains("shape")) bad("missing field 'shape'");
        if (!v.contains("data_offsets")) bad("missing field 'data_offsets'");
        TensorInfo t;
        t.name = name;
        if (!v["dtype"].is_string() || !parse_dtype(v["dtype"].get<std::string>(), t.dtype))
            bad("unknown dtype ", v["dtype"].dump());
        const json& sh = v["shape"];
        if (!sh.is_array()) bad("shape is not an array");
        if (sh.size() > (size_t)Shape::kMaxDims) bad("shape has ", sh.size(), " dims (max ", Shape::kMaxDims, ")");
        uint64_t numel = 1;
        const uint64_t lim = std::numeric_limits<int64_t>::max() / 8;
        for (const json& d : sh) {
            if (!d.is_number_integer()) bad("shape entry ", d.dump(), " is not an integer");
            int64_t dv = d.get<int64_t>();
            if (dv < 0 || (d.is_number_unsigned() && d.get<uint64_t>() > (uint64_t)lim)) bad("negative or huge dimension ", d.dump());
            if (dv != 0 && numel > lim / (uint64_t)dv) bad("element count overflows");
            numel *= (uint64_t)dv;
            t.shape.push_back(dv);
        }
        if (numel > kMaxTensorElements) bad(numel, " elements, more than the limit of ", kMaxTensorElements);
        const json& off = v["data_offsets"];
        if (!off.is_array() || off.size() != 2 || !off[0].is_number_unsigned() || !off[1].is_number_unsigned())
            bad("data_offsets must be two non-negative integers");
        t.begin = off[0].get<uint64_t>();
        t.end = off[1].get<uint64_t>();
        if (t.end < t.begin) bad("data_offsets end ", t.end, " < begin ", t.begin);
        if (t.end > data_size)
            bad("data_offsets [", t.begin, ", ", t.end, ") outside the data section of ", data_size, " bytes");
        if (t.end - t.begin != numel * dtype_size(t.dtype))
            bad("byte range of ", t.end - t.begin, " bytes != ", numel, " elements x ", dtype_size(t.dtype),
                " bytes (", dtype_name(t.dtype), ")");
        if (f.index_.count(name)) bad("duplicate name");
        f.index_[name] = f.infos_.size();
        f.infos_.push_back(std::move(t));
    }
    // Ranges: sorted, without overlap (zero-size tensors may share a position).
    std::vector<const TensorInfo*> by_off;
    for (const auto& t : f.infos_) by_off.push_back(&t);
    std::sort(by_off.begin(), by_off.end(), [](auto a, auto b) {
        return a->begin != b->begin ? a->begin < b->begin : a->end < b->end;
    });
    // ... and contiguous from 0 to the end of the file, as the safetensors library requires.
    uint64_t pos = 0;
    for (size_t i = 0; i < by_off.size(); ++i) {
        const TensorInfo& t = *by_off[i];
        if (i > 0 && t.begin < by_off[i - 1]->end)
            throw_input(path, ": tensor '", t.name, "': byte range [", t.begin, ", ", t.end, ") overlaps tensor '",
                        by_off[i - 1]->name, "' [", by_off[i - 1]->begin, ", ", by_off[i - 1]->end, ")");
        if (t.begin > pos)
            throw_input(path, ": tensor '", t.name, "': gap of ", t.begin - pos, " unused bytes before its data");
        pos = t.end;
    }
    if (pos != data_size)
        throw_input(path, ": data section has ", data_size - pos, " trailing bytes after the last tensor");
}

const TensorInfo* TensorFile::find(const std::string& name) const {
    auto it = index_.find(name);
    return it == index_.end() ? nullptr : &infos_[it->second];
}

const std::string& TensorFile::meta(const std::string& key) const {
    auto it = meta_.find(key);
    if (it == meta_.end()) throw_input(path_, ": metadata key '", key, "' is missing");
    return it->second;
}

void TensorFile::release_pages(const TensorInfo& t) const {
    if (!data_section_) return;
    static const uintptr_t page = (uintptr_t)sysconf(_SC_PAGESIZE);
    const uintptr_t b = reinterpret_cast<uintptr_t>(data_section_ + t.begin) / page * page;
    const uintptr_t e = (reinterpret_cast<uintptr_t>(data_section_ + t.end) + page - 1) / page * page;
    if (e > b) madvise(reinterpret_cast<void*>(b), e - b, MADV_DONTNEED);  // advisory: failure is harmless
}

void TensorFile::unmap() {
    if (!map_) return;
    if (map_->changed_since_open())
        throw_input(path_, ": changed while it was being loaded (an in-place write; update weights by writing a new "
                    "file and renaming it over the old one, docs/reliability.md)");
    map_->release();
    map_.reset();
    data_section_ = nullptr;
}

Tensor TensorFile::read_f32(const TensorInfo& t) const {
    P3D_CHECK(data_section_ != nullptr, path_, ": read after unmap()");
    Tensor out = Tensor::empty(t.to_shape());
    const uint8_t* src = data_section_ + t.begin;
    const int64_t n = t.numel();
    float* d = out.data();
    switch (t.dtype) {
        case DType::F32: std::memcpy(d, src, (size_t)n * 4); break;
        case DType::F16:
            for (int64_t i = 0; i < n; ++i) {
                uint16_t h;
                std::memcpy(&h, src + 2 * i, 2);
                d[i] = half_to_float(h);
            }
            break;
        case DType::BF16:
            for (int64_t i = 0; i < n; ++i) {
                uint16_t h;
                std::memcpy(&h, src + 2 * i, 2);
                uint32_t bits = (uint32_t)h << 16;
                std::memcpy(d + i, &bits, 4);
            }
            break;
        default: throw_input(path_, ": tensor '", t.name, "': dtype ", dtype_name(t.dtype), " is not a float type");
    }
    return out;
}

std::vector<int64_t> TensorFile::read_i64(const TensorInfo& t) const {
    P3D_CHECK(data_section_ != nullptr, path_, ": read after unmap()");
    std::vector<int64_t> v((size_t)t.numel());
    const uint8_t* src = data_section_ + t.begin;
    if (t.dtype == DType::I64) {
        std::memcpy(v.data(), src, v.size() * 8);
    } else if (t.dtype == DType::I32) {
        for (size_t i = 0; i < v.size(); ++i) {
            int32_t x;
            std::memcpy(&x, src + 4 * i, 4);
            v[i] = x;
        }
    } else {
        throw_input(path_, ": tensor '", t.name, "': dtype ", dtype_name(t.dtype), " is not an integer type");
    }
    return v;
}

// ---------------------------------------------------------------- writer

void TensorWriter::add(const std::string& name, const Tensor& t) {
    std::vector<int64_t> s(t.shape().d, t.shape().d + t.ndim());
    add_f32(name, s, t.data());
}

void TensorWriter::add_f32(const std::string& name, const std::vector<int64_t>& shape, const float* data) {
    Item it{name, DType::F32, shape, {}};
    int64_t n = 1;
    for (int64_t d : shape) n *= d;
    it.bytes.resize((size_t)n * 4);
    if (n) std::memcpy(it.bytes.data(), data, (size_t)n * 4);
    items_.push_back(std::move(it));
}

void TensorWriter::add_i64(const std::string& name, const std::vector<int64_t>& shape, const int64_t* data) {
    Item it{name, DType::I64, shape, {}};
    int64_t n = 1;
    for (int64_t d : shape) n *= d;
    it.bytes.resize((size_t)n * 8);
    if (n) std::memcpy(it.bytes.data(), data, (size_t)n * 8);
    items_.push_back(std::move(it));
}

void TensorWriter::save(const std::string& path) const {
    json h = json::object();
    uint64_t off = 0;
    for (const Item& it : items_) {
        h[it.name] = {{"dtype", dtype_name(it.dtype)}, {"shape", it.shape}, {"data_offsets", {off, off + it.bytes.size()}}};
        off += it.bytes.size();
    }
    if (!meta_.empty()) h["__metadata__"] = meta_;
    std::string hs = h.dump();
    while ((8 + hs.size()) % 64) hs.push_back(' ');  // data section starts 64-byte aligned
    std::string buf;
    buf.reserve(8 + hs.size() + off);
    for (int i = 0; i < 8; ++i) buf.push_back((char)(uint8_t)((uint64_t)hs.size() >> (8 * i)));
    buf += hs;
    for (const Item& it : items_) buf.append(reinterpret_cast<const char*>(it.bytes.data()), it.bytes.size());
    write_file_atomic(path, buf);
}

}  // namespace p3d
