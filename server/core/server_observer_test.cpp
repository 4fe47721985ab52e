#include "server/core/server_observer.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

namespace mambabev::server {
namespace {

// Records the name of every event it receives.
class Recorder final : public ServerObserver {
 public:
  void OnRejected(RejectReason) override { seen.push_back("rejected"); }
  void OnQueueDepth(int) override { seen.push_back("queue_depth"); }
  void OnFramesInFlight(int) override { seen.push_back("frames_in_flight"); }
  void OnFrameAdmitted(const FrameRequest&) override { seen.push_back("admitted"); }
  void OnPreprocessed(const absl::Status&, int64_t) override { seen.push_back("preprocessed"); }
  void OnBatch(int, int64_t) override { seen.push_back("batch"); }
  void OnFrameFinished(const absl::Status&, const StageTimings&) override { seen.push_back("finished"); }
  void OnFrameResult(const std::string&, const FrameResult&) override { seen.push_back("result"); }
  void OnModelFailure(const absl::Status&, bool) override { seen.push_back("model_failure"); }
  void OnSessionStarted() override { seen.push_back("session_started"); }
  void OnSessionEnded(const std::string&, const std::string&, SessionEndReason) override {
    seen.push_back("session_ended");
  }
  void OnHistoryReset(HistoryResetReason) override { seen.push_back("history_reset"); }
  void OnSessionCount(int, int64_t) override { seen.push_back("session_count"); }
  void OnSessionStateLoad(StateLoadOutcome) override { seen.push_back("state_load"); }
  void OnSessionStateSave(StateSaveOutcome, int) override { seen.push_back("state_save"); }
  void OnResultWritten(int64_t) override { seen.push_back("written"); }
  void OnStreamCount(int) override { seen.push_back("streams"); }
  void OnUnauthenticated() override { seen.push_back("unauthenticated"); }
  void OnServing(bool) override { seen.push_back("serving"); }
  void OnFrameBytesHeld(int64_t) override { seen.push_back("frame_bytes"); }
  void OnMemoryBound(const MemoryBound&) override { seen.push_back("memory_bound"); }
  void OnSessionCapacity(int) override { seen.push_back("capacity"); }
  std::vector<std::string> seen;
};

TEST(ForwardingObserverTest, PassesEveryEventOn) {
  Recorder next;
  ForwardingObserver link(&next);
  ServerObserver& o = link;
  o.OnRejected(RejectReason::kQueueFull);
  o.OnQueueDepth(1);
  o.OnFramesInFlight(1);
  o.OnFrameAdmitted({});
  o.OnPreprocessed(absl::OkStatus(), 1);
  o.OnBatch(1, 1);
  o.OnFrameFinished(absl::OkStatus(), {});
  o.OnFrameResult("t", {});
  o.OnModelFailure(absl::InternalError("x"), false);
  o.OnSessionStarted();
  o.OnSessionEnded("t", "s", SessionEndReason::kIdleTtl);
  o.OnHistoryReset(HistoryResetReason::kTimeGap);
  o.OnSessionCount(1, 1);
  o.OnSessionStateLoad(StateLoadOutcome::kRestored);
  o.OnSessionStateSave(StateSaveOutcome::kSaved, 1);
  o.OnResultWritten(1);
  o.OnStreamCount(1);
  o.OnUnauthenticated();
  o.OnServing(true);
  o.OnFrameBytesHeld(1);
  o.OnMemoryBound({});
  o.OnSessionCapacity(1);
  EXPECT_EQ(next.seen, (std::vector<std::string>{
                           "rejected", "queue_depth", "frames_in_flight", "admitted",
                           "preprocessed", "batch", "finished", "result", "model_failure",
                           "session_started",
                           "session_ended", "history_reset", "session_count", "state_load",
                           "state_save", "written", "streams", "unauthenticated", "serving",
                           "frame_bytes", "memory_bound", "capacity"}));
}

TEST(ServerObserverTest, StateOutcomesHaveStableNames) {
  EXPECT_STREQ(ToString(StateLoadOutcome::kOtherModel), "other_model");
  EXPECT_STREQ(ToString(StateLoadOutcome::kNoRoom), "no_room");
  EXPECT_STREQ(ToString(StateSaveOutcome::kUnsaved), "unsaved");
}

}  // namespace
}  // namespace mambabev::server
