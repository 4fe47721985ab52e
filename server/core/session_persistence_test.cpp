// The state tier through the batcher: a session that another replica left in the tier continues
// here with its history, and every way a stored value can be wrong (or the store down) falls back
// to "restart the scene" and is counted. FakeModel's map is prev + 1 per frame, so a map's value
// says how many frames it has seen.
#include "server/core/session_persistence.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <atomic>
#include <map>
#include <thread>

#include "absl/synchronization/notification.h"
#include "server/core/batcher.h"
#include "server/core/testing/fake_model.h"
#include "server/core/testing/memory_state_backend.h"
#include "server/core/testing/test_frames.h"

namespace mambabev::server {
namespace {

using testing::MemoryStateStore;
using testing::TestFrame;

constexpr int64_t kCells = 4;
constexpr int64_t kDims = 2;

class CountingObserver : public ServerObserver {
 public:
  void OnSessionStateLoad(StateLoadOutcome outcome) override {
    absl::MutexLock lock(&mu_);
    ++loads_[outcome];
  }
  void OnSessionStateSave(StateSaveOutcome outcome, int snapshots) override {
    absl::MutexLock lock(&mu_);
    saves_[outcome] += snapshots;
  }
  void OnRejected(RejectReason reason) override {
    absl::MutexLock lock(&mu_);
    ++rejected_[reason];
  }
  int loads(StateLoadOutcome o) const {
    absl::MutexLock lock(&mu_);
    auto it = loads_.find(o);
    return it == loads_.end() ? 0 : it->second;
  }
  int saves(StateSaveOutcome o) const {
    absl::MutexLock lock(&mu_);
    auto it = saves_.find(o);
    return it == saves_.end() ? 0 : it->second;
  }
  int rejected(RejectReason r) const {
    absl::MutexLock lock(&mu_);
    auto it = rejected_.find(r);
    return it == rejected_.end() ? 0 : it->second;
  }

 private:
  mutable absl::Mutex mu_;
  std::map<StateLoadOutcome, int> loads_ ABSL_GUARDED_BY(mu_);
  std::map<StateSaveOutcome, int> saves_ ABSL_GUARDED_BY(mu_);
  std::map<RejectReason, int> rejected_ ABSL_GUARDED_BY(mu_);
};

// One replica: its store, tier and batcher over the shared MemoryStateStore.
struct Replica {
  Replica(MemoryStateStore& shared, CountingObserver* observer, int sync_every,
          const std::string& fingerprint = "model-1", int max_sessions = 2,
          const TenantQuotas& quotas = {}) {
    SessionStoreOptions so;
    so.bev_elements = kCells * kDims;
    so.reap_interval_us = 0;
    so.max_sessions = max_sessions;
    so.quotas = quotas;
    so.when_full = SessionsFullPolicy::kRefuseNew;
    store = SessionStore::Create(so, RealClock(), observer).value();
    SessionPersistenceOptions po;
    po.backend = shared.Factory();
    po.model_fingerprint = fingerprint;
    po.cells = kCells;
    po.embed_dims = kDims;
    po.ttl_ms = 60'000;
    po.sync_every_frames = sync_every;
    tier = SessionPersistence::Create(po, observer).value();
    BatcherOptions bo;
    bo.max_queue_delay_us = 0;
    bo.server_id = "replica";
    batcher = Batcher::Create(bo, FrameValidator::Create(testing::TestValidatorOptions()).value(),
                              Preprocessor::Create(testing::TestPreprocessorOptions()).value(),
                              std::make_unique<FakeModel>(FakeModelOptions{kCells, kDims}),
                              store.get(), observer, RealClock(), tier.get())
                  .value();
  }

  // Submits and waits for the frame's answer; `decoded_first` says whether the decoded verdict
  // came before it.
  absl::StatusOr<FrameResult> Run(FrameRequest frame, bool* decoded_first = nullptr) {
    absl::Mutex mu;
    bool decoded = false, answered = false, in_order = false;
    absl::StatusOr<FrameResult> out = absl::UnknownError("no answer");
    absl::Status submitted = batcher->Submit(
        std::move(frame),
        [&](absl::StatusOr<FrameResult> r) {
          absl::MutexLock lock(&mu);
          out = std::move(r);
          in_order = decoded;
          answered = true;
        },
        [&] {
          absl::MutexLock lock(&mu);
          decoded = true;
        });
    if (!submitted.ok()) return submitted;
    absl::MutexLock lock(&mu);
    mu.Await(absl::Condition(&answered));
    if (decoded_first != nullptr) *decoded_first = in_order;
    return out;
  }

  // Drains like a replica on SIGTERM: the batcher, then every session's final snapshot.
  StateSaveReport Drain() {
    batcher->Drain(absl::InfiniteFuture());
    return tier->SaveAll(store->SnapshotAll(), absl::InfiniteFuture());
  }

  std::unique_ptr<SessionStore> store;
  std::unique_ptr<SessionPersistence> tier;
  std::unique_ptr<Batcher> batcher;
};

constexpr int64_t kStep = 100'000;  // 10 Hz

// Runs frames 0..n-1 of `session` (timestamps 1 s + i * kStep).
void RunScene(Replica& r, const std::string& session, int n, const std::string& tenant = "") {
  for (int i = 0; i < n; ++i) {
    FrameRequest f = TestFrame(session, 1'000'000 + i * kStep, i == 0);
    f.tenant = tenant;
    ASSERT_TRUE(r.Run(std::move(f)).ok());
  }
}

FrameRequest Continuing(const std::string& session, int index, const std::string& tenant = "") {
  FrameRequest f = TestFrame(session, 1'000'000 + index * kStep, false);
  f.tenant = tenant;
  return f;
}

TEST(SessionPersistenceTest, ADrainedSessionContinuesWithItsHistoryOnAnotherReplica) {
  MemoryStateStore redis;
  CountingObserver seen;
  Replica a(redis, &seen, 0);
  RunScene(a, "s", 3);
  const StateSaveReport saved = a.Drain();
  EXPECT_EQ(saved.saved, 1);
  EXPECT_EQ(saved.unsaved + saved.failed, 0);
  EXPECT_EQ(redis.TtlMs(SessionPersistence::KeyOf("", "s")), 60'000);

  Replica b(redis, &seen, 0);
  absl::StatusOr<FrameResult> r = b.Run(Continuing("s", 3));
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->used_history);
  EXPECT_TRUE(r->restored_history);
  EXPECT_EQ(r->frame_index, 3);
  EXPECT_EQ(seen.loads(StateLoadOutcome::kRestored), 1);
  // The map that ran is the one replica a left after three frames (3 everywhere) plus this one.
  const std::optional<SessionSnapshot> now = b.store->Snapshot(
      b.store->Admit(Continuing("s", 4), 4).value());
  ASSERT_TRUE(now.has_value());
  EXPECT_TRUE(torch::allclose(now->bev, torch::full({kCells, kDims}, 4.0f)));
  EXPECT_EQ(now->frames_processed, 4);
}

TEST(SessionPersistenceTest, TheNextFrameAfterARestoreIsNoLongerRestored) {
  MemoryStateStore redis;
  CountingObserver seen;
  Replica a(redis, &seen, 0);
  RunScene(a, "s", 2);
  a.Drain();
  Replica b(redis, &seen, 0);
  ASSERT_TRUE(b.Run(Continuing("s", 2)).value().restored_history);
  const FrameResult next = b.Run(Continuing("s", 3)).value();
  EXPECT_TRUE(next.used_history);
  EXPECT_FALSE(next.restored_history);
  EXPECT_EQ(next.frame_index, 3);
}

TEST(SessionPersistenceTest, NothingStoredIsRestartTheSceneAfterTheDecodedVerdict) {
  MemoryStateStore redis;
  CountingObserver seen;
  Replica b(redis, &seen, 0);
  bool decoded_first = false;
  absl::StatusOr<FrameResult> r = b.Run(Continuing("s", 3), &decoded_first);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(decoded_first);
  EXPECT_EQ(seen.loads(StateLoadOutcome::kMissing), 1);
  EXPECT_EQ(seen.rejected(RejectReason::kUnknownSession), 1);
  EXPECT_EQ(b.batcher->queued_frames(), 0);
  // The scene restarts as without the tier.
  FrameRequest start = TestFrame("s", 1'300'000, true);
  EXPECT_TRUE(b.Run(std::move(start)).ok());
}

TEST(SessionPersistenceTest, AFrameNotAfterTheRestoredOneIsOutOfRange) {
  MemoryStateStore redis;
  CountingObserver seen;
  Replica a(redis, &seen, 0);
  RunScene(a, "s", 3);
  a.Drain();
  Replica b(redis, &seen, 0);
  EXPECT_EQ(b.Run(Continuing("s", 2)).status().code(), absl::StatusCode::kOutOfRange);
  // The restored session stays, so the right frame then continues it.
  EXPECT_TRUE(b.Run(Continuing("s", 3)).value().used_history);
}

TEST(SessionPersistenceTest, AnotherTenantsSnapshotIsNeverRestored) {
  MemoryStateStore redis;
  CountingObserver seen;
  Replica a(redis, &seen, 0);
  RunScene(a, "s", 3, "tenant-a");
  a.Drain();
  Replica b(redis, &seen, 0);
  // The key carries the tenant: tenant-b finds nothing.
  EXPECT_EQ(b.Run(Continuing("s", 3, "tenant-b")).status().code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(seen.loads(StateLoadOutcome::kMissing), 1);
  // tenant-a's value copied under tenant-b's key is refused by its contents.
  redis.Put(SessionPersistence::KeyOf("tenant-b", "s"),
            *redis.Value(SessionPersistence::KeyOf("tenant-a", "s")));
  EXPECT_EQ(b.Run(Continuing("s", 3, "tenant-b")).status().code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(seen.loads(StateLoadOutcome::kOtherSession), 1);
  EXPECT_EQ(seen.loads(StateLoadOutcome::kRestored), 0);
}

TEST(SessionPersistenceTest, AnotherModelsWrongSizedOrCorruptSnapshotIsRefusedAndCounted) {
  MemoryStateStore redis;
  CountingObserver seen;
  Replica a(redis, &seen, 0, "model-2");
  RunScene(a, "s", 3);
  a.Drain();
  Replica b(redis, &seen, 0, "model-1");
  EXPECT_EQ(b.Run(Continuing("s", 3)).status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(seen.loads(StateLoadOutcome::kOtherModel), 1);

  SessionSnapshot wide;
  wide.session_id = "w";
  wide.model_fingerprint = "model-1";
  wide.previous_timestamp_us = 1'000'000;
  wide.frame_index = 0;
  wide.frames_processed = 1;
  wide.bev = torch::zeros({kCells, kDims + 1});
  redis.Put(SessionPersistence::KeyOf("", "w"), EncodeSnapshot(wide));
  EXPECT_EQ(b.Run(Continuing("w", 1)).status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(seen.loads(StateLoadOutcome::kWrongSize), 1);

  // A value far larger than any snapshot of this model is refused without being read whole.
  redis.Put(SessionPersistence::KeyOf("", "huge"), std::string(8 << 20, 'x'));
  EXPECT_EQ(b.Run(Continuing("huge", 1)).status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(seen.loads(StateLoadOutcome::kWrongSize), 2);

  redis.Put(SessionPersistence::KeyOf("", "c"), "garbage");
  EXPECT_EQ(b.Run(Continuing("c", 1)).status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(seen.loads(StateLoadOutcome::kCorrupt), 1);
  EXPECT_EQ(b.store->counters().live_sessions, 0);
}

TEST(SessionPersistenceTest, ADownStoreChangesNothingButTheCounters) {
  MemoryStateStore redis;
  CountingObserver seen;
  Replica a(redis, &seen, 1);
  redis.SetDown(true);
  RunScene(a, "s", 3);  // serving goes on; each sync fails
  EXPECT_EQ(a.Run(Continuing("x", 1)).status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(seen.loads(StateLoadOutcome::kFailed), 1);
  const StateSaveReport drained = a.Drain();
  EXPECT_EQ(drained.failed, 1);
  EXPECT_EQ(drained.saved, 0);
  EXPECT_EQ(seen.saves(StateSaveOutcome::kSaved), 0);
  // The drain's one, and at least one of the three syncs (a newer snapshot replaces a queued one).
  EXPECT_GE(seen.saves(StateSaveOutcome::kFailed), 2);
  EXPECT_LE(seen.saves(StateSaveOutcome::kFailed), 3 + 1);
  EXPECT_FALSE(redis.Value(SessionPersistence::KeyOf("", "s")).has_value());
}

TEST(SessionPersistenceTest, SyncEveryTwoFramesKeepsTheLatestEvenFrame) {
  MemoryStateStore redis;
  CountingObserver seen;
  Replica a(redis, &seen, 2);
  RunScene(a, "s", 5);
  // What the writer had queued lands; no drain snapshot (as for a kill -9).
  a.tier->SaveAll({}, absl::InfiniteFuture());
  std::optional<std::string> stored = redis.Value(SessionPersistence::KeyOf("", "s"));
  ASSERT_TRUE(stored.has_value());
  const DecodedSnapshot s = DecodeSnapshot(*stored, {"", "s", "model-1", kCells, kDims});
  ASSERT_TRUE(s.snapshot.has_value()) << s.error.message;
  EXPECT_EQ(s.snapshot->frames_processed, 4);
  EXPECT_EQ(s.snapshot->frame_index, 3);
  EXPECT_EQ(s.snapshot->previous_timestamp_us, 1'000'000 + 3 * kStep);
  EXPECT_TRUE(torch::allclose(s.snapshot->bev, torch::full({kCells, kDims}, 4.0f)));
  // After frame 2 and after frame 4, unless frame 4's replaced frame 2's in the queue.
  EXPECT_GE(seen.saves(StateSaveOutcome::kSaved), 1);
  EXPECT_LE(seen.saves(StateSaveOutcome::kSaved), 2);
  // A replica taking over continues from frame 3's map: the history of frame 4 is lost, no more.
  Replica b(redis, &seen, 2);
  const FrameResult r = b.Run(Continuing("s", 5)).value();
  EXPECT_TRUE(r.restored_history);
  EXPECT_EQ(r.frame_index, 4);  // the scene's frame 5, run on the history of frames 0..3
}

TEST(SessionPersistenceTest, NoRoomForTheRestoredSessionIsCountedAndRefused) {
  MemoryStateStore redis;
  CountingObserver seen;
  Replica a(redis, &seen, 0);
  RunScene(a, "s", 2);
  a.Drain();
  Replica b(redis, &seen, 0);
  RunScene(b, "busy-1", 1);
  RunScene(b, "busy-2", 1);  // max_sessions 2, refuse when full
  EXPECT_EQ(b.Run(Continuing("s", 2)).status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(seen.loads(StateLoadOutcome::kNoRoom), 1);
}

TEST(SessionPersistenceTest, TheWritersQueueIsBoundedAndKeepsTheNewestPerSession) {
  MemoryStateStore redis;
  CountingObserver seen;
  SessionPersistenceOptions po;
  po.backend = redis.Factory();
  po.model_fingerprint = "m";
  po.cells = kCells;
  po.embed_dims = kDims;
  po.max_pending_saves = 2;
  auto tier = SessionPersistence::Create(po, &seen).value();
  auto snapshot = [](const std::string& id, int64_t frames) {
    SessionSnapshot s;
    s.session_id = id;
    s.previous_timestamp_us = frames;
    s.frame_index = frames - 1;
    s.frames_processed = frames;
    s.bev = torch::zeros({kCells, kDims});
    return s;
  };
  auto frames_stored = [&](const std::string& id) {
    const DecodedSnapshot d = DecodeSnapshot(*redis.Value(SessionPersistence::KeyOf("", id)),
                                             {"", id, "m", kCells, kDims});
    return d.snapshot.has_value() ? d.snapshot->frames_processed : -1;
  };
  redis.BlockSets();
  tier->Save(snapshot("a", 1));
  redis.WaitForBlockedSet();  // the writer holds "a"; the queue is empty
  tier->Save(snapshot("b", 1));
  tier->Save(snapshot("c", 1));
  tier->Save(snapshot("d", 1));  // the queue holds two: dropped
  tier->Save(snapshot("b", 7));  // replaces the queued "b"
  EXPECT_EQ(seen.saves(StateSaveOutcome::kDropped), 1);
  redis.UnblockSets();
  const StateSaveReport report = tier->SaveAll({}, absl::InfiniteFuture());
  EXPECT_EQ(report.unsaved, 0);
  EXPECT_EQ(seen.saves(StateSaveOutcome::kSaved), 3);
  EXPECT_EQ(frames_stored("a"), 1);
  EXPECT_EQ(frames_stored("b"), 7);
  EXPECT_EQ(frames_stored("c"), 1);
  EXPECT_FALSE(redis.Value(SessionPersistence::KeyOf("", "d")).has_value());
}

// Many threads submit frames of sessions that are stored, missing or corrupt, while the replica
// drains: every accepted frame gets exactly one answer, after its decoded verdict, and the drain
// waits for the frames being looked up (run under TSan and ASan by tools/sanitize.sh).
TEST(SessionPersistenceTest, ConcurrentLookupsAndADrainAnswerEveryAcceptedFrameOnce) {
  MemoryStateStore redis;
  CountingObserver seen;
  constexpr int kThreads = 6;
  constexpr int kPerThread = 12;
  {
    Replica a(redis, &seen, 0, "model-1", kThreads);
    for (int t = 0; t < kThreads; t += 2) RunScene(a, "stored-" + std::to_string(t), 1);
    a.Drain();
  }
  redis.Put(SessionPersistence::KeyOf("", "corrupt-1"), "junk");
  Replica b(redis, &seen, 1, "model-1", kThreads);
  std::atomic<int> accepted{0}, answers{0}, decoded_before{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&, t] {
      const std::string session =
          t % 2 == 0 ? "stored-" + std::to_string(t) : t == 1 ? "corrupt-1" : "missing-" + std::to_string(t);
      for (int i = 1; i <= kPerThread; ++i) {
        auto decoded = std::make_shared<std::atomic<bool>>(false);
        const absl::Status submitted = b.batcher->Submit(
            Continuing(session, i),
            [&, decoded](absl::StatusOr<FrameResult>) {
              decoded_before += decoded->load() ? 1 : 0;
              ++answers;
            },
            [decoded] { decoded->store(true); });
        if (submitted.ok()) ++accepted;
      }
    });
  }
  std::thread drain([&] { b.batcher->Drain(absl::InfiniteFuture()); });
  for (std::thread& t : threads) t.join();
  drain.join();
  EXPECT_EQ(answers.load(), accepted.load());
  EXPECT_EQ(decoded_before.load(), accepted.load());
  EXPECT_EQ(b.batcher->queued_frames(), 0);
}

TEST(SessionPersistenceTest, AFrameBeingLookedUpCountsInItsTenantsQueue) {
  MemoryStateStore redis;
  CountingObserver seen;
  TenantQuotas quotas;
  quotas.defaults.max_queued_frames = 1;
  Replica b(redis, &seen, 0, "model-1", 4, quotas);
  redis.BlockGets();
  absl::Notification answered;
  ASSERT_TRUE(b.batcher->Submit(Continuing("moved", 3, "fleet"),
                                [&](absl::StatusOr<FrameResult>) { answered.Notify(); })
                  .ok());
  redis.WaitForBlockedGet();
  EXPECT_EQ(b.batcher->queued_frames(), 1);
  FrameRequest other = TestFrame("other", 1'000'000, true);
  other.tenant = "fleet";
  EXPECT_EQ(b.batcher->Submit(other, [](absl::StatusOr<FrameResult>) {}).code(),
            absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(seen.rejected(RejectReason::kTenantQueueFull), 1);
  redis.UnblockGets();
  answered.WaitForNotification();
  EXPECT_EQ(b.batcher->queued_frames(), 0);
  // Its place is free again.
  EXPECT_TRUE(b.Run(std::move(other)).ok());
}

TEST(SessionPersistenceTest, CreateValidatesOptions) {
  SessionPersistenceOptions po;
  EXPECT_EQ(SessionPersistence::Create(po).status().message(), "session state tier: a backend is required");
  MemoryStateStore redis;
  po.backend = redis.Factory();
  po.model_fingerprint = "m";
  po.cells = kCells;
  po.embed_dims = kDims;
  po.sync_every_frames = -1;
  EXPECT_EQ(SessionPersistence::Create(po).status().message(),
            "session_state_sync_every must be non-negative; was -1");
}

TEST(SessionPersistenceTest, KeysCannotCollideAcrossTenants) {
  EXPECT_NE(SessionPersistence::KeyOf("a:b", "c"), SessionPersistence::KeyOf("a", "b:c"));
  EXPECT_EQ(SessionPersistence::KeyOf("fleet", "s1"), "mambabev:session:5:fleet:s1");
}

}  // namespace
}  // namespace mambabev::server
