// Procedural scene registry: make_scene dispatches by name to one generator per file.
#include "boundtree/errors.h"
#include "boundtree/scene.h"
#include "scene/gen_common.h"

namespace boundtree {

std::vector<std::string> scene_names() { return {"terrain", "instances", "soup", "slivers"}; }

Mesh make_scene(const std::string& name, uint64_t triangles, uint64_t seed) {
  using namespace scene_detail;
  if (triangles < 1) throw Error("make_scene: triangles must be at least 1, got 0");
  // Soups store 3 vertices per triangle: keep vertex ids within uint32.
  if (triangles > 1000000000ull)
    throw Error("make_scene: at most 1,000,000,000 triangles are supported, got " + std::to_string(triangles));
  if (name == "terrain") return make_terrain(triangles, seed);
  if (name == "instances") return make_instances(triangles, seed);
  if (name == "soup") return make_soup(triangles, seed);
  if (name == "slivers") return make_slivers(triangles, seed);
  std::string names;
  for (auto& n : scene_names()) names += (names.empty() ? "" : ", ") + n;
  throw Error("unknown scene '" + name + "' (choose from " + names + ")");
}

}  // namespace boundtree
