// TEMPORARY during development: replaced by the BVH builder and traversal.
#include "api/backend_api.h"
#include "boundtree/errors.h"
namespace boundtree {
namespace BT_BACKEND {
Bvh build_bvh(const MeshView&, const BvhOptions&) { throw Error("bvh not built yet"); }
Hits trace_bvh(const Bvh&, const MeshView&, const RayBatch&) { throw Error("bvh not built yet"); }
}  // namespace BT_BACKEND
}  // namespace boundtree
