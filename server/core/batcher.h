// Admission, per-session ordering and cross-session batching of frames, with one inference
// worker thread that owns the model (Triton's "oldest" sequence batching; TF Serving's
// Schedule() contract).
//
// Submit(frame, done):
//   - never blocks (it validates the frame's fields, takes two short locks and schedules the
//     decode on the preprocessing pool);
//   - returns OK only when it takes ownership of the frame; then `done` is called exactly once,
//     with the result or an error;
//   - otherwise nothing was taken, `done` is never called, and the status says why:
//       INVALID_ARGUMENT a field (FrameValidator), FAILED_PRECONDITION unknown session without
//       start_of_scene, OUT_OF_RANGE timestamp not after the session's previous frame (see
//       session_store.h), RESOURCE_EXHAUSTED (retryable) a full queue (max_queued_frames over all
//       sessions, the tenant's quota of queued frames (tenant_quota.h, from the session store's
//       options), max_queued_frames_per_session) or no room for a new session, UNAVAILABLE while
//       draining, after Drain(), or once the worker has failed.
// Submit(frame, done, decoded): `decoded`, when set, is called once after an OK Submit, on a
// preprocessing thread, when the frame's images have been decoded or refused (or skipped as
// cancelled), and before `done`; it must be cheap and may call Submit. A frame whose images are
// refused is retracted from its session before `decoded` runs (SessionStore::Retract), so a frame
// submitted after `decoded` is admitted as if the refused one had never been sent: a stream that
// waits for `decoded` before submitting the next frame loses nothing to a refused frame.
// Errors through `done` after an OK Submit: INVALID_ARGUMENT an image that does not decode
// (cameras[i].data); ABORTED the session was ended while the frame waited; INTERNAL the model
// failed on the frame's batch; UNAVAILABLE the worker had failed before the frame ran, or Drain's
// deadline passed before it ran.
//
// Ordering: the frames of one session run strictly in admission order, at most one at a time,
// never two in one batch; later frames wait in the session's own queue. `done` callbacks of one
// session are called in admission order, one after another. The worker gathers ready frames
// (preprocessed, at the head of their session's queue, session idle) across sessions, oldest
// first, until max_batch_size, or a frame of every live session (no other frame can join), or
// max_queue_delay_us after the earliest became ready. After the
// model call it commits each session's new state (SessionStore::CommitStep), then calls the
// callbacks without holding any lock.
//
// Health: a failed model call fails only its batch's frames (INTERNAL). status() is OK until
// max_consecutive_failures calls in a row have failed (a success resets the count); from then on
// the worker is broken: every Submit gets UNAVAILABLE and frames still queued get UNAVAILABLE.
// Readiness probes read it.
//
// State tier: with a SessionPersistence, a frame of an unknown session without start_of_scene is
// taken (Submit answers OK) and its session looked up in the tier on the batcher's restore thread;
// a snapshot found is restored into the session store (SessionStore::Restore) and the frame is
// admitted as usual. Not found, or admission refuses it then: `decoded` and then `done` are called
// on the restore thread with the refusal (FAILED_PRECONDITION "restart the scene", OUT_OF_RANGE,
// RESOURCE_EXHAUSTED or UNAVAILABLE as for Submit). Frames being looked up count as queued (in
// max_queued_frames and their tenant's quota). After each committed frame the worker hands the session's snapshot to the
// tier when it is due (SessionPersistence::SyncDue).
//
// Cancellation: a frame whose FrameRequest::cancelled flag is set before it runs is answered
// CANCELLED without being decoded or run; its session is left as if it had never been sent.
//
// Threading: Submit, status, queued_frames and Drain may be called from any thread. Callbacks run
// on the inference worker thread (or the restore thread, above): they must be cheap and must not block (e.g. start a gRPC write);
// they may call Submit but not Drain or the destructor. Preprocessing runs on its own pool, never
// on the caller's or the worker's thread.
#pragma once

#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <unordered_map>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "server/core/clock.h"
#include "server/core/frame.h"
#include "server/core/frame_validator.h"
#include "server/core/preprocessor.h"
#include "server/core/server_observer.h"
#include "server/core/session_store.h"

namespace mambabev::server {

class InferenceModel;
class SessionPersistence;
class ThreadPool;

struct BatcherOptions {
  // Most frames in one model call. Larger batches raise throughput and each frame's latency.
  // Must be positive.
  int max_batch_size = 4;
  // How long the worker waits, after the earliest ready frame, for the batch to fill (us); it
  // never waits once every live session has a frame in the batch (a lone stream runs at once).
  // 0: run whatever is ready at once. Ignored while draining. Must be non-negative.
  int64_t max_queue_delay_us = 2000;
  // Most frames admitted and not yet taken into a batch (being decoded or waiting), over all
  // sessions; beyond it Submit answers RESOURCE_EXHAUSTED. Must be positive.
  int max_queued_frames = 64;
  // Most frames of one session admitted and not yet finished (including its running frame).
  // Must be positive.
  int max_queued_frames_per_session = 4;
  // Threads decoding and normalising images. Must be positive.
  int preprocess_threads = 2;
  // Model calls failing in a row that break the worker (see Health). Must be positive.
  int max_consecutive_failures = 3;
  // Names this server in every result (FrameResult::server_id), so that a client behind a
  // proxy can tell which replica served it.
  std::string server_id;
};

// The answer to a frame whose call was cancelled before the frame ran (CANCELLED).
absl::Status CancelledBeforeRunning();

// What one Drain did, for the shutdown log.
struct DrainReport {
  bool in_time = false;      // Drain's result
  int frames_pending = 0;    // admitted and unfinished when the drain began
  int frames_finished = 0;   // of those, answered by running (a result, or the frame's own error)
  int frames_unstarted = 0;  // of those, answered UNAVAILABLE: not started by the deadline
};

class Batcher {
 public:
  using Callback = std::function<void(absl::StatusOr<FrameResult>)>;
  using DecodedCallback = std::function<void()>;

  // Starts the worker and the pool. INVALID_ARGUMENT naming the first invalid option or a missing
  // dependency. `sessions`, `observer`, `clock` and `persistence` (null: no state tier) must
  // outlive the batcher.
  static absl::StatusOr<std::unique_ptr<Batcher>> Create(
      const BatcherOptions& options, FrameValidator validator, Preprocessor preprocessor,
      std::unique_ptr<InferenceModel> model, SessionStore* sessions,
      ServerObserver* observer = NoOpObserver(), Clock* clock = RealClock(),
      SessionPersistence* persistence = nullptr);
  // Drain(absl::InfiniteFuture()) unless drained already.
  ~Batcher();
  Batcher(const Batcher&) = delete;
  Batcher& operator=(const Batcher&) = delete;

  // See the file comment. `done` must be non-null; `decoded` may be null.
  absl::Status Submit(FrameRequest frame, Callback done, DecodedCallback decoded = nullptr);

  // Stops admitting (Submit answers UNAVAILABLE), lets every admitted frame finish and deliver its
  // result, then stops the worker. Frames that have not started by `deadline` (real time) get
  // UNAVAILABLE instead; a batch already running is always finished. Returns whether everything
  // admitted finished normally by the deadline. Returns after every callback has returned.
  // `report`, when non-null, receives what the drain did (zeros from a second Drain).
  bool Drain(absl::Time deadline, DrainReport* report = nullptr);

  // OK, or the worker's first failure (INTERNAL).
  absl::Status status() const;
  // Frames admitted and not yet taken into a batch.
  int queued_frames() const;

 private:
  struct PendingFrame;
  struct SessionQueue {
    std::deque<std::unique_ptr<PendingFrame>> frames;  // admission order; front = next to run
    bool running = false;                              // its previous frame is in a batch
  };
  using Batch = std::vector<std::unique_ptr<PendingFrame>>;

  Batcher(const BatcherOptions& options, FrameValidator validator, Preprocessor preprocessor,
          std::unique_ptr<InferenceModel> model, SessionStore* sessions, ServerObserver* observer,
          Clock* clock, SessionPersistence* persistence);
  // `may_restore`: an unknown session is looked up in the state tier (once per frame).
  absl::Status Admit(FrameRequest frame, Callback done, DecodedCallback decoded, bool may_restore);
  // Takes a frame of an unknown session for RestoreAndAdmit on the restore thread.
  void TakeForRestoreLocked(FrameRequest frame, Callback done, DecodedCallback decoded)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  void RestoreAndAdmit(FrameRequest frame, Callback done, DecodedCallback decoded);
  // Hands the session's snapshot to the state tier when it is due.
  void SyncToTier(const SessionHandle& session);
  void Preprocess(PendingFrame* frame);
  void MarkReadyLocked(const SessionState* session) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  void WorkerLoop();
  Batch NextBatch();
  void RunBatch(Batch batch);
  void FinishBatch(const Batch& batch);
  StageTimings Timings(const PendingFrame& frame, absl::Time picked, int64_t inference_us) const;
  bool HasWorkOrStop() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  bool BatchFullOrDraining() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  bool AllFinished() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const BatcherOptions options_;
  const FrameValidator validator_;
  const Preprocessor preprocessor_;
  const std::unique_ptr<InferenceModel> model_;  // used by the worker thread only
  SessionStore* const sessions_;
  ServerObserver* const observer_;
  Clock* const clock_;
  SessionPersistence* const persistence_;  // null: no state tier

  mutable absl::Mutex mu_;
  std::unordered_map<const SessionState*, SessionQueue> queues_ ABSL_GUARDED_BY(mu_);
  std::map<uint64_t, PendingFrame*> ready_ ABSL_GUARDED_BY(mu_);  // by admission sequence
  uint64_t next_sequence_ ABSL_GUARDED_BY(mu_) = 0;
  int queued_ ABSL_GUARDED_BY(mu_) = 0;      // admitted, not yet in a batch
  std::map<std::string, int> queued_by_tenant_ ABSL_GUARDED_BY(mu_);  // of queued_; absent: 0
  int unfinished_ ABSL_GUARDED_BY(mu_) = 0;  // admitted, callback not yet returned
  bool draining_ ABSL_GUARDED_BY(mu_) = false;
  bool cancel_queued_ ABSL_GUARDED_BY(mu_) = false;  // Drain's deadline passed
  int unstarted_ ABSL_GUARDED_BY(mu_) = 0;  // frames answered UNAVAILABLE for cancel_queued_
  bool stop_ ABSL_GUARDED_BY(mu_) = false;
  absl::Status status_ ABSL_GUARDED_BY(mu_);
  int consecutive_failures_ ABSL_GUARDED_BY(mu_) = 0;

  absl::Mutex join_mu_;  // serialises concurrent Drain() calls' join
  std::unique_ptr<ThreadPool> pool_;
  std::unique_ptr<ThreadPool> restore_pool_;  // one thread, with a state tier only
  std::thread worker_;
};

}  // namespace mambabev::server
