// The server log's two line formats, its level filter and its names (server/core/log.h).
#include "server/core/log.h"

#include <gtest/gtest.h>

#include <regex>
#include <string>

#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "server/core/testing/log_capture.h"

namespace mambabev::server {
namespace {

using testing::LogCapture;

constexpr char kTime[] = R"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{6}Z)";

TEST(LogTest, TextIsTimeLevelEventThenFieldsInOrderWithOddStringsQuoted) {
  LogCapture log(LogFormat::kText, LogLevel::kInfo);
  Log(LogLevel::kWarn, "session_capacity_limited",
      {{"capacity", 3}, {"binding", "max_state_bytes"}, {"ratio", 0.5}, {"fp16", false},
       {"reason", "say \"no\"\nnow"}, {"empty", ""}, {"eq", "a=b"}});
  ASSERT_EQ(log.lines().size(), 1u);
  const std::string line = log.lines()[0];
  EXPECT_TRUE(std::regex_match(
      line, std::regex(std::string(kTime) +
                       R"( warn  session_capacity_limited capacity=3 binding=max_state_bytes )"
                       R"(ratio=0\.5 fp16=false reason="say \\"no\\"\\nnow" empty="" eq="a=b")")))
      << line;
}

TEST(LogTest, JsonIsOneEscapedObjectPerLineWithTimeLevelEventFirst) {
  LogCapture log(LogFormat::kJson, LogLevel::kInfo);
  Log(LogLevel::kError, "model_failure",
      {{"batch_size", 4}, {"error", "line one\nline \"two\"\t\\"}, {"bytes", "\xff\xfe ok"}});
  Log(LogLevel::kInfo, "sigterm");
  ASSERT_EQ(log.lines().size(), 2u);
  const nlohmann::ordered_json first = nlohmann::ordered_json::parse(log.lines()[0]);
  std::vector<std::string> keys;
  for (const auto& item : first.items()) keys.push_back(item.key());
  EXPECT_EQ(keys, (std::vector<std::string>{"time", "level", "event", "batch_size", "error",
                                            "bytes"}));
  EXPECT_TRUE(std::regex_match(first["time"].get<std::string>(), std::regex(kTime)));
  EXPECT_EQ(first["level"], "error");
  EXPECT_EQ(first["event"], "model_failure");
  EXPECT_EQ(first["batch_size"], 4);
  EXPECT_EQ(first["error"], "line one\nline \"two\"\t\\");
  EXPECT_EQ(first["bytes"], "\xef\xbf\xbd\xef\xbf\xbd ok");  // U+FFFD for each invalid byte
  EXPECT_EQ(log.lines()[0].find('\n'), std::string::npos);
  const nlohmann::json second = nlohmann::json::parse(log.lines()[1]);
  EXPECT_EQ(second.size(), 3u);
  EXPECT_EQ(second["event"], "sigterm");
}

TEST(LogTest, TimeIsUtcWithMicroseconds) {
  LogCapture log(LogFormat::kJson, LogLevel::kInfo);
  const absl::Time before = absl::FromUnixMicros(absl::ToUnixMicros(absl::Now()));
  Log(LogLevel::kInfo, "tick");
  const absl::Time after = absl::Now();
  const std::string text = nlohmann::json::parse(log.lines().at(0))["time"].get<std::string>();
  absl::Time logged;
  std::string error;
  ASSERT_TRUE(absl::ParseTime(absl::RFC3339_full, text, &logged, &error)) << text << ": " << error;
  EXPECT_LE(before, logged) << text;
  EXPECT_LE(logged, after) << text;
}

TEST(LogTest, LinesBelowTheLeastLevelAreNotWritten) {
  LogCapture log(LogFormat::kText, LogLevel::kWarn);
  EXPECT_FALSE(LogEnabled(LogLevel::kDebug));
  EXPECT_FALSE(LogEnabled(LogLevel::kInfo));
  EXPECT_TRUE(LogEnabled(LogLevel::kWarn));
  Log(LogLevel::kDebug, "a");
  Log(LogLevel::kInfo, "b");
  Log(LogLevel::kWarn, "c");
  Log(LogLevel::kError, "d");
  ASSERT_EQ(log.lines().size(), 2u);
  EXPECT_NE(log.lines()[0].find(" warn  c"), std::string::npos) << log.lines()[0];
  EXPECT_NE(log.lines()[1].find(" error d"), std::string::npos) << log.lines()[1];
}

TEST(LogTest, NamesRoundTripAndOthersAreRefused) {
  for (LogLevel level : {LogLevel::kDebug, LogLevel::kInfo, LogLevel::kWarn, LogLevel::kError}) {
    EXPECT_EQ(LogLevelNamed(ToString(level)), level);
  }
  EXPECT_EQ(LogFormatNamed("text"), LogFormat::kText);
  EXPECT_EQ(LogFormatNamed("json"), LogFormat::kJson);
  EXPECT_EQ(LogLevelNamed("warning"), std::nullopt);
  EXPECT_EQ(LogLevelNamed("INFO"), std::nullopt);
  EXPECT_EQ(LogFormatNamed("logfmt"), std::nullopt);
}

}  // namespace
}  // namespace mambabev::server
