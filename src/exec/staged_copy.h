// Host <-> device copies through pinned staging buffers on a stream of their own, so that a
// copy runs at DMA speed and beside kernels of other streams (out-of-core phase 2 overlaps
// its transfers with building). Pageable memory cannot be copied asynchronously; pinning the
// caller's whole arrays (cudaHostRegister) costs about as much as the copy itself, so two
// fixed pinned chunks alternate: the host fills (or drains) one while the DMA engine moves the
// other. On the CPU backend a copy is a memcpy.
#pragma once

#include <cstdint>
#include <cstring>
#include <vector>

#include "core/host_pages.h"
#include "exec/exec.h"

namespace boundtree {
namespace BT_BACKEND {

class StagedCopier {
 public:
  static constexpr uint64_t kChunkBytes = 8ull << 20;

  // Binds to the calling thread's current device; a copy may then run on any thread.
  StagedCopier() {
#if defined(BOUNDTREE_CUDA_BACKEND)
    try {
      BT_CUDA_CHECK(cudaGetDevice(&device_));
      BT_CUDA_CHECK(cudaStreamCreateWithFlags(&stream_, cudaStreamNonBlocking));
      for (int k = 0; k < 2; ++k) {
        // Without pinned memory the copies still work on this stream, from pageable memory
        // (the host waits for each).
        if (cudaMallocHost(&stage_[k], kChunkBytes) != cudaSuccess) { cudaGetLastError(); release_staging(); return; }
        BT_CUDA_CHECK(cudaEventCreateWithFlags(&done_[k], cudaEventDisableTiming));
      }
      pinned_ = true;
    } catch (...) {
      release_staging();
      release_stream();
      throw;
    }
#endif
  }
  ~StagedCopier() {
    release_staging();
    release_stream();
  }
  StagedCopier(const StagedCopier&) = delete;
  StagedCopier& operator=(const StagedCopier&) = delete;

  bool pinned() const { return pinned_; }

  // Both return when the copy is complete.
  void to_device(void* dst, const void* src, uint64_t bytes) {
    if (!bytes) return;
#if defined(BOUNDTREE_CUDA_BACKEND)
    BT_CUDA_CHECK(cudaSetDevice(device_));
    if (!pinned_) { BT_CUDA_CHECK(cudaMemcpyAsync(dst, src, bytes, cudaMemcpyHostToDevice, stream_)); sync(); return; }
    for (uint64_t off = 0, j = 0; off < bytes; off += kChunkBytes, ++j) {
      const int k = int(j & 1);
      const uint64_t len = bytes - off < kChunkBytes ? bytes - off : kChunkBytes;
      BT_CUDA_CHECK(cudaEventSynchronize(done_[k]));  // the DMA that last read this chunk is done
      host_copy(stage_[k], static_cast<const char*>(src) + off, len);
      BT_CUDA_CHECK(cudaMemcpyAsync(static_cast<char*>(dst) + off, stage_[k], len, cudaMemcpyHostToDevice, stream_));
      BT_CUDA_CHECK(cudaEventRecord(done_[k], stream_));
    }
    sync();
#else
    host_copy(dst, src, bytes);
#endif
  }

  void to_host(void* dst, const void* src, uint64_t bytes) {
    const CopySegment one{dst, src, bytes};
    to_host(&one, 1);
  }

  // Several device ranges into host memory (e.g. a tree's node blocks), pipelined across all
  // of them: the DMA of the next chunk runs while the host drains this one.
  void to_host(const CopySegment* segs, size_t count) {
#if defined(BOUNDTREE_CUDA_BACKEND)
    BT_CUDA_CHECK(cudaSetDevice(device_));
    if (!pinned_) {
      for (size_t i = 0; i < count; ++i)
        if (segs[i].bytes)
          BT_CUDA_CHECK(cudaMemcpyAsync(segs[i].dst, segs[i].src, segs[i].bytes, cudaMemcpyDeviceToHost, stream_));
      sync();
      return;
    }
    struct Piece {
      char* dst;
      const char* src;
      uint64_t len;
    };
    std::vector<Piece> pieces;  // every segment cut into chunks of at most kChunkBytes
    for (size_t i = 0; i < count; ++i)
      for (uint64_t off = 0; off < segs[i].bytes; off += kChunkBytes)
        pieces.push_back({static_cast<char*>(segs[i].dst) + off, static_cast<const char*>(segs[i].src) + off,
                          segs[i].bytes - off < kChunkBytes ? segs[i].bytes - off : kChunkBytes});
    auto issue = [&](size_t j) {
      const int k = int(j & 1);
      BT_CUDA_CHECK(cudaMemcpyAsync(stage_[k], pieces[j].src, pieces[j].len, cudaMemcpyDeviceToHost, stream_));
      BT_CUDA_CHECK(cudaEventRecord(done_[k], stream_));
    };
    if (!pieces.empty()) issue(0);
    for (size_t j = 0; j < pieces.size(); ++j) {
      if (j + 1 < pieces.size()) issue(j + 1);  // its chunk was drained by the host in step j - 1
      const int k = int(j & 1);
      BT_CUDA_CHECK(cudaEventSynchronize(done_[k]));
      host_copy(pieces[j].dst, stage_[k], pieces[j].len);
    }
#else
    for (size_t i = 0; i < count; ++i) host_copy(segs[i].dst, segs[i].src, segs[i].bytes);
#endif
  }

 private:
  void release_staging() {
#if defined(BOUNDTREE_CUDA_BACKEND)
    if (stream_) cudaStreamSynchronize(stream_);  // no DMA may still read or fill a chunk
    for (int k = 0; k < 2; ++k) {
      if (done_[k]) cudaEventDestroy(done_[k]);
      if (stage_[k]) cudaFreeHost(stage_[k]);
      done_[k] = nullptr;
      stage_[k] = nullptr;
    }
#endif
    pinned_ = false;
  }
  void release_stream() {
#if defined(BOUNDTREE_CUDA_BACKEND)
    if (stream_) cudaStreamDestroy(stream_);
    stream_ = nullptr;
#endif
  }
#if defined(BOUNDTREE_CUDA_BACKEND)
  void sync() { BT_CUDA_CHECK(cudaStreamSynchronize(stream_)); }
  int device_ = 0;
  cudaStream_t stream_ = nullptr;
  void* stage_[2] = {nullptr, nullptr};
  cudaEvent_t done_[2] = {nullptr, nullptr};
#endif
  bool pinned_ = false;
};

// Which of a device's two process stagings a lease takes: kMain, the one every staged copy
// shares, or kUploads, a second pair of chunks that is only ever lent (an out-of-core build's
// uploads, beside its downloads on kMain: the link carries both directions at once).
enum class StagingRole { kMain = 0, kUploads = 1 };

// The process's staging of the current device (the one staged_copy uses), lent to one thread
// for as long as the lease lives, for a copy thread of its own (out-of-core phase 2): pinning
// and freeing a copier's chunks took some 15 ms of every out-of-core build. copier() is null
// where there is none to lend (the CPU backend; another thread holds it; staging switched off
// by BOUNDTREE_STAGED_COPIES=0, or not pinned): the caller makes its own. While lent, every
// other staged copy on that device, the leasing thread's own included, goes directly
// (staged_copy returns false). A kUploads lease lends the second staging instead, and staged
// copies go on using the first.
class StagingLease {
 public:
  explicit StagingLease(StagingRole role = StagingRole::kMain);
  ~StagingLease();
  StagingLease(const StagingLease&) = delete;
  StagingLease& operator=(const StagingLease&) = delete;
  StagedCopier* copier() const { return copier_; }

 private:
  StagedCopier* copier_ = nullptr;
  int device_ = -1;
  StagingRole role_ = StagingRole::kMain;
};

#if !defined(BOUNDTREE_CUDA_BACKEND)
inline StagingLease::StagingLease(StagingRole) {}
inline StagingLease::~StagingLease() {}
#endif

}  // namespace BT_BACKEND
}  // namespace boundtree
