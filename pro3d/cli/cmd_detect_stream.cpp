// pro3d detect --video / --watch: the stream loop (pro3d/cli/detect_stream.h). Goes through the
// public API only (pro3d/api/pro3d.h); OpenCV decodes the frames.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <map>
#include <set>
#include <string>
#include <vector>

#include <opencv2/core/utils/logger.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include <nlohmann/json.hpp>

#include "engine/check.h"
#include "pro3d/cli/detect_stream.h"

namespace p3d::cli {

namespace {

volatile std::sig_atomic_t g_signal = 0;
extern "C" void on_stop_signal(int sig) { g_signal = sig; }

// SIGINT / SIGTERM set g_signal (no SA_RESTART: a sleep or blocking read returns early); the
// previous handlers come back when the run ends.
class StopSignals {
  public:
    StopSignals() {
        g_signal = 0;
        struct sigaction sa {};
        sa.sa_handler = on_stop_signal;
        sigemptyset(&sa.sa_mask);
        sa.sa_flags = 0;
        sigaction(SIGINT, &sa, &old_int_);
        sigaction(SIGTERM, &sa, &old_term_);
    }
    ~StopSignals() {
        sigaction(SIGINT, &old_int_, nullptr);
        sigaction(SIGTERM, &old_term_, nullptr);
    }
    static bool stop() { return g_signal != 0; }

  private:
    struct sigaction old_int_ {}, old_term_ {};
};

double wall_ms() {
    return (double)std::chrono::duration_cast<std::chrono::microseconds>(
               std::chrono::system_clock::now().time_since_epoch())
               .count() /
           1000.0;
}

// The JSON-lines output: each line is written with one fwrite and flushed (and fdatasync'd when
// it is a file), so whatever ends the process, the output is a sequence of complete lines.
class Sink {
  public:
    explicit Sink(const std::string& path) : path_(path.empty() ? "stdout" : path) {
        if (path.empty()) {
            f_ = stdout;
        } else {
            f_ = std::fopen(path.c_str(), "ae");
            if (!f_) throw_input(path, ": cannot open the JSON-lines output (", std::strerror(errno), ")");
            owned_ = true;
        }
    }
    ~Sink() {
        if (owned_) std::fclose(f_);
        else std::fflush(f_);
    }
    void line(const nlohmann::json& j) {
        const std::string s = j.dump() + "\n";
        if (std::fwrite(s.data(), 1, s.size(), f_) != s.size() || std::fflush(f_) != 0)
            throw_input(path_, ": cannot write the JSON-lines output (", std::strerror(errno), ")");
        if (owned_) ::fdatasync(::fileno(f_));
    }

  private:
    std::string path_;
    std::FILE* f_ = nullptr;
    bool owned_ = false;
};

struct Counts {
    long taken = 0, done = 0, decode = 0, size = 0, late = 0, input = 0;
};

// One frame taken from the source: run it or report why not.
class FrameRunner {
  public:
    FrameRunner(pro3d::Detector& det, const pro3d::Calibration& cal, const PriorSet& priors,
                const StreamSpec& s, Sink& sink)
        : det_(det), cal_(cal), priors_(priors), s_(s), sink_(sink) {}

    // Skipped frame: a JSON line with "error" and "kind", and one line on stderr.
    void skip(long index, const std::string& source, double stream_ms, double wall, const std::string& kind,
              const std::string& msg) {
        nlohmann::json j = stamp(index, source, stream_ms, wall);
        j["error"] = msg;
        j["kind"] = kind;
        sink_.line(j);
        std::fprintf(stderr, "pro3d detect: frame %ld (%s): skipped (%s): %s\n", index, source.c_str(), kind.c_str(),
                     msg.c_str());
        (kind == "decode" ? n.decode : kind == "size" ? n.size : kind == "late" ? n.late : n.input)++;
    }

    void run(long index, const std::string& source, double stream_ms, double wall, const cv::Mat& img) {
        if (img.empty() || img.type() != CV_8UC3)
            return skip(index, source, stream_ms, wall, "decode", "not a decodable 8-bit colour image");
        const int sw = det_.source_width(), sh = det_.source_height();
        if (sw > 0 && (img.cols != sw || img.rows != sh))
            return skip(index, source, stream_ms, wall, "size",
                        "image is " + std::to_string(img.cols) + "x" + std::to_string(img.rows) +
                            ", the model expects " + std::to_string(sw) + "x" + std::to_string(sh));
        pro3d::Frame fr;
        fr.image = {img.data, img.cols, img.rows, img.step[0], pro3d::PixelFormat::bgr};
        fr.calib = &cal_;
        fr.name = source;
        std::string prior_name;
        const pro3d::Image* prior = priors_.pick(img, prior_name);
        if (prior) fr.prior = prior, fr.prior_name = prior_name;
        try {
            det_.run(fr, r_);
        } catch (const pro3d::Error& e) {
            if (e.kind() != pro3d::Error::Kind::bad_input) throw;
            return skip(index, source, stream_ms, wall, "input", e.what());
        }
        if (r_.drift_warning)
            std::fprintf(stderr, "pro3d detect: warning: %s: camera moved %.1f px from its scene prior\n",
                         source.c_str(), r_.drift_px);
        std::vector<std::pair<std::string, std::string>> extra = {{"calib", s_.calib}};
        if (prior) extra.push_back({"prior", prior_name});
        nlohmann::json j = nlohmann::json::parse(r_.json(extra));
        nlohmann::json st = stamp(index, source, stream_ms, wall);
        for (auto it = st.begin(); it != st.end(); ++it) j[it.key()] = it.value();
        sink_.line(j);
        ++n.done;
    }

    Counts n;

  private:
    static nlohmann::json stamp(long index, const std::string& source, double stream_ms, double wall) {
        return {{"frame", index}, {"source", source}, {"stream_ms", stream_ms}, {"wall_ms", wall}};
    }
    pro3d::Detector& det_;
    const pro3d::Calibration& cal_;
    const PriorSet& priors_;
    const StreamSpec& s_;
    Sink& sink_;
    pro3d::Result r_;
};

bool all_digits(const std::string& s) {
    return !s.empty() && std::all_of(s.begin(), s.end(), [](unsigned char c) { return std::isdigit(c); });
}

bool more(const StreamSpec& s, const Counts& n) {
    return !StopSignals::stop() && (s.max_frames <= 0 || n.taken < s.max_frames);
}

// Video: the stream clock is the frame's position (CAP_PROP_POS_MSEC). The first frame pins it
// to the wall clock; a frame is late when the wall clock at its grab is more than
// max_latency_ms behind that schedule (the run has fallen behind a real-time source).
void run_video(const StreamSpec& s, FrameRunner& fr) {
    const bool url = s.video.find("://") != std::string::npos;
    const bool device = all_digits(s.video) || s.video.rfind("/dev/", 0) == 0;
    std::error_code ec;
    if (!url && !device && !std::filesystem::is_regular_file(s.video, ec))
        throw_input(s.video, ": video file not found");
    // Devices through V4L2, files and URLs through FFmpeg (then any backend), with OpenCV's own
    // logging off while the backends are tried: the failure is reported in one line below.
    cv::VideoCapture cap;
    const auto level = cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_SILENT);
    try {
        if (all_digits(s.video)) cap.open(std::stoi(s.video), cv::CAP_V4L2);
        else if (device) cap.open(s.video, cv::CAP_V4L2);
        else cap.open(s.video, cv::CAP_FFMPEG);
        if (!cap.isOpened()) {
            if (all_digits(s.video)) cap.open(std::stoi(s.video), cv::CAP_ANY);
            else cap.open(s.video, cv::CAP_ANY);
        }
    } catch (const cv::Exception&) {
    }
    cv::utils::logging::setLogLevel(level);
    if (!cap.isOpened()) throw_input(s.video, ": cannot open the video source (", url ? "URL" : device ? "device" : "file", ")");
    double base = 0;
    bool have_base = false;
    cv::Mat img;
    while (more(s, fr.n)) {
        bool grabbed = false;
        try {
            grabbed = cap.grab();
        } catch (const cv::Exception&) {
        }
        if (!grabbed) break;  // end of the stream
        const double wall = wall_ms();
        const double pos = cap.get(cv::CAP_PROP_POS_MSEC);
        const long index = fr.n.taken++;
        if (s.max_latency_ms > 0) {
            if (!have_base) base = wall - pos, have_base = true;
            const double lag = wall - (base + pos);
            if (lag > s.max_latency_ms) {
                char m[96];
                std::snprintf(m, sizeof m, "%.0f ms behind the stream clock (max %.0f ms)", lag, s.max_latency_ms);
                fr.skip(index, s.video, pos, wall, "late", m);
                continue;
            }
        }
        bool ok = false;
        try {
            ok = cap.retrieve(img);
        } catch (const cv::Exception&) {
            ok = false;
        }
        if (!ok || img.empty()) {
            fr.skip(index, s.video, pos, wall, "decode", "the frame did not decode");
            continue;
        }
        fr.run(index, s.video, pos, wall, img);
    }
}

bool is_image_name(const std::string& name) {
    if (name.empty() || name[0] == '.') return false;  // hidden: a writer's temporary name
    std::string ext = std::filesystem::path(name).extension().string();
    for (char& c : ext) c = (char)std::tolower((unsigned char)c);
    static const std::set<std::string> exts = {".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".pgm", ".pnm",
                                               ".tif", ".tiff", ".webp"};
    return exts.count(ext) > 0;
}

struct Seen {
    long long size = -1, mtime_ns = 0;
    bool operator==(const Seen& o) const { return size == o.size && mtime_ns == o.mtime_ns; }
};

bool stat_file(const std::string& path, Seen& out) {
    struct stat st {};
    if (::stat(path.c_str(), &st) != 0 || !S_ISREG(st.st_mode)) return false;
    out = {(long long)st.st_size, (long long)st.st_mtim.tv_sec * 1000000000LL + st.st_mtim.tv_nsec};
    return true;
}

void sleep_ms(int ms) {
    struct timespec ts {ms / 1000, (long)(ms % 1000) * 1000000L};
    ::nanosleep(&ts, nullptr);  // a signal ends it early
}

// Watched folder: a file is taken once its size and mtime are the same on two scans poll_ms
// apart (writers should still write to a hidden name and rename it in: a hidden name is never
// taken). Files are taken in name order, each once. Its clock is the file's mtime: a file is
// late when it is more than max_latency_ms old when taken.
void run_watch(const StreamSpec& s, FrameRunner& fr) {
    namespace fs = std::filesystem;
    std::error_code ec;
    if (!fs::is_directory(s.watch, ec)) throw_input(s.watch, ": not a folder (--watch)");
    std::set<std::string> taken;
    std::map<std::string, Seen> pending;
    while (more(s, fr.n)) {
        std::vector<std::string> names;
        for (fs::directory_iterator it(s.watch, ec), end; !ec && it != end; it.increment(ec)) {
            const std::string name = it->path().filename().string();
            if (is_image_name(name) && !taken.count(name)) names.push_back(name);
        }
        if (ec) throw_input(s.watch, ": cannot list the watched folder (", ec.message(), ")");
        std::sort(names.begin(), names.end());
        std::vector<std::string> ready;
        for (const std::string& name : names) {
            Seen now;
            if (!stat_file((fs::path(s.watch) / name).string(), now)) continue;
            auto it = pending.find(name);
            if (it != pending.end() && it->second == now) ready.push_back(name);
            else pending[name] = now;
        }
        for (const std::string& name : ready) {
            if (!more(s, fr.n)) break;
            taken.insert(name);
            const Seen seen = pending[name];
            pending.erase(name);
            const std::string path = (fs::path(s.watch) / name).string();
            const double wall = wall_ms(), mtime_ms = (double)seen.mtime_ns / 1e6;
            const long index = fr.n.taken++;
            if (s.max_latency_ms > 0 && wall - mtime_ms > s.max_latency_ms) {
                char m[96];
                std::snprintf(m, sizeof m, "file is %.0f ms old (max %.0f ms)", wall - mtime_ms, s.max_latency_ms);
                fr.skip(index, path, mtime_ms, wall, "late", m);
                continue;
            }
            cv::Mat img;
            try {
                img = cv::imread(path, s.exif_rotate ? cv::IMREAD_COLOR
                                                     : cv::IMREAD_COLOR | cv::IMREAD_IGNORE_ORIENTATION);
            } catch (const cv::Exception&) {
                img.release();
            }
            if (img.empty()) {
                fr.skip(index, path, mtime_ms, wall, "decode", "cannot decode the image file");
                continue;
            }
            fr.run(index, path, mtime_ms, wall, img);
        }
        if (ready.empty() && more(s, fr.n)) sleep_ms(s.poll_ms);
    }
}

}  // namespace

int run_stream(pro3d::Detector& det, const pro3d::Calibration& cal, const PriorSet& priors,
               const StreamSpec& s) {
    StopSignals signals;
    Sink sink(s.jsonl);
    FrameRunner fr(det, cal, priors, s, sink);
    if (!s.video.empty()) run_video(s, fr);
    else run_watch(s, fr);
    const Counts& n = fr.n;
    std::fprintf(stderr,
                 "pro3d detect: %ld frame(s) taken, %ld detected, skipped: %ld decode, %ld size, %ld late, %ld input%s\n",
                 n.taken, n.done, n.decode, n.size, n.late, n.input,
                 g_signal == SIGTERM ? "; stopped by SIGTERM"
                 : g_signal == SIGINT ? "; stopped by SIGINT"
                                      : "");
    return 0;
}

}  // namespace p3d::cli
