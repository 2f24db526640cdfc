// The kd-tree's depth limit, one rule for every builder (GPU/CPU backends and the reference),
// so that their trees and SAH costs are compared under the same limit.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace boundtree {

// `asked` = KdTreeOptions::max_depth (0 = default); `kept` = non-degenerate triangles.
// Default 8 + 1.3 log2(kept) rounded to nearest (Wald & Havran's rule of thumb); at most 60.
inline uint32_t kd_depth_limit(uint32_t asked, uint64_t kept) {
  if (asked) return std::min<uint32_t>(asked, 60);
  double d = 8.0 + 1.3 * std::log2(double(std::max<uint64_t>(kept, 1)));
  return uint32_t(std::min(60.0, std::floor(d + 0.5)));
}

}  // namespace boundtree
