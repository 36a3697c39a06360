// bench_drift --prior P.png [--width W] [--threads N] FRAME...
// Camera drift score (pro3d/models/data/drift.h) of each frame against a scene prior: score, centre
// motion, rotation, phase-correlation response and the median time of 5 runs; a JSON last line.
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "bench/common.h"
#include "engine/parallel.h"
#include "pro3d/models/data/drift.h"

int main(int argc, char** argv) {
    std::string prior_path;
    p3d::DriftOptions opt;
    int threads = 1;
    std::vector<std::string> frames;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--prior" && i + 1 < argc)
            prior_path = argv[++i];
        else if (a == "--width" && i + 1 < argc)
            opt.width = std::atoi(argv[++i]);
        else if (a == "--threads" && i + 1 < argc)
            threads = std::atoi(argv[++i]);
        else
            frames.push_back(a);
    }
    if (prior_path.empty() || frames.empty()) {
        std::fprintf(stderr, "usage: bench_drift --prior P.png [--width W] [--threads N] FRAME...\n");
        return 2;
    }
    p3d::set_num_threads(threads);
    cv::setNumThreads(threads);
    cv::Mat prior = cv::imread(prior_path, cv::IMREAD_COLOR);
    if (prior.empty()) {
        std::fprintf(stderr, "%s: cannot read\n", prior_path.c_str());
        return 2;
    }
    std::printf("%s\n", p3d::bench::machine_line().c_str());
    std::printf("%-40s %9s %8s %8s %8s %7s %7s %7s\n", "frame", "score_px", "tx_px", "ty_px", "rot_deg", "resp", "ms",
                "cpu_ms");
    std::string js = "{\"bench\":\"drift\",\"width\":" + std::to_string(opt.width) + ",\"frames\":[";
    for (size_t k = 0; k < frames.size(); ++k) {
        cv::Mat f = cv::imread(frames[k], cv::IMREAD_COLOR);
        if (f.empty() || f.size() != prior.size()) {
            std::fprintf(stderr, "%s: cannot read or size differs from the prior\n", frames[k].c_str());
            return 2;
        }
        p3d::DriftEstimate e;
        double ms = p3d::bench::median_ms([&] { p3d::drift_score(f, prior, &e, opt); }, 1, 5);
        timespec c0, c1;  // CPU time of one call (the machine is shared: wall time overstates it)
        clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c0);
        p3d::drift_score(f, prior, &e, opt);
        clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c1);
        const double cpu_ms = (c1.tv_sec - c0.tv_sec) * 1e3 + (c1.tv_nsec - c0.tv_nsec) * 1e-6;
        std::printf("%-40s %9.3f %8.3f %8.3f %8.4f %7.4f %7.2f %7.2f%s\n", frames[k].c_str(), e.score_px, e.tx_px,
                    e.ty_px, e.rot_deg, e.response, ms, cpu_ms, e.score_px > p3d::kDriftWarnPx ? "  WARN" : "");
        char b[256];
        std::snprintf(b, sizeof b, "%s{\"frame\":\"%s\",\"score_px\":%.4f,\"rot_deg\":%.5f,\"ms\":%.3f,\"cpu_ms\":%.3f}",
                      k ? "," : "", frames[k].c_str(), e.score_px, e.rot_deg, ms, cpu_ms);
        js += b;
    }
    std::printf("%s]}\n", js.c_str());
    return 0;
}
