// TEMPORARY during development: replaced by the kd-tree traversal.
#include "api/backend_api.h"
#include "boundtree/errors.h"
namespace boundtree {
namespace BT_BACKEND {
Hits trace_kdtree(const KdTree&, const MeshView&, const RayBatch&) { throw Error("kd-tree not built yet"); }
}  // namespace BT_BACKEND
}  // namespace boundtree
