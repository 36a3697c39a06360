// Runs every bundled layers_ golden (tests/golden/manifest.json) through run_golden and requires
// PASS; on failure the per-output report (max-abs, max-rel, NMSE, first mismatches) is printed.
#include <catch.hpp>

#include <fstream>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "engine/parallel.h"
#include "pro3d/tools/golden/golden.h"

using namespace p3d;

static std::string report_text(const GoldenReport& r) {
    std::ostringstream os;
    os << r.file << " [" << r.graph << "]\n";
    if (!r.error.empty()) os << "  ERROR: " << r.error << "\n";
    for (const CompareResult& o : r.outputs)
        os << "  " << o.name << " max_abs " << o.max_abs << " max_rel " << o.max_rel << " nmse " << o.nmse << " "
           << (o.pass ? "PASS" : "FAIL") << "\n"
           << o.detail;
    return os.str();
}

static std::vector<std::string> layers_goldens() {
    std::ifstream f("tests/golden/manifest.json");
    REQUIRE(f.good());  // ctest runs from the repo root
    nlohmann::json m = nlohmann::json::parse(f);
    std::vector<std::string> files;
    for (const auto& e : m.at("goldens")) {
        std::string file = e.at("file").get<std::string>();
        if (file.rfind("layers_", 0) == 0) files.push_back("tests/golden/" + file);
    }
    return files;
}

TEST_CASE("every bundled layers_ golden passes", "[golden]") {
    std::vector<std::string> files = layers_goldens();
    // The sweep covers every layers graph; an empty or shrunken manifest must not pass silently.
    REQUIRE(files.size() >= 40);
    std::set<std::string> graphs;
    for (const std::string& f : files) {
        GoldenReport r = run_golden(f);
        graphs.insert(r.graph);
        INFO(report_text(r));
        CHECK(r.error.empty());
        CHECK(!r.outputs.empty());
        CHECK(r.pass);
    }
    for (const GoldenGraph& g : golden_graphs_layers()) {
        INFO("graph without a bundled golden: " << g.name);
        CHECK(graphs.count(g.name) == 1);
    }
}

TEST_CASE("layers goldens pass with --exact (no Winograd) and on one thread", "[golden]") {
    const int before = num_threads();
    set_num_threads(1);
    for (const char* f : {"tests/golden/layers_resnet18_w4_batch2.safetensors", "tests/golden/layers_conv2d_3x3_wide_bn_relu.safetensors"}) {
        GoldenReport r = run_golden(f, GoldenOptions{true});
        INFO(report_text(r));
        CHECK(r.pass);
    }
    set_num_threads(before);
}
