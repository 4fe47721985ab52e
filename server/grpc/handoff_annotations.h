// Tells ThreadSanitizer about the hand-offs of memory that gRPC's callback API orders itself:
// a message passed to StartRead / StartWrite belongs to gRPC until OnReadDone / OnWriteDone, and
// gRPC core (not instrumented) makes everything the reactor did before the Start visible to the
// thread running the completion. Without these, TSan sees the completion's accesses as racing
// with the reactor's earlier ones; with them it still reports any access that is not ordered
// before the Start (e.g. a handler still using a read buffer when another thread starts the next
// read into it). No-ops outside ThreadSanitizer builds.
#pragma once

#if defined(__has_feature)
#if __has_feature(thread_sanitizer)
#define MAMBABEV_TSAN 1
#endif
#endif
#if defined(__SANITIZE_THREAD__)
#define MAMBABEV_TSAN 1
#endif

#ifdef MAMBABEV_TSAN
#include <sanitizer/tsan_interface.h>
#endif

namespace mambabev::server {

// Call right before handing `buffer` to gRPC (StartRead, StartWrite).
inline void HandOffToGrpc(const void* buffer) {
#ifdef MAMBABEV_TSAN
  __tsan_release(const_cast<void*>(buffer));
#else
  (void)buffer;
#endif
}

// Call first thing in the completion that gives `buffer` back (OnReadDone, OnWriteDone).
inline void TakeBackFromGrpc(const void* buffer) {
#ifdef MAMBABEV_TSAN
  __tsan_acquire(const_cast<void*>(buffer));
#else
  (void)buffer;
#endif
}

}  // namespace mambabev::server
