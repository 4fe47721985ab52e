// What the batcher tells operators: a log line for every failed model call (its batch size and
// error, never a session id) and one when the worker breaks; and Drain's report of what the
// drain finished and what it answered UNAVAILABLE.
#include <gtest/gtest.h>

#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/synchronization/mutex.h"
#include "server/core/batcher.h"
#include "server/core/testing/fake_model.h"
#include "server/core/testing/log_capture.h"
#include "server/core/testing/test_frames.h"

namespace mambabev::server {
namespace {

using testing::LogCapture;
using testing::TestFrame;

constexpr char kSession[] = "tenant-secret-session-7f3a";

// Counts callbacks; waits for a number of them.
class Answers {
 public:
  Batcher::Callback Callback() {
    return [this](absl::StatusOr<FrameResult> r) {
      absl::MutexLock lock(&mu_);
      codes_.push_back(r.status().code());
    };
  }
  std::vector<absl::StatusCode> WaitFor(size_t n) {
    absl::MutexLock lock(&mu_);
    auto done = [this, n]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return codes_.size() >= n; };
    mu_.Await(absl::Condition(&done));
    return codes_;
  }

 private:
  absl::Mutex mu_;
  std::vector<absl::StatusCode> codes_ ABSL_GUARDED_BY(mu_);
};

class BatcherLogTest : public ::testing::Test {
 protected:
  void Make(const BatcherOptions& options, const FakeModelOptions& model_options) {
    SessionStoreOptions so;
    so.bev_elements = 4 * 2;
    so.reap_interval_us = 0;
    store_ = SessionStore::Create(so).value();
    auto model = std::make_unique<FakeModel>(model_options);
    model_ = model.get();
    batcher_ = Batcher::Create(options, FrameValidator::Create(testing::TestValidatorOptions()).value(),
                               Preprocessor::Create(testing::TestPreprocessorOptions()).value(),
                               std::move(model), store_.get())
                   .value();
  }
  absl::Status Submit(const FrameRequest& frame) {
    return batcher_->Submit(frame, answers_.Callback());
  }
  // Lines of `event` ("<time> <level> <event> ...").
  std::vector<std::string> LinesOf(const std::string& event) const {
    std::vector<std::string> found;
    for (const std::string& line : log_.lines()) {
      if (line.find(" " + event + " ") != std::string::npos) found.push_back(line);
    }
    return found;
  }

  LogCapture log_{LogFormat::kText, LogLevel::kInfo};
  Answers answers_;
  std::unique_ptr<SessionStore> store_;
  FakeModel* model_ = nullptr;
  std::unique_ptr<Batcher> batcher_;
};

BatcherOptions OneFramePerBatch(int max_consecutive_failures) {
  BatcherOptions o;
  o.max_batch_size = 1;
  o.max_queue_delay_us = 0;
  o.max_consecutive_failures = max_consecutive_failures;
  return o;
}

TEST_F(BatcherLogTest, AFailedModelCallIsLoggedWithItsBatchSizeAndErrorButNoSessionId) {
  Make(OneFramePerBatch(3), FakeModelOptions{4, 2, /*fail_on_step=*/1, /*fail_steps=*/1});
  ASSERT_TRUE(Submit(TestFrame(kSession, 1, true)).ok());
  EXPECT_EQ(answers_.WaitFor(1), (std::vector<absl::StatusCode>{absl::StatusCode::kInternal}));
  const std::vector<std::string> failures = LinesOf("model_failure");
  ASSERT_EQ(failures.size(), 1u) << ::testing::PrintToString(log_.lines());
  EXPECT_NE(failures[0].find(" error model_failure batch_size=1 consecutive_failures=1 "
                             "code=INTERNAL error=\"fake model failure on step 1\""),
            std::string::npos)
      << failures[0];
  EXPECT_TRUE(LinesOf("worker_broken").empty());
  for (const std::string& line : log_.lines()) {
    EXPECT_EQ(line.find(kSession), std::string::npos) << line;
  }
}

TEST_F(BatcherLogTest, TheFailureThatBreaksTheWorkerIsLoggedWithItsReason) {
  Make(OneFramePerBatch(2), FakeModelOptions{4, 2, /*fail_on_step=*/1, /*fail_steps=*/2});
  ASSERT_TRUE(Submit(TestFrame("a", 1, true)).ok());
  answers_.WaitFor(1);
  ASSERT_TRUE(Submit(TestFrame("b", 1, true)).ok());
  answers_.WaitFor(2);
  const std::vector<std::string> failures = LinesOf("model_failure");
  ASSERT_EQ(failures.size(), 2u);
  EXPECT_NE(failures[0].find("consecutive_failures=1 "), std::string::npos) << failures[0];
  EXPECT_NE(failures[1].find("consecutive_failures=2 "), std::string::npos) << failures[1];
  const std::vector<std::string> broken = LinesOf("worker_broken");
  ASSERT_EQ(broken.size(), 1u);
  EXPECT_NE(broken[0].find(" error worker_broken consecutive_failures=2 "
                           "reason=\"fake model failure on step 2\""),
            std::string::npos)
      << broken[0];
  EXPECT_EQ(batcher_->status().code(), absl::StatusCode::kInternal);
}

// Session a's frame runs (held in the model) while b's waits; the drain starts, then the model is
// let go: a's frame finishes either way, b's runs only when the deadline allows.
class DrainReportTest : public BatcherLogTest {
 protected:
  DrainReport DrainWithAWaitingFrame(absl::Time deadline) {
    BatcherOptions o;
    o.max_batch_size = 4;
    o.max_queue_delay_us = 0;
    Make(o, FakeModelOptions{});
    model_->Block();
    EXPECT_TRUE(Submit(TestFrame("a", 1, true)).ok());
    model_->WaitForCalls(1);
    EXPECT_TRUE(Submit(TestFrame("b", 1, true)).ok());
    DrainReport report;
    std::thread drain([&] { batcher_->Drain(deadline, &report); });
    // Draining refuses every frame, also one that would otherwise be refused as stale (a's
    // timestamp again): once refused UNAVAILABLE, the drain (and a past deadline) is in force.
    while (Submit(TestFrame("a", 1, false)).code() != absl::StatusCode::kUnavailable) {
    }
    model_->Unblock();
    drain.join();
    return report;
  }
};

TEST_F(DrainReportTest, ADrainInTimeFinishesEveryPendingFrame) {
  const DrainReport report = DrainWithAWaitingFrame(absl::InfiniteFuture());
  EXPECT_TRUE(report.in_time);
  EXPECT_EQ(report.frames_pending, 2);
  EXPECT_EQ(report.frames_finished, 2);
  EXPECT_EQ(report.frames_unstarted, 0);
  EXPECT_EQ(answers_.WaitFor(2),
            (std::vector<absl::StatusCode>{absl::StatusCode::kOk, absl::StatusCode::kOk}));
}

TEST_F(DrainReportTest, ADrainPastItsDeadlineCountsTheFramesItAnsweredUnavailable) {
  const DrainReport report = DrainWithAWaitingFrame(absl::InfinitePast());
  EXPECT_FALSE(report.in_time);
  EXPECT_EQ(report.frames_pending, 2);
  EXPECT_EQ(report.frames_finished, 1);
  EXPECT_EQ(report.frames_unstarted, 1);
  EXPECT_EQ(answers_.WaitFor(2), (std::vector<absl::StatusCode>{absl::StatusCode::kOk,
                                                                 absl::StatusCode::kUnavailable}));
  DrainReport again;
  batcher_->Drain(absl::InfiniteFuture(), &again);
  EXPECT_EQ(again.frames_pending, 0);
  EXPECT_EQ(again.frames_unstarted, 0);
}

}  // namespace
}  // namespace mambabev::server
