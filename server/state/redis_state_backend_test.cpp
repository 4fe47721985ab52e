// The Redis backend against a real redis-server started here.
#include "server/state/redis_state_backend.h"

#include <gtest/gtest.h>

#include "tests/redis_process.h"

namespace mambabev::server {
namespace {

using testing::RedisProcess;

RedisStateOptions OptionsFor(const RedisProcess& redis) {
  RedisStateOptions o;
  EXPECT_TRUE(ParseRedisAddress(redis.address(), &o).ok());
  o.timeout_ms = 500;
  o.retry_after_ms = 0;
  return o;
}

TEST(RedisStateBackendTest, StoresBinaryValuesWithTheirExpiry) {
  RedisProcess redis;
  ASSERT_TRUE(redis.Start());
  RedisStateBackend backend(OptionsFor(redis));
  std::string value = "a\0b\r\n";
  value += std::string(3 << 20, '\x7f');  // 3 MiB, like a small map
  ASSERT_TRUE(backend.Set("mambabev:session:1:t:s", value, 90'000).ok());
  absl::StatusOr<std::optional<std::string>> got = backend.Get("mambabev:session:1:t:s", value.size());
  ASSERT_TRUE(got.ok()) << got.status();
  ASSERT_TRUE(got->has_value());
  EXPECT_EQ(**got, value);
  const int pttl = std::stoi(redis.Cli("PTTL mambabev:session:1:t:s"));
  EXPECT_GT(pttl, 80'000);
  EXPECT_LE(pttl, 90'000);
  absl::StatusOr<std::optional<std::string>> absent = backend.Get("mambabev:session:1:t:other", 100);
  ASSERT_TRUE(absent.ok());
  EXPECT_FALSE(absent->has_value());
}

TEST(RedisStateBackendTest, AValueLongerThanAskedForIsCutAfterOneByteMore) {
  RedisProcess redis;
  ASSERT_TRUE(redis.Start());
  RedisStateBackend backend(OptionsFor(redis));
  ASSERT_TRUE(backend.Set("big", std::string(1 << 20, 'x'), 90'000).ok());
  absl::StatusOr<std::optional<std::string>> got = backend.Get("big", 1000);
  ASSERT_TRUE(got.ok() && got->has_value()) << got.status();
  EXPECT_EQ((*got)->size(), 1001u);
  ASSERT_TRUE(backend.Set("exact", "12345", 90'000).ok());
  EXPECT_EQ(**backend.Get("exact", 5), "12345");
}

TEST(RedisStateBackendTest, ADeadRedisIsUnavailableAndAComebackIsUsedAgain) {
  RedisProcess redis;
  ASSERT_TRUE(redis.Start());
  RedisStateOptions o = OptionsFor(redis);
  o.retry_after_ms = 60'000;
  RedisStateBackend pausing(o);
  RedisStateBackend eager(OptionsFor(redis));
  ASSERT_TRUE(pausing.Set("k", "v", 1000).ok());
  ASSERT_TRUE(eager.Set("k", "v", 1000).ok());
  redis.Kill();
  EXPECT_EQ(pausing.Get("k", 100).status().code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(eager.Set("k", "v", 1000).code(), absl::StatusCode::kUnavailable);
  // Within the pause no connection is tried: the answer says so.
  EXPECT_NE(pausing.Get("k", 100).status().message().find("down (retrying after a pause)"),
            std::string::npos);
  ASSERT_TRUE(redis.Start());  // the same port again, empty
  EXPECT_TRUE(eager.Set("k", "back", 1000).ok());  // a fresh connection
  EXPECT_EQ(pausing.Get("k", 100).status().code(), absl::StatusCode::kUnavailable);  // still pausing
  EXPECT_EQ(**eager.Get("k", 100), "back");
}

TEST(RedisStateBackendTest, NobodyListeningIsUnavailable) {
  RedisStateOptions o;
  o.port = testing::FreePort();
  RedisStateBackend backend(o);
  absl::StatusOr<std::optional<std::string>> got = backend.Get("k", 100);
  EXPECT_EQ(got.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_NE(got.status().message().find("Connection refused"), std::string::npos)
      << got.status().message();
}

TEST(RedisStateBackendTest, ParsesHostAndPort) {
  RedisStateOptions o;
  ASSERT_TRUE(ParseRedisAddress("redis.cache:6380", &o).ok());
  EXPECT_EQ(o.host, "redis.cache");
  EXPECT_EQ(o.port, 6380);
  for (const char* bad : {"", "redis", ":6379", "redis:0", "redis:65536", "redis:x"}) {
    EXPECT_EQ(ParseRedisAddress(bad, &o).code(), absl::StatusCode::kInvalidArgument) << bad;
  }
}

}  // namespace
}  // namespace mambabev::server
