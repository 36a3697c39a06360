// A weights file that changes while it is loaded or used (docs/reliability.md "Weights updates"),
// and the durable writer every output goes through (weights_io/atomic_file.h).
#include <catch.hpp>

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "engine/check.h"
#include "weights_io/atomic_file.h"
#include "weights_io/tensor_file.h"

using namespace p3d;
namespace fs = std::filesystem;

namespace {

fs::path scratch() {
    fs::path d = fs::temp_directory_path() / ("p3d_wupd_" + std::to_string(::getpid()));
    fs::create_directories(d);
    return d;
}

// note: a different metadata length gives a different file size, so the change is seen even
// within one tick of the file system's timestamp clock
std::string write_model(const fs::path& p, float v, const std::string& note = "") {
    TensorWriter w;
    std::vector<float> x(4096, v);
    w.add_f32("a", {64, 64}, x.data());
    w.set_meta("graph", "test");
    w.set_meta("note", note);
    w.save(p.string());
    return p.string();
}

std::string slurp(const std::string& p) {
    std::ifstream f(p, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(f), {});
}

}  // namespace

TEST_CASE("unmap() refuses a file written in place during the load and accepts a rename over it", "[io]") {
    const fs::path d = scratch();
    SECTION("in-place overwrite") {
        const std::string p = write_model(d / "w1.safetensors", 1.f);
        TensorFile f = TensorFile::open(p);
        f.read_f32(*f.find("a"));
        write_model(d / "w1.new", 2.f, std::string(200, 'n'));
        {  // same inode, new bytes (what `cp new old` does)
            std::ofstream o(p, std::ios::binary | std::ios::in | std::ios::out);
            const std::string b = slurp((d / "w1.new").string());
            o.write(b.data(), (std::streamsize)b.size());
        }
        try {
            f.unmap();
            FAIL("unmap() accepted a file changed during its load");
        } catch (const InputError& e) {
            CHECK(std::string(e.what()).find(p) != std::string::npos);
            CHECK(std::string(e.what()).find("changed while it was being loaded") != std::string::npos);
        }
    }
    SECTION("truncation") {
        const std::string p = write_model(d / "w2.safetensors", 1.f);
        TensorFile f = TensorFile::open(p);
        fs::resize_file(p, 100);
        CHECK_THROWS_AS(f.unmap(), InputError);
    }
    SECTION("rename over the path: the opened file is untouched") {
        const std::string p = write_model(d / "w3.safetensors", 1.f);
        TensorFile f = TensorFile::open(p);
        Tensor a = f.read_f32(*f.find("a"));
        write_model(d / ".w3.new", 2.f);
        fs::rename(d / ".w3.new", p);
        REQUIRE_NOTHROW(f.unmap());
        CHECK(!f.mapped());
        CHECK(a.data()[0] == 1.f);
        CHECK(f.meta("graph") == "test");
        CHECK_THROWS_AS(f.read_f32(*f.find("a")), ShapeError);  // reading after unmap is a contract error
        fs::resize_file(p, 0);  // the process no longer maps anything: no SIGBUS possible
        CHECK(a.data()[4095] == 1.f);
    }
    fs::remove_all(d);
}

TEST_CASE("write_file_atomic replaces the file whole and leaves no temporary behind", "[io]") {
    const fs::path d = scratch();
    const std::string p = (d / "out.txt").string();
    write_file_atomic(p, std::string("first\n"));
    CHECK(slurp(p) == "first\n");
    write_file_atomic(p, std::string(100000, 'x'));
    CHECK(slurp(p) == std::string(100000, 'x'));
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(d)) names.push_back(e.path().filename().string());
    CHECK(names == std::vector<std::string>{"out.txt"});
    try {
        write_file_atomic((d / "missing" / "x.txt").string(), std::string("y"));
        FAIL("wrote into a missing folder");
    } catch (const InputError& e) {
        CHECK(std::string(e.what()).find("missing/x.txt") != std::string::npos);
    }
    fs::remove_all(d);
}
