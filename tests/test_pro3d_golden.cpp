// Every bundled pro3d_ golden (tests/golden/manifest.json) must PASS through run_golden, in the
// default mode and with --exact; a listed file that is missing fails (run_golden throws). Every
// Pro3D graph must be covered by at least one golden.
#include <catch.hpp>

#include <cstdio>
#include <fstream>
#include <set>
#include <string>

#include <nlohmann/json.hpp>

#include "golden_test_util.h"
#include "pro3d/tools/golden/golden.h"

using namespace p3d;
using namespace p3d::testing;

TEST_CASE("bundled pro3d goldens pass", "[golden][pro3d]") {
    std::ifstream f(source_dir() + "/tests/golden/manifest.json");
    REQUIRE(f.good());
    nlohmann::json j = nlohmann::json::parse(f);
    std::vector<std::string> files;
    std::set<std::string> graphs;
    for (const auto& e : j["goldens"]) {
        const std::string file = e["file"].get<std::string>();
        if (file.rfind("pro3d_", 0) != 0) continue;
        files.push_back(source_dir() + "/tests/golden/" + file);
        graphs.insert(e["graph"].get<std::string>());
    }
    CHECK(graphs == std::set<std::string>{"pro3d", "pro3d_prompt_encoder", "pro3d_fusion", "pro3d_bev_encoder",
                                          "pro3d_link"});
    for (bool exact : {false, true}) {
        for (const std::string& file : files) {
            GoldenReport r = run_golden(file, GoldenOptions{exact});
            INFO((exact ? "--exact " : "") << golden_report(r));
            CHECK(r.error.empty());
            CHECK(r.pass);
            CHECK(r.outputs.size() >= 1);
        }
    }
}
