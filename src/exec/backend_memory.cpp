// Where each backend's memory comes from.
#include <sys/sysinfo.h>

#include <algorithm>
#include <cstdlib>
#include <mutex>

#include "exec/exec.h"
#include "exec/staged_copy.h"

namespace boundtree {
namespace BT_BACKEND {

#if defined(BOUNDTREE_CUDA_BACKEND)

namespace {
void release_device(void* base, uint64_t) { cudaFree(base); }
}  // namespace

namespace {

// Whether `host` is pageable host memory (pinned or device memory: the DMA reads it directly).
bool pageable(const void* host) {
  cudaPointerAttributes a{};
  if (cudaPointerGetAttributes(&a, host) != cudaSuccess) {
    cudaGetLastError();
    return false;
  }
  return a.type == cudaMemoryTypeUnregistered;
}

// The process's staging of each device and its lock (plain statics, shared by every kind of
// copy: one staging per device). Never freed: at exit the CUDA runtime may be gone before
// static destructors run.
constexpr int kMaxStagingDevices = 64;
std::mutex staging_guard[kMaxStagingDevices];
StagedCopier* staging[kMaxStagingDevices] = {};
// Each device's second staging (StagingRole::kUploads), only ever lent.
std::mutex upload_staging_guard[kMaxStagingDevices];
StagedCopier* upload_staging[kMaxStagingDevices] = {};
// The device whose staging this thread holds through a StagingLease (-1: none): its own
// staged copies must not try_lock a mutex it owns.
thread_local int leased_device = -1;

// The current device where its staging may be used (BOUNDTREE_STAGED_COPIES not 0, and not
// lent to this thread), else -1.
int staging_device() {
  const char* e = std::getenv("BOUNDTREE_STAGED_COPIES");
  if (e && e[0] == '0') return -1;
  int device = 0;
  BT_CUDA_CHECK(cudaGetDevice(&device));
  return device < 0 || device >= kMaxStagingDevices || device == leased_device ? -1 : device;
}
// The staging of `device`, made on first use; the caller holds staging_guard[device].
StagedCopier& staging_of(int device) {
  if (!staging[device]) staging[device] = new StagedCopier();
  return *staging[device];
}

// Runs `copy` on the current device's staging, after c's work; false (nothing copied) when the
// staging is switched off, busy on another thread or cannot be pinned. One staging per device
// for the process's lifetime (pinning 16 MB costs about as much as copying it).
template <class Copy>
bool with_staging(Context& c, Copy copy) {
  const int device = staging_device();
  if (device < 0) return false;
  std::unique_lock<std::mutex> lock(staging_guard[device], std::try_to_lock);
  if (!lock.owns_lock() || !staging_of(device).pinned()) return false;
  BT_CUDA_CHECK(cudaStreamSynchronize(c.stream));  // the staging's stream runs after c's work
  copy(*staging[device]);
  return true;
}

}  // namespace

StagingLease::StagingLease(StagingRole role) : role_(role) {
  const bool uploads = role == StagingRole::kUploads;
  int device = -1;
  if (uploads) {  // no staged copy uses it: only the switch and the device's range matter
    const char* e = std::getenv("BOUNDTREE_STAGED_COPIES");
    if (e && e[0] == '0') return;
    BT_CUDA_CHECK(cudaGetDevice(&device));
    if (device < 0 || device >= kMaxStagingDevices) return;
  } else {
    device = staging_device();
    if (device < 0) return;
  }
  std::unique_lock<std::mutex> lock(uploads ? upload_staging_guard[device] : staging_guard[device], std::try_to_lock);
  if (!lock.owns_lock()) return;
  StagedCopier*& slot = uploads ? upload_staging[device] : staging[device];
  if (!slot) slot = new StagedCopier();  // may throw: the lock is let go
  lock.release();                        // held until the lease ends
  device_ = device;
  if (!uploads) leased_device = device;
  if (slot->pinned()) copier_ = slot;
}

StagingLease::~StagingLease() {
  if (device_ < 0) return;
  if (role_ == StagingRole::kUploads) {
    upload_staging_guard[device_].unlock();
    return;
  }
  leased_device = -1;
  staging_guard[device_].unlock();
}

bool staged_copy(Context& c, void* dst, const void* src, uint64_t bytes, bool to_host) {
  if (!pageable(to_host ? dst : src)) return false;
  return with_staging(c, [&](StagedCopier& s) {
    if (to_host)
      s.to_host(dst, src, bytes);
    else
      s.to_device(dst, src, bytes);
  });
}

bool staged_copy_to_host(Context& c, const CopySegment* segs, size_t count) {
  for (size_t i = 0; i < count; ++i)
    if (segs[i].bytes && !pageable(segs[i].dst)) return false;
  return with_staging(c, [&](StagedCopier& s) { s.to_host(segs, count); });
}

int device_count() {
  int n = 0;
  if (cudaGetDeviceCount(&n) != cudaSuccess) { cudaGetLastError(); return 0; }
  return n;
}

uint64_t unbounded_bytes() {
  size_t free_b = 0, total_b = 0;
  BT_CUDA_CHECK(cudaMemGetInfo(&free_b, &total_b));
  // Leave room for the CUDA context's own needs and for tracing after the build.
  uint64_t margin = std::max<uint64_t>(256ull << 20, uint64_t(free_b) / 20);
  return free_b > margin ? uint64_t(free_b) - margin : 0;
}

Reservation reserve_backend_memory(uint64_t bytes) {
  if (bytes == 0) bytes = unbounded_bytes();
  Reservation r;
  r.bytes = bytes;
  cudaError_t e = cudaMalloc(&r.base, bytes);
  if (e != cudaSuccess) {
    cudaGetLastError();
    size_t free_b = 0, total_b = 0;
    cudaMemGetInfo(&free_b, &total_b);
    throw MemoryLimitError("cannot reserve a pool of " + format_bytes(bytes) + " on the GPU (" +
                               format_bytes(free_b) + " free of " + format_bytes(total_b) + ")",
                           bytes);
  }
  r.release = release_device;
  return r;
}

void* backend_malloc(uint64_t bytes) {
  void* p = nullptr;
  cudaError_t e = cudaMalloc(&p, bytes);
  if (e != cudaSuccess) {
    (void)cudaGetLastError();  // clear it, or the next launch check reports it
    size_t free_b = 0, total_b = 0;
    cudaMemGetInfo(&free_b, &total_b);
    throw MemoryLimitError("cannot allocate " + format_bytes(bytes) + " of GPU memory outside the build pool (" +
                               format_bytes(free_b) + " free): " + cudaGetErrorString(e),
                           bytes);
  }
  return p;
}
void backend_free(void* p) { cudaFree(p); }

void check_backend_pointer(const void* p, const char* what) {
  if (!p) return;
  cudaPointerAttributes a{};
  if (cudaPointerGetAttributes(&a, p) != cudaSuccess) {
    cudaGetLastError();
    throw Error(std::string(what) + " is not memory CUDA knows");
  }
  if (a.type != cudaMemoryTypeDevice && a.type != cudaMemoryTypeManaged)
    throw Error(std::string(what) + " is marked as GPU memory but is " +
                (a.type == cudaMemoryTypeHost ? "pinned host memory" : "host memory"));
  int current = 0;
  BT_CUDA_CHECK(cudaGetDevice(&current));
  if (a.device != current)
    throw Error(std::string(what) + " is on cuda:" + std::to_string(a.device) + ", but boundtree runs on cuda:" +
                std::to_string(current) + " (make that device current, e.g. `with cupy.cuda.Device(" +
                std::to_string(a.device) + "):`)");
}

SceneArrays::SceneArrays(Context& c, const MeshView& mesh) {
  uint64_t vb = mesh.num_vertices * 3 * sizeof(float), ib = mesh.num_triangles * 3 * sizeof(uint32_t);
  bytes_ = vb + ib;
  if (bytes_ == 0) return;
  if (scene_read_in_place(mesh)) {
    if (vb) check_backend_pointer(mesh.vertices, "the mesh's vertices");
    if (ib) check_backend_pointer(mesh.indices, "the mesh's indices");
    v_ = mesh.vertices;
    i_ = mesh.indices;
    return;
  }
  owned_ = backend_malloc(bytes_);
  char* p = static_cast<char*>(owned_);
  copy_to_device(c, p, mesh.vertices, vb);
  copy_to_device(c, p + vb, mesh.indices, ib);
  v_ = reinterpret_cast<const float*>(p);
  i_ = reinterpret_cast<const uint32_t*>(p + vb);
}
SceneArrays::~SceneArrays() { if (owned_) backend_free(owned_); }

#else

int device_count() { return 1; }  // the host

uint64_t unbounded_bytes() {
  struct sysinfo si;
  uint64_t ram = 8ull << 30;
  if (sysinfo(&si) == 0) ram = uint64_t(si.totalram) * si.mem_unit;
  // Address space only (MAP_NORESERVE): what the build touches is its footprint.
  return ram / 2;
}

Reservation reserve_backend_memory(uint64_t bytes) { return reserve_host_memory(bytes ? bytes : unbounded_bytes()); }

void* backend_malloc(uint64_t bytes) {
  void* p = std::malloc(bytes ? bytes : 1);
  if (!p) throw Error("out of host memory allocating " + format_bytes(bytes));
  return p;
}
void backend_free(void* p) { std::free(p); }

void check_backend_pointer(const void*, const char*) {}

SceneArrays::SceneArrays(Context&, const MeshView& mesh) : v_(mesh.vertices), i_(mesh.indices) {
  if (mesh.on_device)
    throw Error("the mesh is in GPU memory, which the CPU backend cannot read (use device='cuda', or copy it "
                "to host arrays: Mesh.to_host() in Python)");
  bytes_ = (mesh.num_vertices + mesh.num_triangles) * 3 * 4;
}
SceneArrays::~SceneArrays() {}

#endif

}  // namespace BT_BACKEND
}  // namespace boundtree
