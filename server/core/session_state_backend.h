// The key-value store behind the session state tier (session_persistence.h): Redis in production
// (server/state/redis_state_backend.h), an in-memory map in tests (testing/memory_state_backend.h).
//
// Contract: every call returns within the backend's own deadline; a store that is down or slow is
// an error (UNAVAILABLE or DEADLINE_EXCEEDED), never a hang.
// Threading: an instance is used by one thread at a time; the tier makes one per thread.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace mambabev::server {

class SessionStateBackend {
 public:
  virtual ~SessionStateBackend() = default;
  // The value stored under `key`, cut after max_bytes + 1 bytes (so a caller can tell a value
  // longer than max_bytes without holding it); std::nullopt when there is none, it expired, or it
  // is empty.
  virtual absl::StatusOr<std::optional<std::string>> Get(const std::string& key,
                                                         size_t max_bytes) = 0;
  // Stores `value` under `key`, replacing any, expiring `ttl_ms` milliseconds from now (> 0).
  virtual absl::Status Set(const std::string& key, std::string_view value, int64_t ttl_ms) = 0;
};

// Makes a backend (a connection of its own). Called from any thread.
using SessionStateBackendFactory = std::function<std::unique_ptr<SessionStateBackend>()>;

}  // namespace mambabev::server
