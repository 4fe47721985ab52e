#include "server/grpc/tenant_auth.h"

#include <gtest/gtest.h>

#include <string>

namespace mambabev::server {
namespace {

std::string Bearer(const std::string& token) { return "Bearer " + token; }

TEST(TenantAuthTest, TokensMapToTheirTenantsAndQuotasToTheirTenant) {
  absl::StatusOr<TenantAuthenticator> auth = TenantAuthenticator::FromTokensText(
      "# comment\n"
      "tok-a1 alpha max_sessions=3 max_queued_frames=5\n"
      "tok-a2 alpha\n"
      "\n"
      "tok-b beta max_state_bytes=4194304\n"
      "tok-c gamma\n");
  ASSERT_TRUE(auth.ok()) << auth.status();
  const std::string a2 = Bearer("tok-a2");
  EXPECT_EQ(auth->Authenticate(&a2, "ignored").value(), "alpha");
  const std::map<std::string, TenantQuotaOverride>& q = auth->quota_overrides();
  ASSERT_EQ(q.size(), 2u);
  EXPECT_EQ(q.at("alpha").max_sessions, 3);
  EXPECT_EQ(q.at("alpha").max_queued_frames, 5);
  EXPECT_FALSE(q.at("alpha").max_state_bytes.has_value());
  EXPECT_EQ(q.at("beta").max_state_bytes, 4194304);
  EXPECT_FALSE(q.at("beta").max_sessions.has_value());
  EXPECT_EQ(q.count("gamma"), 0u);

  TenantQuotas quotas;
  quotas.defaults.max_sessions = 8;
  quotas.defaults.max_queued_frames = 16;
  quotas.overrides = q;
  EXPECT_EQ(quotas.For("alpha").max_sessions, 3);
  EXPECT_EQ(quotas.For("beta").max_sessions, 8);
  EXPECT_EQ(quotas.For("beta").max_queued_frames, 16);
  EXPECT_EQ(quotas.For("gamma").max_sessions, 8);
}

TEST(TenantAuthTest, MalformedQuotasNameTheLineAndNeverTheToken) {
  const struct {
    const char* text;
    const char* message;
  } cases[] = {
      {"secret-1 t max_sessions=-1\n", "line 1: quota \"max_sessions\" must be a non-negative integer"},
      {"secret-1 t max_sessions\n", "line 1: quota \"max_sessions\" must be a non-negative integer"},
      {"secret-1 t max_session=2\n",
       "line 1: \"max_session\" is repeated, too large or not a quota (max_sessions, "
       "max_state_bytes, max_queued_frames)"},
      {"secret-1 t max_sessions=2 max_sessions=3\n",
       "line 1: \"max_sessions\" is repeated, too large or not a quota (max_sessions, "
       "max_state_bytes, max_queued_frames)"},
      {"secret-1 t max_queued_frames=3000000000\n",
       "line 1: \"max_queued_frames\" is repeated, too large or not a quota (max_sessions, "
       "max_state_bytes, max_queued_frames)"},
      {"secret-1 t max_sessions=2\nsecret-2 t max_queued_frames=1\n",
       "line 2: tenant \"t\" has quotas on an earlier line"},
  };
  for (const auto& c : cases) {
    absl::StatusOr<TenantAuthenticator> auth = TenantAuthenticator::FromTokensText(c.text);
    EXPECT_EQ(auth.status().code(), absl::StatusCode::kInvalidArgument) << c.text;
    EXPECT_EQ(auth.status().message(), c.message) << c.text;
    EXPECT_EQ(auth.status().message().find("secret"), absl::string_view::npos);
  }
}

}  // namespace
}  // namespace mambabev::server
