// pro3d golden FILE... : run golden files, print per output max-abs / max-rel / NMSE / PASS|FAIL,
// then "N passed, M failed". Exit 0 only if all pass.
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "engine/check.h"
#include "layers/precision.h"
#include "pro3d/cli/cli.h"
#include "pro3d/tools/golden/golden.h"

namespace p3d::cli {

void add_golden_cmd(CLI::App& app) {
    auto* sub = app.add_subcommand("golden", "run golden files and compare with the PyTorch reference");
    static std::vector<std::string> files;
    static int threads = 0;
    static bool exact = false, verbose = false, no_tie_align = false;
    static std::string dump_dir, precision;
    sub->add_option("files", files, "golden .safetensors files")->required();
    add_threads_option(sub, threads);
    add_precision_option(sub, precision);
    sub->add_flag("--exact", exact, "disable Winograd (direct summation order)");
    sub->add_flag("-v,--verbose", verbose, "print the first mismatches of passing outputs too");
    sub->add_flag("--no-tie-align", no_tie_align,
                  "dino: compare the engine's own top-k order (no near-tie alignment, docs/dino.md)");
    sub->add_option("--dump", dump_dir,
                    "write the engine's outputs of each golden to DIR/<file name> (safetensors, bit for bit)");
    sub->callback([] {
        apply_threads(threads);
        const Precision prec = parse_precision(precision);
        check_precision(prec);  // one line and exit 4 before any output where bf16 cannot run
        if (prec != Precision::fp32)
            std::printf("precision %s: each output passes at NMSE <= %.1e (not the golden's fp32 tolerance)\n",
                        precision_name(prec), reduced_precision_nmse_bound(prec));
        int passed = 0, failed = 0;
        for (const std::string& f : files) {
            GoldenReport r;
            try {
                GoldenOptions o;
                o.exact = exact;
                o.precision = prec;
                o.tie_align = !no_tie_align;
                if (!dump_dir.empty()) o.dump = dump_dir + "/" + std::filesystem::path(f).filename().string();
                r = run_golden(f, o);
            } catch (const InputError&) {
                throw;  // malformed/unknown file: one line, exit 2
            }
            std::printf("%s  [%s]\n", f.c_str(), r.graph.c_str());
            if (!r.error.empty()) std::printf("  ERROR: %s\n", r.error.c_str());
            for (const std::string& n : r.notes) std::printf("  note: %s\n", n.c_str());
            for (const CompareResult& o : r.outputs) {
                std::printf("  %-32s max_abs %.3e  max_rel %.3e  nmse %.3e  %s\n", o.name.c_str(), o.max_abs,
                            o.max_rel, o.nmse, o.pass ? "PASS" : "FAIL");
                if ((!o.pass || verbose) && !o.detail.empty()) std::fputs(o.detail.c_str(), stdout);
            }
            (r.pass ? passed : failed)++;
        }
        std::printf("%d passed, %d failed\n", passed, failed);
        exit_code = failed ? 1 : 0;
    });
}

}  // namespace p3d::cli
