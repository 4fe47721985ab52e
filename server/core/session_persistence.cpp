#include "server/core/session_persistence.h"

#include <algorithm>
#include <utility>

#include "absl/strings/str_cat.h"

namespace mambabev::server {
namespace {

StateLoadOutcome OutcomeOf(SnapshotRefusal refusal) {
  switch (refusal) {
    case SnapshotRefusal::kCorrupt: return StateLoadOutcome::kCorrupt;
    case SnapshotRefusal::kOtherModel: return StateLoadOutcome::kOtherModel;
    case SnapshotRefusal::kWrongSize: return StateLoadOutcome::kWrongSize;
    case SnapshotRefusal::kOtherSession: return StateLoadOutcome::kOtherSession;
  }
  return StateLoadOutcome::kCorrupt;
}

bool SameSession(const SessionSnapshot& a, const SessionSnapshot& b) {
  return a.tenant == b.tenant && a.session_id == b.session_id;
}

}  // namespace

absl::StatusOr<std::unique_ptr<SessionPersistence>> SessionPersistence::Create(
    SessionPersistenceOptions o, ServerObserver* observer) {
  auto invalid = [](const std::string& m) { return absl::InvalidArgumentError(m); };
  if (!o.backend) return invalid("session state tier: a backend is required");
  if (o.model_fingerprint.empty()) return invalid("session state tier: model_fingerprint is required");
  if (o.cells <= 0 || o.embed_dims <= 0) {
    return invalid(absl::StrCat("session state tier: the map size must be positive; was ", o.cells,
                                "x", o.embed_dims));
  }
  if (o.ttl_ms <= 0) return invalid(absl::StrCat("session state tier: ttl_ms must be positive; was ", o.ttl_ms));
  if (o.sync_every_frames < 0) {
    return invalid(absl::StrCat("session_state_sync_every must be non-negative; was ",
                                o.sync_every_frames));
  }
  if (o.max_pending_saves <= 0) {
    return invalid(absl::StrCat("session state tier: max_pending_saves must be positive; was ",
                                o.max_pending_saves));
  }
  if (observer == nullptr) return invalid("session state tier: observer must be non-null");
  return std::unique_ptr<SessionPersistence>(new SessionPersistence(std::move(o), observer));
}

SessionPersistence::SessionPersistence(SessionPersistenceOptions options, ServerObserver* observer)
    : options_(std::move(options)),
      observer_(observer),
      reader_(options_.backend()),
      drainer_(options_.backend()),
      writer_([this] { WriterLoop(); }) {}

SessionPersistence::~SessionPersistence() {
  int left = 0;
  {
    absl::MutexLock lock(&mu_);
    stop_ = true;
    left = static_cast<int>(pending_.size());
    pending_.clear();
  }
  if (writer_.joinable()) writer_.join();  // SaveAll may have stopped it
  if (left > 0) observer_->OnSessionStateSave(StateSaveOutcome::kUnsaved, left);
}

std::string SessionPersistence::KeyOf(const std::string& tenant, const std::string& session_id) {
  return absl::StrCat("mambabev:session:", tenant.size(), ":", tenant, ":", session_id);
}

void SessionPersistence::Save(SessionSnapshot snapshot) {
  snapshot.model_fingerprint = options_.model_fingerprint;
  absl::MutexLock lock(&mu_);
  if (stop_) return;
  auto same = std::find_if(pending_.begin(), pending_.end(),
                           [&](const SessionSnapshot& p) { return SameSession(p, snapshot); });
  if (same != pending_.end()) {
    *same = std::move(snapshot);  // the newer state supersedes the queued one
    return;
  }
  if (static_cast<int>(pending_.size()) >= options_.max_pending_saves) {
    observer_->OnSessionStateSave(StateSaveOutcome::kDropped, 1);
    return;
  }
  pending_.push_back(std::move(snapshot));
}

absl::Status SessionPersistence::Write(SessionStateBackend& backend, const SessionSnapshot& snapshot) {
  std::string bytes;
  try {
    bytes = EncodeSnapshot(snapshot);
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("encoding the snapshot failed: ", e.what()));
  }
  return backend.Set(KeyOf(snapshot.tenant, snapshot.session_id), bytes, options_.ttl_ms);
}

bool SessionPersistence::HasWorkOrStop() const { return stop_ || !pending_.empty(); }

bool SessionPersistence::Idle() const { return pending_.empty() && !writing_; }

void SessionPersistence::WriterLoop() {
  std::unique_ptr<SessionStateBackend> backend = options_.backend();  // the writer's own
  while (true) {
    SessionSnapshot snapshot;
    {
      absl::MutexLock lock(&mu_);
      mu_.Await(absl::Condition(this, &SessionPersistence::HasWorkOrStop));
      if (stop_) return;
      snapshot = std::move(pending_.front());
      pending_.pop_front();
      writing_ = true;
    }
    const absl::Status written = Write(*backend, snapshot);
    snapshot = SessionSnapshot();  // release the map before reporting
    observer_->OnSessionStateSave(written.ok() ? StateSaveOutcome::kSaved : StateSaveOutcome::kFailed, 1);
    absl::MutexLock lock(&mu_);
    writing_ = false;
  }
}

StateSaveReport SessionPersistence::SaveAll(std::vector<SessionSnapshot> snapshots, absl::Time deadline) {
  StateSaveReport report;
  {
    // Queued snapshots are older than the final ones: they must land first, or not at all.
    absl::MutexLock lock(&mu_);
    mu_.AwaitWithDeadline(absl::Condition(this, &SessionPersistence::Idle), deadline);
    report.unsaved += static_cast<int>(pending_.size());
    pending_.clear();
    stop_ = true;
  }
  if (writer_.joinable()) writer_.join();
  for (SessionSnapshot& snapshot : snapshots) {
    if (absl::Now() >= deadline) {
      ++report.unsaved;
      continue;
    }
    snapshot.model_fingerprint = options_.model_fingerprint;
    if (Write(*drainer_, snapshot).ok()) {
      ++report.saved;
    } else {
      ++report.failed;
    }
    snapshot = SessionSnapshot();
  }
  if (report.saved > 0) observer_->OnSessionStateSave(StateSaveOutcome::kSaved, report.saved);
  if (report.failed > 0) observer_->OnSessionStateSave(StateSaveOutcome::kFailed, report.failed);
  if (report.unsaved > 0) observer_->OnSessionStateSave(StateSaveOutcome::kUnsaved, report.unsaved);
  return report;
}

std::optional<SessionSnapshot> SessionPersistence::Load(const std::string& tenant,
                                                        const std::string& session_id) {
  const SnapshotExpectation expect{tenant, session_id, options_.model_fingerprint, options_.cells,
                                   options_.embed_dims};
  // Every valid snapshot has exactly this size: a longer value is refused unread.
  const size_t size = EncodedSnapshotBytes(expect);
  absl::StatusOr<std::optional<std::string>> stored = reader_->Get(KeyOf(tenant, session_id), size);
  if (!stored.ok()) {
    observer_->OnSessionStateLoad(StateLoadOutcome::kFailed);
    return std::nullopt;
  }
  if (!stored->has_value()) {
    observer_->OnSessionStateLoad(StateLoadOutcome::kMissing);
    return std::nullopt;
  }
  if ((*stored)->size() > size) {
    observer_->OnSessionStateLoad(StateLoadOutcome::kWrongSize);
    return std::nullopt;
  }
  DecodedSnapshot decoded;
  try {
    decoded = DecodeSnapshot(**stored, expect);
  } catch (const std::exception& e) {
    decoded.error = SnapshotDecodeError{SnapshotRefusal::kCorrupt, e.what()};
  }
  if (!decoded.snapshot.has_value()) {
    observer_->OnSessionStateLoad(OutcomeOf(decoded.error.refusal));
    return std::nullopt;
  }
  return std::move(decoded.snapshot);
}

}  // namespace mambabev::server
