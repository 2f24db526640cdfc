// TEMPORARY during development: replaced by the kd-tree builder.
#include "api/backend_api.h"
#include "boundtree/errors.h"
namespace boundtree {
namespace BT_BACKEND {
KdTree build_kdtree(const MeshView&, const KdTreeOptions&) { throw Error("kd-tree not built yet"); }
}  // namespace BT_BACKEND
}  // namespace boundtree
