// Three build/bin/mambabev-server replicas behind a real HAProxy (tests/replica_set.h) running
// deploy/haproxy/haproxy.cfg as shipped: its routing (a consistent hash of x-session-id), health
// checks (/ready) and timeouts; only its addresses are rewritten for loopback. Eight sessions
// go through it with the C++ client library (a stream, then unary Detect calls: separate calls
// that only the hash keeps together) and one streams with the Python client; the replicas'
// own /metrics then show that each session's frames all ran on one replica, and that the
// sessions spread over more than one.
// Failover: a replica killed (SIGKILL) while eight sessions stream through client::SceneSender;
// every frame ends with one result, the killed replica's sessions restart on the survivors. And a
// rolling restart (SIGTERM each replica in turn after its replacement is in) loses no frame.
#include <gtest/gtest.h>

#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "client/scene_sender.h"
#include "client/scene_stream.h"
#include "tests/replica_set.h"
#include "tests/test_server.h"

namespace mambabev {
namespace {

using testing::BackendsUp;
using testing::FailoverSession;
using testing::kReplicas;
using testing::Replica;
using testing::ReplicaSet;
using testing::Sample;
using testing::Shell;

constexpr int kSessions = 8;
constexpr int kFrames = 5;

// What one C++ session saw through the proxy.
struct SessionOutcome {
  int ok = 0;
  int with_history = 0;
  std::set<std::string> server_ids;
  absl::Status finish;
};

// A session's first kStreamedFrames frames on one StreamScene call, the rest as Detect calls:
// each call is routed on its own, so only the x-session-id hash keeps them on one replica.
constexpr int kStreamedFrames = 2;

SessionOutcome SendThroughProxy(int proxy_port, const v1::ModelInfo& info,
                                const std::string& session) {
  SessionOutcome outcome;
  auto count = [&outcome](const v1::FrameResult& r) {
    ++outcome.ok;
    outcome.with_history += r.used_history() ? 1 : 0;
    outcome.server_ids.insert(r.server_id());
  };
  std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(proxy_port);
  client::SceneStream stream(client.get(), session);
  for (int i = 0; i < kStreamedFrames; ++i) {
    stream.Send(testing::SceneFrame(info, session, i, i == 0));
  }
  stream.CloseSend();
  v1::FrameResult r;
  while (stream.Read(&r)) {
    if (r.status().code() == 0) count(r);
  }
  outcome.finish = stream.Finish();
  for (int i = kStreamedFrames; i < kFrames && outcome.finish.ok(); ++i) {
    const absl::StatusOr<v1::FrameResult> detected =
        client->Detect(testing::SceneFrame(info, session, i, false));
    if (!detected.ok()) {
      outcome.finish = detected.status();
      break;
    }
    count(*detected);
  }
  return outcome;
}

TEST(ReplicaSetTest, ASessionStaysOnOneReplicaThroughHaproxyAndSessionsSpread) {
  ReplicaSet set;
  ASSERT_NO_FATAL_FAILURE(set.Start());
  const std::vector<Replica>& replicas = set.replicas;
  const int proxy_port = set.proxy_port;
  testing::HaproxyProcess& haproxy = set.haproxy;

  std::unique_ptr<client::MambaBevClient> probe = testing::ConnectTo(proxy_port);
  const absl::StatusOr<v1::ModelInfo> info = probe->GetModelInfo();
  ASSERT_TRUE(info.ok()) << info.status() << "\n" << haproxy.log();

  std::vector<SessionOutcome> outcomes(kSessions);
  std::vector<std::thread> streams;
  for (int s = 0; s < kSessions; ++s) {
    streams.emplace_back([&, s] {
      outcomes[s] = SendThroughProxy(proxy_port, *info, absl::StrCat("scene-", s));
    });
  }
  int python_status = -1;
  const std::string python = Shell(
      absl::StrCat("/usr/bin/python3 ", MAMBABEV_SOURCE_DIR, "/client/python/mambabev_client.py",
                   " --server=127.0.0.1:", proxy_port, " --session=python-scene --frames=", kFrames,
                   " --proto_dir=", MAMBABEV_SOURCE_DIR, "/proto 2>&1"),
      &python_status);
  for (std::thread& t : streams) t.join();
  EXPECT_EQ(python_status, 0) << python;

  // The clients' view: every frame answered OK by one replica, with history after the first.
  std::map<std::string, int> sessions_on;  // replica id -> C++ sessions it served
  for (int s = 0; s < kSessions; ++s) {
    const SessionOutcome& o = outcomes[s];
    EXPECT_TRUE(o.finish.ok()) << "scene-" << s << ": " << o.finish;
    EXPECT_EQ(o.ok, kFrames) << "scene-" << s;
    EXPECT_EQ(o.with_history, kFrames - 1) << "scene-" << s;
    ASSERT_EQ(o.server_ids.size(), 1u) << "scene-" << s << " ran on several replicas";
    ++sessions_on[*o.server_ids.begin()];
  }
  EXPECT_GT(sessions_on.size(), 1u) << "every session hashed to one replica";

  // The replicas' own view. A frame of a session that reached a replica which did not start it
  // would be refused FAILED_PRECONDITION and restart the session there (one more start).
  double started = 0, refused = 0, frames = 0;
  int python_replicas = 0;
  for (const Replica& r : replicas) {
    const double ok = Sample(r, "mambabev_frames_total{code=\"OK\"}");
    started += Sample(r, "mambabev_sessions_started_total");
    refused += Sample(r, "mambabev_frames_total{code=\"FAILED_PRECONDITION\"}");
    frames += ok;
    // What this replica ran beyond its C++ sessions' frames is the Python session's, whole.
    const double beyond = ok - kFrames * sessions_on[r.id];
    EXPECT_TRUE(beyond == 0 || beyond == kFrames) << r.id << " ran " << ok << " frames";
    python_replicas += beyond == kFrames ? 1 : 0;
  }
  EXPECT_EQ(started, kSessions + 1);
  EXPECT_EQ(refused, 0);
  EXPECT_EQ(frames, (kSessions + 1) * kFrames);
  EXPECT_EQ(python_replicas, 1);
}

constexpr int kFailoverFrames = 16;
// Frames every session has answered before the kill; the frames after it wait for the kill.
constexpr int kFramesBeforeKill = 4;

constexpr int kPythonFrames = 60;
constexpr int kPythonBeforeKill = 3;

// client/python/mambabev_client.py streaming kPythonFrames frames through the proxy (session
// "python-failover"), its output read line by line on a thread of its own.
class PythonStream {
 public:
  void Start(int proxy_port) {
    const std::string command = absl::StrCat(
        "/usr/bin/python3 ", MAMBABEV_SOURCE_DIR, "/client/python/mambabev_client.py",
        " --server=127.0.0.1:", proxy_port, " --session=python-failover --frames=", kPythonFrames,
        " --proto_dir=", MAMBABEV_SOURCE_DIR, "/proto 2>&1");
    pipe_ = popen(command.c_str(), "r");
    reader_ = std::thread([this] {
      char line[4096];
      while (pipe_ != nullptr && fgets(line, sizeof(line), pipe_) != nullptr) {
        absl::MutexLock lock(&mu_);
        lines_.push_back(line);
      }
      absl::MutexLock lock(&mu_);
      done_ = true;
    });
  }
  // The server_id of the first OK result once `results` results are printed (60 s at most);
  // "" when the client printed fewer.
  std::string ServerAfter(int results) {
    const absl::Time deadline = absl::Now() + absl::Seconds(60);
    absl::MutexLock lock(&mu_);
    while (static_cast<int>(ResultLinesLocked().size()) < results && !done_ &&
           absl::Now() < deadline) {
      mu_.Unlock();
      absl::SleepFor(absl::Milliseconds(5));
      mu_.Lock();
    }
    for (const std::string& line : ResultLinesLocked()) {
      const size_t at = line.find("server_id=");
      if (at != std::string::npos) {
        return std::string(absl::StripTrailingAsciiWhitespace(line.substr(at + 10)));
      }
    }
    return "";
  }
  // The exit status, once the client has ended.
  int Wait() {
    reader_.join();
    const int status = pclose(pipe_);
    pipe_ = nullptr;
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  }
  std::vector<std::string> ResultLines() {
    absl::MutexLock lock(&mu_);
    return ResultLinesLocked();
  }
  std::string Text() {
    absl::MutexLock lock(&mu_);
    return absl::StrJoin(lines_, "");
  }

 private:
  std::vector<std::string> ResultLinesLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    std::vector<std::string> results;
    for (const std::string& line : lines_) {
      if (absl::StartsWith(line, "frame ")) results.push_back(line);
    }
    return results;
  }

  FILE* pipe_ = nullptr;
  std::thread reader_;
  absl::Mutex mu_;
  std::vector<std::string> lines_ ABSL_GUARDED_BY(mu_);
  bool done_ ABSL_GUARDED_BY(mu_) = false;
};

// kill -9 of a replica while 8 C++ sessions and the Python client stream through HAProxy (the
// Python session's replica, which the hash also gives C++ sessions): every session finishes with
// every frame answered once, in order; the killed replica's sessions restart on another replica
// (one frame without history), the others never lose history.
TEST(ReplicaSetTest, SessionsOfAKilledReplicaRestartElsewhereAndNoFrameIsLost) {
  ReplicaSet set;
  ASSERT_NO_FATAL_FAILURE(set.Start());
  std::unique_ptr<client::MambaBevClient> probe = testing::ConnectTo(set.proxy_port);
  const absl::StatusOr<v1::ModelInfo> info = probe->GetModelInfo();
  ASSERT_TRUE(info.ok()) << info.status();

  testing::SessionsAcrossKill across(set.proxy_port, *info, "failover-", kSessions,
                                    kFailoverFrames, kFramesBeforeKill);
  const bool all_answered = across.AwaitAnsweredBeforeKill();
  // The replica of each session before the kill, from its early results.
  const std::vector<std::string>& before = across.before();
  // The Python client streams a longer scene from now on; its replica is the one killed, as soon
  // as it has printed kPythonBeforeKill results (the rest of its frames cross the kill).
  PythonStream python;
  python.Start(set.proxy_port);
  const std::string victim = python.ServerAfter(kPythonBeforeKill);
  const int victim_index = set.IndexOf(victim);
  const absl::Time kill_time = absl::Now();
  if (victim_index >= 0) {
    EXPECT_EQ(set.processes[victim_index]->Stop(SIGKILL, absl::Seconds(10)), 128 + SIGKILL);
  }
  across.Killed();
  across.Join();
  const std::vector<FailoverSession>& sessions = across.sessions();
  const int python_status = python.Wait();
  ASSERT_TRUE(all_answered) << set.haproxy.log();
  ASSERT_GE(victim_index, 0) << python.Text();

  // The Python session: exit 0, each frame's line once, in order, OK; restarted on another
  // replica with exactly one frame (after the first) without history.
  EXPECT_EQ(python_status, 0) << python.Text();
  const std::vector<std::string> lines = python.ResultLines();
  ASSERT_EQ(lines.size(), static_cast<size_t>(kPythonFrames)) << python.Text();
  int python_without_history = 0;
  for (int i = 0; i < kPythonFrames; ++i) {
    EXPECT_TRUE(absl::StartsWith(lines[i], absl::StrCat("frame ", i, ": frame_index=")))
        << lines[i];
    python_without_history += i > 0 && absl::StrContains(lines[i], "used_history=false");
  }
  EXPECT_EQ(python_without_history, 1) << python.Text();
  EXPECT_FALSE(absl::StrContains(lines.back(), "server_id=" + victim + "")) << python.Text();

  int restarted = 0;
  for (int s = 0; s < kSessions; ++s) {
    const FailoverSession& o = sessions[s];
    const std::string name = absl::StrCat("failover-", s, " (on ", before[s], ")");
    EXPECT_TRUE(o.status.ok()) << name << ": " << o.status;
    // Exactly one final result per frame, in frame order.
    std::vector<int64_t> expected(kFailoverFrames);
    for (int i = 0; i < kFailoverFrames; ++i) expected[i] = i;
    EXPECT_EQ(o.indices, expected) << name;
    EXPECT_EQ(o.counts.frames, kFailoverFrames) << name;
    EXPECT_EQ(o.counts.ok + o.counts.failed, o.counts.frames) << name;
    // No replica ran these frames before: none can be refused as already seen.
    EXPECT_EQ(o.counts.ok, kFailoverFrames) << name;
    for (const v1::FrameResult& r : o.results) {
      EXPECT_EQ(r.status().code(), 0) << name << ": " << r.status().message();
    }
    // What the kill cost the session (for docs/operations.md), not asserted: timing varies.
    std::cout << name << ": " << o.counts.stream_restarts << " stream restarts, "
              << o.counts.resent << " frames resent, frame " << kFramesBeforeKill << " answered "
              << absl::ToInt64Milliseconds(o.first_after_kill - kill_time)
              << " ms after the kill\n";
    if (before[s] == victim) {
      ++restarted;
      EXPECT_GE(o.counts.stream_restarts, 1) << name;
      EXPECT_EQ(o.counts.without_history, 1) << name;
      EXPECT_FALSE(o.results[kFramesBeforeKill].used_history()) << name;
      EXPECT_NE(o.results[kFramesBeforeKill].server_id(), victim) << name;
      EXPECT_NE(o.results.back().server_id(), victim) << name;
    } else {
      EXPECT_EQ(o.counts.stream_restarts, 0) << name;
      EXPECT_EQ(o.counts.without_history, 0) << name;
      for (const v1::FrameResult& r : o.results) EXPECT_EQ(r.server_id(), before[s]) << name;
    }
  }
  EXPECT_EQ(restarted, across.SessionsOn(victim));
}

// Rolling restart under load: each replica in turn gets a replacement (a spare slot enabled
// through HAProxy's runtime API) and then SIGTERM, while eight sessions stream through
// SceneSender, one frame per 100 ms, until the rollout is done. The draining replica turns
// /ready 503, answers the frames it accepted, refuses later ones UNAVAILABLE and ends its streams;
// the sender resends what had no result. Every frame ends OK, none lost or duplicated.
TEST(ReplicaSetTest, ARollingRestartUnderLoadLosesNoFrame) {
  ReplicaSet set;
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
      int64_t last = -1;  // the last frame, once the rollout is done: two more after it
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
  // The rollout; a failure stops it (EXPECT, so that the sessions are still joined).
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
  }
  rollout_done.store(true);
  for (std::thread& t : threads) t.join();
  ASSERT_FALSE(::testing::Test::HasFailure());

  int64_t restarts = 0, without_history = 0;
  for (int s = 0; s < kSessions; ++s) {
    const FailoverSession& o = sessions[s];
    const std::string name = absl::StrCat("rolling-", s);
    EXPECT_TRUE(o.status.ok()) << name << ": " << o.status;
    ASSERT_EQ(static_cast<int64_t>(o.indices.size()), o.counts.frames) << name;
    for (int64_t i = 0; i < o.counts.frames; ++i) EXPECT_EQ(o.indices[i], i) << name;
    EXPECT_EQ(o.counts.ok, o.counts.frames) << name;
    EXPECT_EQ(o.counts.failed, 0) << name;
    for (const v1::FrameResult& r : o.results) {
      EXPECT_EQ(r.status().code(), 0) << name << ": " << r.status().message();
    }
    // Every old replica is gone: the last frame ran on a replacement.
    EXPECT_TRUE(absl::StartsWith(o.results.back().server_id(), "replacement")) << name;
    restarts += o.counts.stream_restarts;
    without_history += o.counts.without_history;
    std::cout << name << ": " << o.counts.frames << " frames, " << o.counts.stream_restarts
              << " stream restarts, " << o.counts.resent << " resent, "
              << o.counts.without_history << " without history\n";
  }
  EXPECT_GE(restarts, kSessions);  // every session moved at least once
  std::cout << "rollout: " << restarts << " stream restarts, " << without_history
            << " frames without history over " << kSessions << " sessions\n";
}

}  // namespace
}  // namespace mambabev
