#pragma once
// Image files: format and size from the header, checked against the limits before OpenCV decodes
// (and allocates) anything; then decoded to 8-bit BGR (docs/reliability.md, "Limits").
// Formats: PNG, JPEG, BMP, PNM (P1..P6), TIFF, WebP; anything else is refused by name.
#include <cstddef>
#include <cstdint>
#include <string>

#include <opencv2/core.hpp>

#include "pro3d/models/data/limits.h"

namespace p3d {

struct ImageLimits {
    uint64_t max_file_bytes = kMaxImageFileBytes;
    int max_side = kMaxImageSide;
    int64_t max_pixels = kMaxImagePixels;
};

struct ImageHeader {
    const char* format = "";  // "PNG", "JPEG", ...
    int64_t width = 0, height = 0;
};

// Format and size from the first bytes of an encoded image. False when the format is not one of
// the accepted ones; `why` then says what was found (an unknown signature, a truncated or
// malformed header).
bool read_image_header(const uint8_t* p, size_t n, ImageHeader& h, std::string& why);
// While one is alive (on any thread; scopes may overlap), fd 2 points to /dev/null: codec
// libraries (libpng, libjpeg, libtiff, FFmpeg) print their own lines for broken files, and a bad
// input must give exactly one error line. on = false: does nothing.
class QuietStderr {
  public:
    explicit QuietStderr(bool on);
    ~QuietStderr();
    QuietStderr(const QuietStderr&) = delete;
    QuietStderr& operator=(const QuietStderr&) = delete;
  private:
    bool on_;
};

// Header check (format, 1 <= width, height <= max_side, pixels <= max_pixels), then
// cv::imdecode to 8-bit BGR (IMREAD_COLOR; EXIF Orientation applied only with `exif_rotate`);
// the result is checked to be CV_8UC3 of the header's size (up to the EXIF rotation). Every
// failure throws InputError "<where>: <problem>". The codec libraries' stderr lines are silenced.
// `quiet` = false keeps stderr (the fuzz harness, whose crash reports go there).
cv::Mat decode_image_bgr(const uint8_t* p, size_t n, const std::string& where, bool exif_rotate,
                         const ImageLimits& lim = {}, bool quiet = true);
// Whole file (size checked against max_file_bytes before it is read), then decode_image_bgr.
cv::Mat read_image_file_bgr(const std::string& path, bool exif_rotate, const ImageLimits& lim = {});

}  // namespace p3d
