// A real Prometheus server (Debian's `prometheus`) scrapes build/bin/mambabev-server on loopback
// while a scene streams through the real small-preset network; Prometheus's HTTP API then shows
// the frame counter equal to the frames sent and the latency histograms populated, the project's
// alert rules load and evaluate, and `promtool check metrics` accepts the endpoint's output. And
// while 200 idle and slow connections are held against the metrics port, Prometheus still
// scrapes it every second, quickly.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <atomic>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/time/clock.h"
#include "client/scene_stream.h"
#include "tests/server_process.h"
#include "tests/shell.h"
#include "tests/test_server.h"

namespace mambabev {
namespace {

constexpr int kFrames = 6;

using testing::FreePort;
using testing::HttpGet;
using testing::Shell;

class PrometheusProcess {
 public:
  // Starts `prometheus` scraping 127.0.0.1:target_port every second, with the project's alert
  // rules; false when it does not become ready within 60 s.
  bool Start(int target_port) {
    char pattern[] = "/tmp/mambabev-prometheus-XXXXXX";
    if (mkdtemp(pattern) == nullptr) return false;
    dir_ = pattern;
    port_ = FreePort();
    std::ofstream(dir_ + "/prometheus.yml")
        << "global:\n  scrape_interval: 1s\n  evaluation_interval: 1s\n"
        << "rule_files:\n  - " << MAMBABEV_SOURCE_DIR << "/deploy/prometheus/alerts.yml\n"
        << "scrape_configs:\n  - job_name: mambabev\n    static_configs:\n"
        << "      - targets: ['127.0.0.1:" << target_port << "']\n";
    pid_ = fork();
    if (pid_ == 0) {
      const std::string config = "--config.file=" + dir_ + "/prometheus.yml";
      const std::string storage = "--storage.tsdb.path=" + dir_ + "/data";
      const std::string listen = absl::StrCat("--web.listen-address=127.0.0.1:", port_);
      const std::string log = dir_ + "/prometheus.log";
      freopen(log.c_str(), "w", stderr);
      execlp("prometheus", "prometheus", config.c_str(), storage.c_str(), listen.c_str(),
             static_cast<char*>(nullptr));
      _exit(127);
    }
    const absl::Time deadline = absl::Now() + absl::Seconds(60);
    while (absl::Now() < deadline) {
      if (HttpGet(url("/-/ready")).find("Ready") != std::string::npos) return true;
      if (waitpid(pid_, nullptr, WNOHANG) == pid_) {
        pid_ = 0;
        return false;
      }
      absl::SleepFor(absl::Milliseconds(200));
    }
    return false;
  }

  ~PrometheusProcess() {
    if (pid_ > 0) {
      kill(pid_, SIGTERM);
      waitpid(pid_, nullptr, 0);
    }
    if (!dir_.empty()) Shell("rm -rf " + dir_);
  }

  std::string url(const std::string& path) const {
    return absl::StrCat("http://127.0.0.1:", port_, path);
  }
  // The value of an instant query returning one series; NaN when it returns none.
  double Query(const std::string& promql) const {
    std::string escaped;
    for (char c : promql) {
      if (std::isalnum(static_cast<unsigned char>(c)) || c == '_') {
        escaped += c;
      } else {
        escaped += absl::StrFormat("%%%02X", static_cast<unsigned char>(c));
      }
    }
    nlohmann::json reply = nlohmann::json::parse(HttpGet(url("/api/v1/query?query=" + escaped)),
                                                 nullptr, /*allow_exceptions=*/false);
    if (reply.is_discarded() || reply["status"] != "success") return std::nan("");
    const auto& result = reply["data"]["result"];
    if (!result.is_array() || result.size() != 1) return std::nan("");
    return std::stod(result[0]["value"][1].get<std::string>());
  }
  std::string log() const { return Shell("cat " + dir_ + "/prometheus.log"); }

 private:
  std::string dir_;
  int port_ = 0;
  pid_t pid_ = 0;
};

// Polls `promql` until it equals `want` (30 s at most); returns the last value.
double AwaitValue(const PrometheusProcess& prometheus, const std::string& promql, double want) {
  double value = std::nan("");
  const absl::Time deadline = absl::Now() + absl::Seconds(30);
  while (absl::Now() < deadline) {
    value = prometheus.Query(promql);
    if (value == want) break;
    absl::SleepFor(absl::Milliseconds(250));
  }
  return value;
}

// The small preset's BEV map (20 x 20 x 64 float32) and a state budget of four of them, so the
// session capacity (4) is set by --max_state_bytes, below --max_sessions (64).
constexpr int64_t kSmallStateBytes = 20 * 20 * 64 * 4;
constexpr int kSessionCapacity = 4;

// The server (small preset, one thread) with /metrics on a free port, scraped by a real
// Prometheus; *port is the server's gRPC port. A fatal failure when either does not start.
void StartScraped(testing::ServerProcess& server, PrometheusProcess& prometheus, int* port) {
  *port = server.Start({"--metrics_listen=127.0.0.1:0", "--preset=small", "--threads=1",
                        "--preprocess_threads=1", "--max_sessions=64",
                        absl::StrCat("--max_state_bytes=", kSmallStateBytes * kSessionCapacity + 1)});
  ASSERT_GT(*port, 0) << server.log();
  ASSERT_GT(server.metrics_port(), 0) << server.log();
  ASSERT_TRUE(prometheus.Start(server.metrics_port())) << prometheus.log();
}

TEST(PrometheusScrapeTest, ARealPrometheusSeesEveryFrameAndTheLatencyHistograms) {
  testing::ServerProcess server;
  PrometheusProcess prometheus;
  int port = 0;
  ASSERT_NO_FATAL_FAILURE(StartScraped(server, prometheus, &port));

  std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(port);
  absl::StatusOr<v1::ModelInfo> info;
  const absl::Time deadline = absl::Now() + absl::Seconds(60);
  do {
    info = client->GetModelInfo();
    if (!info.ok()) absl::SleepFor(absl::Milliseconds(100));
  } while (!info.ok() && absl::Now() < deadline);
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->session_capacity(), kSessionCapacity);
  EXPECT_EQ(info->state_bytes_per_session(), kSmallStateBytes);

  client::SceneStream stream(client.get(), "scraped");
  for (int i = 0; i < kFrames; ++i) {
    ASSERT_TRUE(stream.Send(testing::SceneFrame(*info, "scraped", i, i == 0)));
  }
  stream.CloseSend();
  int ok = 0;
  v1::FrameResult r;
  while (stream.Read(&r)) ok += r.status().code() == 0 ? 1 : 0;
  ASSERT_TRUE(stream.Finish().ok());
  ASSERT_EQ(ok, kFrames);

  EXPECT_EQ(AwaitValue(prometheus, "sum(mambabev_frames_total)", kFrames), kFrames)
      << prometheus.log();
  EXPECT_EQ(prometheus.Query("mambabev_frames_total{code=\"OK\"}"), kFrames);
  EXPECT_EQ(prometheus.Query("mambabev_frame_latency_seconds_count"), kFrames);
  EXPECT_GT(prometheus.Query("mambabev_frame_latency_seconds_sum"), 0.0);
  for (const char* stage : {"queue", "preprocess", "inference", "write"}) {
    EXPECT_EQ(prometheus.Query(absl::StrCat("mambabev_stage_latency_seconds_count{stage=\"",
                                            stage, "\"}")),
              kFrames)
        << stage;
  }
  const double p50 = prometheus.Query(
      "histogram_quantile(0.5, mambabev_stage_latency_seconds_bucket{stage=\"inference\"})");
  EXPECT_GT(p50, 0.0);
  EXPECT_LT(p50, 60.0);
  EXPECT_EQ(prometheus.Query("mambabev_sessions_started_total"), 1);
  EXPECT_EQ(prometheus.Query("mambabev_sessions_active"), 1);
  EXPECT_EQ(prometheus.Query("mambabev_session_capacity"), kSessionCapacity);
  EXPECT_EQ(prometheus.Query("mambabev_serving"), 1);
  EXPECT_EQ(prometheus.Query("count(mambabev_model_info{preset=\"small\",device=\"cpu\"})"), 1);
  EXPECT_EQ(prometheus.Query("up{job=\"mambabev\"}"), 1);

  // The project's alert rules loaded, and none fires on this healthy server.
  const std::string rules = HttpGet(prometheus.url("/api/v1/rules"));
  nlohmann::json groups = nlohmann::json::parse(rules)["data"]["groups"];
  int alerting_rules = 0;
  for (const auto& group : groups) {
    for (const auto& rule : group["rules"]) {
      if (rule["type"] != "alerting") continue;
      ++alerting_rules;
      EXPECT_EQ(rule["health"], "ok") << rule.dump();
      EXPECT_NE(rule["state"], "firing") << rule.dump();
    }
  }
  EXPECT_GE(alerting_rules, 4) << rules;

  int promtool = -1;
  const std::string checked = Shell(absl::StrCat("curl -s --max-time 5 http://127.0.0.1:",
                                               server.metrics_port(),
                                               "/metrics | promtool check metrics 2>&1"),
                                  &promtool);
  EXPECT_EQ(promtool, 0) << checked;
  EXPECT_EQ(server.Stop(SIGTERM, absl::Seconds(15)), 0);
}

// Connections that never complete a request, held against 127.0.0.1:port from 127.0.0.2 and up
// (40 per address: the server limits connections per address, and Prometheus scrapes from
// 127.0.0.1). Idle ones send nothing; slow ones send a request head's start, then a byte a
// second. Whatever the server closes (its idle timeout) is opened again at once, until destroyed.
// Connects do not wait: a connection the server has not accepted yet is held all the same.
class HostileClients {
 public:
  HostileClients(int port, int idle, int slow) : port_(port) {
    for (int i = 0; i < idle + slow; ++i) {
      clients_.push_back({-1, i >= idle, false, absl::StrCat("127.0.0.", 2 + i / 40)});
      Open(clients_.back());
    }
    thread_ = std::thread([this] { Loop(); });
  }
  ~HostileClients() {
    stop_.store(true);
    thread_.join();
    for (const Client& c : clients_) {
      if (c.fd >= 0) close(c.fd);
    }
  }
  int open() const { return open_.load(); }
  int reopened() const { return reopened_.load(); }

 private:
  struct Client {
    int fd;
    bool slow;
    bool started;  // a slow one has sent its request's start
    std::string source;
  };

  void Open(Client& c) {
    c.started = false;
    c.fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    sockaddr_in from{};
    from.sin_family = AF_INET;
    inet_pton(AF_INET, c.source.c_str(), &from.sin_addr);
    sockaddr_in to{};
    to.sin_family = AF_INET;
    to.sin_port = htons(static_cast<uint16_t>(port_));
    to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (bind(c.fd, reinterpret_cast<sockaddr*>(&from), sizeof(from)) != 0 ||
        (connect(c.fd, reinterpret_cast<sockaddr*>(&to), sizeof(to)) != 0 &&
         errno != EINPROGRESS)) {
      close(c.fd);
      c.fd = -1;
      return;
    }
    ++open_;
  }

  void Loop() {
    const std::string start = "GET /metrics HTTP/1.1\r\nHost: x\r\nX-Slow: ";
    absl::Time next_byte = absl::Now() + absl::Seconds(1);
    while (!stop_.load()) {
      std::vector<pollfd> fds;
      for (const Client& c : clients_) {
        fds.push_back({c.fd, static_cast<short>(POLLIN | (c.slow && !c.started ? POLLOUT : 0)), 0});
      }
      poll(fds.data(), fds.size(), 100);
      for (size_t i = 0; i < clients_.size(); ++i) {
        Client& c = clients_[i];
        if (c.fd < 0) {
          Open(c);
          continue;
        }
        const short events = fds[i].revents;
        if ((events & (POLLIN | POLLHUP | POLLERR)) != 0) {
          char buffer[4096];
          const ssize_t n = recv(c.fd, buffer, sizeof(buffer), MSG_DONTWAIT);
          if (n > 0 || (n < 0 && (errno == EAGAIN || errno == EINTR))) continue;
          close(c.fd);  // closed by the server (or refused)
          c.fd = -1;
          --open_;
          ++reopened_;
          Open(c);
        } else if ((events & POLLOUT) != 0) {  // connected
          send(c.fd, start.data(), start.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
          c.started = true;
        }
      }
      if (absl::Now() >= next_byte) {
        for (const Client& c : clients_) {
          if (c.started) send(c.fd, "a", 1, MSG_NOSIGNAL | MSG_DONTWAIT);
        }
        next_byte += absl::Seconds(1);
      }
    }
  }

  const int port_;
  std::vector<Client> clients_;
  std::atomic<bool> stop_{false};
  std::atomic<int> open_{0};
  std::atomic<int> reopened_{0};
  std::thread thread_;
};

TEST(PrometheusScrapeTest, ScrapesStayUpAndFastWhileHundredsOfConnectionsStallTheEndpoint) {
  testing::ServerProcess server;
  PrometheusProcess prometheus;
  int port = 0;
  ASSERT_NO_FATAL_FAILURE(StartScraped(server, prometheus, &port));
  ASSERT_EQ(AwaitValue(prometheus, "up{job=\"mambabev\"}", 1), 1) << prometheus.log();

  HostileClients hostile(server.metrics_port(), /*idle=*/160, /*slow=*/40);
  EXPECT_EQ(hostile.open(), 200);
  // 12 s of 1 s scrapes with the connections held (twice the server's idle timeout, so some
  // are closed by it and opened again); the 8 s window below lies inside them.
  absl::SleepFor(absl::Seconds(12));
  const std::string job = "{job=\"mambabev\"}";
  EXPECT_EQ(prometheus.Query("min_over_time(up" + job + "[8s])"), 1) << prometheus.log();
  EXPECT_GE(prometheus.Query("count_over_time(up" + job + "[8s])"), 6);
  const double slowest = prometheus.Query("max_over_time(scrape_duration_seconds" + job + "[8s])");
  EXPECT_LT(slowest, 1.0);
  // Fresh samples of the server's own series (`up` is written even for a failed scrape).
  EXPECT_LT(prometheus.Query("time() - timestamp(mambabev_queue_depth" + job + ")"), 3.0);
  std::printf("slowest scrape with 200 stalled connections held: %.1f ms; %d held, %d reopened\n",
              slowest * 1e3, hostile.open(), hostile.reopened());
  EXPECT_GE(hostile.open(), 190);
  EXPECT_GT(hostile.reopened(), 0) << "the server's idle timeout closed none";
  EXPECT_EQ(server.Stop(SIGTERM, absl::Seconds(15)), 0);
}

}  // namespace
}  // namespace mambabev
