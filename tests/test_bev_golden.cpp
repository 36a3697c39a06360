// Every bundled bev_ golden (tests/golden/manifest.json) must PASS through run_golden, in the
// default mode and with --exact; the report is printed on failure.
#include <catch.hpp>

#include <cstdio>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "golden_test_util.h"
#include "pro3d/tools/golden/golden.h"

using namespace p3d;
using namespace p3d::testing;

namespace {

std::vector<std::string> bev_goldens() {
    std::ifstream f(source_dir() + "/tests/golden/manifest.json");
    REQUIRE(f.good());
    nlohmann::json j = nlohmann::json::parse(f);
    std::vector<std::string> files;
    for (const auto& e : j["goldens"]) {
        const std::string file = e["file"].get<std::string>();
        if (file.rfind("bev_", 0) == 0) files.push_back(source_dir() + "/tests/golden/" + file);
    }
    return files;
}

}  // namespace

TEST_CASE("bundled bev goldens pass", "[golden]") {
    auto files = bev_goldens();
    REQUIRE(files.size() >= 4);
    for (bool exact : {false, true}) {
        for (const std::string& f : files) {
            GoldenReport r = run_golden(f, GoldenOptions{exact});
            INFO((exact ? "--exact " : "") << golden_report(r));
            CHECK(r.error.empty());
            CHECK(r.pass);
            CHECK(r.outputs.size() >= 2);
        }
    }
}
