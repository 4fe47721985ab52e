// A replica set for the end-to-end tests: build/bin/mambabev-server replicas (small preset, one
// thread each) behind a real HAProxy (Debian's haproxy 2.6) running deploy/haproxy/haproxy.cfg as
// shipped, only its addresses rewritten for loopback; the replicas' /metrics samples, HAProxy's
// view of its backends, its runtime API; and a session streamed through client::SceneSender
// across a replica's kill. Header-only; MAMBABEV_SERVER_BINARY and MAMBABEV_SOURCE_DIR come from
// the test's build.
#pragma once

#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <fstream>
#include <map>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "absl/synchronization/notification.h"
#include "absl/time/clock.h"
#include "client/scene_sender.h"
#include "tests/server_process.h"
#include "tests/shell.h"
#include "tests/test_server.h"

namespace mambabev::testing {

constexpr int kReplicas = 3;

struct Replica {
  std::string id;
  int grpc_port = 0;
  int metrics_port = 0;
};

// deploy/haproxy/haproxy.cfg with its listener on 127.0.0.1:`port`, its DNS server template
// replaced by one server line per replica with the template's options (health-checked on the
// replica's own metrics port instead of DNS-resolved), and a stats page on `stats_port` for the
// test to see the backends' state.
// `spares` more server lines ("spare0", ...) start disabled, at a placeholder address: a rolling
// restart points one at each replacement through the admin socket `admin_socket` (HAProxy's
// runtime API) and enables it, instead of rewriting the config and reloading haproxy (a reload
// hands the client connections to a new process, which would test haproxy's reload, not the
// replicas' drain).
inline std::string LoopbackConfig(int port, int stats_port, const std::vector<Replica>& replicas,
                           int spares = 0, const std::string& admin_socket = "") {
  std::ifstream shipped(std::string(MAMBABEV_SOURCE_DIR) + "/deploy/haproxy/haproxy.cfg");
  std::stringstream out;
  std::string line;
  bool rewrote_bind = false, rewrote_servers = false;
  while (std::getline(shipped, line)) {
    const absl::string_view directive = absl::StripLeadingAsciiWhitespace(line);
    if (absl::StartsWith(directive, "bind :8080 proto h2")) {
      out << "    bind 127.0.0.1:" << port << " proto h2\n";
      rewrote_bind = true;
    } else if (absl::StartsWith(directive, "server-template ")) {
      // server-template NAME COUNT ADDRESS options...: keep the options but DNS resolution's.
      const std::vector<std::string> words = absl::StrSplit(directive, ' ', absl::SkipEmpty());
      std::string options;
      for (size_t i = 4; i < words.size(); ++i) {
        if (words[i] == "resolvers" || words[i] == "init-addr" || words[i] == "port") {
          ++i;
          continue;
        }
        absl::StrAppend(&options, " ", words[i]);
      }
      for (const Replica& r : replicas) {
        out << "    server " << r.id << " 127.0.0.1:" << r.grpc_port << options << " port "
            << r.metrics_port << "\n";
      }
      for (int i = 0; i < spares; ++i) {
        out << "    server spare" << i << " 127.0.0.1:1" << options << " port 1 disabled\n";
      }
      rewrote_servers = true;
    } else if (directive == "global" && !admin_socket.empty()) {
      out << line << "\n    stats socket " << admin_socket << " level admin\n";
    } else {
      out << line << "\n";
    }
  }
  if (!rewrote_bind || !rewrote_servers) return "";
  out << "\nfrontend stats\n    bind 127.0.0.1:" << stats_port
      << "\n    stats enable\n    stats uri /stats\n";
  return out.str();
}

class HaproxyProcess {
 public:
  // Starts haproxy in the foreground on `config`; false when it exits at once.
  bool Start(const std::string& config) {
    char pattern[] = "/tmp/mambabev-haproxy-XXXXXX";
    if (mkdtemp(pattern) == nullptr) return false;
    dir_ = pattern;
    std::ofstream(dir_ + "/haproxy.cfg") << config;
    const std::string log = dir_ + "/haproxy.log";
    pid_ = fork();
    if (pid_ == 0) {
      // Dies with the test, even when the test crashes (strictly: with the thread that started it).
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      freopen(log.c_str(), "w", stdout);
      freopen(log.c_str(), "a", stderr);
      execlp("haproxy", "haproxy", "-db", "-f", (dir_ + "/haproxy.cfg").c_str(), nullptr);
      _exit(127);
    }
    absl::SleepFor(absl::Milliseconds(300));
    return waitpid(pid_, nullptr, WNOHANG) == 0;
  }
  ~HaproxyProcess() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
    if (!dir_.empty()) Shell("rm -rf " + dir_);
  }
  std::string log() const { return Shell("cat " + dir_ + "/haproxy.log"); }

 private:
  pid_t pid_ = 0;
  std::string dir_;
};

// The backends HAProxy's stats page shows UP.
inline int BackendsUp(int stats_port) {
  const std::string csv = HttpGet(absl::StrCat("http://127.0.0.1:", stats_port, "/stats;csv"));
  int up = 0;
  for (absl::string_view row : absl::StrSplit(csv, '\n')) {
    const std::vector<std::string> fields = absl::StrSplit(row, ',');
    // pxname, svname, ... field 17 is the status.
    if (fields.size() > 17 && fields[0] == "mambabev" && fields[1] != "BACKEND" &&
        fields[17] == "UP") {
      ++up;
    }
  }
  return up;
}

// The value of the sample `series` (name and labels exactly as exported) in a replica's /metrics.
inline double Sample(const Replica& r, const std::string& series) {
  const std::string text = HttpGet(absl::StrCat("http://127.0.0.1:", r.metrics_port, "/metrics"));
  for (absl::string_view line : absl::StrSplit(text, '\n')) {
    if (absl::StartsWith(line, series + " ")) {
      return std::stod(std::string(line.substr(series.size() + 1)));
    }
  }
  return 0.0;
}

// kReplicas build/bin/mambabev-server processes (small preset, one thread each) behind one
// haproxy running the loopback config, once HAProxy's health checks have put every replica in.
struct ReplicaSet {
  std::vector<std::unique_ptr<testing::ServerProcess>> processes;
  std::vector<Replica> replicas;
  HaproxyProcess haproxy;
  int proxy_port = 0;
  int stats_port = 0;

  std::string admin_socket;  // with spare slots: HAProxy's runtime API
  std::vector<std::string> replica_flags;  // given to every replica besides the set's own

  ~ReplicaSet() {
    if (!admin_socket.empty()) Shell("rm -f " + admin_socket);
  }

  // Starts replica `id`; fails the calling test (ASSERT) when it does not come up.
  void StartReplica(const std::string& id) {
    auto process = std::make_unique<testing::ServerProcess>();
    Replica r;
    r.id = id;
    std::vector<std::string> flags = {"--metrics_listen=127.0.0.1:0", "--preset=small",
                                      "--threads=1", "--preprocess_threads=1",
                                      "--max_session_fps=0", "--server_id=" + r.id};
    flags.insert(flags.end(), replica_flags.begin(), replica_flags.end());
    r.grpc_port = process->Start(flags);
    ASSERT_GT(r.grpc_port, 0) << process->log();
    r.metrics_port = process->metrics_port();
    ASSERT_GT(r.metrics_port, 0) << process->log();
    replicas.push_back(r);
    processes.push_back(std::move(process));
  }

  // Fails the calling test (ASSERT) when a process does not come up. `spares`: disabled server
  // slots for replacements (LoopbackConfig).
  void Start(int spares = 0) {
    for (int i = 0; i < kReplicas; ++i) {
      ASSERT_NO_FATAL_FAILURE(StartReplica(absl::StrCat("replica", i)));
    }
    proxy_port = FreePort();
    stats_port = FreePort();
    if (spares > 0) {
      admin_socket = absl::StrCat("/tmp/mambabev-haproxy-admin-", getpid(), "-", proxy_port);
    }
    const std::string config =
        LoopbackConfig(proxy_port, stats_port, replicas, spares, admin_socket);
    ASSERT_FALSE(config.empty())
        << "deploy/haproxy/haproxy.cfg lost its bind or server-template line";
    ASSERT_TRUE(haproxy.Start(config)) << haproxy.log();
    // Each replica turns SERVING once its model is loaded; HAProxy's /ready checks then put it in.
    const absl::Time deadline = absl::Now() + absl::Seconds(90);
    while (BackendsUp(stats_port) < kReplicas && absl::Now() < deadline) {
      absl::SleepFor(absl::Milliseconds(200));
    }
    ASSERT_EQ(BackendsUp(stats_port), kReplicas) << haproxy.log();
  }

  // One command on HAProxy's runtime API; its answer.
  std::string Admin(const std::string& command) const {
    return Shell(absl::StrCat(
        "/usr/bin/python3 -c 'import socket,sys; s=socket.socket(socket.AF_UNIX); s.connect(sys.argv[1]);"
        " s.sendall(sys.argv[2].encode()+b\"\\n\"); print(s.recv(65536).decode())' ",
        admin_socket, " '", command, "'"));
  }

  // Points spare slot `spare` at the replica replicas[index] and takes it into the ring.
  void EnableSpare(int spare, int index) const {
    const Replica& r = replicas[index];
    const std::string server = absl::StrCat("mambabev/spare", spare);
    Admin(absl::StrCat("set server ", server, " addr 127.0.0.1 port ", r.grpc_port));
    Admin(absl::StrCat("set server ", server, " check-port ", r.metrics_port));
    Admin(absl::StrCat("set server ", server, " state ready"));
  }

  int IndexOf(const std::string& id) const {
    for (int i = 0; i < kReplicas; ++i) {
      if (replicas[i].id == id) return i;
    }
    return -1;
  }
};

// Failover: what each session of the kill test saw, through client::SceneSender.
struct FailoverSession {
  std::vector<v1::FrameResult> results;  // in the order the sender gave them
  std::vector<int64_t> indices;          // the frame index of each
  client::SceneCounts counts;
  absl::Status status;
  absl::Time first_after_kill;  // when frame frames_before_kill's result arrived
};

// Streams `frames` frames of `session` with SceneSender. Frame `frames_before_kill` is given only
// once `killed` is notified; `answered_before_kill` counts the sessions whose frame
// frames_before_kill - 1 has its result (`out` may be read then, up to that result).
inline void StreamAcrossKill(int proxy_port, const v1::ModelInfo& info, const std::string& session,
                             int frames, int frames_before_kill, absl::Notification* killed,
                             std::atomic<int>* answered_before_kill, FailoverSession* out) {
  std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(proxy_port);
  client::SceneSender sender(client.get(), session);
  out->status = sender.Run(
      [&](int64_t i) -> std::optional<v1::Frame> {
        if (i >= frames) return std::nullopt;
        if (i == frames_before_kill) killed->WaitForNotification();
        return testing::SceneFrame(info, session, static_cast<int>(i), i == 0);
      },
      [&](int64_t i, const v1::FrameResult& r) {
        out->indices.push_back(i);
        out->results.push_back(r);
        if (i == frames_before_kill - 1) answered_before_kill->fetch_add(1);
        if (i == frames_before_kill) out->first_after_kill = absl::Now();
      });
  out->counts = sender.counts();
}

// `count` sessions ("<prefix>0", ...) streaming through StreamAcrossKill on threads of their own,
// and where each ran before the kill.
class SessionsAcrossKill {
 public:
  SessionsAcrossKill(int proxy_port, const v1::ModelInfo& info, const std::string& prefix,
                     int count, int frames, int frames_before_kill)
      : sessions_(count), before_(count) {
    for (int s = 0; s < count; ++s) {
      threads_.emplace_back([this, proxy_port, &info, prefix, s, frames, frames_before_kill] {
        StreamAcrossKill(proxy_port, info, absl::StrCat(prefix, s), frames, frames_before_kill,
                         &killed_, &answered_before_kill_, &sessions_[s]);
      });
    }
  }
  ~SessionsAcrossKill() { Join(); }

  // Waits (60 s at most) until every session has its results before the kill, then records the
  // replica each ran on; false if some had not.
  bool AwaitAnsweredBeforeKill() {
    const int count = static_cast<int>(sessions_.size());
    const absl::Time deadline = absl::Now() + absl::Seconds(60);
    while (answered_before_kill_.load() < count && absl::Now() < deadline) {
      absl::SleepFor(absl::Milliseconds(20));
    }
    if (answered_before_kill_.load() < count) return false;
    for (int s = 0; s < count; ++s) {
      before_[s] = sessions_[s].results.back().server_id();
      ++sessions_on_[before_[s]];
    }
    return true;
  }
  // The sessions send their frames after the kill from now on.
  void Killed() { killed_.Notify(); }
  void Join() {
    if (!killed_.HasBeenNotified()) killed_.Notify();
    for (std::thread& t : threads_) {
      if (t.joinable()) t.join();
    }
  }

  // After Join.
  const std::vector<FailoverSession>& sessions() const { return sessions_; }
  // After AwaitAnsweredBeforeKill: each session's replica before the kill, and the sessions on
  // each replica.
  const std::vector<std::string>& before() const { return before_; }
  const std::map<std::string, int>& sessions_on() const { return sessions_on_; }
  int SessionsOn(const std::string& replica) const {
    auto it = sessions_on_.find(replica);
    return it == sessions_on_.end() ? 0 : it->second;
  }

 private:
  absl::Notification killed_;
  std::atomic<int> answered_before_kill_{0};
  std::vector<FailoverSession> sessions_;
  std::vector<std::string> before_;
  std::map<std::string, int> sessions_on_;
  std::vector<std::thread> threads_;
};

}  // namespace mambabev::testing
