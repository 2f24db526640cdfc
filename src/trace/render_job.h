// What the host hands a backend renderer: the plan (camera basis, shading constants) and the
// lights, both computed once on the host so that every backend starts from the same floats.
#pragma once

#include <vector>

#include "boundtree/render.h"
#include "trace/camera.h"

namespace boundtree {

struct RenderJob {
  RenderPlan plan;
  std::vector<PointLight> lights;
};

}  // namespace boundtree
