// Who is calling: maps a call's bearer token to its tenant.
//
// Open (no tokens configured): every call is accepted and its tenant is the kTenantMetadataKey
// metadata ("" when absent) — for a trusted network or a proxy that authenticates. A tenant given
// there follows the tokens file's rule (below); any other value is INVALID_ARGUMENT, so no
// unchecked string becomes a session key.
// With tokens: a call must carry `authorization: Bearer <token>` naming a configured token; its
// tenant is the token's, and kTenantMetadataKey is ignored. Tokens are kept as SHA-256 digests
// (base/sha256.h) and looked up by digest, so the lookup's timing does not depend on how much of
// a guess matches.
//
// Tokens file: one "<token> <tenant> [<quota>=<n> ...]" per line; blank lines and lines starting
// with '#' are skipped. A token has no whitespace; a tenant is [A-Za-z0-9._-]{1,64}. The optional
// quotas (max_sessions, max_state_bytes, max_queued_frames: non-negative integers, 0 for no
// per-tenant limit) override the server's per-tenant defaults for that tenant (tenant_quota.h);
// a tenant with several tokens gives its quotas on one of its lines only.
//
// Threading: immutable after construction; Authenticate may be called from any thread.
#pragma once

#include <map>
#include <string>

#include <grpcpp/server_context.h>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "server/core/tenant_quota.h"

namespace mambabev::server {

inline constexpr char kAuthorizationMetadataKey[] = "authorization";

class TenantAuthenticator {
 public:
  // Open: see the file comment.
  TenantAuthenticator() = default;
  // INVALID_ARGUMENT naming the line of a malformed or repeated token (never the token itself);
  // NOT_FOUND when the file cannot be read; an empty list is INVALID_ARGUMENT too.
  static absl::StatusOr<TenantAuthenticator> FromTokensFile(const std::string& path);
  static absl::StatusOr<TenantAuthenticator> FromTokensText(absl::string_view text);

  bool open() const { return tenants_.empty(); }
  // The call's tenant; UNAUTHENTICATED when tokens are configured and the call has none or an
  // unknown one; INVALID_ARGUMENT when open and the tenant metadata breaks the tenant rule.
  absl::StatusOr<std::string> Authenticate(const grpc::CallbackServerContext& context) const;
  // The same on the raw metadata values (an absent header is nullptr).
  absl::StatusOr<std::string> Authenticate(const std::string* authorization,
                                           const std::string& tenant_metadata) const;
  // The tokens file's quota overrides, by tenant.
  const std::map<std::string, TenantQuotaOverride>& quota_overrides() const {
    return quota_overrides_;
  }

 private:
  std::map<std::string, std::string> tenants_;  // SHA-256 hex of the token -> tenant
  std::map<std::string, TenantQuotaOverride> quota_overrides_;
};

}  // namespace mambabev::server
