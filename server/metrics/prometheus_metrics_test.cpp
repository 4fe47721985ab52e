// PrometheusMetrics records each observer event as the documented metric, and MetricsHttpServer
// serves the registry over HTTP (a real socket on 127.0.0.1).
#include "server/metrics/prometheus_metrics.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <string>

#include <prometheus/text_serializer.h>

#include "server/metrics/metrics_http_server.h"

namespace mambabev::server {
namespace {

std::string Text(const PrometheusMetrics& metrics) {
  return prometheus::TextSerializer().Serialize(metrics.registry()->Collect());
}

// Whether the exposition has the line "<series> <value>".
bool HasSample(const std::string& text, const std::string& series, const std::string& value) {
  return text.find("\n" + series + " " + value + "\n") != std::string::npos;
}

TEST(PrometheusMetricsTest, FramesAreCountedByStatusCodeAcceptedOrRefused) {
  PrometheusMetrics m;
  StageTimings t;
  t.queue_us = 2000;
  t.preprocess_us = 3000;
  t.inference_us = 40000;
  t.total_us = 45000;
  m.OnFrameFinished(absl::OkStatus(), t);
  m.OnFrameFinished(absl::OkStatus(), t);
  m.OnFrameFinished(absl::InternalError("boom"), StageTimings());
  m.OnRejected(RejectReason::kQueueFull);
  m.OnRejected(RejectReason::kRateLimited);
  m.OnRejected(RejectReason::kUnknownSession);
  const std::string text = Text(m);
  EXPECT_TRUE(HasSample(text, "mambabev_frames_total{code=\"OK\"}", "2")) << text;
  EXPECT_TRUE(HasSample(text, "mambabev_frames_total{code=\"INTERNAL\"}", "1"));
  EXPECT_TRUE(HasSample(text, "mambabev_frames_total{code=\"RESOURCE_EXHAUSTED\"}", "2"));
  EXPECT_TRUE(HasSample(text, "mambabev_frames_total{code=\"FAILED_PRECONDITION\"}", "1"));
  EXPECT_TRUE(HasSample(text, "mambabev_frames_rejected_total{reason=\"queue_full\"}", "1"));
  EXPECT_TRUE(HasSample(text, "mambabev_frames_rejected_total{reason=\"rate_limited\"}", "1"));
  EXPECT_TRUE(HasSample(text, "mambabev_frames_rejected_total{reason=\"sessions_full\"}", "0"));
  // Latency histograms see the two successful frames only, in seconds.
  EXPECT_TRUE(HasSample(text, "mambabev_frame_latency_seconds_count", "2"));
  EXPECT_TRUE(HasSample(text, "mambabev_frame_latency_seconds_sum", "0.09"));
  EXPECT_TRUE(HasSample(text, "mambabev_frame_latency_seconds_bucket{le=\"0.025\"}", "0"));
  EXPECT_TRUE(HasSample(text, "mambabev_frame_latency_seconds_bucket{le=\"0.05\"}", "2"));
  EXPECT_TRUE(HasSample(text, "mambabev_stage_latency_seconds_sum{stage=\"inference\"}", "0.08"));
  EXPECT_TRUE(HasSample(text, "mambabev_stage_latency_seconds_count{stage=\"queue\"}", "2"));
}

TEST(PrometheusMetricsTest, GaugesFollowTheLatestValueAndSessionsByReason) {
  PrometheusMetrics m;
  m.OnQueueDepth(5);
  m.OnQueueDepth(3);
  m.OnFramesInFlight(7);
  m.OnSessionCount(2, 1 << 20);
  m.OnStreamCount(4);
  m.OnBatch(3, 1000);
  m.OnBatch(8, 1000);
  m.OnSessionStarted();
  m.OnSessionStarted();
  m.OnSessionEnded("tenant-a", "secret-session-id", SessionEndReason::kLruEviction);
  m.OnHistoryReset(HistoryResetReason::kTimeGap);
  m.OnResultWritten(1500);
  m.OnUnauthenticated();
  EXPECT_FALSE(m.serving());
  m.OnServing(true);
  EXPECT_TRUE(m.serving());
  m.OnSessionCapacity(26);
  std::string text = Text(m);
  EXPECT_TRUE(HasSample(text, "mambabev_queue_depth", "3")) << text;
  EXPECT_TRUE(HasSample(text, "mambabev_session_capacity", "26"));
  EXPECT_TRUE(HasSample(text, "mambabev_frames_in_flight", "7"));
  EXPECT_TRUE(HasSample(text, "mambabev_sessions_active", "2"));
  EXPECT_TRUE(HasSample(text, "mambabev_session_state_bytes", "1048576"));
  EXPECT_TRUE(HasSample(text, "mambabev_streams_active", "4"));
  EXPECT_TRUE(HasSample(text, "mambabev_batch_size_count", "2"));
  EXPECT_TRUE(HasSample(text, "mambabev_batch_size_sum", "11"));
  EXPECT_TRUE(HasSample(text, "mambabev_batch_size_bucket{le=\"4\"}", "1"));
  EXPECT_TRUE(HasSample(text, "mambabev_sessions_started_total", "2"));
  EXPECT_TRUE(HasSample(text, "mambabev_sessions_ended_total{reason=\"lru_eviction\"}", "1"));
  EXPECT_TRUE(HasSample(text, "mambabev_sessions_ended_total{reason=\"idle_ttl\"}", "0"));
  EXPECT_TRUE(HasSample(text, "mambabev_history_resets_total{reason=\"time_gap\"}", "1"));
  EXPECT_TRUE(HasSample(text, "mambabev_stage_latency_seconds_count{stage=\"write\"}", "1"));
  EXPECT_TRUE(HasSample(text, "mambabev_unauthenticated_calls_total", "1"));
  EXPECT_TRUE(HasSample(text, "mambabev_serving", "1"));
  EXPECT_TRUE(HasSample(text, "mambabev_worker_healthy", "1"));
  // No session data in the exposition.
  EXPECT_EQ(text.find("secret-session-id"), std::string::npos);
  EXPECT_EQ(text.find("tenant-a"), std::string::npos);

  m.OnModelFailure(absl::InternalError("CUDA error"), /*worker_broken=*/false);
  text = Text(m);
  EXPECT_TRUE(HasSample(text, "mambabev_worker_healthy", "1"));
  EXPECT_TRUE(HasSample(text, "mambabev_worker_failures_total", "1"));
  m.OnModelFailure(absl::InternalError("CUDA error"), /*worker_broken=*/true);
  m.SetModelInfo({"small", "sha256:abc", "cpu"});
  text = Text(m);
  EXPECT_TRUE(HasSample(text, "mambabev_worker_healthy", "0"));
  EXPECT_TRUE(HasSample(text, "mambabev_worker_failures_total", "2"));
  EXPECT_TRUE(HasSample(
      text, "mambabev_model_info{device=\"cpu\",preset=\"small\",weights=\"sha256:abc\"}", "1"))
      << text;
}

// Sends `request` to 127.0.0.1:port and returns the whole response.
std::string HttpExchange(int port, const std::string& request) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<uint16_t>(port));
  ::inet_pton(AF_INET, "127.0.0.1", &address.sin_addr);
  if (::connect(fd, reinterpret_cast<const sockaddr*>(&address), sizeof(address)) != 0) {
    ::close(fd);
    return "connect failed";
  }
  ::send(fd, request.data(), request.size(), MSG_NOSIGNAL);
  std::string response;
  char buffer[4096];
  ssize_t n = 0;
  while ((n = ::recv(fd, buffer, sizeof(buffer), 0)) > 0) response.append(buffer, n);
  ::close(fd);
  return response;
}

TEST(MetricsHttpServerTest, ServesTheRegistryAtMetricsAndNothingElse) {
  PrometheusMetrics m;
  m.OnQueueDepth(9);
  auto server = MetricsHttpServer::Serve("127.0.0.1:0", m.registry()).value();
  ASSERT_GT(server->port(), 0);
  const std::string ok = HttpExchange(server->port(), "GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n");
  EXPECT_EQ(ok.rfind("HTTP/1.1 200 OK\r\n", 0), 0u) << ok;
  EXPECT_NE(ok.find("Content-Type: text/plain; version=0.0.4"), std::string::npos);
  EXPECT_NE(ok.find("\nmambabev_queue_depth 9\n"), std::string::npos) << ok;
  const std::string body = ok.substr(ok.find("\r\n\r\n") + 4);
  EXPECT_NE(ok.find("Content-Length: " + std::to_string(body.size()) + "\r\n"), std::string::npos);

  const std::string head = HttpExchange(server->port(), "HEAD /metrics HTTP/1.1\r\n\r\n");
  EXPECT_EQ(head.rfind("HTTP/1.1 200 OK\r\n", 0), 0u);
  EXPECT_EQ(head.substr(head.find("\r\n\r\n") + 4), "");
  EXPECT_EQ(HttpExchange(server->port(), "GET /sessions HTTP/1.1\r\n\r\n").rfind("HTTP/1.1 404", 0), 0u);
  EXPECT_EQ(HttpExchange(server->port(), "POST /metrics HTTP/1.1\r\n\r\n").rfind("HTTP/1.1 405", 0), 0u);
  EXPECT_EQ(HttpExchange(server->port(), "garbage request\r\n\r\n").rfind("HTTP/1.1 400", 0), 0u);
  const std::string huge(10 << 10, 'x');
  EXPECT_EQ(HttpExchange(server->port(), huge).rfind("HTTP/1.1 414", 0), 0u);
}

TEST(MetricsHttpServerTest, RefusesAMalformedOrTakenAddress) {
  PrometheusMetrics m;
  EXPECT_EQ(MetricsHttpServer::Serve("9464", m.registry()).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(MetricsHttpServer::Serve("not-an-ip:9464", m.registry()).status().code(),
            absl::StatusCode::kInvalidArgument);
  auto first = MetricsHttpServer::Serve("127.0.0.1:0", m.registry()).value();
  const absl::Status taken =
      MetricsHttpServer::Serve("127.0.0.1:" + std::to_string(first->port()), m.registry()).status();
  EXPECT_EQ(taken.code(), absl::StatusCode::kUnavailable) << taken;
}

}  // namespace
}  // namespace mambabev::server
