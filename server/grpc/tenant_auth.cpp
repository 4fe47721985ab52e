#include "server/grpc/tenant_auth.h"

#include <limits>
#include <optional>
#include <string_view>
#include <utility>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "base/sha256.h"
#include "server/grpc/convert.h"
#include "server/grpc/transport_security.h"

namespace mambabev::server {
namespace {

bool ValidTenant(absl::string_view tenant) {
  if (tenant.empty() || tenant.size() > 64) return false;
  for (char c : tenant) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '.' || c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

// One "<quota>=<n>" field of a tokens-file line into `out`.
absl::Status ParseQuotaField(absl::string_view field, TenantQuotaOverride& out) {
  std::pair<absl::string_view, absl::string_view> kv = absl::StrSplit(field, absl::MaxSplits('=', 1));
  int64_t value = 0;
  if (!absl::SimpleAtoi(kv.second, &value) || value < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("quota \"", kv.first, "\" must be a non-negative integer"));
  }
  const bool fits_int = value <= std::numeric_limits<int>::max();
  if (kv.first == "max_sessions" && fits_int && !out.max_sessions.has_value()) {
    out.max_sessions = static_cast<int>(value);
  } else if (kv.first == "max_queued_frames" && fits_int && !out.max_queued_frames.has_value()) {
    out.max_queued_frames = static_cast<int>(value);
  } else if (kv.first == "max_state_bytes" && !out.max_state_bytes.has_value()) {
    out.max_state_bytes = value;
  } else {
    return absl::InvalidArgumentError(absl::StrCat(
        "\"", kv.first, "\" is repeated, too large or not a quota (max_sessions, "
        "max_state_bytes, max_queued_frames)"));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<TenantAuthenticator> TenantAuthenticator::FromTokensFile(const std::string& path) {
  absl::StatusOr<std::string> text = ReadWholeFile(path, "auth tokens file");
  if (!text.ok()) return text.status();
  absl::StatusOr<TenantAuthenticator> auth = FromTokensText(*text);
  if (!auth.ok()) {
    return absl::Status(auth.status().code(), absl::StrCat(path, ": ", auth.status().message()));
  }
  return auth;
}

absl::StatusOr<TenantAuthenticator> TenantAuthenticator::FromTokensText(absl::string_view text) {
  TenantAuthenticator auth;
  int line_number = 0;
  for (absl::string_view line : absl::StrSplit(text, '\n')) {
    ++line_number;
    line = absl::StripAsciiWhitespace(line);
    if (line.empty() || absl::StartsWith(line, "#")) continue;
    std::vector<absl::string_view> fields =
        absl::StrSplit(line, absl::ByAnyChar(" \t"), absl::SkipEmpty());
    if (fields.size() < 2 || !ValidTenant(fields[1])) {
      return absl::InvalidArgumentError(absl::StrCat(
          "line ", line_number, ": expected \"<token> <tenant> [<quota>=<n> ...]\" with a tenant "
          "of 1-64 characters [A-Za-z0-9._-]"));
    }
    if (fields.size() > 2) {
      const std::string tenant(fields[1]);
      if (auth.quota_overrides_.count(tenant) != 0) {
        return absl::InvalidArgumentError(absl::StrCat(
            "line ", line_number, ": tenant \"", tenant, "\" has quotas on an earlier line"));
      }
      TenantQuotaOverride quotas;
      for (size_t i = 2; i < fields.size(); ++i) {
        absl::Status field = ParseQuotaField(fields[i], quotas);
        if (!field.ok()) {
          return absl::InvalidArgumentError(absl::StrCat("line ", line_number, ": ", field.message()));
        }
      }
      auth.quota_overrides_.emplace(tenant, quotas);
    }
    const std::string digest = Sha256Hex(std::string_view(fields[0].data(), fields[0].size()));
    if (!auth.tenants_.emplace(digest, std::string(fields[1])).second) {
      return absl::InvalidArgumentError(
          absl::StrCat("line ", line_number, ": the token is listed twice"));
    }
  }
  if (auth.tenants_.empty()) {
    return absl::InvalidArgumentError("no tokens: the file lists no \"<token> <tenant>\" line");
  }
  return auth;
}

absl::StatusOr<std::string> TenantAuthenticator::Authenticate(
    const grpc::CallbackServerContext& context) const {
  const auto& metadata = context.client_metadata();
  auto value = [&metadata](const char* key) -> std::optional<std::string> {
    auto it = metadata.find(key);
    if (it == metadata.end()) return std::nullopt;
    return std::string(it->second.data(), it->second.size());
  };
  const std::optional<std::string> authorization = value(kAuthorizationMetadataKey);
  return Authenticate(authorization.has_value() ? &*authorization : nullptr,
                      value(kTenantMetadataKey).value_or(""));
}

absl::StatusOr<std::string> TenantAuthenticator::Authenticate(
    const std::string* authorization, const std::string& tenant_metadata) const {
  if (open()) {
    if (!tenant_metadata.empty() && !ValidTenant(tenant_metadata)) {
      return absl::InvalidArgumentError(
          absl::StrCat(kTenantMetadataKey,
                       " metadata must be 1-64 characters of [A-Za-z0-9._-] (was a value of ",
                       tenant_metadata.size(), " characters)"));
    }
    return tenant_metadata;
  }
  if (authorization == nullptr) {
    return absl::UnauthenticatedError(
        "this server requires \"authorization: Bearer <token>\" metadata");
  }
  absl::string_view token = *authorization;
  if (!absl::ConsumePrefix(&token, "Bearer ") || token.empty()) {
    return absl::UnauthenticatedError("authorization metadata must be \"Bearer <token>\"");
  }
  auto it = tenants_.find(Sha256Hex(std::string_view(token.data(), token.size())));
  if (it == tenants_.end()) return absl::UnauthenticatedError("the bearer token is not valid");
  return it->second;
}

}  // namespace mambabev::server
