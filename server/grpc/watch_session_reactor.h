// One WatchSession call: first the live event (the session's latest result when the hub
// registered the subscriber), then the session's results from a bounded WatchBuffer, one write in
// flight; each result event carries the count of results dropped for this subscriber since the
// previous event. The live event is written at once and never dropped.
//
// Lifetime (reactor_lifetime.h): created by the service, deleted after OnDone once no one holds a
// pin. The hub pins a reactor (under its lock) before touching it outside its lock, so a reactor
// never disappears between the hub's decision and its gRPC call.
//
// Threading: every method may be called from any thread; gRPC operations start with no lock held.
#pragma once

#include <memory>
#include <optional>

#include <grpcpp/support/server_callback.h>

#include "absl/synchronization/mutex.h"
#include "mambabev/v1/mambabev.pb.h"
#include "server/core/frame.h"
#include "server/grpc/reactor_lifetime.h"
#include "server/grpc/watch_buffer.h"
#include "server/grpc/watch_hub.h"

namespace mambabev::server {

class WatchSessionReactor final
    : public ReactorLifetime<grpc::ServerWriteReactor<v1::WatchEvent>> {
 public:
  // Registers with `hub` (when `key` is set) and writes the live event; if the hub has ended, the
  // call ends UNAVAILABLE. With `error`, the call ends with it at once and nothing is registered.
  WatchSessionReactor(WatchHub* hub, SessionKey key, int buffer_size,
                      std::optional<grpc::Status> error = std::nullopt);

  // Called by the hub inside Register, with its lock held: the live event's latest result (null:
  // none yet), written before any result pushed later.
  void SetLive(std::shared_ptr<const FrameResult> latest);
  // Called by the hub with its lock held; the hub then calls Pump() and Unpin() without it.
  void PushPinned(std::shared_ptr<const v1::FrameResult> result);
  // Called by the hub with its lock held: write what is buffered, then end with `status`.
  void EndPinned(const grpc::Status& status);
  // Starts the next write or the Finish, as the state allows.
  void Pump();
  using ReactorLifetime::Unpin;

  void OnWriteDone(bool ok) override;
  void OnCancel() override;
  void OnDone() override;

 private:
  WatchHub* const hub_;
  const SessionKey key_;
  // The live event is due: set by SetLive, cleared when its write starts.
  bool live_due_ ABSL_GUARDED_BY(mu_) = false;
  std::shared_ptr<const FrameResult> live_latest_ ABSL_GUARDED_BY(mu_);
  WatchBuffer<v1::FrameResult> buffer_ ABSL_GUARDED_BY(mu_);
  v1::WatchEvent event_;  // the write in flight; owned by the writer while writing_
  bool writing_ ABSL_GUARDED_BY(mu_) = false;
  bool cancelled_ ABSL_GUARDED_BY(mu_) = false;
  bool finished_ ABSL_GUARDED_BY(mu_) = false;
  std::optional<grpc::Status> end_status_ ABSL_GUARDED_BY(mu_);
};

}  // namespace mambabev::server
