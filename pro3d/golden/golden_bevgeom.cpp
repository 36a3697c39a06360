// Golden-graph runners for the bevgeom area (filled in by that area's work).
#include "pro3d/golden/golden.h"

namespace p3d {

std::vector<GoldenGraph> golden_graphs_bevgeom() { return {}; }

}  // namespace p3d
