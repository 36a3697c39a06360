// pro3d detect2d (being built; see the open issue for this command)
#include "engine/check.h"
#include "pro3d/cli/cli.h"

namespace p3d::cli {

void add_detect2d_cmd(CLI::App& app) {
    auto* sub = app.add_subcommand("detect2d", "(not built yet)");
    sub->callback([] { throw_input("pro3d detect2d: not built yet"); });
}

}  // namespace p3d::cli
