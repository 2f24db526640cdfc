// TEMPORARY during development: replaced by the BVH host code.
#include "api/backend_api.h"
#include "boundtree/errors.h"
#include "boundtree/tree_io.h"
namespace boundtree {
Bvh build_bvh_reference(const MeshView&, const BvhOptions&) { throw Error("not built yet"); }
std::string Bvh::digest() const { throw Error("not built yet"); }
double Bvh::sah_cost() const { throw Error("not built yet"); }
void save_bvh(const Bvh&, const std::string&) { throw Error("not built yet"); }
Bvh load_bvh(const std::string&) { throw Error("not built yet"); }
}  // namespace boundtree
