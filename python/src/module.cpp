// The boundtree._core extension: errors are raised as the Python classes of boundtree.errors.
#include "bindings.h"

#include "boundtree/device.h"
#include "boundtree/errors.h"
#include "memory/pool.h"

namespace boundtree::py {

nb::dict stats_to_dict(const Stats& s) {
  nb::dict d;
  d["backend"] = s.backend;
  for (auto& kv : s.values) d[kv.first.c_str()] = kv.second;
  return d;
}

namespace {
void raise_as(const char* cls_name, const std::exception& e, nb::object extra = nb::none()) {
  nb::object errors = nb::module_::import_("boundtree.errors");
  nb::object cls = errors.attr(cls_name);
  nb::object exc = extra.is_none() ? cls(e.what()) : cls(e.what(), extra);
  PyErr_SetObject(cls.ptr(), exc.ptr());
}
}  // namespace

}  // namespace boundtree::py

NB_MODULE(_core, m) {
  using namespace boundtree;
  using namespace boundtree::py;
  m.doc() = "boundtree native core: memory-bounded SAH kd-tree and BVH construction";

  nb::register_exception_translator([](const std::exception_ptr& p, void*) {
    try {
      std::rethrow_exception(p);
    } catch (const MemoryLimitError& e) {
      raise_as("MemoryLimitError", e, nb::int_(e.required_bytes));
    } catch (const InvalidMeshError& e) {
      raise_as("InvalidMeshError", e);
    } catch (const BackendError& e) {
      raise_as("BackendError", e);
    } catch (const PoolExhausted& e) {
      raise_as("MemoryLimitError", e, nb::int_(0));
    } catch (const Error& e) {
      raise_as("Error", e);
    }
  });

  m.def("cuda_backend_compiled", &cuda_backend_compiled);
  m.def("cuda_device_available", &cuda_device_available);
  m.def("cuda_thread_stack_bytes", &cuda_thread_stack_bytes);
  m.def("parse_bytes", &parse_bytes);
  m.def("format_bytes", &format_bytes);

  bind_scene(m);
  bind_trace(m);
  bind_trees(m);
  bind_render(m);
  bind_kd_checks(m);
  bind_bvh_checks(m);
  bind_selftest(m);
}
