// TEMPORARY during development: replaced by the loaders and generators.
#include "boundtree/errors.h"
#include "boundtree/scene.h"
namespace boundtree {
Mesh load_mesh(const std::string& path) { throw Error("load_mesh not built yet: " + path); }
Mesh make_scene(const std::string& name, uint64_t, uint64_t) { throw Error("make_scene not built yet: " + name); }
std::vector<std::string> scene_names() { return {}; }
}  // namespace boundtree
