#pragma once
// `pro3d synth`: writes a SynRoad dataset in the DAIR-V2X-I single-infrastructure layout plus
// BEVHeight's KITTI-style conversion and each camera's empty background (docs/synroad.md).
#include <cstdint>
#include <string>

namespace p3d::synth {

struct SynthOptions {
    std::string out;
    int cameras = 2, frames = 10;
    int first = 0;         // index of the first frame: frames first .. first + frames - 1 (ids, seeds, cameras)
    uint64_t seed = 0;
    int width = 1920, height = 1080;
    double night = 0.25;   // fraction of night frames
    double val = 0.3;      // fraction of frames in the val split
    bool progress = true;  // progress bar on stderr
    // Drift tests: frames i >= frames / 2 are rendered by their camera tilted by drift_deg about
    // its x axis (drifted_scene in pro3d/tools/synth/scene.h), with that camera's true calibration;
    // data_info.json gets "drift_deg" per frame. 0 = off (no change to any output).
    double drift_deg = 0;
    // Also write background/camKK_{day,night}_static.png: the empty background plus the parked
    // vehicles (and their day shadows), no sensor effects: what a perfect scene prior shows.
    bool static_bg = false;
};

struct SynthSummary {
    int frames = 0, objects = 0;
    double seconds = 0;
};

// Validates the options (InputError on bad values) and writes the dataset.
SynthSummary run_synth(const SynthOptions& opt);

}  // namespace p3d::synth
