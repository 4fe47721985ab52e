// The lifetime of a gRPC callback reactor that threads outside gRPC's reactions also reach (the
// core's callbacks, the service's stream registry, the watch hub): the reactor deletes itself once
// gRPC has called OnDone and nobody else holds a pin on it.
//
// Contract, for the reactor that derives from it:
// - mu_ is the reactor's one lock: the reactor guards its own state with it too, so that a pin
//   is taken in the same critical section as the decision that needs it.
// - Every use of the reactor outside a gRPC reaction is covered by a pin, taken with PinLocked()
//   under mu_ by one of the reactor's own methods: before the reactor hands `this` to a callback,
//   or when a registry, under its own lock while the reactor is registered with it, is about to
//   call the reactor outside that lock (the reactor's OnDone unregisters, under the registry's
//   lock, before it calls Done()). Each pin is released by exactly one Unpin().
// - The reactor's OnDone calls Done() as its last statement.
// - `delete this` runs exactly once: in whichever of Unpin() and Done() finds the reactor done
//   with no pin left, on that caller's thread, after mu_ is released. So nobody touches the
//   reactor after their own Unpin() or Done().
//
// Threading: PinLocked() with mu_ held; Unpin() and Done() from any thread, with mu_ not held.
//
// GrpcReactor is the gRPC reactor type (grpc::ServerBidiReactor<...>, ...) the reactor derives
// from through this class, so that `delete this` deletes the whole reactor (gRPC's reactors have
// a virtual destructor).
#pragma once

#include "absl/base/thread_annotations.h"
#include "absl/synchronization/mutex.h"

namespace mambabev::server {

template <typename GrpcReactor>
class ReactorLifetime : public GrpcReactor {
 protected:
  ReactorLifetime() = default;

  void PinLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { ++pins_; }

  // Releases a pin taken with PinLocked(); may delete the reactor.
  void Unpin() ABSL_LOCKS_EXCLUDED(mu_) {
    bool destroy = false;
    {
      absl::MutexLock lock(&mu_);
      --pins_;
      destroy = done_ && pins_ == 0;
    }
    if (destroy) delete this;
  }

  // gRPC has called OnDone: no reaction follows. May delete the reactor.
  void Done() ABSL_LOCKS_EXCLUDED(mu_) {
    bool destroy = false;
    {
      absl::MutexLock lock(&mu_);
      done_ = true;
      destroy = pins_ == 0;
    }
    if (destroy) delete this;
  }

  absl::Mutex mu_;

 private:
  int pins_ ABSL_GUARDED_BY(mu_) = 0;
  bool done_ ABSL_GUARDED_BY(mu_) = false;
};

}  // namespace mambabev::server
