// Model config JSON (the weights file's "config" metadata, and --baseline-config): BEVHeight,
// Pro3D, DINO, proj-prior and preprocessing readers on the same text. An accepted config must
// survive to_json -> from_json unchanged.
#include <nlohmann/json.hpp>

#include "engine/check.h"
#include "pro3d/models/bev/model.h"
#include "pro3d/models/bev/preprocess.h"
#include "pro3d/models/dino/config.h"
#include "pro3d/models/pro3d/config.h"
#include "tests/fuzz/fuzz_util.h"
#include "weights_io/json_depth.h"

using namespace p3d;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    nlohmann::json j;
    try {
        // as WeightStore::config() and meta_json: nesting checked, then parsed
        check_json_depth(reinterpret_cast<const char*>(data), reinterpret_cast<const char*>(data) + size, "fuzz.json");
        j = nlohmann::json::parse(data, data + size);
    } catch (const nlohmann::json::exception&) {
        return 0;  // the readers turn this into InputError naming the file
    } catch (const InputError&) {
        return 0;
    }
    try {
        BevHeightConfig c = BevHeightConfig::from_json(j, "fuzz.json");
        (void)c.grid();
        (void)c.decode();
        BevHeightConfig c2 = BevHeightConfig::from_json(c.to_json(), "fuzz.json");
        fuzz::check(c2.to_json() == c.to_json(), "BEVHeight config round trip");
    } catch (const InputError&) {
    }
    try {
        Pro3DConfig c = Pro3DConfig::from_json(j, "fuzz.json");
        (void)c.group_labels();
        Pro3DConfig c2 = Pro3DConfig::from_json(c.to_json(), "fuzz.json");
        fuzz::check(c2.to_json() == c.to_json(), "Pro3D config round trip");
    } catch (const InputError&) {
    }
    try {
        dino::DinoConfig c = dino::DinoConfig::from_json(j, "fuzz.json");
        (void)c.class_name(0);
    } catch (const InputError&) {
    }
    try {
        PreprocessConfig c = PreprocessConfig::from_json(j, "fuzz.json");
        c.validate("fuzz.json");
    } catch (const InputError&) {
    }
    return 0;
}
