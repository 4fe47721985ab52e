// The bytes of client frames the service holds between reading a frame and decoding its images
// (the encoded camera data: the bulk of a frame), counted against one limit for the whole server,
// so that memory for frames has a bound that no number of streams or sessions can pass.
//
// A frame's bytes are taken when the frame has been read and converted, and given back once its
// images are decoded (or it is refused). A frame that would take the total past the limit is
// refused with RESOURCE_EXHAUSTED (retryable) by the caller.
//
// Threading: thread-safe, lock-free.
#pragma once

#include <atomic>
#include <cstdint>

#include "server/core/frame.h"

namespace mambabev::server {

class FrameByteBudget {
 public:
  // `limit_bytes` must be positive.
  explicit FrameByteBudget(int64_t limit_bytes) : limit_bytes_(limit_bytes) {}

  // Takes `bytes` if the total stays within the limit; returns whether it did.
  bool TryTake(int64_t bytes) {
    int64_t held = held_.load(std::memory_order_relaxed);
    do {
      if (held + bytes > limit_bytes_) return false;
    } while (!held_.compare_exchange_weak(held, held + bytes, std::memory_order_relaxed));
    return true;
  }
  // Gives back what one TryTake took.
  void Give(int64_t bytes) { held_.fetch_sub(bytes, std::memory_order_relaxed); }

  int64_t held_bytes() const { return held_.load(std::memory_order_relaxed); }
  int64_t limit_bytes() const { return limit_bytes_; }

 private:
  const int64_t limit_bytes_;
  std::atomic<int64_t> held_{0};
};

// What a frame charges: the bytes of its cameras' encoded data.
inline int64_t EncodedBytes(const FrameRequest& frame) {
  int64_t bytes = 0;
  for (const CameraInput& camera : frame.cameras) bytes += static_cast<int64_t>(camera.data.size());
  return bytes;
}

}  // namespace mambabev::server
