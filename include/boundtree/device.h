// Backend selection.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace boundtree {

enum class Device { Auto, CPU, CUDA };

// "auto" | "cpu" | "cuda" | "gpu" | "cuda:0" | "cuda:all" | "cuda:0,cuda:1,..." -> Device;
// throws Error on anything else. Device lists map to Device::CUDA (nothing is queried here:
// resolve_device says whether CUDA is there).
Device parse_device(const std::string& name);
// The CUDA device ordinals a device string names: {} for "auto"/"cpu", {0} for "cuda"/"gpu"/
// "cuda:0", 0..n-1 for "cuda:all" (n = visible devices), the listed ordinals for a list.
// A list must name cuda:0..cuda:k-1, each once (any order): builds use the first k visible
// devices (pick others with CUDA_VISIBLE_DEVICES). Throws Error on a malformed string and
// BackendError, as for 'cuda', when CUDA is asked for but there is no backend or device.
std::vector<int> parse_device_list(const std::string& name);
// True for the strings that choose several devices ("cuda:all" and comma lists): for these
// a build's worker count is the number of devices.
bool is_device_list(const std::string& name);
// Auto resolves to CUDA when the CUDA backend is compiled in and a device is present.
Device resolve_device(Device d);
bool cuda_backend_compiled();
bool cuda_device_available();
int cuda_device_count();  // visible CUDA devices; 0 without the backend
// The per-thread stack the CUDA driver reserves local memory for, on every thread the current
// device can hold (cudaLimitStackSize, 1 KB by default): the driver grows it, for the rest of
// the process and outside any pool, at the first launch of a kernel whose local frame is larger.
// The library's kernels stay within the default (the GPU tests read this after builds and
// traces); 0 without the backend or a device.
uint64_t cuda_thread_stack_bytes();
const char* device_name(Device d);

}  // namespace boundtree
