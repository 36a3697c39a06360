// weights_io: round trip, dtype conversion, and a corpus of malformed files. Every malformed file
// must throw InputError whose message names the file, the tensor (where there is one) and the
// problem; the CLI must print one line and exit 2 on each (never crash).
#include <catch.hpp>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "engine/check.h"
#include "layers/conv.h"
#include "weights_io/tensor_file.h"
#include "weights_io/weight_store.h"

using namespace p3d;
namespace fs = std::filesystem;

static fs::path corpus_dir() {
    fs::path d = fs::temp_directory_path() / ("p3d_wio_" + std::to_string(::getpid()));
    fs::create_directories(d);
    return d;
}

// Writes [u64 hlen][header][data]; hlen_override replaces the length field.
static std::string write_raw(const std::string& name, const std::string& header, const std::string& data,
                             int64_t hlen_override = -1, int64_t truncate_to = -1) {
    std::string path = (corpus_dir() / name).string();
    std::string bytes(8, '\0');
    uint64_t hl = hlen_override >= 0 ? (uint64_t)hlen_override : header.size();
    for (int i = 0; i < 8; ++i) bytes[i] = (char)((hl >> (8 * i)) & 0xff);
    bytes += header;
    bytes += data;
    if (truncate_to >= 0) bytes.resize((size_t)truncate_to);
    std::ofstream(path, std::ios::binary).write(bytes.data(), (std::streamsize)bytes.size());
    return path;
}

static std::string open_error(const std::string& path) {
    try {
        TensorFile::open(path);
    } catch (const InputError& e) {
        return e.what();
    }
    return "";
}

struct BadCase {
    const char* file;
    std::string header;
    std::string data;
    int64_t hlen = -1, trunc = -1;
    const char* expect;  // substring of the message
};

static std::vector<BadCase> bad_cases() {
    const std::string d16(16, '\0');
    const std::string ok = R"("a":{"dtype":"F32","shape":[2,2],"data_offsets":[0,16]})";
    return {
        {"empty.st", "", "", 0, 0, "shorter than the 8-byte header length"},
        {"short.st", "", "", 0, 5, "shorter than the 8-byte header length"},
        {"hlen_past_end.st", "{}", "", 1000, -1, "runs past the end of the file"},
        {"hlen_cap.st", "{}", "", (int64_t)(200ull << 20), -1, "exceeds the cap"},
        // the header limit is 16 MiB (TensorFile::kMaxHeaderBytes): 16 MiB + 1 is refused from the length field
        {"hlen_cap_16m.st", "{}", "", (int64_t)((16ull << 20) + 1), -1, "exceeds the cap of 16777216 bytes"},
        // one tensor is limited to 2^31 elements (TensorFile::kMaxTensorElements), checked before its range
        {"too_many_elements.st", R"({"a":{"dtype":"F16","shape":[65536,32769],"data_offsets":[0,16]}})", d16, -1, -1, "tensor 'a': 2147549184 elements, more than the limit of 2147483648"},
        {"not_json.st", "{\"a\": [1,", d16, -1, -1, "header is not valid JSON"},
        {"not_object.st", "[1,2,3]", "", -1, -1, "header is not a JSON object"},
        // found by tests/fuzz: a number out of double range is nlohmann's out_of_range, not a parse error
        {"num_overflow.st", R"({"a":{"dtype":"F32","shape":[1e600],"data_offsets":[0,16]}})", d16, -1, -1, "header is not valid JSON"},
        // and nesting beyond 64 levels (kMaxJsonDepth) overflowed the stack in dump()
        {"deep.st", "{\"a\":" + std::string(100, '[') + std::string(100, ']') + "}", "", -1, -1, "header: JSON nested deeper than 64 levels"},
        {"missing_dtype.st", R"({"a":{"shape":[4],"data_offsets":[0,16]}})", d16, -1, -1, "tensor 'a': missing field 'dtype'"},
        {"missing_shape.st", R"({"a":{"dtype":"F32","data_offsets":[0,16]}})", d16, -1, -1, "tensor 'a': missing field 'shape'"},
        {"missing_offsets.st", R"({"a":{"dtype":"F32","shape":[4]}})", d16, -1, -1, "tensor 'a': missing field 'data_offsets'"},
        {"extra_field.st", R"({"a":{"dtype":"F32","shape":[4],"data_offsets":[0,16],"x":1}})", d16, -1, -1, "tensor 'a': unexpected field 'x'"},
        {"entry_not_object.st", R"({"a":5})", "", -1, -1, "tensor 'a': entry is not an object"},
        {"unknown_dtype.st", R"({"a":{"dtype":"F64","shape":[2],"data_offsets":[0,16]}})", d16, -1, -1, "tensor 'a': unknown dtype \"F64\""},
        {"negative_dim.st", R"({"a":{"dtype":"F32","shape":[-4],"data_offsets":[0,16]}})", d16, -1, -1, "tensor 'a': negative or huge dimension"},
        {"overflow_dim.st", R"({"a":{"dtype":"F32","shape":[4294967296,4294967296,4],"data_offsets":[0,16]}})", d16, -1, -1, "tensor 'a': element count overflows"},
        {"nonint_dim.st", R"({"a":{"dtype":"F32","shape":[1.5],"data_offsets":[0,16]}})", d16, -1, -1, "tensor 'a': shape entry 1.5 is not an integer"},
        {"shape_not_array.st", R"({"a":{"dtype":"F32","shape":4,"data_offsets":[0,16]}})", d16, -1, -1, "tensor 'a': shape is not an array"},
        {"too_many_dims.st", R"({"a":{"dtype":"F32","shape":[1,1,1,1,1,1,4],"data_offsets":[0,16]}})", d16, -1, -1, "tensor 'a': shape has 7 dims"},
        {"bad_offsets.st", R"({"a":{"dtype":"F32","shape":[4],"data_offsets":[0]}})", d16, -1, -1, "tensor 'a': data_offsets must be two non-negative integers"},
        {"neg_offsets.st", R"({"a":{"dtype":"F32","shape":[4],"data_offsets":[-16,0]}})", d16, -1, -1, "tensor 'a': data_offsets must be two non-negative integers"},
        {"end_before_begin.st", R"({"a":{"dtype":"F32","shape":[0],"data_offsets":[16,0]}})", d16, -1, -1, "tensor 'a': data_offsets end 0 < begin 16"},
        {"size_mismatch.st", R"({"a":{"dtype":"F32","shape":[3],"data_offsets":[0,16]}})", d16, -1, -1, "tensor 'a': byte range of 16 bytes != 3 elements x 4 bytes"},
        {"outside_data.st", R"({"a":{"dtype":"F32","shape":[8],"data_offsets":[0,32]}})", d16, -1, -1, "tensor 'a': data_offsets [0, 32) outside the data section of 16 bytes"},
        {"overlap.st", "{" + ok + R"(,"b":{"dtype":"F32","shape":[2],"data_offsets":[8,16]}})", d16, -1, -1, "overlaps tensor"},
        {"duplicate.st", "{" + ok + "," + ok + "}", d16, -1, -1, "tensor 'a': duplicate name"},
        {"gap.st", R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[8,16]}})", d16, -1, -1, "tensor 'a': gap of 8 unused bytes"},
        {"trailing.st", R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})", d16, -1, -1, "8 trailing bytes"},
        {"meta_not_object.st", R"({"__metadata__":[1]})", "", -1, -1, "__metadata__ is not an object"},
        {"meta_not_string.st", R"({"__metadata__":{"config":{"a":1}}})", "", -1, -1, "__metadata__ key 'config' is not a string"},
        {"truncated_data.st", "{" + ok + "}", d16, -1, 8 + (int64_t)("{" + ok + "}").size() + 7, "outside the data section"},
    };
}

TEST_CASE("malformed weight files fail with a message naming file, tensor and problem", "[io]") {
    for (const BadCase& c : bad_cases()) {
        std::string path = write_raw(c.file, c.header, c.data, c.hlen, c.trunc);
        std::string msg = open_error(path);
        INFO(c.file << ": got '" << msg << "'");
        REQUIRE(!msg.empty());
        CHECK(msg.find(path) != std::string::npos);
        CHECK(msg.find(c.expect) != std::string::npos);
    }
}

TEST_CASE("TensorFile::from_bytes applies the same checks as open", "[io]") {
    for (const BadCase& c : bad_cases()) {
        std::string path = write_raw(c.file, c.header, c.data, c.hlen, c.trunc);
        std::ifstream is(path, std::ios::binary);
        std::string bytes((std::istreambuf_iterator<char>(is)), std::istreambuf_iterator<char>());
        std::string msg;
        try {
            TensorFile::from_bytes("mem:" + std::string(c.file), reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
        } catch (const InputError& e) {
            msg = e.what();
        }
        INFO(c.file << ": got '" << msg << "'");
        CHECK(msg.find(std::string("mem:") + c.file) == 0);
        CHECK(msg.find(c.expect) != std::string::npos);
    }
    // and the same result on a good file
    TensorWriter w;
    const float v[3] = {1.f, 2.f, -3.f};
    w.add_f32("x", {3}, v);
    w.set_meta("graph", "g");
    const std::string path = (corpus_dir() / "good.st").string();
    w.save(path);
    std::ifstream is(path, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(is)), std::istreambuf_iterator<char>());
    TensorFile f = TensorFile::from_bytes("mem", reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
    REQUIRE(f.find("x"));
    Tensor x = f.read_f32(*f.find("x"));
    CHECK(x.data()[2] == -3.f);
    CHECK(f.meta("graph") == "g");
}

TEST_CASE("the CLI exits 2 with one line on every malformed file", "[io][cli]") {
    const char* cli = std::getenv("P3D_CLI");
    REQUIRE(cli != nullptr);
    for (const BadCase& c : bad_cases()) {
        std::string path = write_raw(c.file, c.header, c.data, c.hlen, c.trunc);
        std::string err = path + ".err";
        std::string cmd = std::string(cli) + " inspect " + path + " >/dev/null 2>" + err;
        int rc = std::system(cmd.c_str());
        INFO(c.file);
        REQUIRE(WIFEXITED(rc));
        CHECK(WEXITSTATUS(rc) == 2);
        std::ifstream is(err);
        std::string all((std::istreambuf_iterator<char>(is)), std::istreambuf_iterator<char>());
        CHECK(std::count(all.begin(), all.end(), '\n') == 1);
        CHECK(all.find(c.expect) != std::string::npos);
    }
    // Not a file at all.
    std::string cmd = std::string(cli) + " inspect " + corpus_dir().string() + " >/dev/null 2>&1";
    int rc = std::system(cmd.c_str());
    CHECK(WEXITSTATUS(rc) == 2);
}

TEST_CASE("round trip through TensorWriter keeps names, shapes, values and metadata", "[io]") {
    TensorWriter w;
    std::vector<float> a = {1.f, -2.5f, 3.25f, 0.f, 1e-30f, -0.f};
    std::vector<int64_t> b = {7, -9, (int64_t)1 << 40};
    w.add_f32("x.weight", {2, 3}, a.data());
    w.add_i64("idx", {3}, b.data());
    w.add_f32("empty", {0, 4}, nullptr);
    w.set_meta("config", R"({"k": 3})");
    std::string path = (corpus_dir() / "roundtrip.st").string();
    w.save(path);
    TensorFile f = TensorFile::open(path);
    REQUIRE(f.tensors().size() == 3);
    const TensorInfo* t = f.find("x.weight");
    REQUIRE(t);
    CHECK(t->to_shape() == Shape{2, 3});
    Tensor x = f.read_f32(*t);
    for (int i = 0; i < 6; ++i) CHECK(std::memcmp(&x.data()[i], &a[i], 4) == 0);
    CHECK(f.read_i64(*f.find("idx")) == b);
    CHECK(f.find("empty")->numel() == 0);
    WeightStore ws(f);
    CHECK(ws.config()["k"] == 3);
    // the config metadata: number overflow and nesting depth are input errors naming the key
    TensorWriter w2;
    w2.set_meta("config", R"({"k": 1e600})");
    w2.save(path);
    TensorFile f2 = TensorFile::open(path);
    CHECK_THROWS_WITH(WeightStore(f2).config(), Catch::Contains("metadata 'config' is not valid JSON"));
    w2.set_meta("config", std::string(70, '[') + std::string(70, ']'));
    w2.save(path);
    TensorFile f3 = TensorFile::open(path);
    CHECK_THROWS_WITH(WeightStore(f3).config(), Catch::Contains("metadata 'config': JSON nested deeper than 64 levels"));
}

static std::string u16le(std::initializer_list<uint16_t> v) {
    std::string s;
    for (uint16_t x : v) {
        s.push_back((char)(x & 0xff));
        s.push_back((char)(x >> 8));
    }
    return s;
}

TEST_CASE("F16 and BF16 convert to float32 exactly; I32 widens to int64", "[io]") {
    // F16: 1.0=0x3C00, -2.0=0xC000, 0.5=0x3800, 65504=0x7BFF, smallest subnormal 2^-24=0x0001,
    //      +inf=0x7C00, -0=0x8000. BF16: 1.0=0x3F80, -3.0=0xC040 (values by the IEEE formats).
    std::string f16 = u16le({0x3C00, 0xC000, 0x3800, 0x7BFF, 0x0001, 0x7C00, 0x8000, 0x0000});
    std::string bf16 = u16le({0x3F80, 0xC040});
    std::string i32;
    for (int32_t v : {-5, 123456789}) i32.append(reinterpret_cast<const char*>(&v), 4);
    std::string header = R"({"h":{"dtype":"F16","shape":[8],"data_offsets":[0,16]},)"
                         R"("b":{"dtype":"BF16","shape":[2],"data_offsets":[16,20]},)"
                         R"("i":{"dtype":"I32","shape":[2],"data_offsets":[20,28]}})";
    std::string path = write_raw("dtypes.st", header, f16 + bf16 + i32);
    TensorFile f = TensorFile::open(path);
    Tensor h = f.read_f32(*f.find("h"));
    CHECK(h.data()[0] == 1.f);
    CHECK(h.data()[1] == -2.f);
    CHECK(h.data()[2] == 0.5f);
    CHECK(h.data()[3] == 65504.f);
    CHECK(h.data()[4] == std::ldexp(1.f, -24));
    CHECK(std::isinf(h.data()[5]));
    CHECK(std::signbit(h.data()[6]));
    Tensor b = f.read_f32(*f.find("b"));
    CHECK(b.data()[0] == 1.f);
    CHECK(b.data()[1] == -3.f);
    CHECK(f.read_i64(*f.find("i")) == std::vector<int64_t>{-5, 123456789});
    // Reading a float tensor as integers (and vice versa) is an input error, not garbage.
    CHECK_THROWS_AS(f.read_i64(*f.find("h")), InputError);
    CHECK_THROWS_AS(f.read_f32(*f.find("i")), InputError);
}

TEST_CASE("model load checks both directions: missing, wrong shape, unused", "[io]") {
    auto save = [](const std::string& name, std::vector<std::pair<std::string, std::vector<int64_t>>> ts) {
        TensorWriter w;
        std::vector<float> zeros(1024, 0.5f);
        for (auto& [n, s] : ts) w.add_f32(n, s, zeros.data());
        std::string p = (corpus_dir() / name).string();
        w.save(p);
        return p;
    };
    Conv2dGeom g;
    g.cin = 3;
    g.cout = 4;
    g.kh = g.kw = 3;
    auto load_msg = [&](const std::string& path) -> std::string {
        try {
            TensorFile f = TensorFile::open(path);
            WeightStore ws(f);
            Conv2d c;
            c.load(ws, "conv", g, true);
            ws.check_all_used();
        } catch (const InputError& e) {
            return e.what();
        }
        return "";
    };
    CHECK(load_msg(save("ok.st", {{"conv.weight", {4, 3, 3, 3}}, {"conv.bias", {4}}})) == "");
    std::string m = load_msg(save("missing.st", {{"conv.weight", {4, 3, 3, 3}}}));
    CHECK(m.find("tensor 'conv.bias': missing (the model needs it)") != std::string::npos);
    m = load_msg(save("shape.st", {{"conv.weight", {4, 3, 1, 3}}, {"conv.bias", {4}}}));
    CHECK(m.find("tensor 'conv.weight': shape [4, 3, 1, 3], the model expects [4, 3, 3, 3]") != std::string::npos);
    m = load_msg(save("unused.st", {{"conv.weight", {4, 3, 3, 3}}, {"conv.bias", {4}}, {"head.extra", {2}}}));
    CHECK(m.find("1 tensor(s) in the file are not used by the model: 'head.extra'") != std::string::npos);
}
