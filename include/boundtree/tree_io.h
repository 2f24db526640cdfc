// Saved trees: a header with format name ("boundtree-kdtree" / "boundtree-bvh") and version,
// then the arrays. Loading checks both and says what is wrong with a file it cannot read.
#pragma once

#include <string>

#include "boundtree/bvh.h"
#include "boundtree/kdtree.h"

namespace boundtree {

// 2: the header holds a checksum of the body (version 1 files, without one, still load).
constexpr uint32_t kTreeFormatVersion = 2;

void save_kdtree(const KdTree& tree, const std::string& path);
void save_bvh(const Bvh& tree, const std::string& path);
// "kdtree" or "bvh"; throws Error for files that are not boundtree trees.
std::string saved_tree_kind(const std::string& path);
KdTree load_kdtree(const std::string& path);
Bvh load_bvh(const std::string& path);

}  // namespace boundtree
