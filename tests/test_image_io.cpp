// Image path (pro3d/models/data/image_io.h): the size read from each accepted format's header,
// the limits checked before decoding, and the one-line errors for what is refused.
#include <catch.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "engine/check.h"
#include "pro3d/models/data/image_io.h"

using namespace p3d;

namespace {

std::string decode_error(const std::vector<uint8_t>& b, const ImageLimits& lim = {}) {
    try {
        decode_image_bgr(b.data(), b.size(), "img", false, lim);
    } catch (const InputError& e) {
        return e.what();
    }
    return "";
}

// PNG signature + IHDR of the given size (no image data: the header check comes first).
std::vector<uint8_t> png_header(uint32_t w, uint32_t h) {
    std::vector<uint8_t> b = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n', 0, 0, 0, 13, 'I', 'H', 'D', 'R'};
    for (uint32_t v : {w, h})
        for (int s = 24; s >= 0; s -= 8) b.push_back((uint8_t)(v >> s));
    for (int i = 0; i < 9; ++i) b.push_back(i == 0 ? 8 : (i == 1 ? 2 : 0));
    return b;
}

}  // namespace

TEST_CASE("image header size of every accepted format matches the encoded image", "[io][image]") {
    cv::Mat img(23, 37, CV_8UC3, cv::Scalar(10, 200, 30));
    const std::pair<const char*, const char*> fmts[] = {{".png", "PNG"}, {".jpg", "JPEG"}, {".bmp", "BMP"},
                                                        {".ppm", "PNM"}, {".tiff", "TIFF"}, {".webp", "WebP"}};
    for (const auto& [ext, name] : fmts) {
        std::vector<uint8_t> buf;
        REQUIRE(cv::imencode(ext, img, buf));
        ImageHeader h;
        std::string why;
        INFO(ext);
        REQUIRE(read_image_header(buf.data(), buf.size(), h, why));
        CHECK(std::string(h.format) == name);
        CHECK(h.width == 37);
        CHECK(h.height == 23);
        cv::Mat m = decode_image_bgr(buf.data(), buf.size(), "img", false);
        CHECK(m.cols == 37);
        CHECK(m.rows == 23);
        CHECK(m.type() == CV_8UC3);
        // WebP lossless (quality > 100) has its own header (VP8L)
        if (std::string(ext) == ".webp") {
            REQUIRE(cv::imencode(ext, img, buf, {cv::IMWRITE_WEBP_QUALITY, 101}));
            REQUIRE(read_image_header(buf.data(), buf.size(), h, why));
            CHECK(h.width == 37);
            CHECK(h.height == 23);
        }
    }
    // a grey PNM (P5) decodes to 3 channels too
    std::vector<uint8_t> buf;
    REQUIRE(cv::imencode(".pgm", cv::Mat(5, 4, CV_8UC1, cv::Scalar(7)), buf));
    cv::Mat m = decode_image_bgr(buf.data(), buf.size(), "img", false);
    CHECK(m.type() == CV_8UC3);
    CHECK(m.cols == 4);
}

TEST_CASE("image limits are checked from the header, before decoding", "[io][image]") {
    CHECK(decode_error(png_header(16385, 4)).find("img: PNG image of 16385x4 pixels exceeds the limit of 16384 pixels a side") == 0);
    CHECK(decode_error(png_header(4, 16385)).find("exceeds the limit") != std::string::npos);
    CHECK(decode_error(png_header(9000, 9000)).find("and 67108864 pixels") != std::string::npos);
    CHECK(decode_error(png_header(0, 5)).find("img: PNG header gives an empty image (0x5)") == 0);
    CHECK(decode_error(png_header(0xffffffffu, 0xffffffffu)).find("exceeds the limit") != std::string::npos);
    // the largest accepted size passes the header check and fails later only for missing data
    CHECK(decode_error(png_header(8192, 8192)).find("corrupt PNG data") != std::string::npos);
    ImageLimits small;
    small.max_pixels = 100;
    std::vector<uint8_t> buf;
    REQUIRE(cv::imencode(".png", cv::Mat(23, 37, CV_8UC3, cv::Scalar(1, 2, 3)), buf));
    CHECK(decode_error(buf, small).find("37x23 pixels exceeds the limit") != std::string::npos);
    small = {};
    small.max_file_bytes = 10;
    CHECK(decode_error(buf, small).find("img: image file is") == 0);
}

TEST_CASE("unsupported, truncated and malformed headers are refused by name", "[io][image]") {
    auto err = [](const std::string& s) { return decode_error(std::vector<uint8_t>(s.begin(), s.end())); };
    CHECK(err("GIF89a....").find("not a supported image file (PNG, JPEG, BMP, PNM, TIFF or WebP)") != std::string::npos);
    CHECK(err("").find("not a supported image file") != std::string::npos);
    std::vector<uint8_t> png = png_header(10, 10);
    png.resize(20);
    CHECK(decode_error(png).find("truncated or malformed PNG header") != std::string::npos);
    CHECK(err(std::string("\xff\xd8\xff\xd9", 4)).find("no frame header before the scan") != std::string::npos);
    CHECK(err(std::string("\xff\xd8\xff\xe0\x00\x10JFIF", 10)).find("truncated JPEG header") != std::string::npos);
    CHECK(err("P6\n# only a comment").find("malformed or truncated PNM header") != std::string::npos);
    CHECK(err("P6 1234567890 5 255 ").find("dimension too long") != std::string::npos);
    CHECK(err(std::string("BM\0\0\0\0\0\0\0\0\0\0\0\0\x05\0\0\0\0\0\0\0\0\0\0\0", 26)).find("unknown info header size") !=
          std::string::npos);
    // found by tests/fuzz (fuzz_image): a BMP width field < 0 was returned as a negative size
    CHECK(err(std::string("BM\0\0\0\0\0\0\0\0\0\0\0\0\x28\0\0\0\xf0\xff\xff\xff\x10\0\0\0", 26))
              .find("malformed BMP header (negative width)") != std::string::npos);
    CHECK(err(std::string("II*\0\xff\xff\xff\x7f", 8)).find("first directory outside the file") != std::string::npos);
    CHECK(err(std::string("RIFF\0\0\0\0WEBPVP8 ", 16)).find("malformed or truncated WebP header") != std::string::npos);
    // a header that parses but data that does not decode
    std::vector<uint8_t> buf;
    REQUIRE(cv::imencode(".png", cv::Mat(8, 8, CV_8UC3, cv::Scalar(1, 2, 3)), buf));
    buf.resize(buf.size() / 2);
    CHECK(decode_error(buf).find("img: cannot decode image (corrupt PNG data)") == 0);
}

TEST_CASE("image files: missing, directory and size limit before reading", "[io][image]") {
    namespace fs = std::filesystem;
    const fs::path d = fs::temp_directory_path() / ("p3d_img_" + std::to_string(::getpid()));
    fs::create_directories(d);
    auto err = [](const std::string& p, const ImageLimits& lim) -> std::string {
        try {
            read_image_file_bgr(p, false, lim);
        } catch (const InputError& e) {
            return e.what();
        }
        return "";
    };
    CHECK(err((d / "none.png").string(), {}) == (d / "none.png").string() + ": image file not found");
    CHECK(err(d.string(), {}).find("is a directory") != std::string::npos);
    std::vector<uint8_t> buf;
    REQUIRE(cv::imencode(".png", cv::Mat(8, 8, CV_8UC3, cv::Scalar(1, 2, 3)), buf));
    const std::string p = (d / "a.png").string();
    std::ofstream(p, std::ios::binary).write(reinterpret_cast<const char*>(buf.data()), (std::streamsize)buf.size());
    CHECK(err(p, {}) == "");
    ImageLimits lim;
    lim.max_file_bytes = 16;
    CHECK(err(p, lim) == p + ": image file is " + std::to_string(buf.size()) + " bytes, more than the limit of 16 bytes");
    fs::remove_all(d);
}
