// Host arrays of finished trees. A tree's arrays are sized and then filled at once by a copy
// from the build's memory, so value-initializing them first (what std::vector::resize does)
// would touch every page twice; on a large tree that first touch, page faults included, costs
// several times the copy (288 MB: 217 ms against a 21 ms memcpy on a 2-core VM). The
// allocator default-initializes instead, which leaves trivial element types untouched;
// resize_for_copy (src/core/host_pages.h) then faults the pages in on all host cores.
#pragma once

#include <memory>
#include <type_traits>
#include <utility>
#include <vector>

namespace boundtree {

template <class T>
struct DefaultInitAllocator : std::allocator<T> {
  using std::allocator<T>::allocator;
  template <class U>
  struct rebind {
    using other = DefaultInitAllocator<U>;
  };
  template <class U>
  void construct(U* p) noexcept(std::is_nothrow_default_constructible<U>::value) {
    ::new (static_cast<void*>(p)) U;
  }
  template <class U, class... Args>
  void construct(U* p, Args&&... args) {
    ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
  }
};

template <class T>
using HostVector = std::vector<T, DefaultInitAllocator<T>>;

}  // namespace boundtree
