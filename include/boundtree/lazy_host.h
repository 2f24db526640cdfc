// A tree's host arrays that may still be only on a GPU. A build on the GPU leaves its tree
// there (its traversal copy) and `defer`s the copy into host memory: that copy runs once, on the
// first host access, under a lock (traces share trees across threads without the Python GIL).
// Copies of the owner fill first; moves carry a pending fill along.
#pragma once

#include <atomic>
#include <functional>
#include <mutex>
#include <utility>

namespace boundtree {

template <class T>
class LazyHost {
 public:
  using Fill = std::function<void(T&)>;

  LazyHost() = default;
  LazyHost(const LazyHost& o) : value_(o.get()) {}
  LazyHost& operator=(const LazyHost& o) {
    if (this != &o) {
      T v = o.get();
      std::lock_guard<std::mutex> g(mutex_);
      value_ = std::move(v);
      fill_ = nullptr;
      pending_.store(false, std::memory_order_release);
    }
    return *this;
  }
  LazyHost(LazyHost&& o) noexcept { take(o); }
  LazyHost& operator=(LazyHost&& o) noexcept {
    if (this != &o) take(o);
    return *this;
  }

  // The value, filled first where a fill is pending. A fill that throws stays pending.
  const T& get() const {
    if (pending_.load(std::memory_order_acquire)) run_fill();
    return value_;
  }
  T& edit() {
    get();
    return value_;
  }
  // Empties the value; `fill` makes it on first access.
  void defer(Fill fill) {
    std::lock_guard<std::mutex> g(mutex_);
    value_ = T();
    fill_ = std::move(fill);
    pending_.store(true, std::memory_order_release);
  }
  bool pending() const { return pending_.load(std::memory_order_acquire); }

 private:
  void run_fill() const {
    std::lock_guard<std::mutex> g(mutex_);
    if (!pending_.load(std::memory_order_relaxed)) return;  // another thread filled it
    fill_(value_);
    fill_ = nullptr;
    pending_.store(false, std::memory_order_release);
  }
  void take(LazyHost& o) {
    std::lock_guard<std::mutex> g(o.mutex_);
    value_ = std::move(o.value_);
    fill_ = std::move(o.fill_);
    o.fill_ = nullptr;
    pending_.store(o.pending_.load(std::memory_order_relaxed), std::memory_order_release);
    o.pending_.store(false, std::memory_order_release);
  }

  mutable std::mutex mutex_;
  mutable T value_{};
  mutable Fill fill_;
  mutable std::atomic<bool> pending_{false};
};

}  // namespace boundtree
