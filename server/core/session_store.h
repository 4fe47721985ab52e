// Per-session temporal state: the previous BEV map, ego pose and timestamp, counters and the last
// result, keyed by (tenant, session_id), bounded in count and bytes, with an idle-TTL reaper.
//
// Lifecycle. A session is created by an admitted start_of_scene frame. Each admitted frame is
// later either committed (its new BEV map, pose, timestamp and result replace the old ones) or
// aborted (nothing changes); a frame known early not to run (its images do not decode) is
// retracted at once, so the frames after it are admitted as if it had never been sent. A session ends by End(), by the idle reaper, or by LRU eviction;
// frames still queued for an ended session fail with ABORTED at BeginStep.
//
// Admission rules (Admit), checked before anything changes:
//   - unknown (tenant, session_id) without start_of_scene: FAILED_PRECONDITION telling the client
//     to restart the scene with start_of_scene=true (e.g. after being rebalanced to this replica);
//   - a timestamp not after the session's last admitted one (without start_of_scene, which begins
//     a new scene at any timestamp), counting only frames that will still run (not aborted or
//     retracted ones) and else the last committed frame: OUT_OF_RANGE (the frame could be valid later in no state of
//     this session; the code is distinct from malformed-frame INVALID_ARGUMENT);
//   - the session already has max_queued_per_session frames admitted and unfinished:
//     RESOURCE_EXHAUSTED;
//   - a new session when its tenant holds its quota (quotas: sessions, or state bytes at
//     state_bytes_per_session() each) or the store is full (max_sessions, or max_state_bytes):
//     kEvictLruIdle evicts a session with no admitted, unfinished frame, the least recently active
//     of the tenant's own first; only when the store is full and the tenant has none idle, the
//     least recently active idle session of a tenant holding at least two more sessions than the
//     new session's tenant (so a tenant never evicts one that holds fewer or as many sessions as
//     it will). kRefuseNew, or no such session: RESOURCE_EXHAUSTED (tenant_sessions_full when the
//     tenant's quota binds, else sessions_full).
//
// History (BeginStep): the previous map is used unless the frame has start_of_scene, the session
// has no committed frame, the gap since the previous committed frame exceeds max_history_gap_us,
// or the ego moved more than max_history_jump_m (3-D distance of the pose translations). The
// server derives cur_to_prev = inv(T_prev) * T_cur and the CAN vector (CanBusVector) from the two
// poses; after a reset both are as for a first frame (identity, zero deltas).
//
// Memory: each live session is charged state_bytes_per_session() (its BEV map, fp32 or fp16) from
// creation, so max_state_bytes is a hard bound. With fp16_state the map is stored as float16 and
// handed back as float32.
//
// Tenancy: every query takes the caller's tenant; another tenant's session is NOT_FOUND, exactly as
// if it did not exist.
//
// Threading: thread-safe; one internal mutex. The optional reaper thread is owned by the store.
#pragma once

#include <ATen/core/Tensor.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "server/core/clock.h"
#include "server/core/frame.h"
#include "server/core/server_observer.h"
#include "server/core/session_snapshot.h"
#include "server/core/tenant_quota.h"

namespace mambabev::server {

enum class SessionsFullPolicy {
  kEvictLruIdle,  // evict the least recently active session with nothing queued or in flight
  kRefuseNew,     // refuse the new session with RESOURCE_EXHAUSTED
};

struct SessionStoreOptions {
  // Most live sessions. Must be positive.
  int max_sessions = 64;
  // Most bytes of BEV state over all live sessions (each charged state_bytes_per_session()). Must
  // hold at least one session.
  int64_t max_state_bytes = int64_t{1} << 30;
  // Elements of one BEV map: bev_h * bev_w * embed_dims of the model. Must be positive.
  int64_t bev_elements = 50 * 50 * 256;
  // Store BEV maps as float16 (half the bytes, so twice the sessions under max_state_bytes); they
  // are converted back to float32 for the model (a rounding error of ~1e-3 relative).
  bool fp16_state = false;
  // A session with nothing queued or in flight, inactive (no admitted or finished frame) for longer
  // than this, is ended by the reaper. Must be positive.
  int64_t idle_ttl_us = 60'000'000;
  // How often the reaper thread runs (real time). 0: no thread; call ReapIdle() yourself (tests).
  // Must be non-negative.
  int64_t reap_interval_us = 1'000'000;
  SessionsFullPolicy when_full = SessionsFullPolicy::kEvictLruIdle;
  // History resets when the gap to the previous committed frame is larger (us). Must be positive.
  int64_t max_history_gap_us = 2'000'000;
  // History resets when the ego moved farther since the previous frame (metres). Must be positive.
  double max_history_jump_m = 20.0;
  // Most frames per second one session may send (clock time, a token bucket holding one second's
  // worth, at least one frame). Faster frames are refused RESOURCE_EXHAUSTED. 0: no limit.
  double max_frames_per_second = 50.0;
  // Per-tenant limits (sessions and state bytes here; queued frames in the batcher). A per-tenant
  // max_state_bytes, where set, must hold at least one session's state.
  TenantQuotas quotas;

  int64_t state_bytes_per_session() const { return bev_elements * (fp16_state ? 2 : 4); }
  double rate_burst_frames() const { return std::max(1.0, max_frames_per_second); }
};

// What Describe/List report about one session.
struct SessionInfo {
  std::string session_id;
  int64_t frames_processed = 0;        // committed frames over the session's life
  int64_t frame_index = -1;            // index of the last committed frame in its scene; -1: none
  int64_t last_timestamp_us = -1;      // of the last committed frame; -1: none
  int64_t last_admitted_timestamp_us = -1;
  int64_t scene_start_timestamp_us = -1;  // of the current scene's start frame; -1: not yet run
  int64_t state_bytes = 0;             // bytes of the BEV map held now (0 before the first frame)
  int queued_frames = 0;               // admitted, not yet finished
  bool has_history = false;            // a BEV map is held for the next frame
  absl::Time created;
  absl::Time last_active;
  int64_t idle_us = 0;                 // now - last_active
};

struct SessionCounters {
  int64_t sessions_created = 0;
  std::map<SessionEndReason, int64_t> sessions_ended;      // by reason; absent: 0
  std::map<HistoryResetReason, int64_t> history_resets;    // by reason; absent: 0
  int live_sessions = 0;
  int64_t state_bytes = 0;  // charged for the live sessions
};

// A session's state, private to the store. Handles keep it alive past its end.
struct SessionState;
using SessionHandle = std::shared_ptr<SessionState>;

// What the model needs from a session for one frame (computed by BeginStep, changes nothing).
struct SessionStep {
  int64_t frame_index = 0;   // within the scene
  bool use_history = false;
  // use_history, and the map came from the state tier (Restore) rather than this replica.
  bool restored = false;
  HistoryResetReason reset = HistoryResetReason::kNone;
  at::Tensor prev_bev;       // float32 [bev cells, embed_dims] when use_history; else undefined
  Mat4 cur_to_prev = Identity4();
  std::array<float, 18> can_bus{};
};

class SessionStore {
 public:
  // INVALID_ARGUMENT naming the first invalid option. `clock` and `observer` must outlive the store.
  static absl::StatusOr<std::unique_ptr<SessionStore>> Create(
      const SessionStoreOptions& options, Clock* clock = RealClock(),
      ServerObserver* observer = NoOpObserver());
  ~SessionStore();  // stops the reaper thread
  SessionStore(const SessionStore&) = delete;
  SessionStore& operator=(const SessionStore&) = delete;

  // ---- The batcher's side (see the file comment for the rules) ---------------------------
  // Admits `frame` (already validated): on OK the session exists, counts one more unfinished
  // frame and its last admitted timestamp is the frame's. On error nothing changed and `reason`
  // (if given) says why.
  absl::StatusOr<SessionHandle> Admit(const FrameRequest& frame, int max_queued_per_session,
                                      RejectReason* reason = nullptr);
  // The model inputs for `frame`, the session's next frame to run. ABORTED if the session ended.
  absl::StatusOr<SessionStep> BeginStep(const SessionHandle& session, const FrameRequest& frame) const;
  // Replaces the session's state with the frame's outcome (no-op on an ended session) and stores
  // `result` for GetLatest. `bev` [bev cells, embed_dims] float32 must own its storage.
  void CommitStep(const SessionHandle& session, const FrameRequest& frame, const SessionStep& step,
                  const at::Tensor& bev, FrameResult result);
  // The frame failed or was dropped: the unfinished-frame count drops, and nothing else changes.
  // Its timestamp no longer counts as admitted (see Retract), so it may be sent again once no
  // later frame of the session is admitted.
  void AbortStep(const SessionHandle& session);
  // The admitted, unfinished frame with `timestamp_us` will not run (its images do not decode):
  // from now on the session's next frame must only follow the newest admitted frame that will
  // still run, or its last committed frame, as if this one had never been sent. It still counts
  // as unfinished (queue limits) until its AbortStep. Precondition: CommitStep and AbortStep are
  // called in the order the session's frames were admitted.
  void Retract(const SessionHandle& session, int64_t timestamp_us);

  // ---- The state tier's side (session_persistence.h) ----------------------------------------
  // The session's committed state (its map shared, not copied); none for an ended session or one
  // without a committed map. model_fingerprint is left empty.
  std::optional<SessionSnapshot> Snapshot(const SessionHandle& session) const;
  // Snapshot() of every live session.
  std::vector<SessionSnapshot> SnapshotAll() const;
  // Creates the snapshot's session with its committed state, as if its frames had run here: its
  // next frame must follow previous_timestamp_us and continues the scene with the map. Room is
  // made as for a new session (Admit). ALREADY_EXISTS when the session is live (nothing changes);
  // RESOURCE_EXHAUSTED when there is no room, with `reason`.
  absl::Status Restore(SessionSnapshot snapshot, RejectReason* reason = nullptr);

  // ---- Queries (the caller's tenant; NOT_FOUND for absent and for other tenants' sessions) --
  absl::StatusOr<SessionInfo> Describe(const std::string& tenant, const std::string& session_id) const;
  // The tenant's sessions, sorted by id.
  std::vector<SessionInfo> List(const std::string& tenant) const;
  // Ends the session now; its queued frames fail with ABORTED. NOT_FOUND if absent.
  absl::Status End(const std::string& tenant, const std::string& session_id);
  // The session's last result; FAILED_PRECONDITION while it has none yet.
  absl::StatusOr<std::shared_ptr<const FrameResult>> GetLatest(const std::string& tenant,
                                                               const std::string& session_id) const;

  // Ends every session idle longer than idle_ttl_us (by the clock); returns how many.
  int ReapIdle();
  SessionCounters counters() const;
  // Sessions alive now, without a lock (the batcher reads it while holding its own): it may lag
  // a start or end that another thread is making.
  int live_sessions() const { return live_sessions_.load(std::memory_order_relaxed); }
  // The effective session limit of `options`: min(max_sessions, max_state_bytes /
  // state_bytes_per_session()).
  static int CapacityOf(const SessionStoreOptions& options);
  // CapacityOf(options()).
  int capacity() const { return capacity_; }
  // The effective session limit of `tenant`: its quota's, within capacity().
  int TenantCapacity(const std::string& tenant) const;
  // Live sessions of `tenant`.
  int TenantSessions(const std::string& tenant) const;
  const SessionStoreOptions& options() const { return options_; }

 private:
  using Key = std::pair<std::string, std::string>;  // tenant, session id

  SessionStore(const SessionStoreOptions& options, Clock* clock, ServerObserver* observer);
  // Makes room for a new session of `tenant` (see the file comment's admission rules).
  absl::Status MakeRoomLocked(const std::string& tenant, RejectReason* reason)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // The least recently active session with nothing unfinished among those `eligible` accepts;
  // sessions_.end() if none.
  template <typename Eligible>
  std::map<Key, SessionHandle>::iterator LruIdleLocked(Eligible eligible)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  int TenantSessionsLocked(const std::string& tenant) const ABSL_SHARED_LOCKS_REQUIRED(mu_);
  // The session's frame-rate tokens at `now` (1 when unlimited).
  double RateTokensLocked(const SessionState& s, absl::Time now) const
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  void EndLocked(const Key& key, SessionEndReason reason) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Publishes sessions_.size() to live_sessions_ and the observer.
  void SessionCountChangedLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  int ReapIdleLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  SessionInfo InfoLocked(const SessionState& s, absl::Time now) const ABSL_SHARED_LOCKS_REQUIRED(mu_);
  void ReaperLoop();

  const SessionStoreOptions options_;
  const int capacity_;  // min(max_sessions, max_state_bytes / state_bytes_per_session())
  Clock* const clock_;
  ServerObserver* const observer_;

  mutable absl::Mutex mu_;
  std::map<Key, SessionHandle> sessions_ ABSL_GUARDED_BY(mu_);
  std::map<std::string, int> tenant_sessions_ ABSL_GUARDED_BY(mu_);  // live sessions; absent: 0
  SessionCounters counters_ ABSL_GUARDED_BY(mu_);
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::atomic<int> live_sessions_{0};  // sessions_.size(), written under mu_
  std::thread reaper_;
};

}  // namespace mambabev::server
