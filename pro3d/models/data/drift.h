#pragma once
// Camera drift score: how far a fixed roadside camera has moved from the pose its scene prior
// (pro3d/tools/prior/prior.h) was built at. The frame is aligned to the prior with OpenCV's ECC
// (cv::findTransformECC, MOTION_EUCLIDEAN: rotation + translation) on downscaled grayscale,
// coarse to fine (two pyramid levels), with a bounded iteration count. ECC's correlation is
// invariant to the frame's brightness and contrast, and the static structure (road markings,
// kerbs, buildings) dominates it when moving objects cover a minority of the image.
// Deterministic for given inputs (no random sampling); a few ms at the default 480 px width.
#include <opencv2/core.hpp>

namespace p3d {

// Frames whose drift_score exceeds this many full-resolution pixels deserve a warning: at the
// scale of a 1920-px roadside camera (fx ~ 2150 px) 2 px is a rotation of ~0.05 deg, where the
// BEV position error at 60 m reaches ~5 cm; below it ECC's own repeatability on noisy frames
// (docs/pro3d.md "Scene prior") and JPEG noise dominate.
constexpr double kDriftWarnPx = 2.0;

struct DriftOptions {
    int width = 480;      // alignment width (px); the height keeps the aspect ratio
    int iterations = 40;  // ECC iterations at the finest level (the coarse level gets the same)
    double eps = 1e-4;    // ECC stop: change of the warp parameters below eps
};

struct DriftEstimate {
    double tx_px = 0, ty_px = 0;  // motion of the image centre, full-resolution pixels of the frame
    double rot_deg = 0;           // in-plane rotation, degrees (counter-clockwise positive in the image)
    double score_px = 0;          // largest motion of the four image corners (the returned score)
    double correlation = 0;       // ECC correlation coefficient at the solution (1 = perfect match)
    bool ok = false;              // false: ECC failed (score = +inf)
};

// Drift of `frame_bgr` relative to `prior_bgr` (8-bit BGR or gray, same size; ShapeError
// otherwise): the largest displacement, in full-resolution pixels of frame_bgr, that the
// estimated Euclidean motion gives any of the image's four corners. 0 = same pose; +inf when the
// alignment fails (e.g. a frame of a different scene). Details in *est when non-null.
double drift_score(const cv::Mat& frame_bgr, const cv::Mat& prior_bgr, DriftEstimate* est = nullptr,
                   const DriftOptions& opt = {});

}  // namespace p3d
