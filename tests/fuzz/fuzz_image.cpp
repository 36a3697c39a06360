// Image path: header parse (format, size) and the checked decode. The harness uses smaller
// limits than the CLI (1024 a side, 2^18 pixels) so that a header claiming a large image with
// little data stays fast; the checks are the same code.
#include "engine/check.h"
#include "pro3d/models/data/image_io.h"
#include "tests/fuzz/fuzz_util.h"

using namespace p3d;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    ImageLimits lim;
    lim.max_side = 1024;
    lim.max_pixels = 1 << 18;
    ImageHeader h;
    std::string why;
    if (read_image_header(data, size, h, why)) fuzz::check(h.width >= 0 && h.height >= 0, "header size >= 0");
    try {
        cv::Mat m = decode_image_bgr(data, size, "fuzz.img", false, lim, false);
        fuzz::check(m.type() == CV_8UC3 && m.cols >= 1 && m.rows >= 1 && m.cols <= lim.max_side &&
                        m.rows <= lim.max_side && (int64_t)m.cols * m.rows <= lim.max_pixels,
                    "decoded image within the limits");
    } catch (const InputError&) {
    }
    return 0;
}
