#include "model/core/allocator.h"

#include <cstdlib>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace mambabev {

namespace {
constexpr int kMmapThresholdBytes = 256 << 20;  // blocks up to 256 MiB come from the heap
constexpr int kTrimThresholdBytes = 512 << 20;  // keep up to 512 MiB of free heap top
}  // namespace

bool KeepLargeAllocationsInHeap() {
#if defined(__GLIBC__)
  if (std::getenv("MALLOC_MMAP_THRESHOLD_") != nullptr) return false;
  return mallopt(M_MMAP_THRESHOLD, kMmapThresholdBytes) == 1 &&
         mallopt(M_TRIM_THRESHOLD, kTrimThresholdBytes) == 1;
#else
  return false;
#endif
}

}  // namespace mambabev
