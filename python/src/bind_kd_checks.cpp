// Kd-tree invariant checks exposed for tests (filled in with the kd-tree host code).
#include "bindings.h"
namespace boundtree::py {
void bind_kd_checks(nb::module_&) {}
}  // namespace boundtree::py
