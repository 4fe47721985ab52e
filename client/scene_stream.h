// One StreamScene call: send a scene's frames, read one result per frame, in order.
//
// Window: at most ClientOptions::stream_window_frames frames are sent and unanswered (their
// result not yet received). Send waits for a result before sending beyond that: it takes the
// result from a Read waiting on another thread, or, when no Read is waiting, reads the result
// itself and keeps it for the next Read. So one thread may send a whole scene before reading,
// and a writer and a reader thread pipeline up to the window. The server holds at most
// --max_frames_in_flight_per_stream frames of a stream (default 4, the window's default) and
// stops reading beyond that, so a larger window only fills gRPC flow control. A per-frame error
// arrives as a result whose status is not OK; the stream goes on.
//
// "Session unknown" policy (see mambabev_client.h): a result with status FAILED_PRECONDITION marks
// the session, and the next frame sent goes out with start_of_scene = true (unless the stream was
// made with mark_restarts = false: then the caller decides, as SceneSender does, scene_sender.h).
//
// Stream-level RESOURCE_EXHAUSTED (see mambabev_client.h) comes in two kinds, which Finish tells
// apart: with the server's `retry-delay-ms` trailing metadata the stream was refused by the
// server's stream limit (nothing was changed; retry_delay_ms() is set: open a new stream after it,
// a bounded number of times); without it gRPC ended the call because a frame was larger than the
// server's --max_message_bytes (or this client's max_message_bytes): Finish returns
// MessageTooLargeError and retry_delay_ms() is empty: do not resend that frame.
//
// Threading: Send/CloseSend from one thread, Read from one (possibly other) thread; Finish once,
// after Read returned false.
#pragma once

#include <atomic>
#include <cstdint>
#include <deque>
#include <memory>
#include <optional>
#include <string>

#include <grpcpp/client_context.h>
#include <grpcpp/support/sync_stream.h>

#include "absl/status/status.h"
#include "absl/synchronization/mutex.h"
#include "client/mambabev_client.h"

namespace mambabev::client {

class SceneStream {
 public:
  // Starts the call (x-session-id metadata, ClientOptions::stream_timeout_ms deadline).
  // `client` must outlive the stream. `mark_restarts`: apply the "session unknown" policy.
  SceneStream(MambaBevClient* client, std::string session_id, bool mark_restarts = true);
  ~SceneStream();  // cancels the call if Finish was not reached
  SceneStream(const SceneStream&) = delete;
  SceneStream& operator=(const SceneStream&) = delete;

  // Waits until fewer than the window's frames are unanswered (see the file comment), then sets
  // the frame's session_id (and start_of_scene when a restart is pending) and writes it.
  // false: the stream is broken or has ended; read the rest and Finish for the status.
  bool Send(v1::Frame frame);
  // No more frames (half-close).
  bool CloseSend();
  // Blocks for the next result (a result Send has already received comes first). false: the
  // stream has ended; call Finish.
  bool Read(v1::FrameResult* result);
  // The stream's final status: the same code and message as the server's, except a
  // RESOURCE_EXHAUSTED without a retry hint, which becomes MessageTooLargeError.
  absl::Status Finish();
  // After Finish returned RESOURCE_EXHAUSTED: the server's retry hint (ms) when the stream may be
  // opened again (the server's stream limit); empty otherwise (and for every other status).
  std::optional<int64_t> retry_delay_ms() const { return retry_delay_ms_; }
  // Ends the call early; pending Send/Read return false.
  void Cancel() { context_.TryCancel(); }

  bool restart_pending() const { return restart_pending_.load(); }
  const std::string& session_id() const { return session_id_; }

 private:
  // Reads the next result from the call into received_ (or marks the reads done), with mu_
  // released meanwhile; the caller saw no read in progress.
  void ReadOneLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // What a Send / a Read waiting on another thread's read waits for: its own need met, or the
  // read finished without meeting it (then it reads itself).
  bool WindowOpenOrNoReadInProgress() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    return unanswered_ < window_ || reads_done_ || !reading_;
  }
  bool ResultOrNoReadInProgress() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    return !received_.empty() || reads_done_ || !reading_;
  }

  std::string session_id_;
  const bool mark_restarts_;
  const int window_;
  grpc::ClientContext context_;
  std::unique_ptr<grpc::ClientReaderWriter<v1::Frame, v1::FrameResult>> stream_;
  absl::Mutex mu_;
  int unanswered_ ABSL_GUARDED_BY(mu_) = 0;  // frames sent whose result has not been received
  std::deque<v1::FrameResult> received_ ABSL_GUARDED_BY(mu_);  // not yet returned by Read
  bool reading_ ABSL_GUARDED_BY(mu_) = false;     // a thread is in stream_->Read
  bool reads_done_ ABSL_GUARDED_BY(mu_) = false;  // stream_->Read returned false
  std::atomic<bool> restart_pending_{false};
  bool finished_ = false;
  int max_message_bytes_;
  std::optional<int64_t> retry_delay_ms_;
};

}  // namespace mambabev::client
