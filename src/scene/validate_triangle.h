// The checks validate_mesh makes on one triangle, shared by the host scan and the GPU scan of
// device meshes (which finds the first bad triangle there and reports it through this, so both
// give the same message).
#pragma once

#include <cstdint>

namespace boundtree {

// idx: the triangle's three vertex indices; coords[k]: vertex idx[k]'s xyz, read only when
// idx[k] < num_vertices. Throws InvalidMeshError at the first out-of-range index or
// non-finite coordinate, in the order the host scan meets them.
void check_triangle_values(uint64_t tri, const uint32_t idx[3], const float coords[3][3], uint64_t num_vertices);

}  // namespace boundtree
