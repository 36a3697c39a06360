// pro3d: command-line entry point. Exit status: 0 success, 1 a check failed (e.g. a golden
// mismatch), 2 bad input (file, config, flag), 3 internal error, 4 the CPU lacks a feature (the
// start-up check of a fixed-ISA build, engine/cpu_features.cpp; --precision bf16 without
// AVX512-BF16).
#include <cstdio>
#include <exception>

#include <string>

#include "engine/check.h"
#include "engine/cpu_features.h"
#include "engine/kernels/gemm.h"
#include "engine/parallel.h"
#include "pro3d/api/pro3d.h"
#include "pro3d/cli/cli.h"

namespace p3d::cli {

int exit_code = 0;

void add_threads_option(CLI::App* sub, int& threads) {
    sub->add_option("--threads", threads, "worker threads (default: all cores)")->check(CLI::Range(1, 1024));
}
void apply_threads(int threads) {
    if (threads > 0) set_num_threads(threads);
}

void add_precision_option(CLI::App* sub, std::string& precision) {
    sub->add_option("--precision", precision,
                    "GEMM layers' arithmetic: fp32 (default, the reference), bf16 (AVX512-BF16 CPUs), fp16 "
                    "(fp16 weights), fp16fma (Linear + GEMM convs in fp16 arithmetic, armv8.2 builds)");
}
Precision parse_precision(const std::string& p) {
    if (p.empty() || p == "fp32") return Precision::fp32;
    if (p == "bf16") return Precision::bf16;
    if (p == "fp16") return Precision::fp16;
    if (p == "fp16fma") return Precision::fp16fma;
    throw_input("--precision '", p, "': expected fp32, bf16, fp16 or fp16fma");
}

}  // namespace p3d::cli

int main(int argc, char** argv) {
    CLI::App app{"pro3d: roadside monocular 3D detection prompted by 2D detection (CPU engine)"};
    // e.g. "pro3d 0.5.0 (P3D_ARCH=dispatch, kernels avx512)": the build and the kernels that run.
    const std::string version = std::string("pro3d ") + pro3d::version() + " (P3D_ARCH=" + p3d::build_arch() +
                                ", kernels " + p3d::isa_name(p3d::KernelIsa::best) + ")";
    app.set_version_flag("--version", version, "print the version, the build's ISA and the kernels that run");
    app.require_subcommand(1);
    app.fallthrough(false);
    p3d::cli::add_golden_cmd(app);
    p3d::cli::add_inspect_cmd(app);
    p3d::cli::add_detect2d_cmd(app);
    p3d::cli::add_detect_cmd(app);
    p3d::cli::add_draw_cmd(app);
    p3d::cli::add_synth_cmd(app);
    p3d::cli::add_eval_cmd(app);
    p3d::cli::add_prior_cmd(app);
    p3d::cli::add_preproc_cmd(app);
    try {
        app.parse(argc, argv);
    } catch (const CLI::CallForHelp&) {
        std::fputs(app.help().c_str(), stdout);
        return 0;
    } catch (const CLI::CallForAllHelp&) {
        std::fputs(app.help("", CLI::AppFormatMode::All).c_str(), stdout);
        return 0;
    } catch (const CLI::CallForVersion& e) {
        std::printf("%s\n", e.what());
        return 0;
    } catch (const CLI::ParseError& e) {
        std::fprintf(stderr, "pro3d: error: %s (see --help)\n", e.what());
        return 2;
    } catch (const pro3d::Error& e) {
        const bool user = e.kind() == pro3d::Error::Kind::bad_input || e.kind() == pro3d::Error::Kind::unsupported;
        std::fprintf(stderr, "pro3d: %s%s\n", user ? "error: " : "internal error: ", e.what());
        return e.kind() == pro3d::Error::Kind::bad_input ? 2 : e.kind() == pro3d::Error::Kind::unsupported ? 4 : 3;
    } catch (const p3d::UnsupportedError& e) {
        std::fprintf(stderr, "pro3d: error: %s\n", e.what());
        return 4;
    } catch (const p3d::InputError& e) {
        std::fprintf(stderr, "pro3d: error: %s\n", e.what());
        return 2;
    } catch (const std::bad_alloc&) {
        std::fprintf(stderr, "pro3d: error: out of memory\n");
        return 3;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "pro3d: internal error: %s\n", e.what());
        return 3;
    }
    return p3d::cli::exit_code;
}
