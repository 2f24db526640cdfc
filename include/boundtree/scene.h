// Scene input: mesh files and procedural scenes.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "boundtree/mesh.h"

namespace boundtree {

// Loads OBJ, PLY (ASCII and binary, faces or triangle strips), STL (ASCII and binary) and OFF,
// chosen by content and extension. Polygons are fan-triangulated. Throws InvalidMeshError
// with the file, line (or byte offset) and reason when the file does not parse.
Mesh load_mesh(const std::string& path);

// Procedural scenes, deterministic by seed, with about `triangles` triangles:
//   terrain    heightfield
//   instances  many scattered, rotated copies of a small mesh ("falling objects")
//   soup       random triangles of mixed sizes
//   slivers    long thin triangles crossing many cells (stresses kd-tree clipping)
Mesh make_scene(const std::string& name, uint64_t triangles, uint64_t seed);
std::vector<std::string> scene_names();

}  // namespace boundtree
