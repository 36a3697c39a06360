// consumer WEIGHTS IMAGE.ppm INTR.json,L2C.json: runs one frame through the public API and prints
// the KITTI label lines; exit 2 with the API's message on a bad input.
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include <pro3d/api/pro3d.h>

namespace {
// Binary PPM (P6, maxval 255): the consumer needs no image library.
bool read_ppm(const std::string& path, std::vector<std::uint8_t>& px, int& w, int& h) {
    std::ifstream f(path, std::ios::binary);
    std::string magic;
    int maxv = 0;
    if (!(f >> magic >> w >> h >> maxv) || magic != "P6" || maxv != 255 || w < 1 || h < 1) return false;
    f.get();
    px.resize((size_t)w * h * 3);
    return (bool)f.read(reinterpret_cast<char*>(px.data()), (std::streamsize)px.size());
}
}  // namespace

int main(int argc, char** argv) {
    if (argc != 4) {
        std::fprintf(stderr, "usage: consumer WEIGHTS IMAGE.ppm CALIB\n");
        return 2;
    }
    std::vector<std::uint8_t> px;
    int w = 0, h = 0;
    if (!read_ppm(argv[2], px, w, h)) {
        std::fprintf(stderr, "%s: not a binary PPM\n", argv[2]);
        return 2;
    }
    try {
        pro3d::Detector det = pro3d::Detector::open(argv[1], {.threads = 2});
        pro3d::Calibration cal = pro3d::Calibration::load(argv[3], pro3d::CalibFormat::dair);
        pro3d::Frame f;
        f.image = {px.data(), w, h, (size_t)w * 3, pro3d::PixelFormat::rgb};
        f.calib = &cal;
        f.name = argv[2];
        pro3d::Result r;
        det.run(f, r);
        std::fputs(r.kitti_labels().c_str(), stdout);
        std::fprintf(stderr, "pro3d %s: %zu boxes\n", pro3d::version(), r.boxes.size());
    } catch (const pro3d::Error& e) {
        std::fprintf(stderr, "%s\n", e.what());
        return e.kind() == pro3d::Error::Kind::bad_input ? 2 : 3;
    }
    return 0;
}
