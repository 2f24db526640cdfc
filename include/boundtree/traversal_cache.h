// Where a tree keeps the GPU copy its first CUDA trace made (src/trace/resident_tree.h).
// Access is atomic: traces run without the Python GIL and may share a tree. A copy of a tree
// starts without one, because a copy may be edited; a moved tree keeps it.
#pragma once

#include <atomic>
#include <memory>

namespace boundtree {

class TraversalCache {
 public:
  TraversalCache() = default;
  TraversalCache(const TraversalCache&) {}
  TraversalCache& operator=(const TraversalCache&) {
    reset();
    return *this;
  }
  TraversalCache(TraversalCache&& o) noexcept : copy_(o.take()) {}
  TraversalCache& operator=(TraversalCache&& o) noexcept {
    store(o.take());
    return *this;
  }
  std::shared_ptr<const void> load() const { return std::atomic_load(&copy_); }
  void store(std::shared_ptr<const void> p) const { std::atomic_store(&copy_, std::move(p)); }
  void reset() const { store(nullptr); }  // frees the GPU copy once no trace holds it

 private:
  std::shared_ptr<const void> take() { return std::atomic_exchange(&copy_, std::shared_ptr<const void>()); }
  mutable std::shared_ptr<const void> copy_;
};

}  // namespace boundtree
