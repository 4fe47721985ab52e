// An in-memory SessionStateBackend for the state tier's unit tests: every backend a
// MemoryStateStore makes reads and writes its one map (as replicas share one Redis). Expiry is
// recorded, not enforced. Header-only; used by *_test.cpp only.
//
// Threading: the store's methods and its backends may be used from any thread.
#pragma once

#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "absl/synchronization/mutex.h"
#include "server/core/session_state_backend.h"

namespace mambabev::server::testing {

class MemoryStateStore {
 public:
  SessionStateBackendFactory Factory() {
    return [this] { return std::make_unique<Backend>(this); };
  }
  // While down, every call fails UNAVAILABLE (a dead Redis).
  void SetDown(bool down) {
    absl::MutexLock lock(&mu_);
    down_ = down;
  }
  // While blocked, Set waits (after counting itself) until UnblockSets, so a test can hold the
  // tier's writer mid-write without sleeping.
  void BlockSets() {
    absl::MutexLock lock(&mu_);
    blocked_ = true;
  }
  void UnblockSets() {
    absl::MutexLock lock(&mu_);
    blocked_ = false;
  }
  // The same for Get (a slow lookup).
  void BlockGets() {
    absl::MutexLock lock(&mu_);
    gets_blocked_ = true;
  }
  void UnblockGets() {
    absl::MutexLock lock(&mu_);
    gets_blocked_ = false;
  }
  void WaitForBlockedGet() {
    absl::MutexLock lock(&mu_);
    mu_.Await(absl::Condition(&get_waiting_));
  }
  // Waits until a Set is waiting on the block.
  void WaitForBlockedSet() {
    absl::MutexLock lock(&mu_);
    mu_.Await(absl::Condition(&set_waiting_));
  }
  void Put(const std::string& key, std::string value) {
    absl::MutexLock lock(&mu_);
    values_[key] = std::move(value);
  }
  std::optional<std::string> Value(const std::string& key) const {
    absl::MutexLock lock(&mu_);
    auto it = values_.find(key);
    if (it == values_.end()) return std::nullopt;
    return it->second;
  }
  int64_t TtlMs(const std::string& key) const {
    absl::MutexLock lock(&mu_);
    auto it = ttl_ms_.find(key);
    return it == ttl_ms_.end() ? 0 : it->second;
  }
  int sets() const {
    absl::MutexLock lock(&mu_);
    return sets_;
  }

 private:
  class Backend final : public SessionStateBackend {
   public:
    explicit Backend(MemoryStateStore* store) : store_(store) {}
    absl::StatusOr<std::optional<std::string>> Get(const std::string& key,
                                                   size_t max_bytes) override {
      absl::MutexLock lock(&store_->mu_);
      store_->get_waiting_ = store_->gets_blocked_;
      store_->mu_.Await(absl::Condition(
          +[](MemoryStateStore* s) ABSL_EXCLUSIVE_LOCKS_REQUIRED(s->mu_) { return !s->gets_blocked_; },
          store_));
      store_->get_waiting_ = false;
      if (store_->down_) return absl::UnavailableError("memory store down");
      auto it = store_->values_.find(key);
      if (it == store_->values_.end() || it->second.empty()) return std::optional<std::string>();
      return std::optional<std::string>(it->second.substr(0, max_bytes + 1));
    }
    absl::Status Set(const std::string& key, std::string_view value, int64_t ttl_ms) override {
      absl::MutexLock lock(&store_->mu_);
      store_->set_waiting_ = store_->blocked_;
      store_->mu_.Await(absl::Condition(
          +[](MemoryStateStore* s) ABSL_EXCLUSIVE_LOCKS_REQUIRED(s->mu_) { return !s->blocked_; },
          store_));
      store_->set_waiting_ = false;
      if (store_->down_) return absl::UnavailableError("memory store down");
      store_->values_[key] = std::string(value);
      store_->ttl_ms_[key] = ttl_ms;
      ++store_->sets_;
      return absl::OkStatus();
    }

   private:
    MemoryStateStore* const store_;
  };

  mutable absl::Mutex mu_;
  std::map<std::string, std::string> values_ ABSL_GUARDED_BY(mu_);
  std::map<std::string, int64_t> ttl_ms_ ABSL_GUARDED_BY(mu_);
  int sets_ ABSL_GUARDED_BY(mu_) = 0;
  bool down_ ABSL_GUARDED_BY(mu_) = false;
  bool blocked_ ABSL_GUARDED_BY(mu_) = false;
  bool set_waiting_ ABSL_GUARDED_BY(mu_) = false;
  bool gets_blocked_ ABSL_GUARDED_BY(mu_) = false;
  bool get_waiting_ ABSL_GUARDED_BY(mu_) = false;
};

}  // namespace mambabev::server::testing
