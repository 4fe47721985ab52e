#include "server/grpc/watch_hub.h"

#include <gtest/gtest.h>

#include <memory>
#include <string>

namespace mambabev::server {
namespace {

FrameResult ResultOf(const std::string& session, int64_t frame_index) {
  FrameResult result;
  result.session_id = session;
  result.frame_index = frame_index;
  result.timestamp_us = 1'000 * frame_index;
  return result;
}

// The latest result the hub keeps of `key` (the first event of a new watcher); null: none.
std::shared_ptr<const FrameResult> LatestOf(const WatchHub& hub, const SessionKey& key) {
  for (const WatchHub::LatestResult& latest : hub.LatestResults()) {
    if (latest.first == key) return latest.second;
  }
  return nullptr;
}

TEST(WatchHubTest, KeepsEachSessionsLatestResultPerTenant) {
  WatchHub hub;
  hub.OnFrameResult("alpha", ResultOf("s", 0));
  hub.OnFrameResult("alpha", ResultOf("s", 1));
  hub.OnFrameResult("beta", ResultOf("s", 7));
  ASSERT_NE(LatestOf(hub, {"alpha", "s"}), nullptr);
  EXPECT_EQ(LatestOf(hub, {"alpha", "s"})->frame_index, 1);
  EXPECT_EQ(LatestOf(hub, {"alpha", "s"})->timestamp_us, 1'000);
  ASSERT_NE(LatestOf(hub, {"beta", "s"}), nullptr);
  EXPECT_EQ(LatestOf(hub, {"beta", "s"})->frame_index, 7);
  EXPECT_EQ(hub.LatestResults().size(), 2u);
}

TEST(WatchHubTest, ForgetsTheLatestResultWhenTheSessionEndsButNotOnARestart) {
  WatchHub hub;
  hub.OnFrameResult("", ResultOf("restarted", 4));
  hub.OnFrameResult("", ResultOf("ended", 2));
  hub.OnSessionEnded("", "restarted", SessionEndReason::kSceneRestart);
  hub.OnSessionEnded("", "ended", SessionEndReason::kEndedByClient);
  ASSERT_NE(LatestOf(hub, {"", "restarted"}), nullptr);
  EXPECT_EQ(LatestOf(hub, {"", "restarted"})->frame_index, 4);
  EXPECT_EQ(LatestOf(hub, {"", "ended"}), nullptr);
  hub.OnFrameResult("", ResultOf("evicted", 0));
  hub.EndSession({"", "evicted"}, grpc::Status::OK);
  EXPECT_EQ(LatestOf(hub, {"", "evicted"}), nullptr);
}

// A result that arrives after its session ended (its frame was running) is kept until the
// housekeeping pass finds the session gone; ForgetLatest then drops it, unless a newer result of
// a session of the same id has replaced it meanwhile.
TEST(WatchHubTest, ForgetLatestDropsOnlyTheResultItWasShown) {
  WatchHub hub;
  hub.OnSessionEnded("", "late", SessionEndReason::kEndedByClient);
  hub.OnFrameResult("", ResultOf("late", 3));
  const std::shared_ptr<const FrameResult> stale = LatestOf(hub, {"", "late"});
  ASSERT_NE(stale, nullptr);
  hub.OnFrameResult("", ResultOf("late", 0));  // a new session of that id ran its first frame
  hub.ForgetLatest({"", "late"}, stale);
  ASSERT_NE(LatestOf(hub, {"", "late"}), nullptr);
  EXPECT_EQ(LatestOf(hub, {"", "late"})->frame_index, 0);
  hub.ForgetLatest({"", "late"}, LatestOf(hub, {"", "late"}));
  EXPECT_EQ(LatestOf(hub, {"", "late"}), nullptr);
  EXPECT_TRUE(hub.LatestResults().empty());
}

}  // namespace
}  // namespace mambabev::server
