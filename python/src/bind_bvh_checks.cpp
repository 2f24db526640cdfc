// BVH invariant checks exposed for tests (filled in with the BVH code).
#include "bindings.h"
namespace boundtree::py {
void bind_bvh_checks(nb::module_&) {}
}  // namespace boundtree::py
