#include "server/core/batcher.h"

#include <gtest/gtest.h>

#include <atomic>
#include <map>
#include <set>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/synchronization/notification.h"
#include "server/core/testing/fake_model.h"
#include "server/core/testing/test_frames.h"

namespace mambabev::server {
namespace {

using testing::TestFrame;

// Every callback, in call order.
class ResultLog {
 public:
  struct Entry {
    std::string session;
    absl::StatusOr<FrameResult> result;
    absl::Time called;  // real time
  };

  Batcher::Callback For(const std::string& session) {
    return [this, session](absl::StatusOr<FrameResult> r) {
      absl::MutexLock lock(&mu_);
      entries_.push_back({session, std::move(r), absl::Now()});
    };
  }
  void WaitFor(size_t n) {
    absl::MutexLock lock(&mu_);
    auto done = [this, n]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return entries_.size() >= n; };
    mu_.Await(absl::Condition(&done));
  }
  // Whether n callbacks arrived within `timeout`.
  bool WaitFor(size_t n, absl::Duration timeout) {
    absl::MutexLock lock(&mu_);
    auto done = [this, n]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return entries_.size() >= n; };
    return mu_.AwaitWithTimeout(absl::Condition(&done), timeout);
  }
  std::vector<Entry> entries() const {
    absl::MutexLock lock(&mu_);
    return entries_;
  }

 private:
  mutable absl::Mutex mu_;
  std::vector<Entry> entries_ ABSL_GUARDED_BY(mu_);
};

class RecordingObserver : public ServerObserver {
 public:
  void OnPreprocessed(const absl::Status& status, int64_t preprocess_us) override {
    absl::MutexLock lock(&mu_);
    ++preprocessed_;
  }
  void OnRejected(RejectReason reason) override {
    absl::MutexLock lock(&mu_);
    rejected_.push_back(reason);
  }
  void OnBatch(int batch_size, int64_t inference_us) override {
    absl::MutexLock lock(&mu_);
    batch_sizes_.push_back(batch_size);
  }
  void OnFrameFinished(const absl::Status& status, const StageTimings& timings) override {
    absl::MutexLock lock(&mu_);
    ++finished_[status.code()];
  }
  void OnModelFailure(const absl::Status& status, bool worker_broken) override {
    absl::MutexLock lock(&mu_);
    model_failures_.push_back(worker_broken);
  }
  void OnFrameAdmitted(const FrameRequest& frame) override {
    absl::MutexLock lock(&mu_);
    admitted_.push_back(absl::StrCat(frame.session_id, "@", frame.timestamp_us, ":",
                                     frame.cameras.size(), " cameras"));
  }
  // "<session>@<timestamp_us>:<n> cameras" per OnFrameAdmitted, in call order.
  std::vector<std::string> admitted() const {
    absl::MutexLock lock(&mu_);
    return admitted_;
  }
  std::vector<bool> model_failures() const {
    absl::MutexLock lock(&mu_);
    return model_failures_;
  }
  void WaitForPreprocessed(int n) {
    absl::MutexLock lock(&mu_);
    auto done = [this, n]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return preprocessed_ >= n; };
    mu_.Await(absl::Condition(&done));
  }
  std::vector<RejectReason> rejected() const {
    absl::MutexLock lock(&mu_);
    return rejected_;
  }
  std::vector<int> batch_sizes() const {
    absl::MutexLock lock(&mu_);
    return batch_sizes_;
  }
  std::map<absl::StatusCode, int> finished() const {
    absl::MutexLock lock(&mu_);
    return finished_;
  }

 private:
  mutable absl::Mutex mu_;
  int preprocessed_ ABSL_GUARDED_BY(mu_) = 0;
  std::vector<RejectReason> rejected_ ABSL_GUARDED_BY(mu_);
  std::vector<int> batch_sizes_ ABSL_GUARDED_BY(mu_);
  std::map<absl::StatusCode, int> finished_ ABSL_GUARDED_BY(mu_);
  std::vector<bool> model_failures_ ABSL_GUARDED_BY(mu_);
  std::vector<std::string> admitted_ ABSL_GUARDED_BY(mu_);
};

BatcherOptions Options(int max_batch, int64_t delay_us, int max_queued = 64, int per_session = 8) {
  BatcherOptions o;
  o.max_batch_size = max_batch;
  o.max_queue_delay_us = delay_us;
  o.max_queued_frames = max_queued;
  o.max_queued_frames_per_session = per_session;
  o.preprocess_threads = 2;
  return o;
}

// A frame whose camera 0 is a JPEG with a valid 8x4 frame header but no tables or scan: it
// passes validation and fails decoding.
FrameRequest UndecodableFrame(const std::string& session, int64_t timestamp_us) {
  FrameRequest frame = TestFrame(session, timestamp_us, false);
  frame.cameras[0].encoding = ImageEncoding::kJpeg;
  frame.cameras[0].data = std::string("\xFF\xD8\xFF\xC0\x00\x11\x08\x00\x04\x00\x08\x03"
                                      "\x01\x11\x00\x02\x11\x00\x03\x11\x00\xFF\xD9", 23);
  frame.cameras[0].width = frame.cameras[0].height = 0;
  return frame;
}

class BatcherTest : public ::testing::Test {
 protected:
  void Make(const BatcherOptions& options, int fail_on_step = 0, int fail_steps = 1,
            const TenantQuotas& quotas = {}) {
    SessionStoreOptions so;
    so.bev_elements = 4 * 2;
    so.reap_interval_us = 0;
    so.max_sessions = 64;
    so.quotas = quotas;
    store_ = SessionStore::Create(so).value();
    auto model = std::make_unique<FakeModel>(FakeModelOptions{4, 2, fail_on_step, fail_steps});
    model_ = model.get();
    batcher_ = Batcher::Create(options, FrameValidator::Create(testing::TestValidatorOptions()).value(),
                               Preprocessor::Create(testing::TestPreprocessorOptions()).value(),
                               std::move(model), store_.get(), &observer_)
                   .value();
  }

  absl::Status Submit(const FrameRequest& frame) {
    return batcher_->Submit(frame, log_.For(frame.session_id));
  }

  ResultLog log_;
  RecordingObserver observer_;
  std::unique_ptr<SessionStore> store_;
  FakeModel* model_ = nullptr;
  std::unique_ptr<Batcher> batcher_;
};

TEST_F(BatcherTest, CreateValidatesOptions) {
  SessionStoreOptions so;
  so.bev_elements = 8;
  auto store = SessionStore::Create(so).value();
  BatcherOptions o = Options(0, 0);
  EXPECT_EQ(Batcher::Create(o, FrameValidator::Create(testing::TestValidatorOptions()).value(),
                            Preprocessor::Create(testing::TestPreprocessorOptions()).value(),
                            std::make_unique<FakeModel>(FakeModelOptions{}), store.get())
                .status()
                .message(),
            "max_batch_size must be positive; was 0");
}

TEST_F(BatcherTest, SessionsStayInOrderAndNeverShareABatchUnderConcurrency) {
  constexpr int kSessions = 8;
  constexpr int kFrames = 6;
  Make(Options(4, 500, 64, kFrames));
  std::vector<std::thread> clients;
  for (int s = 0; s < kSessions; ++s) {
    clients.emplace_back([this, s] {
      for (int f = 0; f < kFrames; ++f) {
        const FrameRequest frame = TestFrame("s" + std::to_string(s), 1'000'000 + f * 100'000, f == 0);
        EXPECT_TRUE(Submit(frame).ok());
      }
    });
  }
  for (std::thread& t : clients) t.join();
  log_.WaitFor(kSessions * kFrames);

  std::map<std::string, int64_t> next_index;
  for (const auto& e : log_.entries()) {
    ASSERT_TRUE(e.result.ok()) << e.result.status();
    EXPECT_EQ(e.result->frame_index, next_index[e.session]++) << e.session;
    EXPECT_EQ(e.result->used_history, e.result->frame_index > 0);
  }
  std::map<std::string, int64_t> run_index;
  int frames_run = 0;
  for (const FakeModel::BatchRecord& batch : model_->batches()) {
    EXPECT_LE(batch.size(), 4u);
    std::set<std::string> in_batch;
    for (const auto& [session, index] : batch) {
      EXPECT_TRUE(in_batch.insert(session).second) << "two frames of " << session << " in one batch";
      EXPECT_EQ(index, run_index[session]++) << session << " ran out of order";
      ++frames_run;
    }
  }
  EXPECT_EQ(frames_run, kSessions * kFrames);
  // BEV state carried across all six frames: the fake model adds 1 per frame.
  EXPECT_EQ(store_->Describe("", "s3")->frames_processed, kFrames);
}

TEST_F(BatcherTest, FillsBatchesUpToMaxBatchSizeOldestFirst) {
  Make(Options(3, 0));
  model_->Block();
  ASSERT_TRUE(Submit(TestFrame("s0", 1, true)).ok());
  model_->WaitForCalls(1);  // the worker holds s0's batch
  for (int s = 1; s <= 5; ++s) ASSERT_TRUE(Submit(TestFrame("s" + std::to_string(s), 1, true)).ok());
  observer_.WaitForPreprocessed(6);  // all five are ready before the worker looks again
  model_->Unblock();
  log_.WaitFor(6);
  const auto batches = model_->batches();
  ASSERT_EQ(batches.size(), 3u);
  EXPECT_EQ(batches[0], (FakeModel::BatchRecord{{"s0", 0}}));
  EXPECT_EQ(batches[1], (FakeModel::BatchRecord{{"s1", 0}, {"s2", 0}, {"s3", 0}}));
  EXPECT_EQ(batches[2], (FakeModel::BatchRecord{{"s4", 0}, {"s5", 0}}));
  EXPECT_EQ(observer_.batch_sizes(), (std::vector<int>{1, 3, 2}));
  for (const auto& e : log_.entries()) {
    EXPECT_EQ(e.result->batch_size, e.session == "s0" ? 1 : (e.session <= "s3" ? 3 : 2)) << e.session;
  }
}

// With a queue delay of an hour, a batch runs only when no other live session could add a frame.
TEST_F(BatcherTest, ABatchRunsAtOnceWhenEveryLiveSessionHasAFrameInIt) {
  Make(Options(4, int64_t{3600} * 1'000'000));
  ASSERT_TRUE(Submit(TestFrame("s0", 1, true)).ok());
  ASSERT_TRUE(log_.WaitFor(1, absl::Seconds(60))) << "a lone session waited for the queue delay";
  ASSERT_TRUE(Submit(TestFrame("s1", 1, true)).ok());  // s0 is live: s1's frame waits for it
  observer_.WaitForPreprocessed(2);
  EXPECT_FALSE(log_.WaitFor(2, absl::Milliseconds(200)));
  ASSERT_TRUE(Submit(TestFrame("s0", 2, false)).ok());  // both live sessions: run now
  ASSERT_TRUE(log_.WaitFor(3, absl::Seconds(60)));
  const auto batches = model_->batches();
  ASSERT_EQ(batches.size(), 2u);
  EXPECT_EQ(batches[0], (FakeModel::BatchRecord{{"s0", 0}}));
  EXPECT_EQ(batches[1], (FakeModel::BatchRecord{{"s1", 0}, {"s0", 1}}));
}

// Two ready frames, three live sessions, max_batch_size 4: no frame can complete the batch, so
// the worker runs the two together once max_queue_delay_us has passed since the earlier became
// ready, and not before. The delay is a real-time wait (clock.h), so the test bounds real time
// from below: a frame becomes ready after it is submitted, hence a batch that waited the delay
// finishes at least that long after the submission, however late any thread runs.
TEST_F(BatcherTest, APartialBatchRunsOnceTheQueueDelayHasPassed) {
  constexpr int64_t kDelayUs = 200'000;
  Make(Options(4, kDelayUs));
  model_->Block();
  ASSERT_TRUE(Submit(TestFrame("s0", 1, true)).ok());  // a lone session: runs at once
  model_->WaitForCalls(1);                              // and holds the worker
  const absl::Time submitted = absl::Now();
  ASSERT_TRUE(Submit(TestFrame("s1", 1, true)).ok());
  ASSERT_TRUE(Submit(TestFrame("s2", 1, true)).ok());
  observer_.WaitForPreprocessed(3);  // both ready while s0 still runs
  model_->Unblock();
  ASSERT_TRUE(log_.WaitFor(3, absl::Seconds(60))) << "the partial batch never ran";
  const auto entries = log_.entries();
  ASSERT_EQ(entries.size(), 3u);
  for (size_t i = 1; i < 3; ++i) {
    ASSERT_TRUE(entries[i].result.ok()) << entries[i].session << ": " << entries[i].result.status();
    EXPECT_EQ(entries[i].result->batch_size, 2) << entries[i].session;
    EXPECT_GE(entries[i].called - submitted, absl::Microseconds(kDelayUs))
        << entries[i].session << " ran before the queue delay had passed";
  }
  EXPECT_EQ(model_->batches(), (std::vector<FakeModel::BatchRecord>{
                                   {{"s0", 0}}, {{"s1", 0}, {"s2", 0}}}));
  EXPECT_EQ(observer_.batch_sizes(), (std::vector<int>{1, 2}));
}

TEST_F(BatcherTest, QueueBoundsRefuseWithResourceExhaustedAndLoseNoAcceptedFrame) {
  Make(Options(1, 0, /*max_queued=*/3, /*per_session=*/2));
  model_->Block();
  ASSERT_TRUE(Submit(TestFrame("a", 1, true)).ok());
  model_->WaitForCalls(1);                             // a#1 runs; nothing queued
  ASSERT_TRUE(Submit(TestFrame("a", 2, false)).ok());  // a: 2 unfinished
  const absl::Status per_session = Submit(TestFrame("a", 3, false));
  EXPECT_EQ(per_session.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(per_session.message().find("max_queued_frames_per_session"), std::string::npos);
  ASSERT_TRUE(Submit(TestFrame("b", 1, true)).ok());
  ASSERT_TRUE(Submit(TestFrame("c", 1, true)).ok());  // 3 queued: a#2, b, c
  const absl::Status global = Submit(TestFrame("d", 1, true));
  EXPECT_EQ(global.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(global.message().find("max_queued_frames)"), std::string::npos) << global.message();
  EXPECT_EQ(store_->Describe("", "d").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->Describe("", "a")->last_admitted_timestamp_us, 2);
  EXPECT_EQ(observer_.rejected(),
            (std::vector<RejectReason>{RejectReason::kSessionQueueFull, RejectReason::kQueueFull}));
  model_->Unblock();
  log_.WaitFor(4);
  const auto entries = log_.entries();
  ASSERT_EQ(entries.size(), 4u);
  for (const auto& e : entries) EXPECT_TRUE(e.result.ok()) << e.session << ": " << e.result.status();
  EXPECT_EQ(store_->Describe("", "a")->frames_processed, 2);
}

TEST_F(BatcherTest, ATenantAtItsQueueQuotaIsRefusedWhileAnotherTenantsFramesAreAdmitted) {
  TenantQuotas quotas;
  quotas.defaults.max_queued_frames = 4;
  quotas.overrides["noisy"].max_queued_frames = 2;
  Make(Options(1, 0, /*max_queued=*/8), 0, 1, quotas);
  auto frame = [](const std::string& tenant, const std::string& session, int64_t t, bool start) {
    FrameRequest f = TestFrame(session, t, start);
    f.tenant = tenant;
    return f;
  };
  model_->Block();
  ASSERT_TRUE(Submit(frame("noisy", "n0", 1, true)).ok());
  model_->WaitForCalls(1);  // n0 runs: it no longer counts as queued
  ASSERT_TRUE(Submit(frame("noisy", "n1", 1, true)).ok());
  ASSERT_TRUE(Submit(frame("noisy", "n2", 1, true)).ok());
  const absl::Status refused = Submit(frame("noisy", "n3", 1, true));
  EXPECT_EQ(refused.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(refused.message(),
            "tenant \"noisy\" has 2 frames queued (its max_queued_frames quota); retry shortly");
  EXPECT_EQ(store_->Describe("noisy", "n3").status().code(), absl::StatusCode::kNotFound);
  for (int i = 0; i < 4; ++i) {
    ASSERT_TRUE(Submit(frame("quiet", "q" + std::to_string(i), 1, true)).ok()) << i;
  }
  EXPECT_EQ(Submit(frame("quiet", "q4", 1, true)).code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(observer_.rejected(), (std::vector<RejectReason>{RejectReason::kTenantQueueFull,
                                                             RejectReason::kTenantQueueFull}));
  model_->Unblock();
  log_.WaitFor(7);
  for (const auto& e : log_.entries()) EXPECT_TRUE(e.result.ok()) << e.session << ": " << e.result.status();
  // Once its frames ran, the tenant's quota is free again.
  ASSERT_TRUE(Submit(frame("noisy", "n3", 1, true)).ok());
  log_.WaitFor(8);
}

TEST_F(BatcherTest, RefusedFramesTakeNothingAndNameTheirCause) {
  Make(Options(2, 0));
  const absl::Status unknown = Submit(TestFrame("s", 5, false));
  EXPECT_EQ(unknown.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(unknown.message().find("start_of_scene=true"), std::string::npos);
  FrameRequest bad = TestFrame("s", 5, true);
  bad.cameras[0].intrinsics[0] = 0.0;
  const absl::Status invalid = Submit(bad);
  EXPECT_EQ(invalid.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(invalid.message(), "cameras[0].intrinsics: fx must be positive; was 0");
  EXPECT_TRUE(store_->List("").empty());

  ASSERT_TRUE(Submit(TestFrame("s", 5, true)).ok());
  log_.WaitFor(1);
  const std::string before = absl::StrCat(store_->Describe("", "s")->frames_processed, "/",
                                          store_->Describe("", "s")->last_admitted_timestamp_us);
  EXPECT_EQ(Submit(TestFrame("s", 5, false)).code(), absl::StatusCode::kOutOfRange);
  EXPECT_EQ(absl::StrCat(store_->Describe("", "s")->frames_processed, "/",
                         store_->Describe("", "s")->last_admitted_timestamp_us),
            before);
  ASSERT_TRUE(Submit(TestFrame("s", 6, false)).ok());
  log_.WaitFor(2);
  EXPECT_EQ(log_.entries().size(), 2u);  // refused frames never call back
  EXPECT_TRUE(log_.entries()[1].result->used_history);
  EXPECT_EQ(observer_.rejected(),
            (std::vector<RejectReason>{RejectReason::kUnknownSession, RejectReason::kInvalidFrame,
                                       RejectReason::kStaleTimestamp}));
  // Only the frames taken are announced as admitted, once each, with their images.
  const std::string cameras = absl::StrCat(TestFrame("s", 5, true).cameras.size(), " cameras");
  EXPECT_EQ(observer_.admitted(), (std::vector<std::string>{"s@5:" + cameras, "s@6:" + cameras}));
}

TEST_F(BatcherTest, AModelFailureFailsOnlyItsBatch) {
  Make(Options(1, 0), /*fail_on_step=*/2);
  ASSERT_TRUE(Submit(TestFrame("a", 1, true)).ok());
  log_.WaitFor(1);
  ASSERT_TRUE(Submit(TestFrame("b", 1, true)).ok());
  log_.WaitFor(2);
  ASSERT_TRUE(Submit(TestFrame("b", 1, true)).ok());  // the failed frame, sent again
  log_.WaitFor(3);
  ASSERT_TRUE(Submit(TestFrame("a", 2, false)).ok());
  log_.WaitFor(4);
  const auto entries = log_.entries();
  EXPECT_EQ(entries[1].result.status().code(), absl::StatusCode::kInternal);
  EXPECT_TRUE(entries[2].result.ok()) << entries[2].result.status();
  EXPECT_EQ(entries[2].result->frame_index, 0);
  EXPECT_TRUE(entries[3].result.ok());
  EXPECT_TRUE(batcher_->status().ok());
  EXPECT_EQ(observer_.model_failures(), (std::vector<bool>{false}));
}

TEST_F(BatcherTest, ConsecutiveModelFailuresBreakTheWorker) {
  BatcherOptions o = Options(1, 0);
  o.max_consecutive_failures = 2;
  Make(o, /*fail_on_step=*/2, /*fail_steps=*/2);
  ASSERT_TRUE(Submit(TestFrame("a", 1, true)).ok());
  log_.WaitFor(1);
  model_->Block();
  ASSERT_TRUE(Submit(TestFrame("b", 1, true)).ok());
  model_->WaitForCalls(2);
  ASSERT_TRUE(Submit(TestFrame("c", 1, true)).ok());  // fails too: the second in a row
  ASSERT_TRUE(Submit(TestFrame("a", 2, false)).ok());  // queued behind the failing batches
  observer_.WaitForPreprocessed(4);
  model_->Unblock();
  log_.WaitFor(4);
  const auto entries = log_.entries();
  EXPECT_TRUE(entries[0].result.ok());
  EXPECT_EQ(entries[1].session, "b");
  EXPECT_EQ(entries[1].result.status().code(), absl::StatusCode::kInternal);
  EXPECT_NE(entries[1].result.status().message().find("fake model failure on step 2"), std::string::npos);
  EXPECT_EQ(entries[2].session, "c");
  EXPECT_EQ(entries[2].result.status().code(), absl::StatusCode::kInternal);
  EXPECT_EQ(entries[3].result.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(batcher_->status().code(), absl::StatusCode::kInternal);
  EXPECT_EQ(observer_.model_failures(), (std::vector<bool>{false, true}));
  EXPECT_EQ(Submit(TestFrame("a", 3, false)).code(), absl::StatusCode::kUnavailable);
  // Failed frames left the sessions as they were.
  EXPECT_EQ(store_->Describe("", "b")->frames_processed, 0);
  EXPECT_EQ(store_->Describe("", "a")->frames_processed, 1);
  EXPECT_EQ(store_->Describe("", "a")->queued_frames, 0);
}

TEST_F(BatcherTest, CancelledFramesThatHaveNotStartedAreDroppedAndCanBeSentAgain) {
  Make(Options(4, 0));
  model_->Block();
  ASSERT_TRUE(Submit(TestFrame("a", 1, true)).ok());
  model_->WaitForCalls(1);  // frame 1 runs; 2 and 3 wait behind it
  auto cancelled = std::make_shared<std::atomic<bool>>(false);
  for (int64_t t : {2, 3}) {
    FrameRequest f = TestFrame("a", t, false);
    f.cancelled = cancelled;
    ASSERT_TRUE(Submit(f).ok());
  }
  observer_.WaitForPreprocessed(3);
  cancelled->store(true);  // the client went away
  model_->Unblock();
  log_.WaitFor(3);
  const auto entries = log_.entries();
  EXPECT_TRUE(entries[0].result.ok());
  for (int i = 1; i < 3; ++i) {
    EXPECT_EQ(entries[i].result.status().code(), absl::StatusCode::kCancelled)
        << entries[i].result.status();
  }
  EXPECT_EQ(model_->batches().size(), 1u);
  absl::StatusOr<SessionInfo> info = store_->Describe("", "a");
  EXPECT_EQ(info->frames_processed, 1);
  EXPECT_EQ(info->last_admitted_timestamp_us, 1);
  // The dropped frames go again on a new call and continue the scene with history.
  ASSERT_TRUE(Submit(TestFrame("a", 2, false)).ok());
  log_.WaitFor(4);
  ASSERT_TRUE(log_.entries()[3].result.ok()) << log_.entries()[3].result.status();
  EXPECT_EQ(log_.entries()[3].result->frame_index, 1);
  EXPECT_TRUE(log_.entries()[3].result->used_history);
  EXPECT_EQ(observer_.finished().at(absl::StatusCode::kCancelled), 2);
}

TEST_F(BatcherTest, DrainDeliversEveryAcceptedFrameThenRefuses) {
  Make(Options(4, 1'000'000));  // a long batch delay that draining must cut short
  for (int s = 0; s < 3; ++s) {
    for (int f = 0; f < 3; ++f) ASSERT_TRUE(Submit(TestFrame("s" + std::to_string(s), 1 + f, f == 0)).ok());
  }
  EXPECT_TRUE(batcher_->Drain(absl::InfiniteFuture()));
  const auto entries = log_.entries();
  ASSERT_EQ(entries.size(), 9u);
  for (const auto& e : entries) EXPECT_TRUE(e.result.ok()) << e.result.status();
  EXPECT_EQ(Submit(TestFrame("s0", 10, false)).code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(observer_.finished(), (std::map<absl::StatusCode, int>{{absl::StatusCode::kOk, 9}}));
}

TEST_F(BatcherTest, DrainPastItsDeadlineFailsFramesThatHaveNotStarted) {
  Make(Options(4, 60'000'000));
  ASSERT_TRUE(Submit(TestFrame("b", 1, true)).ok());
  log_.WaitFor(1);
  ASSERT_TRUE(Submit(TestFrame("a", 1, true)).ok());  // waits for b's next frame to join it
  observer_.WaitForPreprocessed(2);
  EXPECT_FALSE(batcher_->Drain(absl::InfinitePast()));
  const auto entries = log_.entries();
  ASSERT_EQ(entries.size(), 2u);
  EXPECT_EQ(entries[1].session, "a");
  EXPECT_EQ(entries[1].result.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(store_->Describe("", "a")->queued_frames, 0);
  EXPECT_EQ(model_->batches(), (std::vector<FakeModel::BatchRecord>{{{"b", 0}}}));
}

TEST_F(BatcherTest, UndecodableImageFailsThroughItsCallbackInOrderAndLeavesTheStateAlone) {
  Make(Options(2, 0));
  const FrameRequest broken = UndecodableFrame("s", 2);
  ASSERT_TRUE(Submit(TestFrame("s", 1, true)).ok());
  ASSERT_TRUE(Submit(broken).ok());
  ASSERT_TRUE(Submit(TestFrame("s", 3, false)).ok());
  log_.WaitFor(3);
  const auto entries = log_.entries();
  EXPECT_EQ(entries[0].result->frame_index, 0);
  EXPECT_EQ(entries[1].result.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(entries[1].result.status().message().rfind("cameras[0].data: ", 0), 0u)
      << entries[1].result.status().message();
  EXPECT_EQ(entries[2].result->frame_index, 1);
  EXPECT_TRUE(entries[2].result->used_history);
}

// The `decoded` callback comes once per accepted frame, before `done`; once it has come for a
// frame whose images are refused, the same timestamp is admitted again while the frames before
// it are still waiting (the worker is held), and the session goes on as if it were never sent.
TEST_F(BatcherTest, DecodedComesBeforeDoneAndARefusedImageIsRetractedAtOnce) {
  Make(Options(2, 0));
  const FrameRequest broken = UndecodableFrame("s", 3);
  model_->Block();
  absl::Notification broken_decoded;
  std::atomic<bool> done_before_decoded{false};
  ASSERT_TRUE(Submit(TestFrame("s", 1, true)).ok());
  ASSERT_TRUE(Submit(TestFrame("s", 2, false)).ok());
  auto done = [&](absl::StatusOr<FrameResult> r) {
    if (!broken_decoded.HasBeenNotified()) done_before_decoded.store(true);
    log_.For("s")(std::move(r));
  };
  ASSERT_TRUE(batcher_->Submit(broken, done, [&] { broken_decoded.Notify(); }).ok());
  broken_decoded.WaitForNotification();
  // Frames 1 and 2 have not finished: the worker is held.
  EXPECT_TRUE(log_.entries().empty());
  ASSERT_TRUE(Submit(TestFrame("s", 3, false)).ok());
  model_->Unblock();
  log_.WaitFor(4);
  const auto entries = log_.entries();
  EXPECT_FALSE(done_before_decoded.load());
  EXPECT_EQ(entries[1].result->frame_index, 1);
  EXPECT_EQ(entries[2].result.status().code(), absl::StatusCode::kInvalidArgument);
  ASSERT_TRUE(entries[3].result.ok()) << entries[3].result.status();
  EXPECT_EQ(entries[3].result->frame_index, 2);
  EXPECT_TRUE(entries[3].result->used_history);
  EXPECT_EQ(observer_.rejected().size(), 0u);
}

TEST_F(BatcherTest, ResultsCarryDetectionsAttributesGlobalBoxesAndTimings) {
  BatcherOptions options = Options(2, 0);
  options.server_id = "replica-7";
  Make(options);
  FrameRequest f = TestFrame("s", 1, true);
  f.ego_pose.translation = {100.0, 50.0, 0.0};
  f.ego_pose.rotation = {std::sqrt(0.5), 0.0, 0.0, std::sqrt(0.5)};  // yaw +90 degrees
  f.options.want_global = true;
  ASSERT_TRUE(Submit(f).ok());
  FrameRequest g = TestFrame("s", 2, false);
  g.options.score_threshold = 0.5f;
  ASSERT_TRUE(Submit(g).ok());
  log_.WaitFor(2);
  const FrameResult r = log_.entries()[0].result.value();
  EXPECT_EQ(r.server_id, "replica-7");
  ASSERT_EQ(r.detections.size(), 2u);
  const Detection& car = r.detections[0];
  EXPECT_EQ(car.class_name, "car");
  EXPECT_FLOAT_EQ(car.score, 0.9f);
  EXPECT_EQ(car.attribute, "vehicle.moving");  // speed 5 m/s
  EXPECT_EQ(r.detections[1].class_name, "pedestrian");
  EXPECT_EQ(r.detections[1].attribute, "pedestrian.standing");  // 0.1 m/s
  ASSERT_TRUE(car.global.has_value());
  // Ego box at (0, 0, 0.5) (frame index 0, no history) -> global (100, 50, 0.5); v (3, 4) -> (-4, 3).
  EXPECT_NEAR(car.global->center[0], 100.0, 1e-9);
  EXPECT_NEAR(car.global->center[1], 50.0, 1e-9);
  EXPECT_NEAR(car.global->velocity[0], -4.0, 1e-9);
  EXPECT_NEAR(car.global->velocity[1], 3.0, 1e-9);
  EXPECT_NEAR(car.global->yaw, 0.25 + M_PI / 2, 1e-9);
  EXPECT_EQ(r.batch_size, 1);
  EXPECT_GE(r.timings.total_us + 3, r.timings.queue_us + r.timings.preprocess_us + r.timings.inference_us);
  const FrameResult second = log_.entries()[1].result.value();
  ASSERT_EQ(second.detections.size(), 1u);  // the 0.2 pedestrian is under the threshold
  EXPECT_FALSE(second.detections[0].global.has_value());
  EXPECT_EQ(store_->GetLatest("", "s").value()->frame_index, 1);
}

}  // namespace
}  // namespace mambabev::server
