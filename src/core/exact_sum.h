// Sums of non-negative reals as 128-bit fixed point, for the builders' SAH stats: the builders
// add one term per node inside their kernels' reductions, whose order depends on the thread
// count and the backend. Integer addition is associative, so the total does not; each term is
// rounded once, to 2^-60 (below 1e-18 of a term of 1).
#pragma once

#include <cmath>
#include <cstdint>

#include "boundtree/config.h"

namespace boundtree {

struct ExactSum {
  uint64_t lo = 0, hi = 0;

  // x in [0, 2^67). Both steps are exact: scaling by powers of two, and a difference that
  // keeps fewer significant bits than x has.
  static BT_HD ExactSum of(double x) {
    ExactSum s;
    const double scaled = x * 0x1p60;
    const double high = floor(scaled * 0x1p-64);
    s.hi = uint64_t(high);
    s.lo = uint64_t(scaled - high * 0x1p64);
    return s;
  }
  BT_HD ExactSum operator+(const ExactSum& o) const {
    ExactSum r;
    r.lo = lo + o.lo;
    r.hi = hi + o.hi + (r.lo < lo ? 1u : 0u);
    return r;
  }
  double value() const { return (double(hi) * 0x1p64 + double(lo)) * 0x1p-60; }
};

}  // namespace boundtree
