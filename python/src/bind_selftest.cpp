// Self-tests of the exec layer and pool on each backend: _core.exec_selftest(device, seed).
// On a GPU machine this is how "the CUDA pool and exec layer pass the same tests" is checked.
#include "bindings.h"

#include "boundtree/device.h"
#include "boundtree/errors.h"
#include "exec/selftest.h"

namespace boundtree::py {

void bind_selftest(nb::module_& m) {
  m.def(
      "exec_selftest",
      [](const std::string& device, uint64_t seed) {
        Device dev = resolve_device(parse_device(device));
        ExecSelftestReport r;
        {
          nb::gil_scoped_release nogil;
#if defined(BOUNDTREE_HAS_CUDA)
          r = dev == Device::CUDA ? cuda::run_exec_selftest(seed) : cpu::run_exec_selftest(seed);
#else
          (void)dev;
          r = cpu::run_exec_selftest(seed);
#endif
        }
        nb::dict d;
        d["backend"] = r.backend;
        d["passed"] = r.passed();
        d["checks"] = r.checks;
        d["failures"] = r.failures;
        d["first_failure"] = r.first_failure;
        d["failure_list"] = r.failure_list;
        d["pool_capacity"] = r.pool_capacity;
        d["pool_high_water"] = r.pool_high_water;
        d["pool_allocations"] = r.pool_allocations;
        d["scratch_allocations"] = r.scratch_allocations;
        d["live_allocations_after"] = r.live_allocations_after;
        d["blocks_after"] = r.blocks_after;
        d["ms"] = r.ms;
        return d;
      },
      nb::arg("device") = "cpu", nb::arg("seed") = 0,
      "Runs every exec primitive and the pool self-test on one backend; returns the counts.");
}

}  // namespace boundtree::py
