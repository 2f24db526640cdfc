// Self-tests of the exec layer and pool on each backend (filled in by the foundation tests).
#include "bindings.h"
namespace boundtree::py {
void bind_selftest(nb::module_&) {}
}  // namespace boundtree::py
