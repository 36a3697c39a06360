// pro3d synth (being built; see the open issue for this command)
#include "engine/check.h"
#include "pro3d/cli/cli.h"

namespace p3d::cli {

void add_synth_cmd(CLI::App& app) {
    auto* sub = app.add_subcommand("synth", "(not built yet)");
    sub->callback([] { throw_input("pro3d synth: not built yet"); });
}

}  // namespace p3d::cli
