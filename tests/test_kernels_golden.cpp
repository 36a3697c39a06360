// The kernels_ goldens (tests/golden/manifest.json): PyTorch-reference convs whose shapes take the
// Winograd F(4x4,3x3) path (cin, cout >= 32, >= 64 output pixels). They must pass both with
// Winograd (default) and with --exact (direct path), and the two runs must differ, which proves
// the default run really went through Winograd (docs/perf.md records the errors).
#include <catch.hpp>

#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/parallel.h"
#include "pro3d/tools/golden/golden.h"

using namespace p3d;

static std::vector<std::string> kernels_goldens() {
    std::ifstream f("tests/golden/manifest.json");
    REQUIRE(f.good());  // ctest runs from the repo root
    nlohmann::json m = nlohmann::json::parse(f);
    std::vector<std::string> files;
    for (const auto& e : m.at("goldens")) {
        std::string file = e.at("file").get<std::string>();
        if (file.rfind("kernels_", 0) == 0) files.push_back("tests/golden/" + file);
    }
    return files;
}

TEST_CASE("kernels goldens pass with and without Winograd, and Winograd is really used", "[golden][winograd]") {
    set_num_threads(2);
    const auto files = kernels_goldens();
    REQUIRE(files.size() >= 2);
    for (const std::string& f : files) {
        GoldenOptions fast, exact;
        exact.exact = true;
        GoldenReport a = run_golden(f, fast), b = run_golden(f, exact);
        INFO(f << ": " << a.error << b.error);
        CHECK(a.pass);
        CHECK(b.pass);
        REQUIRE(a.outputs.size() == b.outputs.size());
        REQUIRE(!a.outputs.empty());
        bool differs = false;
        for (size_t i = 0; i < a.outputs.size(); ++i) {
            INFO(a.outputs[i].name << " wino nmse " << a.outputs[i].nmse << " exact nmse " << b.outputs[i].nmse);
            CHECK(a.outputs[i].nmse < 1e-11);  // Winograd error budget on these shapes
            differs |= a.outputs[i].max_abs != b.outputs[i].max_abs;
        }
        CHECK(differs);
    }
}
