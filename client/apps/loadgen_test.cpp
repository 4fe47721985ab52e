#include "client/apps/loadgen.h"

#include <gtest/gtest.h>

namespace mambabev::client {
namespace {

SessionTally::Result Ok(double latency_ms, int batch, int64_t inference_us) {
  SessionTally::Result r;
  r.latency_ms = latency_ms;
  r.batch_size = batch;
  r.queue_us = 1000;
  r.preprocess_us = 2000;
  r.inference_us = inference_us;
  r.total_us = 3000 + inference_us;
  return r;
}

SessionTally::Result Failed(absl::StatusCode code) {
  SessionTally::Result r;
  r.code = static_cast<int>(code);
  r.latency_ms = 1000.0;  // never counted: only OK results have a latency
  return r;
}

TEST(PercentileTest, NearestRank) {
  std::vector<double> v = {5, 1, 4, 2, 3};
  EXPECT_EQ(Percentile(v, 50), 3);
  EXPECT_EQ(Percentile(v, 90), 5);
  EXPECT_EQ(Percentile(v, 20), 1);
  EXPECT_EQ(Percentile(v, 21), 2);
  std::vector<double> none;
  EXPECT_EQ(Percentile(none, 99), 0);
}

TEST(SummarizeTest, EverySentFrameIsAResultOrAnError) {
  SessionTally a;  // 4 sent: 3 OK, 1 refused
  a.sent = 4;
  a.results = {Ok(10, 1, 40'000), Ok(20, 2, 60'000), Failed(absl::StatusCode::kResourceExhausted),
               Ok(30, 2, 80'000)};
  SessionTally b;  // 5 sent: 1 OK, 1 out of range, 3 lost when the server went away
  b.sent = 5;
  b.results = {Ok(40, 1, 20'000), Failed(absl::StatusCode::kOutOfRange)};
  b.finish = absl::UnavailableError("shutting down");
  b.without_history = 1;  // restarted on another replica after two reopened streams
  a.restored = 2;         // moved twice, continued from the state tier each time
  b.stream_restarts = 2;
  SessionTally c;  // the stream ended OK yet one frame has no result
  c.sent = 1;

  const LoadReport report = Summarize({a, b, c}, 2.0);
  EXPECT_EQ(report.sessions, 3);
  EXPECT_EQ(report.frames_sent, 10);
  EXPECT_EQ(report.results, 4);
  EXPECT_EQ(report.errors, (std::map<std::string, int64_t>{{"RESOURCE_EXHAUSTED", 1},
                                                           {"OUT_OF_RANGE", 1},
                                                           {"UNAVAILABLE", 3},
                                                           {"UNKNOWN", 1}}));
  EXPECT_EQ(report.unanswered, 4);
  EXPECT_EQ(report.without_history, 1);
  EXPECT_EQ(report.restored, 2);
  EXPECT_EQ(report.stream_restarts, 2);
  EXPECT_EQ(report.frames_sent, report.results + report.TotalErrors());
  EXPECT_DOUBLE_EQ(report.throughput_fps, 2.0);
  EXPECT_EQ(report.latency_ms.p50, 20);
  EXPECT_EQ(report.latency_ms.p90, 40);
  EXPECT_EQ(report.latency_ms.max, 40);
  EXPECT_DOUBLE_EQ(report.latency_ms.mean, 25);
  EXPECT_DOUBLE_EQ(report.queue_ms, 1.0);
  EXPECT_DOUBLE_EQ(report.preprocess_ms, 2.0);
  EXPECT_DOUBLE_EQ(report.inference_ms, 50.0);
  EXPECT_DOUBLE_EQ(report.server_total_ms, 53.0);
  EXPECT_EQ(report.batch_sizes, (std::map<int, int64_t>{{1, 2}, {2, 2}}));
  EXPECT_DOUBLE_EQ(report.mean_batch_size, 1.5);
  EXPECT_EQ(report.stream_status, (std::map<std::string, int64_t>{{"OK", 2}, {"UNAVAILABLE", 1}}));

  const nlohmann::ordered_json j = report.ToJson();
  EXPECT_EQ(j["frames_sent"], 10);
  EXPECT_EQ(j["results"], 4);
  EXPECT_EQ(j["errors"]["UNAVAILABLE"], 3);
  EXPECT_EQ(j["latency_ms"]["p99"], 40.0);
  EXPECT_EQ(j["batch_sizes"]["2"], 2);
  EXPECT_EQ(j["mean_batch_size"], 1.5);
  EXPECT_EQ(j["without_history"], 1);
  EXPECT_EQ(j["restored"], 2);
  EXPECT_EQ(j["stream_restarts"], 2);
}

TEST(SummarizeTest, NothingSentIsAnEmptyReport) {
  const LoadReport report = Summarize({SessionTally{}}, 0.0);
  EXPECT_EQ(report.frames_sent, 0);
  EXPECT_EQ(report.results, 0);
  EXPECT_TRUE(report.errors.empty());
  EXPECT_EQ(report.throughput_fps, 0.0);
  EXPECT_EQ(report.mean_batch_size, 0.0);
}

TEST(RunLoadTest, RejectsOptionsWithoutAnEnd) {
  ClientOptions client_options;
  client_options.target = "127.0.0.1:1";
  std::unique_ptr<MambaBevClient> client = MambaBevClient::Create(client_options).value();
  LoadgenOptions options;
  options.frames = 0;
  options.duration_s = 0;
  EXPECT_EQ(RunLoad(client.get(), options).status().code(), absl::StatusCode::kInvalidArgument);
  options.frames = 1;
  options.sessions = 0;
  EXPECT_EQ(RunLoad(client.get(), options).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace mambabev::client
