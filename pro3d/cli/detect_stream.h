#pragma once
// pro3d detect on a stream of frames: --video (OpenCV VideoCapture: file, device, URL) or --watch
// (a folder: new image files in name order, each once). One JSON line per frame to stdout or
// --jsonl; bad, wrong-size and late frames are reported and skipped; SIGINT / SIGTERM end the
// run after the current frame (exit 0). docs/reliability.md "Stream input".
#include <string>

#include <opencv2/core.hpp>

#include "pro3d/api/pro3d.h"

namespace p3d::cli {

// The camera's scene priors: one image for every frame, or a day and a night image chosen per
// frame by its mean BT.601 luma (< night_luma -> night), the rule of `pro3d prior --split day-night`.
struct PriorSet {
    const pro3d::Image* day = nullptr;    // --prior (every frame when night is null)
    const pro3d::Image* night = nullptr;  // --prior-night
    std::string day_name, night_name;
    double night_luma = 60;
    // -> this frame's prior (null: none); name = its file
    const pro3d::Image* pick(const cv::Mat& bgr, std::string& name) const;
};

struct StreamSpec {
    std::string video;              // --video: a file, a device index ("0") or path, a URL
    std::string watch;              // --watch: a folder
    std::string jsonl;              // --jsonl: output file (appended); empty = stdout
    std::string calib;              // names the calibration in every line
    double max_latency_ms = 0;      // > 0: frames older than this are skipped as late
    int poll_ms = 200;              // --watch: folder scan period
    long max_frames = 0;            // > 0: stop after this many frames taken from the source
    bool exif_rotate = false;
};

// Runs until the source ends (video), a signal arrives or max_frames are taken. Returns the exit
// status (0). Throws InputError for a source that cannot be opened.
int run_stream(pro3d::Detector& det, const pro3d::Calibration& cal, const PriorSet& priors,
               const StreamSpec& s);

}  // namespace p3d::cli
