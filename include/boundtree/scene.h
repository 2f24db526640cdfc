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

// Frame `frame` (0 .. frames-1) of a "falling objects" animation: objects drop onto a ground
// plane and pile up; landed objects stay put. The triangle count grows linearly from about 8%
// of max_triangles at frame 0 to max_triangles at the last frame. Deterministic by seed.
Mesh make_animation_frame(uint64_t frame, uint64_t frames, uint64_t max_triangles, uint64_t seed);

}  // namespace boundtree
