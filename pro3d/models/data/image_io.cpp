// Image header parsing (size before decoding) and the checked decode. See image_io.h.
#include "pro3d/models/data/image_io.h"

#include <fcntl.h>
#include <unistd.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "engine/check.h"

namespace p3d {

namespace {

uint32_t be16(const uint8_t* p) { return (uint32_t)p[0] << 8 | p[1]; }
uint32_t be32(const uint8_t* p) { return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3]; }
uint32_t le16(const uint8_t* p) { return (uint32_t)p[1] << 8 | p[0]; }
uint32_t le24(const uint8_t* p) { return (uint32_t)p[2] << 16 | (uint32_t)p[1] << 8 | p[0]; }
uint32_t le32(const uint8_t* p) { return (uint32_t)p[3] << 24 | (uint32_t)p[2] << 16 | (uint32_t)p[1] << 8 | p[0]; }

bool fail(std::string& why, const char* w) {
    why = w;
    return false;
}

bool jpeg_size(const uint8_t* p, size_t n, ImageHeader& h, std::string& why) {
    size_t i = 2;
    while (true) {
        if (i >= n) return fail(why, "truncated JPEG header (no frame header)");
        if (p[i] != 0xFF) return fail(why, "malformed JPEG header (expected a marker)");
        while (i < n && p[i] == 0xFF) ++i;  // fill bytes
        if (i >= n) return fail(why, "truncated JPEG header (no frame header)");
        const uint8_t m = p[i++];
        if (m == 0xD8 || m == 0x01 || (m >= 0xD0 && m <= 0xD7)) continue;  // no length field
        if (m == 0xD9 || m == 0xDA) return fail(why, "malformed JPEG header (no frame header before the scan)");
        if (i + 2 > n) return fail(why, "truncated JPEG header (no frame header)");
        const uint32_t len = be16(p + i);
        if (len < 2) return fail(why, "malformed JPEG header (segment length < 2)");
        const bool sof = m >= 0xC0 && m <= 0xCF && m != 0xC4 && m != 0xC8 && m != 0xCC;
        if (sof) {
            if (len < 7 || i + 7 > n) return fail(why, "truncated JPEG frame header");
            h.height = be16(p + i + 3);
            h.width = be16(p + i + 5);
            return true;
        }
        i += len;
    }
}

// PNM: "P1".."P6", whitespace / '#' comments, width, height (ASCII decimal).
bool pnm_size(const uint8_t* p, size_t n, ImageHeader& h, std::string& why) {
    size_t i = 2;
    int64_t v[2] = {0, 0};
    for (int k = 0; k < 2; ++k) {
        while (i < n && (std::strchr(" \t\r\n\v\f", p[i]) || p[i] == '#')) {
            if (p[i] == '#')
                while (i < n && p[i] != '\n' && p[i] != '\r') ++i;
            else
                ++i;
        }
        int digits = 0;
        while (i < n && p[i] >= '0' && p[i] <= '9') {
            if (++digits > 9) return fail(why, "malformed PNM header (dimension too long)");
            v[k] = v[k] * 10 + (p[i++] - '0');
        }
        if (digits == 0) return fail(why, "malformed or truncated PNM header");
    }
    h.width = v[0];
    h.height = v[1];
    return true;
}

bool tiff_size(const uint8_t* p, size_t n, ImageHeader& h, std::string& why) {
    const bool le = p[0] == 'I';
    auto u16 = [&](size_t o) { return le ? le16(p + o) : be16(p + o); };
    auto u32 = [&](size_t o) { return le ? le32(p + o) : be32(p + o); };
    const uint64_t ifd = u32(4);
    if (ifd + 2 > n) return fail(why, "truncated TIFF header (first directory outside the file)");
    const uint32_t cnt = u16((size_t)ifd);
    bool w = false, ht = false;
    for (uint32_t k = 0; k < cnt; ++k) {
        const uint64_t e = ifd + 2 + 12ull * k;
        if (e + 12 > n) return fail(why, "truncated TIFF directory");
        const uint32_t tag = u16((size_t)e), type = u16((size_t)e + 2);
        if (tag != 256 && tag != 257) continue;
        int64_t val;
        if (type == 3) val = u16((size_t)e + 8);
        else if (type == 4) val = u32((size_t)e + 8);
        else return fail(why, "malformed TIFF header (image size of an unexpected type)");
        (tag == 256 ? h.width : h.height) = val;
        (tag == 256 ? w : ht) = true;
    }
    if (!w || !ht) return fail(why, "malformed TIFF header (no image width / length)");
    return true;
}

bool webp_size(const uint8_t* p, size_t n, ImageHeader& h, std::string& why) {
    if (n >= 30 && std::memcmp(p + 12, "VP8 ", 4) == 0) {
        if (p[23] != 0x9d || p[24] != 0x01 || p[25] != 0x2a) return fail(why, "malformed WebP (VP8) header");
        h.width = le16(p + 26) & 0x3fff;
        h.height = le16(p + 28) & 0x3fff;
        return true;
    }
    if (n >= 25 && std::memcmp(p + 12, "VP8L", 4) == 0) {
        if (p[20] != 0x2f) return fail(why, "malformed WebP (VP8L) header");
        const uint32_t b = le32(p + 21);
        h.width = (b & 0x3fff) + 1;
        h.height = ((b >> 14) & 0x3fff) + 1;
        return true;
    }
    if (n >= 30 && std::memcmp(p + 12, "VP8X", 4) == 0) {
        h.width = (int64_t)le24(p + 24) + 1;
        h.height = (int64_t)le24(p + 27) + 1;
        return true;
    }
    return fail(why, "malformed or truncated WebP header");
}


}  // namespace

// Process-wide: fd 2 is one per process, so the first of overlapping scopes (on any thread)
// points it to /dev/null and the last one restores it; a per-scope save/restore would race and
// could leave stderr at /dev/null for good.
namespace {
std::mutex g_quiet_mu;
int g_quiet_depth = 0, g_quiet_saved = -1;
}  // namespace

QuietStderr::QuietStderr(bool on) : on_(on) {
    if (!on_) return;
    std::lock_guard<std::mutex> lk(g_quiet_mu);
    if (g_quiet_depth++ > 0) return;
    std::fflush(stderr);
    g_quiet_saved = ::dup(2);
    const int null = ::open("/dev/null", O_WRONLY | O_CLOEXEC);
    if (g_quiet_saved >= 0 && null >= 0) ::dup2(null, 2);
    if (null >= 0) ::close(null);
}

QuietStderr::~QuietStderr() {
    if (!on_) return;
    std::lock_guard<std::mutex> lk(g_quiet_mu);
    if (--g_quiet_depth > 0) return;
    if (g_quiet_saved >= 0) {
        ::dup2(g_quiet_saved, 2);
        ::close(g_quiet_saved);
        g_quiet_saved = -1;
    }
}

bool read_image_header(const uint8_t* p, size_t n, ImageHeader& h, std::string& why) {
    static const uint8_t png[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
    h = ImageHeader{};
    if (n >= 8 && std::memcmp(p, png, 8) == 0) {
        h.format = "PNG";
        if (n < 24 || std::memcmp(p + 12, "IHDR", 4) != 0) return fail(why, "truncated or malformed PNG header");
        h.width = be32(p + 16);
        h.height = be32(p + 20);
        return true;
    }
    if (n >= 3 && p[0] == 0xFF && p[1] == 0xD8 && p[2] == 0xFF) {
        h.format = "JPEG";
        return jpeg_size(p, n, h, why);
    }
    if (n >= 2 && p[0] == 'B' && p[1] == 'M') {
        h.format = "BMP";
        if (n < 26) return fail(why, "truncated BMP header");
        const uint32_t dib = le32(p + 14);
        if (dib == 12) {
            h.width = le16(p + 18);
            h.height = le16(p + 20);
        } else if (dib >= 40) {
            const int64_t w = (int32_t)le32(p + 18);
            if (w < 0) return fail(why, "malformed BMP header (negative width)");
            h.width = w;
            const int64_t hh = (int32_t)le32(p + 22);
            h.height = hh < 0 ? -hh : hh;  // negative = top-down rows
        } else {
            return fail(why, "malformed BMP header (unknown info header size)");
        }
        return true;
    }
    if (n >= 3 && p[0] == 'P' && p[1] >= '1' && p[1] <= '6') {
        h.format = "PNM";
        return pnm_size(p, n, h, why);
    }
    if (n >= 8 && ((p[0] == 'I' && p[1] == 'I' && p[2] == 42 && p[3] == 0) ||
                   (p[0] == 'M' && p[1] == 'M' && p[2] == 0 && p[3] == 42))) {
        h.format = "TIFF";
        return tiff_size(p, n, h, why);
    }
    if (n >= 16 && std::memcmp(p, "RIFF", 4) == 0 && std::memcmp(p + 8, "WEBP", 4) == 0) {
        h.format = "WebP";
        return webp_size(p, n, h, why);
    }
    return fail(why, "not a supported image file (PNG, JPEG, BMP, PNM, TIFF or WebP)");
}

cv::Mat decode_image_bgr(const uint8_t* p, size_t n, const std::string& where, bool exif_rotate,
                         const ImageLimits& lim, bool quiet) {
    if (n > lim.max_file_bytes)
        throw_input(where, ": image file is ", n, " bytes, more than the limit of ", lim.max_file_bytes, " bytes");
    ImageHeader h;
    std::string why;
    if (!read_image_header(p, n, h, why)) throw_input(where, ": cannot decode image (", why, ")");
    if (h.width < 1 || h.height < 1)
        throw_input(where, ": ", h.format, " header gives an empty image (", h.width, "x", h.height, ")");
    if (h.width > lim.max_side || h.height > lim.max_side || h.width * h.height > lim.max_pixels)
        throw_input(where, ": ", h.format, " image of ", h.width, "x", h.height, " pixels exceeds the limit of ",
                    lim.max_side, " pixels a side and ", lim.max_pixels, " pixels");
    cv::Mat m;
    {
        QuietStderr q(quiet);
        try {
            const cv::Mat buf(1, (int)n, CV_8U, const_cast<uint8_t*>(p));
            m = cv::imdecode(buf, exif_rotate ? cv::IMREAD_COLOR : cv::IMREAD_COLOR | cv::IMREAD_IGNORE_ORIENTATION);
        } catch (const cv::Exception&) {
            m.release();
        }
    }
    if (m.empty()) throw_input(where, ": cannot decode image (corrupt ", h.format, " data)");
    const bool same = (m.cols == h.width && m.rows == h.height) || (exif_rotate && m.cols == h.height && m.rows == h.width);
    if (m.type() != CV_8UC3 || !same)
        throw_input(where, ": decoded image (", m.cols, "x", m.rows, ", ", m.channels(), " channels) does not match its ",
                    h.format, " header (", h.width, "x", h.height, ")");
    return m;
}

cv::Mat read_image_file_bgr(const std::string& path, bool exif_rotate, const ImageLimits& lim) {
    std::error_code ec;
    if (!std::filesystem::exists(path, ec)) throw_input(path, ": image file not found");
    if (std::filesystem::is_directory(path, ec)) throw_input(path, ": is a directory, expected an image");
    std::ifstream f(path, std::ios::binary);
    if (!f) throw_input(path, ": cannot open the image file");
    const std::uintmax_t size = std::filesystem::file_size(path, ec);
    if (!ec && size > lim.max_file_bytes)
        throw_input(path, ": image file is ", size, " bytes, more than the limit of ", lim.max_file_bytes, " bytes");
    std::vector<uint8_t> bytes;
    if (!ec) bytes.reserve((size_t)size);
    char buf[65536];
    while (f) {  // also pipes, which have no size: read up to the cap
        f.read(buf, sizeof buf);
        bytes.insert(bytes.end(), buf, buf + f.gcount());
        if (bytes.size() > lim.max_file_bytes)
            throw_input(path, ": image file is more than the limit of ", lim.max_file_bytes, " bytes");
    }
    if (f.bad()) throw_input(path, ": read error");
    return decode_image_bgr(bytes.data(), bytes.size(), path, exif_rotate, lim);
}

}  // namespace p3d
