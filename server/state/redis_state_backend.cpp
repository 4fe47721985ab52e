#include "server/state/redis_state_backend.h"

#include <hiredis/hiredis.h>

#include <memory>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"

namespace mambabev::server {
namespace {

struct ReplyDeleter {
  void operator()(redisReply* reply) const { freeReplyObject(reply); }
};
using Reply = std::unique_ptr<redisReply, ReplyDeleter>;

timeval ToTimeval(int64_t ms) {
  timeval tv;
  tv.tv_sec = static_cast<time_t>(ms / 1000);
  tv.tv_usec = static_cast<suseconds_t>((ms % 1000) * 1000);
  return tv;
}

}  // namespace

absl::Status ParseRedisAddress(const std::string& address, RedisStateOptions* options) {
  const size_t colon = address.rfind(':');
  int port = 0;
  if (colon == std::string::npos || colon == 0 ||
      !absl::SimpleAtoi(address.substr(colon + 1), &port) || port < 1 || port > 65535) {
    return absl::InvalidArgumentError(
        absl::StrCat("session_state_redis: expected HOST:PORT; was \"", address, "\""));
  }
  options->host = address.substr(0, colon);
  options->port = port;
  return absl::OkStatus();
}

RedisStateBackend::RedisStateBackend(RedisStateOptions options) : options_(std::move(options)) {}

RedisStateBackend::~RedisStateBackend() {
  if (context_ != nullptr) redisFree(context_);
}

absl::Status RedisStateBackend::Fail(const std::string& error) {
  if (context_ != nullptr) redisFree(context_);
  context_ = nullptr;
  retry_at_ = absl::Now() + absl::Milliseconds(options_.retry_after_ms);
  return absl::UnavailableError(absl::StrCat("redis ", options_.host, ":", options_.port, ": ", error));
}

absl::StatusOr<redisContext*> RedisStateBackend::Connection() {
  if (context_ != nullptr) return context_;
  if (absl::Now() < retry_at_) {
    return absl::UnavailableError(absl::StrCat("redis ", options_.host, ":", options_.port,
                                               ": down (retrying after a pause)"));
  }
  const timeval timeout = ToTimeval(options_.timeout_ms);
  context_ = redisConnectWithTimeout(options_.host.c_str(), options_.port, timeout);
  if (context_ == nullptr) return Fail("cannot allocate a connection");
  if (context_->err != 0) return Fail(context_->errstr);
  if (redisSetTimeout(context_, timeout) != REDIS_OK) return Fail("cannot set the socket timeout");
  return context_;
}

absl::StatusOr<std::optional<std::string>> RedisStateBackend::Get(const std::string& key,
                                                                  size_t max_bytes) {
  absl::StatusOr<redisContext*> c = Connection();
  if (!c.ok()) return c.status();
  // GETRANGE's end is inclusive: bytes 0 .. max_bytes, i.e. at most max_bytes + 1. A missing key
  // reads as "".
  const std::string end = absl::StrCat(max_bytes);
  Reply reply(static_cast<redisReply*>(
      redisCommand(*c, "GETRANGE %b 0 %s", key.data(), key.size(), end.c_str())));
  if (reply == nullptr) return Fail((*c)->errstr);
  if (reply->type != REDIS_REPLY_STRING) {
    return absl::InternalError(absl::StrCat("redis GETRANGE: unexpected reply type ", reply->type));
  }
  if (reply->len == 0) return std::optional<std::string>();
  return std::optional<std::string>(std::string(reply->str, reply->len));
}

absl::Status RedisStateBackend::Set(const std::string& key, std::string_view value, int64_t ttl_ms) {
  absl::StatusOr<redisContext*> c = Connection();
  if (!c.ok()) return c.status();
  const std::string px = absl::StrCat(ttl_ms);
  Reply reply(static_cast<redisReply*>(redisCommand(*c, "SET %b %b PX %s", key.data(), key.size(),
                                                    value.data(), value.size(), px.c_str())));
  if (reply == nullptr) return Fail((*c)->errstr);
  if (reply->type == REDIS_REPLY_ERROR) {
    return absl::InternalError(absl::StrCat("redis SET: ", std::string(reply->str, reply->len)));
  }
  return absl::OkStatus();
}

}  // namespace mambabev::server
