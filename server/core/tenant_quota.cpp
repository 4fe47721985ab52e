#include "server/core/tenant_quota.h"

#include "absl/strings/str_cat.h"

namespace mambabev::server {
namespace {

absl::Status CheckQuota(const TenantQuota& q, const std::string& whose) {
  auto negative = [&](const char* name, int64_t value) {
    return absl::InvalidArgumentError(
        absl::StrCat(whose, name, " must be non-negative (0: no per-tenant limit); was ", value));
  };
  if (q.max_sessions < 0) return negative("max_sessions", q.max_sessions);
  if (q.max_state_bytes < 0) return negative("max_state_bytes", q.max_state_bytes);
  if (q.max_queued_frames < 0) return negative("max_queued_frames", q.max_queued_frames);
  return absl::OkStatus();
}

}  // namespace

TenantQuota TenantQuotas::For(const std::string& tenant) const {
  TenantQuota q = defaults;
  auto it = overrides.find(tenant);
  if (it == overrides.end()) return q;
  const TenantQuotaOverride& o = it->second;
  if (o.max_sessions.has_value()) q.max_sessions = *o.max_sessions;
  if (o.max_state_bytes.has_value()) q.max_state_bytes = *o.max_state_bytes;
  if (o.max_queued_frames.has_value()) q.max_queued_frames = *o.max_queued_frames;
  return q;
}

absl::Status TenantQuotas::Validate() const {
  absl::Status status = CheckQuota(defaults, "per-tenant ");
  if (!status.ok()) return status;
  for (const auto& [tenant, unused] : overrides) {
    status = CheckQuota(For(tenant), absl::StrCat("tenant \"", tenant, "\": "));
    if (!status.ok()) return status;
  }
  return absl::OkStatus();
}

}  // namespace mambabev::server
