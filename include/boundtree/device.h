// Backend selection.
#pragma once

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
const char* device_name(Device d);

}  // namespace boundtree
