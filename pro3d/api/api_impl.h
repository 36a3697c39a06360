#pragma once
// Internals shared by the API's translation units (not installed).
#include <exception>
#include <new>

#include <opencv2/core.hpp>

#include "engine/check.h"
#include "pro3d/api/pro3d.h"
#include "pro3d/models/bev/export_labels.h"
#include "pro3d/models/data/camera.h"

namespace pro3d {

struct Calibration::Impl {
    p3d::CameraModel cam;
};

inline p3d::CalibFormat to_engine(CalibFormat f) {
    switch (f) {
        case CalibFormat::kitti: return p3d::CalibFormat::kitti;
        case CalibFormat::rope3d: return p3d::CalibFormat::rope3d;
        default: return p3d::CalibFormat::dair;
    }
}

// Runs fn, turning engine exceptions into pro3d::Error.
template <class F>
auto guarded(F&& fn) -> decltype(fn()) {
    try {
        return fn();
    } catch (const Error&) {
        throw;
    } catch (const p3d::InputError& e) {
        throw Error(Error::Kind::bad_input, e.what());
    } catch (const p3d::UnsupportedError& e) {
        throw Error(Error::Kind::unsupported, e.what());
    } catch (const std::bad_alloc&) {
        throw Error(Error::Kind::internal, "out of memory");
    } catch (const std::exception& e) {
        throw Error(Error::Kind::internal, e.what());
    }
}

// The frame's pixels as an 8-bit BGR cv::Mat: a header over the caller's memory for BGR, a
// conversion into `scratch` (reused) for RGB. InputError on a bad description.
cv::Mat as_bgr(const Image& im, cv::Mat& scratch, const std::string& where);

Box3D to_api(const p3d::ExportedBox& e);
void to_api(const p3d::ExportedBox& e, Box3D& b);  // in place: b.label's capacity is reused
p3d::ExportedBox to_engine(const Box3D& b);

}  // namespace pro3d
