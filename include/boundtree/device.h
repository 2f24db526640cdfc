// Backend selection.
#pragma once

#include <string>

namespace boundtree {

enum class Device { Auto, CPU, CUDA };

// "auto" | "cpu" | "cuda" | "cuda:0" -> Device; throws Error on anything else.
Device parse_device(const std::string& name);
// Auto resolves to CUDA when the CUDA backend is compiled in and a device is present.
Device resolve_device(Device d);
bool cuda_backend_compiled();
bool cuda_device_available();
const char* device_name(Device d);

}  // namespace boundtree
