#pragma once
// Camera drift score: how far a fixed roadside camera has moved from the pose its scene prior
// (pro3d/tools/prior/prior.h) was built at. Frame and prior are downscaled to a fixed width
// (grayscale, INTER_AREA) and cut into 2 x 2 quadrants; each quadrant of the frame is aligned to
// the same quadrant of the prior by phase correlation (cv::phaseCorrelate, Hann window), then
// refined to sub-pixel by three Gauss-Newton steps on the translation. A rotation + translation about the image centre is fitted to the four shifts by weighted
// least squares (weights = peak responses); a quadrant whose residual exceeds 1 aligned px is
// dropped and the fit repeated, so one quadrant filled by a bus or a truck does not spoil it.
// Phase correlation finds one peak of the static structure (lane markings, kerbs, facades) and is
// insensitive to a global brightness change. Deterministic (FFT, no sampling); timing in
// docs/pro3d.md "Scene prior".
#include <opencv2/core.hpp>

namespace p3d {

// Frames whose drift_score exceeds this many full-resolution pixels deserve a warning. At the
// scale of a 1920-px roadside camera (fx ~ 2150 px) 2 px is a rotation of ~0.05 deg; on SynRoad
// unperturbed frames score below 0.5 px and a 0.1 deg tilt about 2 px at 960 px, 3.7-5.6 px at
// 1920 px (docs/pro3d.md "Scene prior").
constexpr double kDriftWarnPx = 2.0;

struct DriftOptions {
    int width = 512;         // alignment width (px); the height keeps the aspect ratio
    double min_response = 0.03;  // quadrants with a weaker phase-correlation peak are not used
};

struct DriftEstimate {
    double tx_px = 0, ty_px = 0;  // motion of the image centre, full-resolution pixels of the frame
    double rot_deg = 0;           // in-plane rotation, degrees (counter-clockwise positive on screen)
    double score_px = 0;          // largest motion of the four image corners (the returned score)
    double response = 0;          // mean phase-correlation peak of the quadrants used (0..1; low = unreliable)
    int used = 0;                 // quadrants in the final fit (2..4)
    bool ok = false;              // false: fewer than 2 usable quadrants (score = +inf)
};

// Drift of `frame_bgr` relative to `prior_bgr` (8-bit BGR or gray, same size, >= 64x32;
// ShapeError otherwise): the largest displacement, in full-resolution pixels of frame_bgr, that the
// estimated rotation + translation gives any of the image's four corners. 0 = same pose; +inf when
// the alignment fails. Details in *est when non-null. Use the prior of the frame's lighting (day or
// night): across lighting the score is unreliable; treat +inf or est->response < 0.2 as "not
// checked" (docs/pro3d.md "Scene prior").
double drift_score(const cv::Mat& frame_bgr, const cv::Mat& prior_bgr, DriftEstimate* est = nullptr,
                   const DriftOptions& opt = {});

}  // namespace p3d
