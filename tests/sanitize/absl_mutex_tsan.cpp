// Makes absl::Mutex visible to ThreadSanitizer when Abseil itself is not instrumented (Debian's
// libabsl_synchronization is built without -fsanitize=thread, so TSan sees neither its locks nor
// the happens-before they create, and every ABSL_GUARDED_BY member shared between threads would
// be reported as a race).
//
// How: this file, linked into a TSan test executable only, defines the absl::Mutex and
// absl::CondVar entry points that lock or unlock. The executable's definitions take precedence
// over the shared library's for every caller (our code, and libgrpc, whose internal mutexes are
// absl::Mutex too); each forwards to the library's own function (dlsym RTLD_NEXT) and tells TSan
// what happened: __tsan_acquire(mu) once the mutex is held, __tsan_release(mu) before it is let
// go (Unlock, and the wait inside Await and CondVar::Wait). No lock behaviour changes.
//
// Threading: the forwarding pointers are resolved once, under C++ static-initialisation guards.
#include <dlfcn.h>
#include <sanitizer/tsan_interface.h>

#include <cstdio>
#include <cstdlib>
#include <string>

#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"

namespace {

#define MAMBABEV_STR2(x) #x
#define MAMBABEV_STR(x) MAMBABEV_STR2(x)

// The library's symbol for absl::<inline namespace>::<rest>, e.g. rest "5Mutex4LockEv".
template <typename Fn>
Fn Real(const char* rest) {
  const std::string ns = MAMBABEV_STR(ABSL_OPTION_INLINE_NAMESPACE_NAME);
  const std::string name = "_ZN4absl" + std::to_string(ns.size()) + ns + rest;
  void* fn = dlsym(RTLD_NEXT, name.c_str());
  if (fn == nullptr) {
    std::fprintf(stderr, "absl_mutex_tsan: %s not found\n", name.c_str());
    std::abort();
  }
  return reinterpret_cast<Fn>(fn);
}

using Plain = void (*)(absl::Mutex*);
using Try = bool (*)(absl::Mutex*);
using WithCondition = void (*)(absl::Mutex*, const absl::Condition&);
using WithTimeout = bool (*)(absl::Mutex*, const absl::Condition&, absl::Duration);
using WithDeadline = bool (*)(absl::Mutex*, const absl::Condition&, absl::Time);
using CvWait = void (*)(absl::CondVar*, absl::Mutex*);
using CvWaitTimeout = bool (*)(absl::CondVar*, absl::Mutex*, absl::Duration);
using CvWaitDeadline = bool (*)(absl::CondVar*, absl::Mutex*, absl::Time);

void Acquired(void* mu) { __tsan_acquire(mu); }
void Releasing(void* mu) { __tsan_release(mu); }

// A condition is evaluated with the mutex held, on whichever thread holds it: often inside
// Await or LockWhen on the waiter's own thread, before the wait returns. The wrapper tells TSan
// the evaluating thread holds the mutex for the evaluation.
struct HeldCondition {
  absl::Mutex* mu;
  const absl::Condition* cond;
  static bool Eval(HeldCondition* c) {
    Acquired(c->mu);
    const bool met = c->cond->Eval();
    Releasing(c->mu);
    return met;
  }
};

}  // namespace

namespace absl {
ABSL_NAMESPACE_BEGIN

void Mutex::Lock() {
  static const Plain real = Real<Plain>("5Mutex4LockEv");
  real(this);
  Acquired(this);
}

void Mutex::ReaderLock() {
  static const Plain real = Real<Plain>("5Mutex10ReaderLockEv");
  real(this);
  Acquired(this);
}

void Mutex::Unlock() {
  static const Plain real = Real<Plain>("5Mutex6UnlockEv");
  Releasing(this);
  real(this);
}

void Mutex::ReaderUnlock() {
  static const Plain real = Real<Plain>("5Mutex12ReaderUnlockEv");
  Releasing(this);
  real(this);
}

bool Mutex::TryLock() {
  static const Try real = Real<Try>("5Mutex7TryLockEv");
  const bool locked = real(this);
  if (locked) Acquired(this);
  return locked;
}

bool Mutex::ReaderTryLock() {
  static const Try real = Real<Try>("5Mutex13ReaderTryLockEv");
  const bool locked = real(this);
  if (locked) Acquired(this);
  return locked;
}

void Mutex::LockWhen(const Condition& cond) {
  HeldCondition wrapped{this, &cond};
  const Condition held(&HeldCondition::Eval, &wrapped);
  static const WithCondition real = Real<WithCondition>("5Mutex8LockWhenERKNS0_9ConditionE");
  real(this, held);
  Acquired(this);
}

void Mutex::ReaderLockWhen(const Condition& cond) {
  HeldCondition wrapped{this, &cond};
  const Condition held(&HeldCondition::Eval, &wrapped);
  static const WithCondition real = Real<WithCondition>("5Mutex14ReaderLockWhenERKNS0_9ConditionE");
  real(this, held);
  Acquired(this);
}

bool Mutex::LockWhenWithTimeout(const Condition& cond, absl::Duration timeout) {
  HeldCondition wrapped{this, &cond};
  const Condition held(&HeldCondition::Eval, &wrapped);
  static const WithTimeout real =
      Real<WithTimeout>("5Mutex19LockWhenWithTimeoutERKNS0_9ConditionENS0_8DurationE");
  const bool met = real(this, held, timeout);
  Acquired(this);  // held either way
  return met;
}

bool Mutex::LockWhenWithDeadline(const Condition& cond, absl::Time deadline) {
  HeldCondition wrapped{this, &cond};
  const Condition held(&HeldCondition::Eval, &wrapped);
  static const WithDeadline real =
      Real<WithDeadline>("5Mutex20LockWhenWithDeadlineERKNS0_9ConditionENS0_4TimeE");
  const bool met = real(this, held, deadline);
  Acquired(this);
  return met;
}

bool Mutex::ReaderLockWhenWithTimeout(const Condition& cond, absl::Duration timeout) {
  HeldCondition wrapped{this, &cond};
  const Condition held(&HeldCondition::Eval, &wrapped);
  static const WithTimeout real =
      Real<WithTimeout>("5Mutex25ReaderLockWhenWithTimeoutERKNS0_9ConditionENS0_8DurationE");
  const bool met = real(this, held, timeout);
  Acquired(this);
  return met;
}

bool Mutex::ReaderLockWhenWithDeadline(const Condition& cond, absl::Time deadline) {
  HeldCondition wrapped{this, &cond};
  const Condition held(&HeldCondition::Eval, &wrapped);
  static const WithDeadline real =
      Real<WithDeadline>("5Mutex26ReaderLockWhenWithDeadlineERKNS0_9ConditionENS0_4TimeE");
  const bool met = real(this, held, deadline);
  Acquired(this);
  return met;
}

void Mutex::Await(const Condition& cond) {
  HeldCondition wrapped{this, &cond};
  const Condition held(&HeldCondition::Eval, &wrapped);
  static const WithCondition real = Real<WithCondition>("5Mutex5AwaitERKNS0_9ConditionE");
  Releasing(this);
  real(this, held);
  Acquired(this);
}

bool Mutex::AwaitWithTimeout(const Condition& cond, absl::Duration timeout) {
  HeldCondition wrapped{this, &cond};
  const Condition held(&HeldCondition::Eval, &wrapped);
  static const WithTimeout real =
      Real<WithTimeout>("5Mutex16AwaitWithTimeoutERKNS0_9ConditionENS0_8DurationE");
  Releasing(this);
  const bool met = real(this, held, timeout);
  Acquired(this);
  return met;
}

bool Mutex::AwaitWithDeadline(const Condition& cond, absl::Time deadline) {
  HeldCondition wrapped{this, &cond};
  const Condition held(&HeldCondition::Eval, &wrapped);
  static const WithDeadline real =
      Real<WithDeadline>("5Mutex17AwaitWithDeadlineERKNS0_9ConditionENS0_4TimeE");
  Releasing(this);
  const bool met = real(this, held, deadline);
  Acquired(this);
  return met;
}

void CondVar::Wait(Mutex* mu) {
  static const CvWait real = Real<CvWait>("7CondVar4WaitEPNS0_5MutexE");
  Releasing(mu);
  real(this, mu);
  Acquired(mu);
}

bool CondVar::WaitWithTimeout(Mutex* mu, absl::Duration timeout) {
  static const CvWaitTimeout real =
      Real<CvWaitTimeout>("7CondVar15WaitWithTimeoutEPNS0_5MutexENS0_8DurationE");
  Releasing(mu);
  const bool timed_out = real(this, mu, timeout);
  Acquired(mu);
  return timed_out;
}

bool CondVar::WaitWithDeadline(Mutex* mu, absl::Time deadline) {
  static const CvWaitDeadline real =
      Real<CvWaitDeadline>("7CondVar16WaitWithDeadlineEPNS0_5MutexENS0_4TimeE");
  Releasing(mu);
  const bool timed_out = real(this, mu, deadline);
  Acquired(mu);
  return timed_out;
}

ABSL_NAMESPACE_END
}  // namespace absl
