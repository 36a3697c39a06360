#include "pro3d/models/pro3d/bev_encoder.h"

namespace p3d {

void SingleConvBevEncoder::load(WeightStore& ws, const std::string& prefix, int cin, int cout) {
    Conv2dGeom g;
    g.cin = cin, g.cout = cout, g.kh = g.kw = 3, g.ph = g.pw = 1;
    conv.load(ws, prefix + ".conv", g, false, {prefix + ".bn"}, Act::relu);
}

}  // namespace p3d
