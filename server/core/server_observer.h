// A narrow window onto the server core for metrics and for result fan-out (watchers): the
// batcher and the session store report events here. The default implementation ignores all.
//
// Core events come from the batcher and the session store; transport events from the gRPC layer.
//
// Threading: methods are called from the submitting thread (OnRejected, OnFrameAdmitted), the inference worker
// (batches, frames, results), the preprocessing pool, the reaper and gRPC's callback threads. They must be thread-safe,
// cheap and never block. They may be called with the Batcher's or the SessionStore's lock held
// (so that successive gauge values arrive in order): they must not call back into either.
#pragma once

#include <cstdint>
#include <string>

#include "absl/status/status.h"
#include "server/core/frame.h"

namespace mambabev::server {

// Why Submit refused a frame (nothing was taken).
enum class RejectReason {
  kInvalidFrame,      // INVALID_ARGUMENT: a field failed validation
  kMissingHead,       // FAILED_PRECONDITION: forecasts or a plan asked of a model without the head
  kUnknownSession,    // FAILED_PRECONDITION: no such session and no start_of_scene
  kStaleTimestamp,    // OUT_OF_RANGE: timestamp not after the session's previous frame
  kQueueFull,         // RESOURCE_EXHAUSTED: max_queued_frames reached
  kSessionQueueFull,  // RESOURCE_EXHAUSTED: max_queued_frames_per_session reached
  kSessionsFull,      // RESOURCE_EXHAUSTED: no room for a new session
  kTenantSessionsFull,  // RESOURCE_EXHAUSTED: the tenant holds its session quota (tenant_quota.h)
  kTenantQueueFull,   // RESOURCE_EXHAUSTED: the tenant holds its queued-frame quota
  kRateLimited,       // RESOURCE_EXHAUSTED: the session sends faster than its frame-rate limit
  kFrameBytesFull,    // RESOURCE_EXHAUSTED: the server holds max_frame_bytes_held of frames
  kUnavailable,       // UNAVAILABLE: draining, shut down, or the worker failed
};

// Why a session (or its scene) ended.
enum class SessionEndReason {
  kEndedByClient,  // SessionStore::End
  kIdleTtl,        // the reaper: idle longer than idle_ttl_us
  kLruEviction,    // evicted to make room for a new session (kEvictLruIdle)
  kSceneRestart,   // a start_of_scene frame ended the session's previous scene (session lives on)
};

// Why a frame ran without the previous BEV map although its session had one.
enum class HistoryResetReason {
  kNone,          // history used, or the session had no previous frame
  kStartOfScene,  // the frame's start_of_scene flag
  kTimeGap,       // timestamp gap > max_history_gap_us
  kEgoJump,       // ego translation change > max_history_jump_m
};

// What a lookup in the session state tier (session_persistence.h) found for an unknown session.
enum class StateLoadOutcome {
  kRestored,      // a valid snapshot: the session continues with its history
  kMissing,       // none stored (never saved, or expired)
  kCorrupt,       // stored bytes that do not parse (SnapshotRefusal::kCorrupt)
  kOtherModel,    // made by another model fingerprint
  kWrongSize,     // a map of another size
  kOtherSession,  // names another tenant or session
  kNoRoom,        // valid, but the store had no room for the session
  kFailed,        // the tier did not answer in time, or is down
};

// What became of one snapshot the server meant to write.
enum class StateSaveOutcome {
  kSaved,    // written
  kFailed,   // the tier refused it, did not answer in time, or is down
  kDropped,  // the writer's queue was full (a newer snapshot of the session may follow)
  kUnsaved,  // the drain's deadline passed before it was written
};

// Stable snake_case names, for metric labels and logs ("queue_full", "idle_ttl", "time_gap").
const char* ToString(RejectReason reason);
const char* ToString(SessionEndReason reason);
const char* ToString(HistoryResetReason reason);
const char* ToString(StateLoadOutcome outcome);
const char* ToString(StateSaveOutcome outcome);
// The status code a refusal for `reason` carries.
absl::StatusCode StatusCodeOf(RejectReason reason);

// The process's worst-case memory as its limits set it, bytes, by part (docs/operations.md,
// "Memory bound"; computed by MambaBevServer::AttachModel).
struct MemoryBound {
  int64_t base_bytes = 0;           // resident once the model is loaded (and warmed up)
  int64_t session_state_bytes = 0;  // the session store's cap on BEV state
  int64_t frame_bytes = 0;          // max_frame_bytes_held, frames being converted, decoded images
  int64_t transport_bytes = 0;      // gRPC's resource quota: received, unparsed data
  int64_t result_bytes = 0;         // results waiting to be written, every stream at its limit
  int64_t viewer_bytes = 0;         // the live viewer's queued and pending messages and results
  int64_t total_bytes() const {
    return base_bytes + session_state_bytes + frame_bytes + transport_bytes + result_bytes +
           viewer_bytes;
  }
};

class ServerObserver {
 public:
  virtual ~ServerObserver() = default;

  // ---- core events
  // A frame refused before it was accepted (nothing was taken).
  virtual void OnRejected(RejectReason reason) {}
  // Frames admitted and not yet taken into a batch (being preprocessed or waiting).
  virtual void OnQueueDepth(int queued_frames) {}
  // Frames admitted and not yet finished (queued, preprocessing or running).
  virtual void OnFramesInFlight(int frames) {}
  // Once per frame the batcher takes (Submit answered OK and the session admitted it; for a
  // frame taken for a state-tier lookup, once the lookup admits it), on the admitting thread
  // (the submitter's, or the restore thread's) with the batcher's lock held, before its images
  // go to preprocessing. `frame` lives only for the call: copy what is needed, cheaply.
  virtual void OnFrameAdmitted(const FrameRequest& frame) {}
  // A frame's images were decoded and normalised (or failed to), on the preprocessing pool.
  // Called with the batcher's lock held, once the frame is visible to the worker.
  virtual void OnPreprocessed(const absl::Status& status, int64_t preprocess_us) {}
  // One model call: its size (frames that ran) and its duration.
  virtual void OnBatch(int batch_size, int64_t inference_us) {}
  // Every accepted frame, exactly once, just before its callback: its final status and timings
  // (zeros for stages it never reached). A frame taken for a state-tier lookup and then refused
  // admission is reported by OnRejected instead, as if Submit had refused it.
  virtual void OnFrameFinished(const absl::Status& status, const StageTimings& timings) {}
  // Every successful result, per session in frame order, before the frame's own callback
  // (for WatchSession fan-out and GetLatest-style caches).
  virtual void OnFrameResult(const std::string& tenant, const FrameResult& result) {}
  // A model call failed (its batch's frames get INTERNAL). `worker_broken`: that was the
  // max_consecutive_failures-th in a row, and the worker refuses every later frame (once).
  virtual void OnModelFailure(const absl::Status& status, bool worker_broken) {}
  virtual void OnSessionStarted() {}
  // A session ended (for kSceneRestart: its scene ended, the session lives on).
  virtual void OnSessionEnded(const std::string& tenant, const std::string& session_id,
                              SessionEndReason reason) {}
  virtual void OnHistoryReset(HistoryResetReason reason) {}
  // Live sessions and the state bytes charged for them, after every change.
  virtual void OnSessionCount(int sessions, int64_t state_bytes) {}
  // A lookup in the session state tier ended (on the batcher's restore thread).
  virtual void OnSessionStateLoad(StateLoadOutcome outcome) {}
  // Snapshots written to (or not written to) the session state tier (writer or draining thread).
  virtual void OnSessionStateSave(StateSaveOutcome outcome, int snapshots) {}

  // ---- transport events
  // A frame's result reached the wire: from result ready to the write's completion.
  virtual void OnResultWritten(int64_t write_us) {}
  // Open StreamScene calls, after every change.
  virtual void OnStreamCount(int streams) {}
  // A call refused for a missing or unknown bearer token.
  virtual void OnUnauthenticated() {}
  // The health status of the service changed (SERVING = true).
  virtual void OnServing(bool serving) {}
  // Encoded bytes of the frames the service holds (FrameByteBudget), after a change.
  virtual void OnFrameBytesHeld(int64_t bytes) {}
  // The memory bound, once the model is attached.
  virtual void OnMemoryBound(const MemoryBound& bound) {}
  // The effective session limit (SessionStore::capacity()), once the model is attached.
  virtual void OnSessionCapacity(int sessions) {}
};

// An observer that ignores everything; lives for the whole process.
ServerObserver* NoOpObserver();

// Passes every event on to `next`: the base of the observers in the chain (WatchHub, the
// viewer's), which override only the events they also act on and call the base for them. A new
// ServerObserver event is forwarded here once, for every link of the chain.
class ForwardingObserver : public ServerObserver {
 public:
  // `next` is not owned and must outlive this observer.
  explicit ForwardingObserver(ServerObserver* next) : next_(next) {}

  void OnRejected(RejectReason reason) override { next_->OnRejected(reason); }
  void OnQueueDepth(int queued_frames) override { next_->OnQueueDepth(queued_frames); }
  void OnFramesInFlight(int frames) override { next_->OnFramesInFlight(frames); }
  void OnFrameAdmitted(const FrameRequest& frame) override { next_->OnFrameAdmitted(frame); }
  void OnPreprocessed(const absl::Status& status, int64_t preprocess_us) override {
    next_->OnPreprocessed(status, preprocess_us);
  }
  void OnBatch(int batch_size, int64_t inference_us) override {
    next_->OnBatch(batch_size, inference_us);
  }
  void OnFrameFinished(const absl::Status& status, const StageTimings& timings) override {
    next_->OnFrameFinished(status, timings);
  }
  void OnFrameResult(const std::string& tenant, const FrameResult& result) override {
    next_->OnFrameResult(tenant, result);
  }
  void OnModelFailure(const absl::Status& status, bool worker_broken) override {
    next_->OnModelFailure(status, worker_broken);
  }
  void OnSessionStarted() override { next_->OnSessionStarted(); }
  void OnSessionEnded(const std::string& tenant, const std::string& session_id,
                      SessionEndReason reason) override {
    next_->OnSessionEnded(tenant, session_id, reason);
  }
  void OnHistoryReset(HistoryResetReason reason) override { next_->OnHistoryReset(reason); }
  void OnSessionCount(int sessions, int64_t state_bytes) override {
    next_->OnSessionCount(sessions, state_bytes);
  }
  void OnSessionStateLoad(StateLoadOutcome outcome) override { next_->OnSessionStateLoad(outcome); }
  void OnSessionStateSave(StateSaveOutcome outcome, int snapshots) override {
    next_->OnSessionStateSave(outcome, snapshots);
  }
  void OnResultWritten(int64_t write_us) override { next_->OnResultWritten(write_us); }
  void OnStreamCount(int streams) override { next_->OnStreamCount(streams); }
  void OnUnauthenticated() override { next_->OnUnauthenticated(); }
  void OnServing(bool serving) override { next_->OnServing(serving); }
  void OnFrameBytesHeld(int64_t bytes) override { next_->OnFrameBytesHeld(bytes); }
  void OnMemoryBound(const MemoryBound& bound) override { next_->OnMemoryBound(bound); }
  void OnSessionCapacity(int sessions) override { next_->OnSessionCapacity(sessions); }

 private:
  ServerObserver* const next_;
};

}  // namespace mambabev::server
