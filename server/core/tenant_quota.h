// Per-tenant resource limits: how many sessions, how many bytes of BEV state and how many queued
// frames one tenant may hold, so that one tenant's load cannot take another's room. They apply
// inside the server's own limits (SessionStoreOptions, BatcherOptions), never beyond them.
//
// Every tenant gets `defaults`; a tenant named in `overrides` (from the tokens file,
// tenant_auth.h) gets each limit its override sets instead. A limit of 0 means "no per-tenant
// limit": only the server's applies.
//
// Threading: plain value type.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>

#include "absl/status/status.h"

namespace mambabev::server {

struct TenantQuota {
  int max_sessions = 0;         // live sessions
  int64_t max_state_bytes = 0;  // BEV state charged to its live sessions, bytes
  int max_queued_frames = 0;    // frames admitted and not yet taken into a batch
};

// The limits one tenant's override replaces; unset ones stay at the defaults.
struct TenantQuotaOverride {
  std::optional<int> max_sessions;
  std::optional<int64_t> max_state_bytes;
  std::optional<int> max_queued_frames;
};

struct TenantQuotas {
  TenantQuota defaults;
  std::map<std::string, TenantQuotaOverride> overrides;  // by tenant

  // The limits of `tenant`.
  TenantQuota For(const std::string& tenant) const;
  // INVALID_ARGUMENT naming the first negative limit (and its tenant, for an override).
  absl::Status Validate() const;
};

}  // namespace mambabev::server
