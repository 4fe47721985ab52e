// build/bin/mambabev-server's log (server/core/log.h, docs/operations.md "Logs") as an operator
// reads it: the start-up summary with the session capacity the flags imply, every line a JSON
// object with --log_format=json, refused flags named, and no bearer token, tenant or session id.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <regex>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "tests/server_process.h"
#include "tests/test_server.h"

namespace mambabev {
namespace {

using testing::AwaitServing;
using testing::LogField;
using testing::LogLinesOf;

// The small preset's BEV map: 20 x 20 cells x 64 channels of float32.
constexpr int64_t kSmallStateBytes = 20 * 20 * 64 * 4;

// Starts the small preset with `flags`, waits for SERVING and the start-up summary, runs `use`
// against it, sends SIGTERM; returns the whole stderr. Fails the test when the server does not
// serve or exit 0.
template <typename Use>
std::string ServeThenStop(std::vector<std::string> flags, Use use) {
  for (const char* flag : {"--metrics_listen=", "--preset=small", "--threads=1",
                           "--preprocess_threads=1"}) {
    flags.push_back(flag);
  }
  testing::ServerProcess process;
  const int port = process.Start(flags);
  EXPECT_GT(port, 0) << process.log();
  if (port > 0) {
    std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(port);
    EXPECT_TRUE(AwaitServing(*client)) << "never SERVING";
    EXPECT_TRUE(process.AwaitLogLine("serving")) << process.log();
    use(port);
  }
  EXPECT_EQ(process.Stop(SIGTERM, absl::Seconds(30)), 0);
  return process.log() + process.RestOfLog();
}

TEST(ServerLogTest, TheStartUpSummaryStatesTheSessionCapacityTheFlagsImplyAndWhichLimitBinds) {
  // Room for three maps and a half: --max_state_bytes binds, not --max_sessions.
  const int64_t state_bytes = 3 * kSmallStateBytes + kSmallStateBytes / 2;
  const std::string log = ServeThenStop(
      {"--max_sessions=64", "--max_state_bytes=" + std::to_string(state_bytes)}, [](int) {});
  const std::vector<std::string> serving = LogLinesOf(log, "serving");
  ASSERT_EQ(serving.size(), 1u) << log;
  EXPECT_NE(serving[0].find(" info  serving port="), std::string::npos) << serving[0];
  EXPECT_EQ(LogField(serving[0], "session_capacity"), "3");
  EXPECT_EQ(LogField(serving[0], "max_sessions"), "64");
  EXPECT_EQ(LogField(serving[0], "max_state_bytes"), std::to_string(state_bytes));
  EXPECT_EQ(LogField(serving[0], "state_bytes_per_session"), std::to_string(kSmallStateBytes));
  EXPECT_EQ(LogField(serving[0], "model"), "small");
  EXPECT_EQ(LogField(serving[0], "device"), "cpu");
  EXPECT_EQ(LogField(serving[0], "dtype"), "float32");
  EXPECT_EQ(LogField(serving[0], "torch_threads"), "1");
  EXPECT_EQ(LogField(serving[0], "preprocess_threads"), "1");
  EXPECT_EQ(LogField(serving[0], "opencv_threads"), "1");
  EXPECT_EQ(LogField(serving[0], "max_batch_size"), "4");
  const std::vector<std::string> limited = LogLinesOf(log, "session_capacity_limited");
  ASSERT_EQ(limited.size(), 1u) << log;
  EXPECT_NE(limited[0].find(" warn  session_capacity_limited "), std::string::npos) << limited[0];
  EXPECT_EQ(LogField(limited[0], "session_capacity"), "3");
  EXPECT_EQ(LogField(limited[0], "limit"), "max_state_bytes");
  EXPECT_EQ(LogField(limited[0], "max_sessions"), "64");
  // The load is timed, and the shutdown is told.
  ASSERT_EQ(LogLinesOf(log, "model_load_start").size(), 1u) << log;
  const std::vector<std::string> loaded = LogLinesOf(log, "model_load_end");
  ASSERT_EQ(loaded.size(), 1u) << log;
  EXPECT_GT(std::stod(LogField(loaded[0], "elapsed_s")), 0.0) << loaded[0];
  const std::vector<std::string> signal = LogLinesOf(log, "signal_received");
  ASSERT_EQ(signal.size(), 1u) << log;
  EXPECT_EQ(LogField(signal[0], "signal"), "SIGTERM");
  const std::vector<std::string> drain_end = LogLinesOf(log, "drain_end");
  ASSERT_EQ(drain_end.size(), 1u) << log;
  EXPECT_EQ(LogField(drain_end[0], "in_time"), "true");
  EXPECT_EQ(LogField(drain_end[0], "frames_finished"), "0");
  EXPECT_EQ(LogField(drain_end[0], "frames_unstarted"), "0");
}

// The live viewer's queues count in the memory bound: every viewer's --viewer_queue_bytes, the
// pending frames' 32 MiB and 64 pending results (the small preset's 100 detections of 512 bytes).
TEST(ServerLogTest, TheViewersQueuesAreInTheMemoryBound) {
  const std::string without = ServeThenStop({}, [](int) {});
  const std::string with = ServeThenStop(
      {"--viewer_listen=127.0.0.1:0", "--max_viewers=3", "--viewer_queue_bytes=1000000"}, [](int) {});
  const std::vector<std::string> off = LogLinesOf(without, "serving");
  const std::vector<std::string> on = LogLinesOf(with, "serving");
  ASSERT_EQ(off.size(), 1u) << without;
  ASSERT_EQ(on.size(), 1u) << with;
  EXPECT_EQ(LogField(off[0], "memory_viewer_bytes"), "0");
  EXPECT_EQ(LogField(on[0], "memory_viewer_bytes"),
            std::to_string(3 * 1'000'000 + (int64_t{32} << 20) + 64 * 100 * 512));
}

TEST(ServerLogTest, WithJsonEveryLineIsAnObjectWithTimeLevelAndEventInOrder) {
  const std::string log = ServeThenStop({"--log_format=json"}, [](int port) {
    std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(port);
    const v1::ModelInfo info = client->GetModelInfo().value();
    EXPECT_TRUE(client->Detect(testing::SceneFrame(info, "json", 0, true)).ok());
  });
  const std::regex time(R"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{6}Z)");
  const std::set<std::string> levels = {"debug", "info", "warn", "error"};
  std::vector<std::string> events;
  nlohmann::json serving;
  for (const absl::string_view line : absl::StrSplit(log, '\n', absl::SkipEmpty())) {
    const nlohmann::json object = nlohmann::json::parse(line, nullptr, /*allow_exceptions=*/false);
    ASSERT_TRUE(object.is_object()) << line;
    ASSERT_TRUE(object["time"].is_string()) << line;
    EXPECT_TRUE(std::regex_match(object["time"].get<std::string>(), time)) << line;
    ASSERT_TRUE(object["level"].is_string()) << line;
    EXPECT_EQ(levels.count(object["level"].get<std::string>()), 1u) << line;
    ASSERT_TRUE(object["event"].is_string()) << line;
    events.push_back(object["event"].get<std::string>());
    if (events.back() == "serving") serving = object;
  }
  EXPECT_EQ(events, (std::vector<std::string>{"listening", "model_load_start", "model_load_end",
                                              "serving", "signal_received", "drain_start",
                                              "drain_end"}));
  // The default state budget (1 GiB) holds more than --max_sessions: no warning.
  EXPECT_EQ(serving["session_capacity"], 64);
  EXPECT_EQ(serving["max_state_bytes"], int64_t{1} << 30);
  EXPECT_EQ(serving["opencv_threads"], 1);
}

// A value a flag cannot take ends the server with exit code 2 and a config_refused line naming
// the flag, in the format asked for, before anything listens.
TEST(ServerLogTest, ARefusedFlagIsLoggedByNameAndEndsTheServerWithExitTwo) {
  const std::vector<std::pair<std::vector<std::string>, std::string>> cases = {
      {{"--when_full=sometimes"}, "when_full"},
      {{"--opencv_threads=-1"}, "opencv_threads"},
      {{"--log_level=verbose"}, "log_level"},
      {{"--threads=many"}, "threads"},
      {{"--model=/m", "--preset=tiny"}, "model"},
  };
  for (const auto& [flags, flag] : cases) {
    testing::ServerProcess process;
    EXPECT_EQ(process.Start(flags), 0) << process.log();
    EXPECT_EQ(process.Stop(0, absl::Seconds(10)), 2) << flag;
    const std::vector<std::string> refused =
        LogLinesOf(process.log() + process.RestOfLog(), "config_refused");
    ASSERT_EQ(refused.size(), 1u) << flag << ": " << process.log();
    EXPECT_EQ(LogField(refused[0], "flag"), flag) << refused[0];
    EXPECT_NE(LogField(refused[0], "reason").find("--" + flag), std::string::npos) << refused[0];
  }
  testing::ServerProcess json;
  EXPECT_EQ(json.Start({"--log_format=json", "--when_full=sometimes"}), 0);
  EXPECT_EQ(json.Stop(0, absl::Seconds(10)), 2);
  const nlohmann::json line = nlohmann::json::parse(json.log() + json.RestOfLog());
  EXPECT_EQ(line["event"], "config_refused");
  EXPECT_EQ(line["level"], "error");
  EXPECT_EQ(line["flag"], "when_full");
  EXPECT_EQ(line["reason"], "--when_full: expected evict or refuse, got \"sometimes\"");
}

// Bearer tokens (used and refused), the tenant they name and a session's id never reach the log,
// even at debug level.
TEST(ServerLogTest, NoTokenTenantOrSessionIdIsEverLogged) {
  constexpr char kToken[] = "tok-3f9a1c5e77d2-secret";
  constexpr char kWrongToken[] = "tok-wrong-8b0d44e1";
  constexpr char kTenant[] = "tenant-quokka";
  constexpr char kSession[] = "session-6c2f-private";
  char dir[] = "/tmp/mambabev-log-test-XXXXXX";
  ASSERT_NE(mkdtemp(dir), nullptr);
  const std::string tokens = std::string(dir) + "/tokens";
  std::ofstream(tokens) << kToken << " " << kTenant << "\n";
  const std::string log = ServeThenStop(
      {"--auth_tokens_file=" + tokens, "--log_level=debug"}, [&](int port) {
        client::ClientOptions options;
        options.target = "127.0.0.1:" + std::to_string(port);
        options.bearer_token = kToken;
        std::unique_ptr<client::MambaBevClient> client =
            client::MambaBevClient::Create(options).value();
        const v1::ModelInfo info = client->GetModelInfo().value();
        EXPECT_TRUE(client->Detect(testing::SceneFrame(info, kSession, 0, true)).ok());
        options.bearer_token = kWrongToken;
        EXPECT_EQ(client::MambaBevClient::Create(options).value()->GetModelInfo().status().code(),
                  absl::StatusCode::kUnauthenticated);
      });
  std::remove(tokens.c_str());
  std::remove(dir);
  ASSERT_EQ(LogLinesOf(log, "serving").size(), 1u) << log;
  EXPECT_EQ(LogField(LogLinesOf(log, "serving")[0], "auth"), "bearer_tokens");
  for (const char* secret : {kToken, kWrongToken, kTenant, kSession}) {
    EXPECT_EQ(log.find(secret), std::string::npos) << secret << " in:\n" << log;
  }
}

}  // namespace
}  // namespace mambabev
