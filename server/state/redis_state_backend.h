// The session state tier's store on Redis (one connection, hiredis's blocking API): GETRANGE (so
// no value larger than asked for is ever read into memory), and SET with PX for the expiry.
//
// Deadlines: connecting, and every command, time out after `timeout_ms` (hiredis's socket
// timeouts), and a failed connection is not retried for `retry_after_ms`: while Redis is down or
// unreachable each call fails at once with UNAVAILABLE, so a dead Redis costs the serving path
// nothing but a counter. A timed-out or broken connection is dropped and made afresh on the next
// call after that pause.
//
// Threading: one thread at a time (SessionStateBackend's contract).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "server/core/session_state_backend.h"

struct redisContext;

namespace mambabev::server {

struct RedisStateOptions {
  std::string host = "127.0.0.1";
  int port = 6379;
  int64_t timeout_ms = 200;       // connect and each command; positive
  int64_t retry_after_ms = 1000;  // after a failure, calls fail at once for this long
};

// "HOST:PORT" (PORT 1..65535, HOST non-empty) into the options' host and port.
absl::Status ParseRedisAddress(const std::string& address, RedisStateOptions* options);

class RedisStateBackend final : public SessionStateBackend {
 public:
  explicit RedisStateBackend(RedisStateOptions options);
  ~RedisStateBackend() override;
  RedisStateBackend(const RedisStateBackend&) = delete;
  RedisStateBackend& operator=(const RedisStateBackend&) = delete;

  absl::StatusOr<std::optional<std::string>> Get(const std::string& key, size_t max_bytes) override;
  absl::Status Set(const std::string& key, std::string_view value, int64_t ttl_ms) override;

 private:
  // The connection, made if needed; UNAVAILABLE while pausing after a failure.
  absl::StatusOr<redisContext*> Connection();
  // Drops the connection and starts the pause; returns `error` as UNAVAILABLE.
  absl::Status Fail(const std::string& error);

  const RedisStateOptions options_;
  redisContext* context_ = nullptr;  // owned
  absl::Time retry_at_ = absl::InfinitePast();
};

}  // namespace mambabev::server
