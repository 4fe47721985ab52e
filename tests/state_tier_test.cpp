// The session state tier end to end: build/bin/mambabev-server replicas with
// --session_state_redis on a real redis-server (Debian's, started here), behind HAProxy
// (tests/replica_set.h), with client::SceneSender streaming.
//   - A rolling restart (replacement in, then SIGTERM of the old replica, for each replica) in
//     which no session runs a frame without history: every move continues from the state the old
//     replica left (FrameResult.restored_history).
//   - A kill -9 with --session_state_sync_every=2: the killed replica's sessions continue on the
//     survivors with at most two frames of history lost.
//   - Redis killed under a streaming session changes nothing but the counters.
//   - Another model's or another tenant's state is never restored.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <iostream>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "client/scene_sender.h"
#include "tests/redis_process.h"
#include "tests/replica_set.h"
#include "tests/server_process.h"
#include "tests/test_server.h"

namespace mambabev {
namespace {

using testing::BackendsUp;
using testing::FailoverSession;
using testing::kReplicas;
using testing::RedisProcess;
using testing::Replica;
using testing::ReplicaSet;
using testing::Sample;

constexpr int kSessions = 8;

// Sum of `series` over the replicas.
double SumOf(const ReplicaSet& set, const std::string& series) {
  double sum = 0;
  for (const Replica& r : set.replicas) sum += Sample(r, series);
  return sum;
}

// Frames of history a result lost: how far its frame index lags the frame's place in the scene
// (0 when the session's history is whole).
int64_t HistoryLost(int64_t scene_index, const v1::FrameResult& r) { return scene_index - r.frame_index(); }

TEST(StateTierTest, ARollingRestartKeepsEverySessionsHistory) {
  RedisProcess redis;
  ASSERT_TRUE(redis.Start());
  ReplicaSet set;
  // Every frame synced: a session that the replacement's arrival moves off a replica that stays
  // up (no drain) finds its state too.
  set.replica_flags = {"--session_state_redis=" + redis.address(), "--session_state_sync_every=1"};
  ASSERT_NO_FATAL_FAILURE(set.Start(/*spares=*/kReplicas));
  std::unique_ptr<client::MambaBevClient> probe = testing::ConnectTo(set.proxy_port);
  const absl::StatusOr<v1::ModelInfo> info = probe->GetModelInfo();
  ASSERT_TRUE(info.ok()) << info.status();

  std::atomic<bool> rollout_done{false};
  std::vector<FailoverSession> sessions(kSessions);
  std::vector<std::thread> threads;
  for (int s = 0; s < kSessions; ++s) {
    threads.emplace_back([&, s] {
      const std::string session = absl::StrCat("rolling-", s);
      std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(set.proxy_port);
      client::SceneSender sender(client.get(), session);
      FailoverSession& out = sessions[s];
      int64_t last = -1;  // once the rollout is done: two more frames
      out.status = sender.Run(
          [&](int64_t i) -> std::optional<v1::Frame> {
            if (last < 0 && rollout_done.load()) last = i + 2;
            if (last >= 0 && i > last) return std::nullopt;
            absl::SleepFor(absl::Milliseconds(100));
            return testing::SceneFrame(*info, session, static_cast<int>(i), i == 0);
          },
          [&](int64_t i, const v1::FrameResult& r) {
            out.indices.push_back(i);
            out.results.push_back(r);
          });
      out.counts = sender.counts();
    });
  }
  std::vector<std::string> drain_logs;
  for (int i = 0; i < kReplicas; ++i) {
    set.StartReplica(absl::StrCat("replacement", i));
    if (::testing::Test::HasFatalFailure()) break;
    set.EnableSpare(i, kReplicas + i);
    const absl::Time deadline = absl::Now() + absl::Seconds(30);
    while (BackendsUp(set.stats_port) < kReplicas + 1 && absl::Now() < deadline) {
      absl::SleepFor(absl::Milliseconds(100));
    }
    const int up = BackendsUp(set.stats_port);
    EXPECT_EQ(up, kReplicas + 1) << set.haproxy.log();
    if (up != kReplicas + 1) break;
    EXPECT_EQ(set.processes[i]->Stop(SIGTERM, absl::Seconds(30)), 0) << "replica" << i;
    drain_logs.push_back(set.processes[i]->RestOfLog());
  }
  rollout_done.store(true);
  for (std::thread& t : threads) t.join();
  ASSERT_FALSE(::testing::Test::HasFailure());

  int64_t restored = 0, moves = 0, lost = 0;
  for (int s = 0; s < kSessions; ++s) {
    const FailoverSession& o = sessions[s];
    const std::string name = absl::StrCat("rolling-", s);
    EXPECT_TRUE(o.status.ok()) << name << ": " << o.status;
    ASSERT_EQ(static_cast<int64_t>(o.indices.size()), o.counts.frames) << name;
    EXPECT_EQ(o.counts.ok, o.counts.frames) << name;
    // The point: no frame after the first ran without history, although every session moved.
    EXPECT_EQ(o.counts.without_history, 0) << name;
    EXPECT_TRUE(absl::StartsWith(o.results.back().server_id(), "replacement")) << name;
    int64_t lag = 0;  // frames of history the session has lost so far
    for (size_t k = 1; k < o.results.size(); ++k) {
      const v1::FrameResult& r = o.results[k];
      EXPECT_TRUE(r.used_history()) << name << " frame " << k;
      moves += r.server_id() != o.results[k - 1].server_id();
      if (r.restored_history()) {
        ++restored;
        lost = std::max(lost, HistoryLost(o.indices[k], r) - lag);
        lag = HistoryLost(o.indices[k], r);
      } else {
        EXPECT_EQ(HistoryLost(o.indices[k], r), lag) << name << " frame " << k;
      }
    }
    EXPECT_GE(o.counts.restored, 1) << name;  // every old replica is gone
    EXPECT_EQ(o.counts.restored, static_cast<int64_t>(std::count_if(
                                     o.results.begin(), o.results.end(),
                                     [](const v1::FrameResult& r) { return r.restored_history(); })))
        << name;
  }
  EXPECT_EQ(restored, moves);  // every move of a session continued from the tier
  // Written every frame, a snapshot lags its session by at most the frame being written.
  EXPECT_LE(lost, 1);
  int drained_saved = 0;
  for (const std::string& log : drain_logs) {
    const std::vector<std::string> lines = testing::LogLinesOf(log, "state_saved");
    ASSERT_EQ(lines.size(), 1u) << log;
    EXPECT_EQ(testing::LogField(lines[0], "failed"), "0") << lines[0];
    EXPECT_EQ(testing::LogField(lines[0], "unsaved"), "0") << lines[0];
    drained_saved += std::stoi(testing::LogField(lines[0], "saved"));
  }
  EXPECT_GE(SumOf(set, "mambabev_session_state_loads_total{outcome=\"restored\"}"), 1);
  std::cout << "rollout with the state tier: " << moves << " session moves, " << restored
            << " restored, at most " << lost << " frame(s) of history lost, " << drained_saved
            << " snapshots written by the drains\n";
}

constexpr int kKillFrames = 12;
// Five frames answered before the kill: the last snapshot (every 2 frames) is frame 3's, so the
// first frame after the move runs on history that lacks frame 4.
constexpr int kFramesBeforeKill = 5;

TEST(StateTierTest, AKilledReplicasSessionsLoseAtMostTwoFramesOfHistory) {
  RedisProcess redis;
  ASSERT_TRUE(redis.Start());
  ReplicaSet set;
  set.replica_flags = {"--session_state_redis=" + redis.address(), "--session_state_sync_every=2"};
  ASSERT_NO_FATAL_FAILURE(set.Start());
  std::unique_ptr<client::MambaBevClient> probe = testing::ConnectTo(set.proxy_port);
  const absl::StatusOr<v1::ModelInfo> info = probe->GetModelInfo();
  ASSERT_TRUE(info.ok()) << info.status();

  testing::SessionsAcrossKill across(set.proxy_port, *info, "kill-", kSessions, kKillFrames,
                                    kFramesBeforeKill);
  const bool all_answered = across.AwaitAnsweredBeforeKill();
  const std::vector<std::string>& before = across.before();
  // The busiest replica dies.
  std::string victim;
  for (const auto& [id, n] : across.sessions_on()) {
    if (victim.empty() || n > across.SessionsOn(victim)) victim = id;
  }
  const int victim_index = set.IndexOf(victim);
  if (victim_index >= 0) {
    EXPECT_EQ(set.processes[victim_index]->Stop(SIGKILL, absl::Seconds(10)), 128 + SIGKILL);
  }
  across.Killed();
  across.Join();
  const std::vector<FailoverSession>& sessions = across.sessions();
  ASSERT_TRUE(all_answered) << set.haproxy.log();
  ASSERT_GE(victim_index, 0);

  int moved = 0;
  for (int s = 0; s < kSessions; ++s) {
    const FailoverSession& o = sessions[s];
    const std::string name = absl::StrCat("kill-", s, " (on ", before[s], ")");
    EXPECT_TRUE(o.status.ok()) << name << ": " << o.status;
    ASSERT_EQ(o.results.size(), static_cast<size_t>(kKillFrames)) << name;
    EXPECT_EQ(o.counts.ok, kKillFrames) << name;
    EXPECT_EQ(o.counts.without_history, 0) << name;
    if (before[s] != victim) {
      EXPECT_EQ(o.counts.restored, 0) << name;
      EXPECT_EQ(o.counts.stream_restarts, 0) << name;
      continue;
    }
    ++moved;
    const v1::FrameResult& first = o.results[kFramesBeforeKill];
    EXPECT_NE(first.server_id(), victim) << name;
    EXPECT_TRUE(first.used_history()) << name;
    EXPECT_TRUE(first.restored_history()) << name;
    EXPECT_EQ(o.counts.restored, 1) << name;
    const int64_t lost = HistoryLost(kFramesBeforeKill, first);
    EXPECT_GE(lost, 0) << name;
    EXPECT_LE(lost, 2) << name;
    std::cout << name << ": continued on " << first.server_id() << " with " << lost
              << " frame(s) of history lost\n";
  }
  EXPECT_EQ(moved, across.SessionsOn(victim));
  EXPECT_EQ(SumOf(set, "mambabev_session_state_loads_total{outcome=\"restored\"}"), moved);
}

TEST(StateTierTest, RedisKilledUnderAStreamChangesNothingButTheCounters) {
  RedisProcess redis;
  ASSERT_TRUE(redis.Start());
  testing::ServerProcess server;
  const int port = server.Start({"--metrics_listen=127.0.0.1:0", "--preset=small", "--threads=1",
                                 "--max_session_fps=0", "--session_state_redis=" + redis.address(),
                                 "--session_state_sync_every=1",
                                 "--session_state_timeout_ms=100"});
  ASSERT_GT(port, 0) << server.log();
  ASSERT_TRUE(server.AwaitLogLine("serving")) << server.log();
  const Replica replica{"solo", port, server.metrics_port()};
  std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(port);
  const absl::StatusOr<v1::ModelInfo> info = client->GetModelInfo();
  ASSERT_TRUE(info.ok()) << info.status();

  constexpr int kFrames = 8;
  std::vector<v1::FrameResult> results;
  client::SceneSender sender(client.get(), "through-redis-death");
  const absl::Status status = sender.Run(
      [&](int64_t i) -> std::optional<v1::Frame> {
        if (i >= kFrames) return std::nullopt;
        return testing::SceneFrame(*info, "through-redis-death", static_cast<int>(i), i == 0);
      },
      [&](int64_t i, const v1::FrameResult& r) {
        results.push_back(r);
        if (i == 2) redis.Kill();  // frame 0's snapshot has gone out; the last frames' fail
      });
  ASSERT_TRUE(status.ok()) << status;
  ASSERT_EQ(results.size(), static_cast<size_t>(kFrames));
  for (int i = 0; i < kFrames; ++i) {
    EXPECT_EQ(results[i].status().code(), 0) << i;
    EXPECT_EQ(results[i].used_history(), i > 0) << i;
    EXPECT_EQ(results[i].frame_index(), i);
  }
  // An unknown session's lookup fails fast and is answered as without the tier.
  const absl::StatusOr<v1::FrameResult> unknown =
      client->Detect(testing::SceneFrame(*info, "never-started", 3, false));
  EXPECT_EQ(unknown.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(testing::HttpGet(absl::StrCat("http://127.0.0.1:", replica.metrics_port, "/ready")),
            "SERVING\n");
  EXPECT_GE(Sample(replica, "mambabev_session_state_saves_total{outcome=\"saved\"}"), 1);
  EXPECT_GE(Sample(replica, "mambabev_session_state_saves_total{outcome=\"failed\"}"), 1);
  EXPECT_EQ(Sample(replica, "mambabev_session_state_loads_total{outcome=\"failed\"}"), 1);
  EXPECT_EQ(Sample(replica, "mambabev_frames_total{code=\"OK\"}"), kFrames);
  // The tier's queued and in-flight maps (8 queued + 2 being encoded) count in the memory bound.
  const double fp32_map = 4.0 * info->bev_w() * info->bev_h() * info->embed_dims();
  EXPECT_EQ(Sample(replica, "mambabev_memory_bound_bytes{part=\"session_state\"}"),
            static_cast<double>(info->state_bytes_per_session()) * info->session_capacity() +
                10 * fp32_map);
  // The drain's snapshot fails too, counted, and the process exits cleanly.
  EXPECT_EQ(server.Stop(SIGTERM, absl::Seconds(30)), 0);
  const std::vector<std::string> saved = testing::LogLinesOf(server.RestOfLog(), "state_saved");
  ASSERT_EQ(saved.size(), 1u);
  EXPECT_EQ(testing::LogField(saved[0], "saved"), "0");
  EXPECT_EQ(testing::LogField(saved[0], "failed"), "1");
}

// A client of the server on `port` for `tenant` (no tokens: the tenant travels as metadata).
std::unique_ptr<client::MambaBevClient> TenantClient(int port, const std::string& tenant) {
  client::ClientOptions options;
  options.target = absl::StrCat("127.0.0.1:", port);
  options.tenant = tenant;
  return client::MambaBevClient::Create(options).value();
}

// A replica on the shared Redis, serving the small preset with random weights of `seed`.
struct TierReplica {
  TierReplica(const RedisProcess& redis, int seed) {
    port = process.Start({"--metrics_listen=127.0.0.1:0", "--preset=small", "--threads=1",
                          "--max_session_fps=0", absl::StrCat("--seed=", seed),
                          "--session_state_redis=" + redis.address()});
    ok = port > 0 && process.AwaitLogLine("serving");
    replica = Replica{"r", port, process.metrics_port()};
  }
  double Loads(const std::string& outcome) const {
    return Sample(replica, "mambabev_session_state_loads_total{outcome=\"" + outcome + "\"}");
  }
  testing::ServerProcess process;
  int port = 0;
  bool ok = false;
  Replica replica;
};

// What Redis holds of a session is restored only by the model that made it, for its own tenant.
TEST(StateTierTest, AnotherModelsOrAnotherTenantsStateIsNeverRestored) {
  RedisProcess redis;
  ASSERT_TRUE(redis.Start());
  v1::ModelInfo info;
  {
    TierReplica first(redis, /*seed=*/0);
    ASSERT_TRUE(first.ok) << first.process.log();
    std::unique_ptr<client::MambaBevClient> fleet = TenantClient(first.port, "fleet-a");
    info = fleet->GetModelInfo().value();
    for (int i = 0; i < 3; ++i) {
      ASSERT_TRUE(fleet->Detect(testing::SceneFrame(info, "scene", i, i == 0)).ok());
    }
    ASSERT_EQ(first.process.Stop(SIGTERM, absl::Seconds(30)), 0);  // the drain writes "scene"
  }
  ASSERT_EQ(redis.Cli("EXISTS mambabev:session:7:fleet-a:scene"), "1");
  {
    TierReplica other_model(redis, /*seed=*/1);
    ASSERT_TRUE(other_model.ok) << other_model.process.log();
    const absl::StatusOr<v1::FrameResult> r =
        TenantClient(other_model.port, "fleet-a")->Detect(testing::SceneFrame(info, "scene", 3, false));
    EXPECT_EQ(r.status().code(), absl::StatusCode::kFailedPrecondition) << r.status();
    EXPECT_EQ(other_model.Loads("other_model"), 1);
    EXPECT_EQ(other_model.Loads("restored"), 0);
  }
  TierReplica same_model(redis, /*seed=*/0);
  ASSERT_TRUE(same_model.ok) << same_model.process.log();
  const absl::StatusOr<v1::FrameResult> stranger =
      TenantClient(same_model.port, "fleet-b")->Detect(testing::SceneFrame(info, "scene", 3, false));
  EXPECT_EQ(stranger.status().code(), absl::StatusCode::kFailedPrecondition) << stranger.status();
  EXPECT_EQ(same_model.Loads("missing"), 1);
  // The owner continues its scene where the first replica left it.
  const absl::StatusOr<v1::FrameResult> owner =
      TenantClient(same_model.port, "fleet-a")->Detect(testing::SceneFrame(info, "scene", 3, false));
  ASSERT_TRUE(owner.ok()) << owner.status();
  EXPECT_TRUE(owner->restored_history());
  EXPECT_EQ(owner->frame_index(), 3);
  EXPECT_EQ(same_model.Loads("restored"), 1);
}

}  // namespace
}  // namespace mambabev
