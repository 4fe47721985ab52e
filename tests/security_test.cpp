// TLS, mutual TLS, bearer tokens and tenant scoping, and the stream limit, end to end over
// loopback with the real core and FakeModel.
#include <gtest/gtest.h>

#include <chrono>
#include <fstream>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "client/scene_stream.h"
#include "server/core/testing/fake_model.h"
#include "server/grpc/tenant_auth.h"
#include "tests/test_certs.h"
#include "tests/test_server.h"

namespace mambabev {
namespace {

using server::FakeModel;
using server::FakeModelOptions;

constexpr int kCameras = 2;

class SecurityTest : public ::testing::Test {
 protected:
  void SetUp() override {
    char pattern[] = "/tmp/mambabev-tokens-XXXXXX";
    ASSERT_NE(mkdtemp(pattern), nullptr);
    dir_ = pattern;
  }
  void TearDown() override {
    server_.reset();
    std::system(("rm -rf " + dir_).c_str());
  }

  absl::Status Start(server::ServerOptions options) {
    absl::StatusOr<std::unique_ptr<server::MambaBevServer>> server =
        server::MambaBevServer::Start(options);
    if (!server.ok()) return server.status();
    server_ = *std::move(server);
    ModelConfig config = Preset("small");
    config.num_cameras = kCameras;
    FakeModelOptions fake;
    fake.bev_cells = config.bev_h * config.bev_w;
    fake.embed_dims = config.embed_dims;
    return server_->AttachModel(std::make_unique<FakeModel>(fake), config, "fake-weights");
  }

  server::ServerOptions WithTokens() {
    const std::string path = dir_ + "/tokens";
    std::ofstream(path) << "# token tenant\n"
                           "alpha-secret-token alpha\n"
                           "\n"
                           "beta-secret-token beta\n";
    server::ServerOptions o = testing::LoopbackOptions(kCameras);
    o.auth_tokens_file = path;
    return o;
  }

  std::unique_ptr<client::MambaBevClient> Client(client::ClientOptions o) {
    o.target = "127.0.0.1:" + std::to_string(server_->port());
    o.retry.max_attempts = 1;
    o.call_timeout_ms = 5000;
    return client::MambaBevClient::Create(o).value();
  }
  std::unique_ptr<client::MambaBevClient> ClientWithToken(const std::string& token,
                                                          const std::string& tenant = "") {
    client::ClientOptions o;
    o.bearer_token = token;
    o.tenant = tenant;
    return Client(o);
  }

  // Every call but health, and a stream's first frame, end with `code` for `client`.
  void ExpectEveryCallRefused(client::MambaBevClient& client, absl::StatusCode code) {
    EXPECT_EQ(client.GetModelInfo().status().code(), code);
    EXPECT_EQ(client.ListSessions().status().code(), code);
    EXPECT_EQ(client.Detect(Frame("s", 0, true)).status().code(), code);
    EXPECT_EQ(client.DescribeSession("s").status().code(), code);
    EXPECT_EQ(client.GetLatest("s").status().code(), code);
    EXPECT_EQ(client.EndSession("s").status().code(), code);
    client::SceneStream stream(&client, "s");
    stream.Send(Frame("s", 0, true));
    stream.CloseSend();
    v1::FrameResult r;
    EXPECT_FALSE(stream.Read(&r));
    EXPECT_EQ(stream.Finish().code(), code);
  }

  v1::Frame Frame(const std::string& session, int index, bool start) {
    v1::ModelInfo info = *server_->model_info();
    return testing::SceneFrame(info, session, index, start);
  }

  std::string dir_;
  std::unique_ptr<server::MambaBevServer> server_;
};

TEST_F(SecurityTest, TlsServesATlsClientAndRefusesPlaintext) {
  testing::TestCertificates certs;
  std::string failed;
  ASSERT_TRUE(certs.Make(&failed)) << failed;
  server::ServerOptions o = testing::LoopbackOptions(kCameras);
  o.tls = {certs.server_cert, certs.server_key, ""};
  ASSERT_TRUE(Start(o).ok());

  client::ClientOptions tls;
  tls.tls_ca_file = certs.ca_cert;
  absl::StatusOr<v1::ModelInfo> info = Client(tls)->GetModelInfo();
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->weights_id(), "fake-weights");
  EXPECT_TRUE(Client(tls)->Detect(Frame("tls", 0, true)).ok());

  EXPECT_EQ(Client({})->GetModelInfo().status().code(), absl::StatusCode::kUnavailable);
  client::ClientOptions wrong_ca;
  wrong_ca.tls_ca_file = certs.other_ca_cert;
  EXPECT_EQ(Client(wrong_ca)->GetModelInfo().status().code(), absl::StatusCode::kUnavailable);
}

TEST_F(SecurityTest, MutualTlsRequiresAClientCertificateSignedByTheClientCa) {
  testing::TestCertificates certs;
  std::string failed;
  ASSERT_TRUE(certs.Make(&failed)) << failed;
  server::ServerOptions o = testing::LoopbackOptions(kCameras);
  o.tls = {certs.server_cert, certs.server_key, certs.ca_cert};
  ASSERT_TRUE(Start(o).ok());

  client::ClientOptions with_cert;
  with_cert.tls_ca_file = certs.ca_cert;
  with_cert.tls_cert_file = certs.client_cert;
  with_cert.tls_key_file = certs.client_key;
  absl::StatusOr<v1::ModelInfo> info = Client(with_cert)->GetModelInfo();
  EXPECT_TRUE(info.ok()) << info.status();

  client::ClientOptions without_cert;
  without_cert.tls_ca_file = certs.ca_cert;
  EXPECT_EQ(Client(without_cert)->GetModelInfo().status().code(), absl::StatusCode::kUnavailable);
}

TEST_F(SecurityTest, StartRefusesHalfATlsPairAndUnreadableFiles) {
  server::ServerOptions o = testing::LoopbackOptions(kCameras);
  o.tls.cert_file = dir_ + "/server.pem";
  EXPECT_EQ(server::MambaBevServer::Start(o).status().code(), absl::StatusCode::kInvalidArgument);
  o.tls.key_file = dir_ + "/server.key";
  EXPECT_EQ(server::MambaBevServer::Start(o).status().code(), absl::StatusCode::kNotFound);
  server::ServerOptions tokens = testing::LoopbackOptions(kCameras);
  tokens.auth_tokens_file = dir_ + "/absent";
  EXPECT_EQ(server::MambaBevServer::Start(tokens).status().code(), absl::StatusCode::kNotFound);
  std::ofstream(dir_ + "/bad") << "only-a-token\n";
  tokens.auth_tokens_file = dir_ + "/bad";
  absl::Status bad = server::MambaBevServer::Start(tokens).status();
  EXPECT_EQ(bad.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(bad.message().find("line 1"), std::string::npos) << bad;
  EXPECT_EQ(bad.message().find("only-a-token"), std::string::npos) << "the token leaked: " << bad;
}

TEST_F(SecurityTest, EveryCallWithoutAValidTokenIsUnauthenticated) {
  ASSERT_TRUE(Start(WithTokens()).ok());
  for (const std::string& token : {std::string(), std::string("not-a-token")}) {
    ExpectEveryCallRefused(*ClientWithToken(token), absl::StatusCode::kUnauthenticated);
  }
  // Health stays open for probes.
  absl::StatusOr<bool> health = ClientWithToken("")->CheckHealth();
  ASSERT_TRUE(health.ok()) << health.status();
  EXPECT_TRUE(*health);
  EXPECT_TRUE(server_->sessions()->List("").empty());
  EXPECT_TRUE(ClientWithToken("alpha-secret-token")->GetModelInfo().ok());
}

TEST_F(SecurityTest, ATenantCannotSeeContinueEndOrListAnotherTenantsSession) {
  ASSERT_TRUE(Start(WithTokens()).ok());
  auto alpha = ClientWithToken("alpha-secret-token");
  // The tenant header cannot impersonate when tokens are on.
  auto beta = ClientWithToken("beta-secret-token", /*tenant=*/"alpha");
  ASSERT_TRUE(alpha->Detect(Frame("shared-id", 0, true)).ok());

  EXPECT_EQ(beta->DescribeSession("shared-id").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(beta->GetLatest("shared-id").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(beta->EndSession("shared-id").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(beta->ListSessions()->sessions_size(), 0);
  EXPECT_EQ(beta->Detect(Frame("shared-id", 1, false)).status().code(),
            absl::StatusCode::kFailedPrecondition);

  // Beta's own session of the same id is another session; alpha's is untouched.
  ASSERT_TRUE(beta->Detect(Frame("shared-id", 5, true)).ok());
  absl::StatusOr<v1::SessionInfo> mine = alpha->DescribeSession("shared-id");
  ASSERT_TRUE(mine.ok()) << mine.status();
  EXPECT_EQ(mine->frames_processed(), 1);
  EXPECT_EQ(mine->last_timestamp_us(), 1'000'000);
  absl::StatusOr<v1::FrameResult> next = alpha->Detect(Frame("shared-id", 1, false));
  ASSERT_TRUE(next.ok()) << next.status();
  EXPECT_EQ(next->frame_index(), 1);
  EXPECT_TRUE(next->used_history());
  ASSERT_EQ(alpha->ListSessions()->sessions_size(), 1);
  EXPECT_EQ(beta->DescribeSession("shared-id")->frames_processed(), 1);
  EXPECT_TRUE(beta->EndSession("shared-id").ok());
  EXPECT_TRUE(alpha->DescribeSession("shared-id").ok());
}

// A WatchSession call with `token`'s tenant: its first event, if any (then the call is
// cancelled), and its status.
struct WatchOutcome {
  std::optional<v1::WatchEvent> first;
  grpc::Status status;
};
WatchOutcome WatchFirst(int port, const std::string& token, const std::string& session) {
  auto stub = v1::MambaBEV::NewStub(grpc::CreateChannel("127.0.0.1:" + std::to_string(port),
                                                        grpc::InsecureChannelCredentials()));
  grpc::ClientContext context;
  context.AddMetadata(server::kAuthorizationMetadataKey, "Bearer " + token);
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  v1::WatchRequest request;
  request.set_session_id(session);
  std::unique_ptr<grpc::ClientReader<v1::WatchEvent>> reader =
      stub->WatchSession(&context, request);
  WatchOutcome outcome;
  v1::WatchEvent event;
  if (reader->Read(&event)) {
    outcome.first = event;
    context.TryCancel();
    while (reader->Read(&event)) {
    }
  }
  outcome.status = reader->Finish();
  return outcome;
}

// Watching another tenant's session is refused exactly as watching one that never existed,
// before any event (the live event would carry the session's latest result).
TEST_F(SecurityTest, ATenantCannotWatchAnotherTenantsSession) {
  ASSERT_TRUE(Start(WithTokens()).ok());
  ASSERT_TRUE(ClientWithToken("alpha-secret-token")->Detect(Frame("shared-id", 0, true)).ok());
  const WatchOutcome other = WatchFirst(server_->port(), "beta-secret-token", "shared-id");
  const WatchOutcome ghost = WatchFirst(server_->port(), "alpha-secret-token", "ghost-id");
  EXPECT_FALSE(other.first.has_value());
  EXPECT_FALSE(ghost.first.has_value());
  EXPECT_EQ(other.status.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(ghost.status.error_code(), grpc::StatusCode::NOT_FOUND);
  std::string expected = ghost.status.error_message();
  const size_t at = expected.find("ghost-id");
  ASSERT_NE(at, std::string::npos) << expected;
  expected.replace(at, 8, "shared-id");
  EXPECT_EQ(other.status.error_message(), expected);
}

// Two tenants' sessions of one id: each watcher's live event carries its own tenant's result.
TEST_F(SecurityTest, AWatchersLiveEventCarriesItsOwnTenantsResult) {
  ASSERT_TRUE(Start(WithTokens()).ok());
  const v1::Frame alpha_frame = Frame("shared-id", 0, true);
  const v1::Frame beta_frame = Frame("shared-id", 5, true);
  ASSERT_TRUE(ClientWithToken("alpha-secret-token")->Detect(alpha_frame).ok());
  ASSERT_TRUE(ClientWithToken("beta-secret-token")->Detect(beta_frame).ok());
  for (const auto& [token, frame] : {std::pair{"alpha-secret-token", alpha_frame},
                                     std::pair{"beta-secret-token", beta_frame}}) {
    const WatchOutcome own = WatchFirst(server_->port(), token, "shared-id");
    ASSERT_TRUE(own.first.has_value()) << token;
    ASSERT_TRUE(own.first->live().has_latest()) << token;
    EXPECT_EQ(own.first->live().latest().timestamp_us(), frame.timestamp_us()) << token;
    EXPECT_EQ(own.status.error_code(), grpc::StatusCode::CANCELLED) << token;
  }
}

// Without tokens the tenant header names the tenant, so it follows the tokens file's tenant rule:
// anything else is refused on every call before it reaches a session.
TEST_F(SecurityTest, AnOpenServerRefusesATenantHeaderOutsideTheTenantRule) {
  ASSERT_TRUE(Start(testing::LoopbackOptions(kCameras)).ok());
  for (const std::string& tenant : {std::string("two words"), std::string("a/b"),
                                    std::string("semi;colon"), std::string(65, 'x')}) {
    auto client = ClientWithToken("", tenant);
    absl::Status info = client->GetModelInfo().status();
    EXPECT_EQ(info.code(), absl::StatusCode::kInvalidArgument) << tenant;
    EXPECT_EQ(info.message(),
              absl::StrCat("x-mambabev-tenant metadata must be 1-64 characters of [A-Za-z0-9._-] "
                           "(was a value of ",
                           tenant.size(), " characters)"));
    ExpectEveryCallRefused(*client, absl::StatusCode::kInvalidArgument);
  }
  EXPECT_TRUE(server_->sessions()->List("").empty());
  // At the edges of the rule: 64 characters, every allowed kind, and no header at all.
  for (const std::string& tenant : {std::string(64, 'x'), std::string("Az09._-"), std::string()}) {
    EXPECT_TRUE(ClientWithToken("", tenant)
                    ->Detect(Frame("s-" + std::to_string(tenant.size()), 0, true))
                    .ok())
        << tenant;
  }
  EXPECT_EQ(server_->sessions()->List(std::string(64, 'x')).size(), 1u);
}

// Session ids of `client`'s tenant, in order.
std::vector<std::string> SessionIds(client::MambaBevClient& client) {
  const v1::ListSessionsResponse listed = client.ListSessions().value();
  std::vector<std::string> ids;
  for (const auto& s : listed.sessions()) ids.push_back(s.session_id());
  return ids;
}

TEST_F(SecurityTest, ATokensFileQuotaBindsItsTenantOnly) {
  const std::string path = dir_ + "/tokens";
  std::ofstream(path) << "alpha-secret-token alpha max_sessions=1\n"
                         "beta-secret-token beta\n";
  server::ServerOptions o = testing::LoopbackOptions(kCameras);
  o.auth_tokens_file = path;
  o.sessions.max_sessions = 3;
  o.sessions.when_full = server::SessionsFullPolicy::kRefuseNew;
  ASSERT_TRUE(Start(o).ok());
  auto alpha = ClientWithToken("alpha-secret-token");
  auto beta = ClientWithToken("beta-secret-token");
  EXPECT_EQ(alpha->GetModelInfo()->session_capacity(), 3);
  EXPECT_EQ(alpha->GetModelInfo()->tenant_session_capacity(), 1);
  EXPECT_EQ(beta->GetModelInfo()->tenant_session_capacity(), 3);
  ASSERT_TRUE(alpha->Detect(Frame("a0", 0, true)).ok());
  const absl::Status refused = alpha->Detect(Frame("a1", 0, true)).status();
  EXPECT_EQ(refused.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(refused.message().find("tenant \"alpha\" holds its limit of 1 sessions"),
            std::string::npos)
      << refused;
  ASSERT_TRUE(beta->Detect(Frame("b0", 0, true)).ok());
  ASSERT_TRUE(beta->Detect(Frame("b1", 0, true)).ok());
  EXPECT_EQ(SessionIds(*alpha), (std::vector<std::string>{"a0"}));
  EXPECT_EQ(SessionIds(*beta), (std::vector<std::string>{"b0", "b1"}));
}

TEST_F(SecurityTest, ANoisyTenantOnAFullServerEvictsItsOwnSessionsNotAnothersIdleOne) {
  server::ServerOptions o = WithTokens();
  o.sessions.max_sessions = 2;
  ASSERT_TRUE(Start(o).ok());
  auto alpha = ClientWithToken("alpha-secret-token");
  auto beta = ClientWithToken("beta-secret-token");
  ASSERT_TRUE(beta->Detect(Frame("quiet", 0, true)).ok());  // the least recently active session
  for (int i = 0; i < 4; ++i) {
    ASSERT_TRUE(alpha->Detect(Frame(absl::StrCat("noisy", i), 0, true)).ok()) << i;
  }
  EXPECT_EQ(SessionIds(*beta), (std::vector<std::string>{"quiet"}));
  EXPECT_EQ(SessionIds(*alpha), (std::vector<std::string>{"noisy3"}));
}

TEST_F(SecurityTest, StreamsBeyondTheLimitAreResourceExhaustedAndTheSlotFreesWhenOneEnds) {
  server::ServerOptions o = testing::LoopbackOptions(kCameras);
  o.service.max_concurrent_streams = 1;
  ASSERT_TRUE(Start(o).ok());
  auto client = Client({});
  client::SceneStream first(client.get(), "first");
  ASSERT_TRUE(first.Send(Frame("first", 0, true)));
  v1::FrameResult r;
  ASSERT_TRUE(first.Read(&r));  // the first stream is registered and open
  {
    client::SceneStream second(client.get(), "second");
    second.Send(Frame("second", 0, true));
    second.CloseSend();
    EXPECT_FALSE(second.Read(&r));
    absl::Status refused = second.Finish();
    EXPECT_EQ(refused.code(), absl::StatusCode::kResourceExhausted) << refused;
    EXPECT_NE(refused.message().find("max_concurrent_streams"), std::string::npos) << refused;
  }
  EXPECT_FALSE(server_->sessions()->Describe("", "second").ok());
  first.CloseSend();
  while (first.Read(&r)) {
  }
  EXPECT_TRUE(first.Finish().ok());
  // The slot frees once the server has seen the first stream done (just after its client did).
  absl::Status third_finish = absl::ResourceExhaustedError("not tried");
  for (int attempt = 0; attempt < 100 && absl::IsResourceExhausted(third_finish); ++attempt) {
    if (attempt > 0) absl::SleepFor(absl::Milliseconds(10));
    client::SceneStream third(client.get(), "third");
    third.Send(Frame("third", 0, true));
    third.CloseSend();
    int results = 0;
    while (third.Read(&r)) ++results;
    third_finish = third.Finish();
    if (third_finish.ok()) {
      EXPECT_EQ(results, 1);
    }
  }
  EXPECT_TRUE(third_finish.ok()) << third_finish;
}

}  // namespace
}  // namespace mambabev
