#pragma once
// CLI subcommands. Each add_*_cmd registers one subcommand on the app; its callback throws
// InputError for bad input (main prints one line and exits 2) and sets `exit_code` otherwise.
#include <CLI/CLI.hpp>

#include "engine/pack_options.h"

namespace p3d::cli {

extern int exit_code;

// Adds --threads N to a subcommand; the value is applied before the command runs.
void add_threads_option(CLI::App* sub, int& threads);
void apply_threads(int threads);
// Adds --precision fp32|bf16|fp16|fp16fma (default fp32); parse_precision checks the value (InputError,
// exit 2, on anything else).
void add_precision_option(CLI::App* sub, std::string& precision);
Precision parse_precision(const std::string& precision);

void add_golden_cmd(CLI::App& app);
void add_inspect_cmd(CLI::App& app);
void add_detect2d_cmd(CLI::App& app);
void add_detect_cmd(CLI::App& app);
void add_draw_cmd(CLI::App& app);
void add_synth_cmd(CLI::App& app);
void add_eval_cmd(CLI::App& app);
void add_prior_cmd(CLI::App& app);
void add_preproc_cmd(CLI::App& app);  // hidden: tests only

}  // namespace p3d::cli
