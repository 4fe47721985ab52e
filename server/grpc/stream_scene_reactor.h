// One StreamScene call: reads frames, hands each to the core, writes one result per frame in the
// order the frames arrived (a refused frame gets its error result in its place).
//
// Flow: at most one read and one write in flight. The message a read fills (frame_) belongs to
// gRPC from StartRead until OnReadDone and to OnReadDone until it has converted the frame: only
// then does the read count as finished, so no other path (a write completing, a result, a decode
// verdict) can start the next read into a frame still in use. A frame read is converted and
// submitted at once unless the stream's previous frame is still being decoded: then it is held
// (one at most; no read starts meanwhile) and submitted when that verdict arrives, so a frame
// whose images are refused never makes the next one OUT_OF_RANGE (Batcher::Submit's `decoded`).
// If the call is cancelled meanwhile, the held frame is answered CANCELLED without entering the
// session's queue.
// The next read starts only while fewer than max_frames_in_flight_per_stream frames are
// unanswered or unwritten. Results arrive from the core's callbacks (worker thread) into ordered
// slots; the filled prefix moves to the write queue.
// Ending: after the client half-closes and every result is written, Finish(OK). A client cancel
// (or a failed write) finishes with CANCELLED once no write is in flight; the frames handed to the
// core that have not started running are dropped (answered CANCELLED, the session as if they
// were never sent); a frame already running finishes and updates the session. The session's
// state stays for a later stream. The service's
// EndCalls stops reading and finishes with its status after the pending results.
//
// Lifetime (reactor_lifetime.h): deleted after OnDone once no core callback or service call still
// holds a pin; each frame held or handed to the core holds one until it is answered. Every
// operation is started before Finish: a read decided under the lock holds Finish back until it
// has been started.
// Threading: every method may be called from any thread; gRPC operations start with no lock held.
#pragma once

#include <atomic>
#include <cstdint>
#include <deque>
#include <memory>
#include <optional>
#include <string>

#include <grpcpp/server_context.h>
#include <grpcpp/support/server_callback.h>

#include "absl/status/status.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "mambabev/v1/mambabev.pb.h"
#include "server/core/frame.h"
#include "server/grpc/reactor_lifetime.h"

namespace mambabev::server {

class MambaBevService;

class StreamSceneReactor final
    : public ReactorLifetime<grpc::ServerBidiReactor<v1::Frame, v1::FrameResult>> {
 public:
  // Registers with `service` and starts the first read. `service` must outlive the call.
  StreamSceneReactor(MambaBevService* service, grpc::CallbackServerContext* context);

  // Called by the service with its registry lock held; the service then calls EndUnpin() without it.
  void PinForEnd(const grpc::Status& status);
  void EndUnpin();

  void OnReadDone(bool ok) override;
  void OnWriteDone(bool ok) override;
  void OnCancel() override;
  void OnDone() override;

 private:
  // Converts frame_ (read by the caller's OnReadDone) and submits it, holds it, or answers it.
  void HandleFrame();
  // The stream carries one session, fixed by its first convertible frame: INVALID_ARGUMENT for
  // a frame naming another.
  absl::Status CheckSessionLocked(const std::string& session_id) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Hands `request` (slot `sequence`, pinned, `bytes` taken from the frame budget) to the core;
  // the caller has set decoding_.
  void SubmitFrame(uint64_t sequence, FrameRequest request, int64_t bytes);
  // The previous frame's decode verdict: submits the held frame (answers it CANCELLED if the call
  // was cancelled), if any, else lets reads go on.
  void OnDecoded();
  // Stores the result of the frame with sequence number `sequence` and writes what is in order.
  void Complete(uint64_t sequence, v1::FrameResult result);
  // Starts the next write, read or Finish, as the state allows.
  void Pump();

  MambaBevService* const service_;
  std::string tenant_;  // set by the constructor, before the first read
  // Shared with every frame handed to the core: set on cancel, so frames not yet running skip.
  const std::shared_ptr<std::atomic<bool>> call_cancelled_ = std::make_shared<std::atomic<bool>>(false);
  const std::string metadata_session_id_;

  v1::Frame frame_;        // the read in flight's target; touched only by the read path
  v1::FrameResult write_;  // the write in flight; owned by the writer while writing_
  std::deque<std::optional<v1::FrameResult>> slots_ ABSL_GUARDED_BY(mu_);  // unanswered, in order
  uint64_t first_slot_ ABSL_GUARDED_BY(mu_) = 0;  // sequence number of slots_.front()
  uint64_t next_sequence_ ABSL_GUARDED_BY(mu_) = 0;
  std::deque<v1::FrameResult> writable_ ABSL_GUARDED_BY(mu_);
  std::deque<absl::Time> writable_since_ ABSL_GUARDED_BY(mu_);  // when each became writable
  absl::Time write_since_ ABSL_GUARDED_BY(mu_);  // the same for the write in flight
  std::string session_id_ ABSL_GUARDED_BY(mu_);  // fixed by the stream's first convertible frame
  // A submitted frame's decode verdict is pending; the frame read meanwhile waits in held_.
  bool decoding_ ABSL_GUARDED_BY(mu_) = false;
  struct HeldFrame {
    uint64_t sequence;
    FrameRequest request;
    int64_t bytes;  // taken from the frame budget
  };
  std::optional<HeldFrame> held_ ABSL_GUARDED_BY(mu_);  // pinned like a submitted frame
  // From StartRead until OnReadDone has finished with frame_.
  bool reading_ ABSL_GUARDED_BY(mu_) = false;
  // A read decided under the lock and not yet started: Finish waits for it (an operation must
  // never start after Finish).
  bool starting_read_ ABSL_GUARDED_BY(mu_) = false;
  bool writing_ ABSL_GUARDED_BY(mu_) = false;
  bool reads_done_ ABSL_GUARDED_BY(mu_) = false;
  bool cancelled_ ABSL_GUARDED_BY(mu_) = false;
  bool finished_ ABSL_GUARDED_BY(mu_) = false;
  std::optional<grpc::Status> end_status_ ABSL_GUARDED_BY(mu_);
};

}  // namespace mambabev::server
