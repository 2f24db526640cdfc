// Rendering bindings (filled in by the renderer).
#include "bindings.h"
namespace boundtree::py {
void bind_render(nb::module_&) {}
}  // namespace boundtree::py
