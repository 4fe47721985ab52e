// The session state tier: sessions' snapshots (session_snapshot.h) kept in a key-value store
// shared by the replicas (session_state_backend.h; Redis in production), so that a session whose
// replica drained, was scaled down or crashed continues its scene with history on another one.
//
// Keys: "mambabev:session:<tenant length>:<tenant>:<session id>" (the tenant is part of the key
// and of the value; no lookup reaches another tenant's snapshot). Values expire with the
// session's idle TTL.
//
// Writes:
//   - Save() (the inference worker, every sync_every_frames committed frames of a session) queues
//     a snapshot for the writer thread and never blocks. A queued snapshot of the same session is
//     replaced by the newer one; past max_pending_saves a new session's snapshot is dropped
//     (counted). A queued snapshot shares the session's map (no copy); the writer encodes it.
//   - SaveAll() (the draining thread, after the batcher drained) first lets the writer finish
//     what is queued, then writes every session's final snapshot itself, until the deadline; what
//     did not fit is counted kUnsaved.
// Reads: Load() (the batcher's restore thread) asks the store for an unknown session's snapshot,
// reading no more than a valid snapshot's size plus one byte (a larger value cannot make the
// server hold it), and checks it strictly: another model's, another size's, another session's or a corrupt value
// is refused and counted, never used. Every failure of the store (down, slow: the backend's own
// deadline) is counted kFailed and answered as "no snapshot": serving goes on as without the tier.
//
// Threading: Save from any thread; Load from one thread at a time; SaveAll from one thread, once
// no more Save calls come. The writer thread is owned by the tier.
#pragma once

#include <cstdint>
#include <deque>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "server/core/server_observer.h"
#include "server/core/session_snapshot.h"
#include "server/core/session_state_backend.h"

namespace mambabev::server {

struct SessionPersistenceOptions {
  SessionStateBackendFactory backend;  // required
  std::string model_fingerprint;       // ModelFingerprint of the served model; required
  int64_t cells = 0;                   // bev_h * bev_w of the model; positive
  int64_t embed_dims = 0;              // positive
  int64_t ttl_ms = 60'000;             // the sessions' idle TTL; positive
  // Committed frames between snapshots of a session (1: every frame). 0: only SaveAll (drain).
  int sync_every_frames = 0;
  // Snapshots waiting for the writer at most (each holds a map: bounds the tier's extra memory).
  // Positive.
  int max_pending_saves = 8;
};

// What SaveAll did.
struct StateSaveReport {
  int saved = 0;
  int failed = 0;
  int unsaved = 0;  // the deadline passed first
};

class SessionPersistence {
 public:
  // INVALID_ARGUMENT naming the first invalid option. `observer` must outlive the tier.
  static absl::StatusOr<std::unique_ptr<SessionPersistence>> Create(
      SessionPersistenceOptions options, ServerObserver* observer = NoOpObserver());
  // Stops the writer after the snapshot it is writing; the queued ones are counted kUnsaved.
  ~SessionPersistence();
  SessionPersistence(const SessionPersistence&) = delete;
  SessionPersistence& operator=(const SessionPersistence&) = delete;

  static std::string KeyOf(const std::string& tenant, const std::string& session_id);

  // Whether a session that has committed `frames_processed` frames is due for a snapshot.
  bool SyncDue(int64_t frames_processed) const {
    return options_.sync_every_frames > 0 && frames_processed % options_.sync_every_frames == 0;
  }
  // See the file comment; `snapshot.model_fingerprint` is set here.
  void Save(SessionSnapshot snapshot);
  StateSaveReport SaveAll(std::vector<SessionSnapshot> snapshots, absl::Time deadline);
  // The stored snapshot of (tenant, session_id) that this model can continue from, or none.
  // Reports every outcome but kRestored and kNoRoom, which the caller reports once the session
  // store took or refused the snapshot.
  std::optional<SessionSnapshot> Load(const std::string& tenant, const std::string& session_id);

  const SessionPersistenceOptions& options() const { return options_; }

 private:
  SessionPersistence(SessionPersistenceOptions options, ServerObserver* observer);
  absl::Status Write(SessionStateBackend& backend, const SessionSnapshot& snapshot);
  void WriterLoop();
  bool HasWorkOrStop() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  bool Idle() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const SessionPersistenceOptions options_;
  ServerObserver* const observer_;
  std::unique_ptr<SessionStateBackend> reader_;  // Load's; one caller at a time
  std::unique_ptr<SessionStateBackend> drainer_;  // SaveAll's

  mutable absl::Mutex mu_;
  std::deque<SessionSnapshot> pending_ ABSL_GUARDED_BY(mu_);
  bool writing_ ABSL_GUARDED_BY(mu_) = false;
  bool stop_ ABSL_GUARDED_BY(mu_) = false;
  std::thread writer_;  // owns its backend
};

}  // namespace mambabev::server
