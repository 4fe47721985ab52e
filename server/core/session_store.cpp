#include "server/core/session_store.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <deque>
#include <optional>

#include "absl/strings/str_cat.h"
#include "model/core/ego_motion.h"

namespace mambabev::server {

// One admitted, unfinished frame of a session.
struct AdmittedFrame {
  int64_t timestamp_us = 0;
  bool retracted = false;  // will not run (Retract): later frames are checked as if never sent
};

struct SessionState {
  std::string tenant;
  std::string session_id;
  absl::Time created;
  absl::Time last_active;
  bool ended = false;
  // Frames admitted and not yet committed or aborted, in admission order (the batcher finishes a
  // session's frames in that order, so CommitStep and AbortStep take the front).
  std::deque<AdmittedFrame> unfinished;
  // Frame-rate token bucket (max_frames_per_second): tokens left at rate_refilled.
  double rate_tokens = 0.0;
  absl::Time rate_refilled;
  // Committed state of the current scene.
  int64_t scene_start_timestamp_us = -1;
  std::optional<Pose> previous_pose;  // of the last committed frame; none: no frame in this scene
  int64_t previous_timestamp_us = -1;
  int64_t frame_index = -1;
  at::Tensor bev;  // float32 or float16 [cells, embed_dims]; undefined before the first frame
  int64_t frames_processed = 0;
  std::shared_ptr<const FrameResult> last_result;
  bool restored = false;  // `bev` came from the state tier and no frame has run on it yet
};

namespace {

// The timestamp the session's next frame must follow: its newest admitted frame that will still
// run, else its last committed frame; none for a session that has neither.
std::optional<int64_t> LastAdmittedTimestamp(const SessionState& s) {
  for (auto it = s.unfinished.rbegin(); it != s.unfinished.rend(); ++it) {
    if (!it->retracted) return it->timestamp_us;
  }
  if (s.previous_timestamp_us >= 0) return s.previous_timestamp_us;
  return std::nullopt;
}

int UnfinishedFrames(const SessionState& s) { return static_cast<int>(s.unfinished.size()); }

double Distance(const Pose& a, const Pose& b) {
  double sum = 0.0;
  for (int i = 0; i < 3; ++i) {
    const double d = a.translation[static_cast<size_t>(i)] - b.translation[static_cast<size_t>(i)];
    sum += d * d;
  }
  return std::sqrt(sum);
}

absl::Status NotFound(const std::string& session_id) {
  return absl::NotFoundError(absl::StrCat("session \"", session_id, "\" not found"));
}

void SetReason(RejectReason* out, RejectReason reason) {
  if (out != nullptr) *out = reason;
}

}  // namespace

absl::StatusOr<std::unique_ptr<SessionStore>> SessionStore::Create(const SessionStoreOptions& o,
                                                                   Clock* clock,
                                                                   ServerObserver* observer) {
  auto invalid = [](const std::string& m) { return absl::InvalidArgumentError(m); };
  if (o.max_sessions <= 0) return invalid(absl::StrCat("max_sessions must be positive; was ", o.max_sessions));
  if (o.bev_elements <= 0) return invalid(absl::StrCat("bev_elements must be positive; was ", o.bev_elements));
  if (o.max_state_bytes < o.state_bytes_per_session()) {
    return invalid(absl::StrCat("max_state_bytes must hold at least one session's state (",
                                o.state_bytes_per_session(), " bytes); was ", o.max_state_bytes));
  }
  if (o.idle_ttl_us <= 0) return invalid(absl::StrCat("idle_ttl_us must be positive; was ", o.idle_ttl_us));
  if (o.reap_interval_us < 0) {
    return invalid(absl::StrCat("reap_interval_us must be non-negative; was ", o.reap_interval_us));
  }
  if (!(o.max_frames_per_second >= 0.0)) {
    return invalid(absl::StrCat("max_frames_per_second must be non-negative; was ",
                                o.max_frames_per_second));
  }
  if (o.max_history_gap_us <= 0) {
    return invalid(absl::StrCat("max_history_gap_us must be positive; was ", o.max_history_gap_us));
  }
  if (!(o.max_history_jump_m > 0.0)) {
    return invalid(absl::StrCat("max_history_jump_m must be positive; was ", o.max_history_jump_m));
  }
  absl::Status quotas = o.quotas.Validate();
  if (!quotas.ok()) return quotas;
  auto too_small = [&](const TenantQuota& q) {
    return q.max_state_bytes > 0 && q.max_state_bytes < o.state_bytes_per_session();
  };
  if (too_small(o.quotas.defaults)) {
    return invalid(absl::StrCat("per-tenant max_state_bytes must hold at least one session's state (",
                                o.state_bytes_per_session(), " bytes); was ",
                                o.quotas.defaults.max_state_bytes));
  }
  for (const auto& [tenant, unused] : o.quotas.overrides) {
    if (too_small(o.quotas.For(tenant))) {
      return invalid(absl::StrCat("tenant \"", tenant, "\": max_state_bytes must hold at least one "
                                  "session's state (", o.state_bytes_per_session(), " bytes); was ",
                                  o.quotas.For(tenant).max_state_bytes));
    }
  }
  return std::unique_ptr<SessionStore>(new SessionStore(o, clock, observer));
}

SessionStore::SessionStore(const SessionStoreOptions& options, Clock* clock, ServerObserver* observer)
    : options_(options),
      capacity_(CapacityOf(options)),
      clock_(clock),
      observer_(observer) {
  if (options_.reap_interval_us > 0) reaper_ = std::thread([this] { ReaperLoop(); });
}

int SessionStore::CapacityOf(const SessionStoreOptions& options) {
  return static_cast<int>(std::min<int64_t>(
      options.max_sessions, options.max_state_bytes / options.state_bytes_per_session()));
}

SessionStore::~SessionStore() {
  {
    absl::MutexLock lock(&mu_);
    stopping_ = true;
  }
  if (reaper_.joinable()) reaper_.join();
}

absl::StatusOr<SessionHandle> SessionStore::Admit(const FrameRequest& frame, int max_queued_per_session,
                                                  RejectReason* reason) {
  absl::MutexLock lock(&mu_);
  const absl::Time now = clock_->Now();
  const Key key(frame.tenant, frame.session_id);
  auto it = sessions_.find(key);
  if (it == sessions_.end()) {
    if (!frame.start_of_scene) {
      SetReason(reason, RejectReason::kUnknownSession);
      return absl::FailedPreconditionError(absl::StrCat(
          "session \"", frame.session_id, "\" is unknown to this server (never started, ended, "
          "evicted or idle too long, or served by another replica): restart the scene by sending "
          "this frame with start_of_scene=true"));
    }
    absl::Status room = MakeRoomLocked(frame.tenant, reason);
    if (!room.ok()) return room;
    auto session = std::make_shared<SessionState>();
    session->tenant = frame.tenant;
    session->session_id = frame.session_id;
    session->created = now;
    session->rate_tokens = options_.rate_burst_frames();
    session->rate_refilled = now;
    it = sessions_.emplace(key, std::move(session)).first;
    ++tenant_sessions_[frame.tenant];
    ++counters_.sessions_created;
    observer_->OnSessionStarted();
    SessionCountChangedLocked();
  } else {
    SessionState& s = *it->second;
    const std::optional<int64_t> last_admitted = LastAdmittedTimestamp(s);
    if (!frame.start_of_scene && last_admitted.has_value() && frame.timestamp_us <= *last_admitted) {
      SetReason(reason, RejectReason::kStaleTimestamp);
      return absl::OutOfRangeError(absl::StrCat(
          "timestamp_us: must be after the session's previous frame (", *last_admitted, "); was ",
          frame.timestamp_us));
    }
    if (UnfinishedFrames(s) >= max_queued_per_session) {
      SetReason(reason, RejectReason::kSessionQueueFull);
      return absl::ResourceExhaustedError(absl::StrCat(
          "session \"", frame.session_id, "\" already has ", UnfinishedFrames(s),
          " frames queued or running (max_queued_frames_per_session); retry after a result"));
    }
  }
  SessionState& s = *it->second;
  const double tokens = RateTokensLocked(s, now);
  if (tokens < 1.0) {
    SetReason(reason, RejectReason::kRateLimited);
    return absl::ResourceExhaustedError(absl::StrCat(
        "session \"", frame.session_id, "\" sends frames faster than ",
        options_.max_frames_per_second, " per second (max_session_fps); retry shortly"));
  }
  s.rate_tokens = tokens - 1.0;
  s.rate_refilled = now;
  s.unfinished.push_back(AdmittedFrame{frame.timestamp_us});
  s.last_active = now;
  return it->second;
}

double SessionStore::RateTokensLocked(const SessionState& s, absl::Time now) const {
  if (options_.max_frames_per_second <= 0.0) return 1.0;
  const double refill = absl::ToDoubleSeconds(now - s.rate_refilled) * options_.max_frames_per_second;
  return std::min(options_.rate_burst_frames(), s.rate_tokens + std::max(0.0, refill));
}

int SessionStore::TenantCapacity(const std::string& tenant) const {
  const TenantQuota q = options_.quotas.For(tenant);
  int64_t limit = capacity_;
  if (q.max_sessions > 0) limit = std::min<int64_t>(limit, q.max_sessions);
  if (q.max_state_bytes > 0) limit = std::min(limit, q.max_state_bytes / options_.state_bytes_per_session());
  return static_cast<int>(limit);
}

int SessionStore::TenantSessions(const std::string& tenant) const {
  absl::ReaderMutexLock lock(&mu_);
  return TenantSessionsLocked(tenant);
}

int SessionStore::TenantSessionsLocked(const std::string& tenant) const {
  auto it = tenant_sessions_.find(tenant);
  return it == tenant_sessions_.end() ? 0 : it->second;
}

template <typename Eligible>
std::map<SessionStore::Key, SessionHandle>::iterator SessionStore::LruIdleLocked(Eligible eligible) {
  auto lru = sessions_.end();
  for (auto it = sessions_.begin(); it != sessions_.end(); ++it) {
    const SessionState& s = *it->second;
    if (!s.unfinished.empty() || !eligible(s)) continue;
    if (lru == sessions_.end() || s.last_active < lru->second->last_active) lru = it;
  }
  return lru;
}

absl::Status SessionStore::MakeRoomLocked(const std::string& tenant, RejectReason* reason) {
  const int tenant_capacity = TenantCapacity(tenant);
  while (true) {
    const int own = TenantSessionsLocked(tenant);
    // A tenant without a quota of its own below the server's is limited by the server's only.
    const bool tenant_full = tenant_capacity < capacity_ && own >= tenant_capacity;
    const bool server_full = static_cast<int>(sessions_.size()) >= capacity_;
    if (!tenant_full && !server_full) return absl::OkStatus();
    const bool evict = options_.when_full == SessionsFullPolicy::kEvictLruIdle;
    if (evict) {
      auto victim = LruIdleLocked([&](const SessionState& s) { return s.tenant == tenant; });
      if (victim == sessions_.end() && !tenant_full) {
        victim = LruIdleLocked(
            [&](const SessionState& s) { return TenantSessionsLocked(s.tenant) >= own + 2; });
      }
      if (victim != sessions_.end()) {
        EndLocked(victim->first, SessionEndReason::kLruEviction);
        continue;
      }
    }
    const char* state = evict ? "every session that could make room is busy"
                              : "new sessions are refused";
    if (tenant_full) {
      SetReason(reason, RejectReason::kTenantSessionsFull);
      const TenantQuota q = options_.quotas.For(tenant);
      return absl::ResourceExhaustedError(absl::StrCat(
          "tenant \"", tenant, "\" holds its limit of ", tenant_capacity, " sessions (max_sessions ",
          q.max_sessions, ", max_state_bytes ", q.max_state_bytes,
          " per tenant; 0: the server's) and ", state, "; end a session or retry later"));
    }
    SetReason(reason, RejectReason::kSessionsFull);
    return absl::ResourceExhaustedError(absl::StrCat(
        "the server's session limit is reached and ", state, " (", capacity_,
        " sessions: max_sessions ", options_.max_sessions, ", max_state_bytes ",
        options_.max_state_bytes, " at ", options_.state_bytes_per_session(),
        " bytes each); retry later"));
  }
}

absl::StatusOr<SessionStep> SessionStore::BeginStep(const SessionHandle& session,
                                                    const FrameRequest& frame) const {
  absl::ReaderMutexLock lock(&mu_);
  const SessionState& s = *session;
  if (s.ended) {
    return absl::AbortedError(absl::StrCat("session \"", s.session_id,
                                           "\" ended while this frame was queued"));
  }
  SessionStep step;
  const bool has_previous = !frame.start_of_scene && s.previous_pose.has_value();
  if (frame.start_of_scene && s.previous_pose.has_value()) {
    step.reset = HistoryResetReason::kStartOfScene;
  } else if (has_previous && frame.timestamp_us - s.previous_timestamp_us > options_.max_history_gap_us) {
    step.reset = HistoryResetReason::kTimeGap;
  } else if (has_previous && Distance(*s.previous_pose, frame.ego_pose) > options_.max_history_jump_m) {
    step.reset = HistoryResetReason::kEgoJump;
  }
  step.frame_index = has_previous ? s.frame_index + 1 : 0;
  const bool continues = has_previous && step.reset == HistoryResetReason::kNone;
  step.use_history = continues && s.bev.defined();
  step.restored = step.use_history && s.restored;
  if (step.use_history) step.prev_bev = s.bev.to(torch::kFloat);
  if (continues) step.cur_to_prev = CurrentToPrevious(*s.previous_pose, frame.ego_pose);
  step.can_bus = CanBusVector(frame.ego_pose, continues ? &*s.previous_pose : nullptr,
                              frame.can.value_or(CanSignals{}));
  return step;
}

void SessionStore::CommitStep(const SessionHandle& session, const FrameRequest& frame,
                              const SessionStep& step, const at::Tensor& bev, FrameResult result) {
  absl::MutexLock lock(&mu_);
  SessionState& s = *session;
  if (!s.unfinished.empty()) s.unfinished.pop_front();
  s.last_active = clock_->Now();
  if (s.ended) return;
  if (frame.start_of_scene && s.previous_pose.has_value()) {
    ++counters_.sessions_ended[SessionEndReason::kSceneRestart];
    observer_->OnSessionEnded(s.tenant, s.session_id, SessionEndReason::kSceneRestart);
  }
  if (step.reset != HistoryResetReason::kNone) {
    ++counters_.history_resets[step.reset];
    observer_->OnHistoryReset(step.reset);
  }
  if (frame.start_of_scene) s.scene_start_timestamp_us = frame.timestamp_us;
  s.bev = options_.fp16_state ? bev.to(torch::kHalf) : bev;
  s.previous_pose = frame.ego_pose;
  s.previous_timestamp_us = frame.timestamp_us;
  s.frame_index = step.frame_index;
  s.restored = false;
  ++s.frames_processed;
  s.last_result = std::make_shared<const FrameResult>(std::move(result));
}

std::optional<SessionSnapshot> SessionStore::Snapshot(const SessionHandle& session) const {
  absl::ReaderMutexLock lock(&mu_);
  const SessionState& s = *session;
  if (s.ended || !s.bev.defined() || !s.previous_pose.has_value()) return std::nullopt;
  SessionSnapshot snapshot;
  snapshot.tenant = s.tenant;
  snapshot.session_id = s.session_id;
  snapshot.scene_start_timestamp_us = s.scene_start_timestamp_us;
  snapshot.previous_timestamp_us = s.previous_timestamp_us;
  snapshot.frame_index = s.frame_index;
  snapshot.frames_processed = s.frames_processed;
  snapshot.previous_pose = *s.previous_pose;
  snapshot.bev = s.bev;  // CommitStep replaces the tensor, never writes into it
  return snapshot;
}

std::vector<SessionSnapshot> SessionStore::SnapshotAll() const {
  std::vector<SessionHandle> live;
  {
    absl::ReaderMutexLock lock(&mu_);
    for (const auto& [key, session] : sessions_) live.push_back(session);
  }
  std::vector<SessionSnapshot> out;
  for (const SessionHandle& session : live) {
    std::optional<SessionSnapshot> snapshot = Snapshot(session);
    if (snapshot.has_value()) out.push_back(*std::move(snapshot));
  }
  return out;
}

absl::Status SessionStore::Restore(SessionSnapshot snapshot, RejectReason* reason) {
  absl::MutexLock lock(&mu_);
  const Key key(snapshot.tenant, snapshot.session_id);
  if (sessions_.count(key) > 0) {
    return absl::AlreadyExistsError(absl::StrCat("session \"", snapshot.session_id, "\" is live"));
  }
  absl::Status room = MakeRoomLocked(snapshot.tenant, reason);
  if (!room.ok()) return room;
  const absl::Time now = clock_->Now();
  auto session = std::make_shared<SessionState>();
  session->tenant = snapshot.tenant;
  session->session_id = snapshot.session_id;
  session->created = now;
  session->last_active = now;
  session->rate_tokens = options_.rate_burst_frames();
  session->rate_refilled = now;
  session->scene_start_timestamp_us = snapshot.scene_start_timestamp_us;
  session->previous_pose = snapshot.previous_pose;
  session->previous_timestamp_us = snapshot.previous_timestamp_us;
  session->frame_index = snapshot.frame_index;
  session->frames_processed = snapshot.frames_processed;
  session->bev = snapshot.bev.to(options_.fp16_state ? torch::kHalf : torch::kFloat);
  session->restored = true;
  sessions_.emplace(key, std::move(session));
  ++tenant_sessions_[snapshot.tenant];
  ++counters_.sessions_created;
  observer_->OnSessionStarted();
  SessionCountChangedLocked();
  return absl::OkStatus();
}

void SessionStore::AbortStep(const SessionHandle& session) {
  absl::MutexLock lock(&mu_);
  SessionState& s = *session;
  if (!s.unfinished.empty()) s.unfinished.pop_front();
  s.last_active = clock_->Now();
}

void SessionStore::Retract(const SessionHandle& session, int64_t timestamp_us) {
  absl::MutexLock lock(&mu_);
  // Two unfinished frames share a timestamp only across a start_of_scene; either one retracted
  // leaves the same last admitted timestamp.
  for (auto it = session->unfinished.rbegin(); it != session->unfinished.rend(); ++it) {
    if (!it->retracted && it->timestamp_us == timestamp_us) {
      it->retracted = true;
      return;
    }
  }
}

void SessionStore::SessionCountChangedLocked() {
  const int count = static_cast<int>(sessions_.size());
  live_sessions_.store(count, std::memory_order_relaxed);
  observer_->OnSessionCount(count, int64_t{count} * options_.state_bytes_per_session());
}

void SessionStore::EndLocked(const Key& key, SessionEndReason reason) {
  auto it = sessions_.find(key);
  const SessionState& ended = *it->second;
  observer_->OnSessionEnded(ended.tenant, ended.session_id, reason);
  it->second->ended = true;
  it->second->bev = at::Tensor();  // free the map now, even if queued frames hold the handle
  auto tenant = tenant_sessions_.find(ended.tenant);
  if (--tenant->second == 0) tenant_sessions_.erase(tenant);
  sessions_.erase(it);
  ++counters_.sessions_ended[reason];
  SessionCountChangedLocked();
}

SessionInfo SessionStore::InfoLocked(const SessionState& s, absl::Time now) const {
  SessionInfo info;
  info.session_id = s.session_id;
  info.frames_processed = s.frames_processed;
  info.frame_index = s.frame_index;
  info.last_timestamp_us = s.previous_timestamp_us;
  info.last_admitted_timestamp_us = LastAdmittedTimestamp(s).value_or(-1);
  info.scene_start_timestamp_us = s.scene_start_timestamp_us;
  info.state_bytes = s.bev.defined() ? static_cast<int64_t>(s.bev.nbytes()) : 0;
  info.queued_frames = UnfinishedFrames(s);
  info.has_history = s.bev.defined();
  info.created = s.created;
  info.last_active = s.last_active;
  info.idle_us = absl::ToInt64Microseconds(now - s.last_active);
  return info;
}

absl::StatusOr<SessionInfo> SessionStore::Describe(const std::string& tenant,
                                                   const std::string& session_id) const {
  absl::ReaderMutexLock lock(&mu_);
  auto it = sessions_.find(Key(tenant, session_id));
  if (it == sessions_.end()) return NotFound(session_id);
  return InfoLocked(*it->second, clock_->Now());
}

std::vector<SessionInfo> SessionStore::List(const std::string& tenant) const {
  absl::ReaderMutexLock lock(&mu_);
  const absl::Time now = clock_->Now();
  std::vector<SessionInfo> out;
  for (auto it = sessions_.lower_bound(Key(tenant, "")); it != sessions_.end() && it->first.first == tenant;
       ++it) {
    out.push_back(InfoLocked(*it->second, now));
  }
  return out;
}

absl::Status SessionStore::End(const std::string& tenant, const std::string& session_id) {
  absl::MutexLock lock(&mu_);
  const Key key(tenant, session_id);
  if (sessions_.count(key) == 0) return NotFound(session_id);
  EndLocked(key, SessionEndReason::kEndedByClient);
  return absl::OkStatus();
}

absl::StatusOr<std::shared_ptr<const FrameResult>> SessionStore::GetLatest(
    const std::string& tenant, const std::string& session_id) const {
  absl::ReaderMutexLock lock(&mu_);
  auto it = sessions_.find(Key(tenant, session_id));
  if (it == sessions_.end()) return NotFound(session_id);
  if (it->second->last_result == nullptr) {
    return absl::FailedPreconditionError(absl::StrCat(
        "session \"", session_id, "\" has no result yet; retry after its first frame finishes"));
  }
  return it->second->last_result;
}

int SessionStore::ReapIdle() {
  absl::MutexLock lock(&mu_);
  return ReapIdleLocked();
}

int SessionStore::ReapIdleLocked() {
  const absl::Time now = clock_->Now();
  const absl::Duration ttl = absl::Microseconds(options_.idle_ttl_us);
  std::vector<Key> idle;
  for (const auto& [key, s] : sessions_) {
    if (s->unfinished.empty() && now - s->last_active > ttl) idle.push_back(key);
  }
  for (const Key& key : idle) EndLocked(key, SessionEndReason::kIdleTtl);
  return static_cast<int>(idle.size());
}

SessionCounters SessionStore::counters() const {
  absl::ReaderMutexLock lock(&mu_);
  SessionCounters c = counters_;
  c.live_sessions = static_cast<int>(sessions_.size());
  c.state_bytes = static_cast<int64_t>(sessions_.size()) * options_.state_bytes_per_session();
  return c;
}

void SessionStore::ReaperLoop() {
  absl::MutexLock lock(&mu_);
  while (!stopping_) {
    mu_.AwaitWithTimeout(absl::Condition(&stopping_), absl::Microseconds(options_.reap_interval_us));
    if (!stopping_) ReapIdleLocked();
  }
}

}  // namespace mambabev::server
