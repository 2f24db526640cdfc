// Typed errors. Every message says what was wrong and where.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>

namespace boundtree {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
};

// The mesh (or file) cannot be used: names the first bad triangle / value / line.
class InvalidMeshError : public Error {
 public:
  explicit InvalidMeshError(const std::string& what) : Error(what) {}
};

// The user's bound is too small for the scene, or the device cannot give it. required_bytes is
// what the failing step needs: for a bound too small, a bound expected to work (the message says
// how it was found, e.g. measured and verified for the kd-tree, planned for the in-core BVH);
// for a reservation the device refused, the size asked; 0 if unknown.
class MemoryLimitError : public Error {
 public:
  MemoryLimitError(const std::string& what, uint64_t required_bytes)
      : Error(what), required_bytes(required_bytes) {}
  uint64_t required_bytes;
};

// A pool allocation did not fit. Internal: the PBFS scheduler catches it to roll back.
class PoolExhausted : public Error {
 public:
  PoolExhausted(const std::string& what, uint64_t requested, uint64_t footprint, bool injected)
      : Error(what), requested(requested), footprint(footprint), injected(injected) {}
  uint64_t requested, footprint;
  bool injected;  // raised by fault injection rather than by a full pool
};

// A backend or device problem (no CUDA device, CUDA error, ...).
class BackendError : public Error {
 public:
  explicit BackendError(const std::string& what) : Error(what) {}
};

}  // namespace boundtree
