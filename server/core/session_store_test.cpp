#include "server/core/session_store.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "server/core/testing/test_frames.h"

namespace mambabev::server {
namespace {

using testing::TestFrame;

constexpr int64_t kCells = 4;
constexpr int64_t kDims = 2;
constexpr int kQueue = 4;

SessionStoreOptions SmallOptions() {
  SessionStoreOptions o;
  o.bev_elements = kCells * kDims;
  o.reap_interval_us = 0;
  o.idle_ttl_us = 10'000'000;
  return o;
}

// Everything Describe reports that a rejected frame must not change.
std::string Snapshot(const SessionStore& store, const std::string& tenant, const std::string& id) {
  absl::StatusOr<SessionInfo> i = store.Describe(tenant, id);
  if (!i.ok()) return std::string(i.status().message());
  return absl::StrCat(i->frames_processed, "/", i->frame_index, "/", i->last_timestamp_us, "/",
                      i->last_admitted_timestamp_us, "/", i->state_bytes, "/", i->queued_frames, "/",
                      i->has_history, "/", absl::FormatTime(i->last_active));
}

std::string CountersSnapshot(const SessionStore& store) {
  const SessionCounters c = store.counters();
  std::string s = absl::StrCat(c.sessions_created, "/", c.live_sessions, "/", c.state_bytes);
  for (const auto& [reason, n] : c.sessions_ended) absl::StrAppend(&s, "/", ToString(reason), n);
  for (const auto& [reason, n] : c.history_resets) absl::StrAppend(&s, "/", ToString(reason), n);
  return s;
}

class SessionStoreTest : public ::testing::Test {
 protected:
  void Make(const SessionStoreOptions& options) {
    store_ = SessionStore::Create(options, &clock_).value();
  }

  // Admits, steps and commits one frame whose new BEV map is all `value`.
  SessionStep RunFrame(const FrameRequest& frame, float value) {
    SessionHandle h = store_->Admit(frame, kQueue).value();
    SessionStep step = store_->BeginStep(h, frame).value();
    FrameResult r;
    r.session_id = frame.session_id;
    r.frame_index = step.frame_index;
    store_->CommitStep(h, frame, step, torch::full({kCells, kDims}, value), r);
    return step;
  }

  FakeClock clock_;
  std::unique_ptr<SessionStore> store_;
};

TEST_F(SessionStoreTest, CreateValidatesOptions) {
  SessionStoreOptions o = SmallOptions();
  o.max_sessions = 0;
  EXPECT_EQ(SessionStore::Create(o).status().message(), "max_sessions must be positive; was 0");
  o = SmallOptions();
  o.max_state_bytes = 31;  // one session needs 4 * 2 * 4 = 32 bytes
  EXPECT_EQ(SessionStore::Create(o).status().message(),
            "max_state_bytes must hold at least one session's state (32 bytes); was 31");
  o = SmallOptions();
  o.max_history_jump_m = 0.0;
  EXPECT_EQ(SessionStore::Create(o).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(SessionStoreTest, UnknownSessionWithoutStartIsFailedPreconditionAndCreatesNothing) {
  Make(SmallOptions());
  RejectReason reason = RejectReason::kUnavailable;
  const absl::Status s = store_->Admit(TestFrame("s", 1000, false), kQueue, &reason).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(s.message().find("start_of_scene=true"), std::string::npos) << s.message();
  EXPECT_EQ(reason, RejectReason::kUnknownSession);
  EXPECT_TRUE(store_->List("").empty());
  EXPECT_EQ(store_->counters().sessions_created, 0);
}

TEST_F(SessionStoreTest, SecondFrameUsesHistoryAndServerDerivedMotion) {
  Make(SmallOptions());
  FrameRequest f0 = TestFrame("s", 1'000'000, true);
  const SessionStep s0 = RunFrame(f0, 3.0f);
  EXPECT_FALSE(s0.use_history);
  EXPECT_EQ(s0.frame_index, 0);
  EXPECT_EQ(s0.reset, HistoryResetReason::kNone);

  FrameRequest f1 = TestFrame("s", 1'500'000, false);
  f1.ego_pose.rotation = {std::cos(0.05), 0.0, 0.0, std::sin(0.05)};  // yaw 0.1 rad
  SessionHandle h = store_->Admit(f1, kQueue).value();
  const SessionStep s1 = store_->BeginStep(h, f1).value();
  EXPECT_TRUE(s1.use_history);
  EXPECT_EQ(s1.frame_index, 1);
  ASSERT_TRUE(s1.prev_bev.defined());
  EXPECT_TRUE(torch::equal(s1.prev_bev, torch::full({kCells, kDims}, 3.0f)));
  const Mat4 expected = CurrentToPrevious(f0.ego_pose, f1.ego_pose);
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) EXPECT_DOUBLE_EQ(s1.cur_to_prev[i][j], expected[i][j]);
  const auto can = CanBusVector(f1.ego_pose, &f0.ego_pose, CanSignals{});
  EXPECT_EQ(s1.can_bus, can);
  EXPECT_NEAR(s1.can_bus[0], 0.5, 1e-6);                   // 0.5 m forward in the previous frame
  EXPECT_NEAR(s1.can_bus[17], 0.1 * 180.0 / M_PI, 1e-3);   // yaw change in degrees
}

TEST_F(SessionStoreTest, HistoryResetsOnStartGapAndJumpAndCounts) {
  SessionStoreOptions o = SmallOptions();
  o.max_history_gap_us = 1'000'000;
  o.max_history_jump_m = 5.0;
  Make(o);
  RunFrame(TestFrame("s", 1'000'000, true), 1.0f);
  // Gap 1.5 s > 1 s.
  SessionStep gap = RunFrame(TestFrame("s", 2'500'000, false), 1.0f);
  EXPECT_EQ(gap.reset, HistoryResetReason::kTimeGap);
  EXPECT_FALSE(gap.use_history);
  EXPECT_FALSE(gap.prev_bev.defined());
  EXPECT_EQ(gap.frame_index, 1);  // the scene goes on; only the history is dropped
  EXPECT_EQ(gap.can_bus[0], 0.0f);
  EXPECT_EQ(gap.cur_to_prev, Identity4());
  // Jump: 0.5 s later but 10 m away.
  FrameRequest jump = TestFrame("s", 3'000'000, false);
  jump.ego_pose.translation = {12.5, 0.0, 0.0};
  SessionStep j = RunFrame(jump, 1.0f);
  EXPECT_EQ(j.reset, HistoryResetReason::kEgoJump);
  EXPECT_FALSE(j.use_history);
  // Within limits: history used.
  FrameRequest ok = TestFrame("s", 3'500'000, false);
  ok.ego_pose.translation = {13.0, 0.0, 0.0};
  EXPECT_TRUE(RunFrame(ok, 1.0f).use_history);
  // A new start flag on a live session: scene restart, index 0, at an earlier timestamp too.
  SessionStep start = RunFrame(TestFrame("s", 100, true), 1.0f);
  EXPECT_EQ(start.reset, HistoryResetReason::kStartOfScene);
  EXPECT_EQ(start.frame_index, 0);
  EXPECT_FALSE(start.use_history);

  const SessionCounters c = store_->counters();
  EXPECT_EQ(c.history_resets.at(HistoryResetReason::kTimeGap), 1);
  EXPECT_EQ(c.history_resets.at(HistoryResetReason::kEgoJump), 1);
  EXPECT_EQ(c.history_resets.at(HistoryResetReason::kStartOfScene), 1);
  EXPECT_EQ(c.sessions_ended.at(SessionEndReason::kSceneRestart), 1);
  const SessionInfo info = store_->Describe("", "s").value();
  EXPECT_EQ(info.frames_processed, 5);
  EXPECT_EQ(info.scene_start_timestamp_us, 100);
}

TEST_F(SessionStoreTest, NonIncreasingTimestampIsOutOfRangeAndChangesNothing) {
  Make(SmallOptions());
  RunFrame(TestFrame("s", 2000, true), 1.0f);
  const std::string before = Snapshot(*store_, "", "s");
  const std::string counters_before = CountersSnapshot(*store_);
  clock_.Advance(absl::Seconds(1));
  for (int64_t ts : {2000, 1999}) {
    RejectReason reason = RejectReason::kUnavailable;
    const absl::Status s = store_->Admit(TestFrame("s", ts, false), kQueue, &reason).status();
    EXPECT_EQ(s.code(), absl::StatusCode::kOutOfRange);
    EXPECT_EQ(s.message(), absl::StrCat("timestamp_us: must be after the session's previous frame "
                                        "(2000); was ", ts));
    EXPECT_EQ(reason, RejectReason::kStaleTimestamp);
  }
  EXPECT_EQ(Snapshot(*store_, "", "s"), before);
  EXPECT_EQ(CountersSnapshot(*store_), counters_before);
  EXPECT_TRUE(RunFrame(TestFrame("s", 2001, false), 1.0f).use_history);
}

// Frames admitted back to back: f1 (will run), f2 (its images do not decode: retracted), then f2
// sent again with the same timestamp is admitted; f2's retraction does not let f1's timestamp
// repeat; and a retracted frame still counts against the session's queue until it is aborted.
TEST_F(SessionStoreTest, ARetractedFrameIsAsIfNeverSentButStillQueued) {
  Make(SmallOptions());
  RunFrame(TestFrame("s", 1000, true), 1.0f);
  const FrameRequest f1 = TestFrame("s", 2000, false);
  const FrameRequest f2 = TestFrame("s", 3000, false);
  SessionHandle h1 = store_->Admit(f1, kQueue).value();
  SessionHandle h2 = store_->Admit(f2, kQueue).value();
  EXPECT_EQ(store_->Admit(f2, kQueue).status().code(), absl::StatusCode::kOutOfRange);
  store_->Retract(h2, 3000);
  EXPECT_EQ(store_->Describe("", "s")->last_admitted_timestamp_us, 2000);
  EXPECT_EQ(store_->Admit(f1, kQueue).status().code(), absl::StatusCode::kOutOfRange);
  SessionHandle again = store_->Admit(f2, kQueue).value();
  EXPECT_EQ(store_->Describe("", "s")->queued_frames, 3);
  EXPECT_EQ(store_->Describe("", "s")->last_admitted_timestamp_us, 3000);
  // In admission order: f1 commits, the refused f2 aborts, the resent f2 commits.
  SessionStep step = store_->BeginStep(h1, f1).value();
  store_->CommitStep(h1, f1, step, torch::full({kCells, kDims}, 2.0f), FrameResult());
  store_->AbortStep(h2);
  EXPECT_EQ(store_->Describe("", "s")->last_admitted_timestamp_us, 3000);
  step = store_->BeginStep(again, f2).value();
  EXPECT_TRUE(step.use_history);
  EXPECT_EQ(step.frame_index, 2);
  store_->CommitStep(again, f2, step, torch::full({kCells, kDims}, 3.0f), FrameResult());
  const SessionInfo info = store_->Describe("", "s").value();
  EXPECT_EQ(info.queued_frames, 0);
  EXPECT_EQ(info.frames_processed, 3);
  EXPECT_EQ(info.last_admitted_timestamp_us, 3000);
}

// With every admitted frame retracted or aborted, the next frame must only follow the last
// committed one.
TEST_F(SessionStoreTest, RetractingTheOnlyPendingFrameFallsBackToTheLastCommitted) {
  Make(SmallOptions());
  RunFrame(TestFrame("s", 1000, true), 1.0f);
  SessionHandle h = store_->Admit(TestFrame("s", 2000, false), kQueue).value();
  store_->Retract(h, 2000);
  EXPECT_EQ(store_->Describe("", "s")->last_admitted_timestamp_us, 1000);
  EXPECT_TRUE(store_->Admit(TestFrame("s", 1500, false), kQueue).ok());
}

TEST_F(SessionStoreTest, SessionQueueBoundIsResourceExhaustedAndChangesNothing) {
  Make(SmallOptions());
  SessionHandle h = store_->Admit(TestFrame("s", 1, true), 2).value();
  ASSERT_TRUE(store_->Admit(TestFrame("s", 2, false), 2).ok());
  const std::string before = Snapshot(*store_, "", "s");
  RejectReason reason = RejectReason::kUnavailable;
  EXPECT_EQ(store_->Admit(TestFrame("s", 3, false), 2, &reason).status().code(),
            absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(reason, RejectReason::kSessionQueueFull);
  EXPECT_EQ(Snapshot(*store_, "", "s"), before);
  store_->AbortStep(h);
  EXPECT_TRUE(store_->Admit(TestFrame("s", 3, false), 2).ok());
}

TEST_F(SessionStoreTest, FullStoreEvictsLeastRecentlyUsedIdleSession) {
  SessionStoreOptions o = SmallOptions();
  o.max_sessions = 2;
  Make(o);
  RunFrame(TestFrame("a", 1, true), 1.0f);
  clock_.Advance(absl::Seconds(1));
  RunFrame(TestFrame("b", 1, true), 1.0f);
  clock_.Advance(absl::Seconds(1));
  RunFrame(TestFrame("a", 2, false), 1.0f);  // a is now the most recent
  clock_.Advance(absl::Seconds(1));
  RunFrame(TestFrame("c", 1, true), 1.0f);
  EXPECT_EQ(store_->Describe("", "b").status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(store_->Describe("", "a").ok());
  EXPECT_TRUE(store_->Describe("", "c").ok());
  EXPECT_EQ(store_->counters().sessions_ended.at(SessionEndReason::kLruEviction), 1);

  // Busy sessions are never evicted: with both holding an unfinished frame, a new one is refused.
  ASSERT_TRUE(store_->Admit(TestFrame("a", 3, false), kQueue).ok());
  ASSERT_TRUE(store_->Admit(TestFrame("c", 2, false), kQueue).ok());
  const std::string a_before = Snapshot(*store_, "", "a");
  const std::string counters_before = CountersSnapshot(*store_);
  RejectReason reason = RejectReason::kUnavailable;
  const absl::Status s = store_->Admit(TestFrame("d", 1, true), kQueue, &reason).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(s.message().find("every session that could make room is busy"), std::string::npos)
      << s.message();
  EXPECT_EQ(reason, RejectReason::kSessionsFull);
  EXPECT_EQ(Snapshot(*store_, "", "a"), a_before);
  EXPECT_EQ(CountersSnapshot(*store_), counters_before);
}

FrameRequest TenantFrame(const std::string& tenant, const std::string& session, int64_t t,
                         bool start) {
  FrameRequest f = TestFrame(session, t, start);
  f.tenant = tenant;
  return f;
}

TEST_F(SessionStoreTest, ATenantAtItsQuotaEvictsOnlyItsOwnIdleSessions) {
  SessionStoreOptions o = SmallOptions();
  o.max_sessions = 8;
  o.quotas.defaults.max_sessions = 2;
  Make(o);
  RunFrame(TenantFrame("quiet", "q1", 1, true), 1.0f);  // the least recently active of all
  clock_.Advance(absl::Seconds(1));
  for (int i = 0; i < 5; ++i) {
    RunFrame(TenantFrame("noisy", absl::StrCat("n", i), 1, true), 1.0f);
    clock_.Advance(absl::Seconds(1));
  }
  // Each of the noisy tenant's new sessions past its two evicted its own oldest.
  EXPECT_EQ(store_->TenantSessions("noisy"), 2);
  EXPECT_EQ(store_->List("noisy").front().session_id, "n3");
  EXPECT_EQ(store_->TenantSessions("quiet"), 1);
  EXPECT_TRUE(store_->Describe("quiet", "q1").ok());
  EXPECT_EQ(store_->counters().sessions_ended.at(SessionEndReason::kLruEviction), 3);
}

TEST_F(SessionStoreTest, ATenantAtItsQuotaWithNothingIdleIsRefusedAndOthersStillStart) {
  SessionStoreOptions o = SmallOptions();
  o.max_sessions = 4;
  o.quotas.defaults.max_sessions = 3;
  o.quotas.overrides["noisy"].max_sessions = 2;
  Make(o);
  EXPECT_EQ(store_->TenantCapacity("noisy"), 2);
  EXPECT_EQ(store_->TenantCapacity("quiet"), 3);
  ASSERT_TRUE(store_->Admit(TenantFrame("noisy", "n0", 1, true), kQueue).ok());
  ASSERT_TRUE(store_->Admit(TenantFrame("noisy", "n1", 1, true), kQueue).ok());
  const std::string counters_before = CountersSnapshot(*store_);
  RejectReason reason = RejectReason::kUnavailable;
  const absl::Status refused =
      store_->Admit(TenantFrame("noisy", "n2", 1, true), kQueue, &reason).status();
  EXPECT_EQ(refused.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(reason, RejectReason::kTenantSessionsFull);
  EXPECT_NE(refused.message().find("tenant \"noisy\" holds its limit of 2 sessions"),
            std::string::npos)
      << refused;
  EXPECT_EQ(CountersSnapshot(*store_), counters_before);
  // The server has room left, and the other tenant gets it.
  EXPECT_TRUE(store_->Admit(TenantFrame("quiet", "q0", 1, true), kQueue).ok());
  EXPECT_TRUE(store_->Admit(TenantFrame("quiet", "q1", 1, true), kQueue).ok());
}

TEST_F(SessionStoreTest, AStateByteQuotaBindsAtWholeSessions) {
  SessionStoreOptions o = SmallOptions();  // 32 bytes a session
  o.quotas.defaults.max_state_bytes = 3 * 32 + 31;
  o.when_full = SessionsFullPolicy::kRefuseNew;
  Make(o);
  EXPECT_EQ(store_->TenantCapacity("t"), 3);
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(store_->Admit(TenantFrame("t", absl::StrCat(i), 1, true), kQueue).ok());
  RejectReason reason = RejectReason::kUnavailable;
  EXPECT_EQ(store_->Admit(TenantFrame("t", "3", 1, true), kQueue, &reason).status().code(),
            absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(reason, RejectReason::kTenantSessionsFull);
  EXPECT_EQ(store_->TenantSessions("t"), 3);
}

TEST_F(SessionStoreTest, AFullServerTakesRoomFromTheTenantWithTwoMoreSessionsOnly) {
  SessionStoreOptions o = SmallOptions();
  o.max_sessions = 3;
  Make(o);
  RunFrame(TenantFrame("big", "b0", 1, true), 1.0f);
  clock_.Advance(absl::Seconds(1));
  RunFrame(TenantFrame("big", "b1", 1, true), 1.0f);
  clock_.Advance(absl::Seconds(1));
  RunFrame(TenantFrame("big", "b2", 1, true), 1.0f);
  clock_.Advance(absl::Seconds(1));
  // "small" holds none; "big" holds three (two more than small will): its oldest makes room.
  RunFrame(TenantFrame("small", "s0", 1, true), 1.0f);
  EXPECT_EQ(store_->Describe("big", "b0").status().code(), absl::StatusCode::kNotFound);
  clock_.Advance(absl::Seconds(1));
  // Now big 2, small 1: small's next session evicts its own (the only one of small's) rather
  // than one of big's, which would leave big with as many as small.
  RunFrame(TenantFrame("small", "s1", 1, true), 1.0f);
  EXPECT_EQ(store_->Describe("small", "s0").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->TenantSessions("big"), 2);
  clock_.Advance(absl::Seconds(1));
  // With small's only session busy, small may not take from big (2 is not two more than 1).
  ASSERT_TRUE(store_->Admit(TenantFrame("small", "s1", 5, false), kQueue).ok());
  RejectReason reason = RejectReason::kUnavailable;
  EXPECT_EQ(store_->Admit(TenantFrame("small", "s2", 1, true), kQueue, &reason).status().code(),
            absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(reason, RejectReason::kSessionsFull);
  // And big, with idle sessions of its own, never evicts small's.
  RunFrame(TenantFrame("big", "b3", 1, true), 1.0f);
  EXPECT_TRUE(store_->Describe("small", "s1").ok());
  EXPECT_EQ(store_->TenantSessions("big"), 2);
}

TEST_F(SessionStoreTest, CreateValidatesQuotas) {
  SessionStoreOptions o = SmallOptions();
  o.quotas.overrides["t"].max_queued_frames = -1;
  EXPECT_EQ(SessionStore::Create(o).status().message(),
            "tenant \"t\": max_queued_frames must be non-negative (0: no per-tenant limit); was -1");
  o = SmallOptions();
  o.quotas.defaults.max_state_bytes = 31;
  EXPECT_EQ(SessionStore::Create(o).status().message(),
            "per-tenant max_state_bytes must hold at least one session's state (32 bytes); was 31");
}

TEST_F(SessionStoreTest, RefuseNewPolicyKeepsExistingSessions) {
  SessionStoreOptions o = SmallOptions();
  o.max_sessions = 1;
  o.when_full = SessionsFullPolicy::kRefuseNew;
  Make(o);
  RunFrame(TestFrame("a", 1, true), 1.0f);
  const std::string before = Snapshot(*store_, "", "a");
  const absl::Status s = store_->Admit(TestFrame("b", 1, true), kQueue).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(s.message().find("new sessions are refused"), std::string::npos) << s.message();
  EXPECT_EQ(Snapshot(*store_, "", "a"), before);
  EXPECT_EQ(store_->counters().sessions_ended.count(SessionEndReason::kLruEviction), 0u);
}

TEST_F(SessionStoreTest, StateBytesBoundAdmitsTwiceAsManyFp16Sessions) {
  for (const bool fp16 : {false, true}) {
    SessionStoreOptions o = SmallOptions();
    o.max_sessions = 100;
    o.bev_elements = 100;          // 400 bytes fp32, 200 bytes fp16
    o.max_state_bytes = 1000;      // 2 fp32 sessions or 5 fp16 sessions
    o.fp16_state = fp16;
    o.when_full = SessionsFullPolicy::kRefuseNew;
    Make(o);
    int admitted = 0;
    while (store_->Admit(TestFrame("s" + std::to_string(admitted), 1, true), kQueue).ok()) ++admitted;
    EXPECT_EQ(admitted, fp16 ? 5 : 2);
    EXPECT_EQ(store_->counters().state_bytes, fp16 ? 1000 : 800);
  }
}

TEST_F(SessionStoreTest, Fp16StateHalvesHeldBytesAndIsRestoredToFloat32) {
  SessionStoreOptions o = SmallOptions();
  o.fp16_state = true;
  Make(o);
  SessionHandle h = store_->Admit(TestFrame("s", 1, true), kQueue).value();
  SessionStep step = store_->BeginStep(h, TestFrame("s", 1, true)).value();
  const torch::Tensor bev = torch::linspace(-2.0, 2.0, kCells * kDims).reshape({kCells, kDims});
  store_->CommitStep(h, TestFrame("s", 1, true), step, bev, FrameResult{});
  EXPECT_EQ(store_->Describe("", "s")->state_bytes, kCells * kDims * 2);
  h = store_->Admit(TestFrame("s", 2, false), kQueue).value();
  step = store_->BeginStep(h, TestFrame("s", 2, false)).value();
  EXPECT_EQ(step.prev_bev.scalar_type(), torch::kFloat);
  EXPECT_TRUE(torch::allclose(step.prev_bev, bev, 1e-3, 1e-3));
}

TEST_F(SessionStoreTest, ReaperEndsIdleSessionsByTheClockButNotBusyOnes) {
  Make(SmallOptions());  // idle_ttl 10 s
  RunFrame(TestFrame("idle", 1, true), 1.0f);
  RunFrame(TestFrame("busy", 1, true), 1.0f);
  ASSERT_TRUE(store_->Admit(TestFrame("busy", 2, false), kQueue).ok());  // unfinished frame
  clock_.Advance(absl::Seconds(9));
  EXPECT_EQ(store_->ReapIdle(), 0);
  clock_.Advance(absl::Seconds(2));
  EXPECT_EQ(store_->ReapIdle(), 1);
  EXPECT_EQ(store_->Describe("", "idle").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->Describe("", "busy")->idle_us, 11'000'000);
  EXPECT_EQ(store_->counters().sessions_ended.at(SessionEndReason::kIdleTtl), 1);
  // The ended session is unknown again: its next frame must restart the scene.
  EXPECT_EQ(store_->Admit(TestFrame("idle", 2, false), kQueue).status().code(),
            absl::StatusCode::kFailedPrecondition);
}

TEST_F(SessionStoreTest, TenantsNeverSeeEachOthersSessions) {
  Make(SmallOptions());
  FrameRequest a = TestFrame("s", 1, true);
  a.tenant = "alpha";
  RunFrame(a, 1.0f);
  const std::string before = Snapshot(*store_, "alpha", "s");
  EXPECT_EQ(store_->Describe("beta", "s").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->GetLatest("beta", "s").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->End("beta", "s").code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(store_->List("beta").empty());
  FrameRequest b = TestFrame("s", 2, false);
  b.tenant = "beta";
  EXPECT_EQ(store_->Admit(b, kQueue).status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(Snapshot(*store_, "alpha", "s"), before);
  ASSERT_EQ(store_->List("alpha").size(), 1u);
  EXPECT_EQ(store_->List("alpha")[0].session_id, "s");
}

TEST_F(SessionStoreTest, EndAbortsQueuedFramesAndGetLatestFollowsResults) {
  Make(SmallOptions());
  SessionHandle h = store_->Admit(TestFrame("s", 1, true), kQueue).value();
  EXPECT_EQ(store_->GetLatest("", "s").status().code(), absl::StatusCode::kFailedPrecondition);
  SessionStep step = store_->BeginStep(h, TestFrame("s", 1, true)).value();
  FrameResult r;
  r.session_id = "s";
  r.timestamp_us = 1;
  store_->CommitStep(h, TestFrame("s", 1, true), step, torch::ones({kCells, kDims}), r);
  EXPECT_EQ(store_->GetLatest("", "s").value()->timestamp_us, 1);

  SessionHandle queued = store_->Admit(TestFrame("s", 2, false), kQueue).value();
  ASSERT_TRUE(store_->End("", "s").ok());
  EXPECT_EQ(store_->BeginStep(queued, TestFrame("s", 2, false)).status().code(),
            absl::StatusCode::kAborted);
  store_->AbortStep(queued);
  EXPECT_EQ(store_->counters().sessions_ended.at(SessionEndReason::kEndedByClient), 1);
  EXPECT_EQ(store_->counters().live_sessions, 0);
}

TEST_F(SessionStoreTest, FramesFasterThanTheRateLimitAreRefusedAndChangeNothing) {
  SessionStoreOptions o = SmallOptions();
  o.max_frames_per_second = 2.0;  // a burst of two, then one per 0.5 s of clock time
  Make(o);
  RunFrame(TestFrame("s", 1'000'000, true), 1.0f);
  RunFrame(TestFrame("s", 1'100'000, false), 1.0f);
  const std::string before = Snapshot(*store_, "", "s");
  RejectReason reason = RejectReason::kUnavailable;
  const absl::Status refused =
      store_->Admit(TestFrame("s", 1'200'000, false), kQueue, &reason).status();
  EXPECT_EQ(refused.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(refused.message().find("max_session_fps"), std::string::npos) << refused;
  EXPECT_EQ(reason, RejectReason::kRateLimited);
  EXPECT_EQ(Snapshot(*store_, "", "s"), before);
  // Other sessions have their own budget.
  EXPECT_TRUE(store_->Admit(TestFrame("other", 1'000'000, true), kQueue).ok());

  clock_.Advance(absl::Milliseconds(499));
  EXPECT_FALSE(store_->Admit(TestFrame("s", 1'200'000, false), kQueue).ok());
  clock_.Advance(absl::Milliseconds(1));
  EXPECT_TRUE(store_->Admit(TestFrame("s", 1'200'000, false), kQueue).ok());
  EXPECT_FALSE(store_->Admit(TestFrame("s", 1'300'000, false), kQueue).ok());
  // A long pause refills the bucket to its burst, not beyond.
  clock_.Advance(absl::Seconds(60));
  EXPECT_TRUE(store_->Admit(TestFrame("s", 1'300'000, false), kQueue).ok());
  EXPECT_TRUE(store_->Admit(TestFrame("s", 1'400'000, false), kQueue).ok());
  EXPECT_FALSE(store_->Admit(TestFrame("s", 1'500'000, false), kQueue).ok());
}

TEST_F(SessionStoreTest, ZeroFrameRateMeansNoLimitAndNegativeIsInvalid) {
  SessionStoreOptions o = SmallOptions();
  o.max_frames_per_second = -1.0;
  EXPECT_EQ(SessionStore::Create(o).status().code(), absl::StatusCode::kInvalidArgument);
  o.max_frames_per_second = 0.0;
  Make(o);
  RunFrame(TestFrame("s", 1'000'000, true), 1.0f);
  for (int i = 1; i <= 200; ++i) RunFrame(TestFrame("s", 1'000'000 + i * 1000, false), 1.0f);
  EXPECT_EQ(store_->Describe("", "s")->frames_processed, 201);
}

}  // namespace
}  // namespace mambabev::server
