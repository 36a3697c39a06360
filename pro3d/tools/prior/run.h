#pragma once
// `pro3d prior`: builds a camera's scene prior from a folder of frames or a video
// (pro3d/tools/prior/prior.h for the methods; docs/pro3d.md "Scene prior").
#include <string>

namespace p3d::prior {

struct PriorOptions {
    std::string frames_dir, video;  // exactly one
    std::string out;                // prior image (.png); with split: <stem>_day<ext>, <stem>_night<ext>
    std::string method = "mask-mean";
    std::string detector;           // DINO weights (mask-mean); or
    std::string boxes_dir;          // box files per frame stem (mask-mean)
    double score_thresh = 0.3;      // detector / detect2d-JSON boxes kept at score >= this
    double box_margin = 2.0;        // px added around every box
    std::string split;              // "" or "day-night"
    double night_luma = 60.0;       // split: mean luma < this -> night
    int max_frames = 0;             // 0 = all
    int median_frames = 50;         // frame sample size of the median (memory bound)
    std::string psnr_ref;           // optional reference image: print the prior's PSNR against it
    bool progress = true;           // progress bar on stderr (when it is a terminal)
};

struct PriorSummary {
    int frames = 0, day = 0, night = 0;
    long filled = 0;
    double psnr = 0;  // when psnr_ref was given
};

// Validates the options (InputError on bad values and inputs), builds and writes the prior(s).
PriorSummary run_prior(const PriorOptions& opt);

}  // namespace p3d::prior
