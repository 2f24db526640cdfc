// TEMPORARY during development: replaced by the kd-tree host code.
#include "api/backend_api.h"
#include "boundtree/errors.h"
#include "boundtree/tree_io.h"
namespace boundtree {
KdTree build_kdtree_reference(const MeshView&, const KdTreeOptions&) { throw Error("not built yet"); }
std::string KdTree::digest() const { throw Error("not built yet"); }
double KdTree::sah_cost() const { throw Error("not built yet"); }
void save_kdtree(const KdTree&, const std::string&) { throw Error("not built yet"); }
KdTree load_kdtree(const std::string&) { throw Error("not built yet"); }
std::string saved_tree_kind(const std::string&) { throw Error("not built yet"); }
}  // namespace boundtree
