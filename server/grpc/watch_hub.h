// Fans each session's successful results out to its WatchSession subscribers, and passes every
// core event on to the next observer (metrics).
//
// The hub is the core's ServerObserver. OnFrameResult runs on the inference worker, possibly with
// the batcher's lock held: it keeps a copy of the result as the session's latest and, when the
// session has subscribers, converts it to its wire form once, appends that to each subscriber's
// bounded buffer (dropping that subscriber's oldest on overflow) and starts the subscriber's next
// write. It never waits for a subscriber.
//
// A new subscriber's first event carries the session's latest result as the hub has it, taken
// under the same lock as the subscription and every fan-out: no result falls between the two and
// none comes twice. The hub keeps its own copy (one result per session, besides the session
// store's): the store's latest is committed before the result reaches the hub, so a snapshot of
// it could be fanned out once more. The hub forgets a session's latest when the session ends; a
// result that arrives after that (its frame was running) is dropped by ForgetLatest from the
// housekeeping pass.
//
// Threading: thread-safe. Lock order: the hub's mutex, then a subscriber's; gRPC operations are
// started with neither held (a reaction may run inline on the calling thread). The core may hold
// its locks while it calls the hub, so the hub never calls into the core.
#pragma once

#include <map>
#include <memory>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include <grpcpp/support/status.h>

#include "absl/synchronization/mutex.h"
#include "server/core/frame.h"
#include "server/core/server_observer.h"

namespace mambabev::server {

class WatchSessionReactor;

// (tenant, session id).
using SessionKey = std::pair<std::string, std::string>;

class WatchHub final : public ForwardingObserver {
 public:
  // `next` receives every event too; it must outlive the hub.
  explicit WatchHub(ServerObserver* next = NoOpObserver()) : ForwardingObserver(next) {}

  // Adds a subscriber and, in the same critical section, hands it the session's latest result
  // (WatchSessionReactor::SetLive; null: none yet). false once EndAll has run (the caller ends
  // the reactor itself).
  bool Register(const SessionKey& key, WatchSessionReactor* reactor);
  // Removes a subscriber (no-op when already removed). Called from the reactor's OnDone.
  void Unregister(const SessionKey& key, WatchSessionReactor* reactor);
  // The session's subscribers get their buffered results, then their stream ends with `status`.
  void EndSession(const SessionKey& key, const grpc::Status& status);
  // Every subscriber ends with `status`; later Register calls fail.
  void EndAll(const grpc::Status& status);
  // Sessions with at least one subscriber.
  std::vector<SessionKey> WatchedSessions() const;
  // The sessions the hub keeps a latest result of, with that result.
  using LatestResult = std::pair<SessionKey, std::shared_ptr<const FrameResult>>;
  std::vector<LatestResult> LatestResults() const;
  // Forgets `key`'s latest result if it is still `result` (its session has been found ended).
  void ForgetLatest(const SessionKey& key, const std::shared_ptr<const FrameResult>& result);

  // ServerObserver: every event is forwarded to `next`; OnFrameResult also fans out.
  void OnFrameResult(const std::string& tenant, const FrameResult& result) override;
  // Also ends the session's watchers (OK, after their buffered results) and forgets its latest
  // result, except on kSceneRestart.
  void OnSessionEnded(const std::string& tenant, const std::string& session_id,
                      SessionEndReason reason) override;

 private:
  // Pump() then Unpin() each reactor pinned by the caller; called without the hub's lock.
  static void PumpAndUnpin(const std::vector<WatchSessionReactor*>& reactors);

  mutable absl::Mutex mu_;
  std::map<SessionKey, std::set<WatchSessionReactor*>> subscribers_ ABSL_GUARDED_BY(mu_);
  // Each live session's latest successful result (a new subscriber's first event).
  std::map<SessionKey, std::shared_ptr<const FrameResult>> latest_ ABSL_GUARDED_BY(mu_);
  bool ended_ ABSL_GUARDED_BY(mu_) = false;
};

}  // namespace mambabev::server
