// Keeps the C allocator from handing large tensor buffers back to the kernel after every use.
//
// glibc serves blocks above its mmap threshold (dynamic, at most 32 MiB) with mmap and unmaps them
// on free, so a forward pass that allocates and frees the same large activations each call pays
// fresh page faults for all of them every time. On this project's 2-core VM that made the small
// preset's batch-4 forward 213 ms instead of 134 ms (docs/benchmarks.md). Raising the mmap and
// trim thresholds lets freed blocks be reused from the heap; the process keeps its peak heap.
//
// Call once at start, before other threads exist. No-op on other C libraries, and when the
// environment already sets MALLOC_MMAP_THRESHOLD_ (the operator's choice wins).
#pragma once

namespace mambabev {

// Returns true when the thresholds were changed.
bool KeepLargeAllocationsInHeap();

}  // namespace mambabev
