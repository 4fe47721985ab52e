#include "client/mambabev_client.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <random>
#include <sstream>
#include <thread>
#include <utility>

#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/io/zero_copy_stream_impl_lite.h>
#include <google/protobuf/wire_format_lite.h>
#include <grpcpp/create_channel.h>
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/support/byte_buffer.h>
#include <grpcpp/security/credentials.h>
#include <grpcpp/support/channel_arguments.h>

#include "absl/strings/numbers.h"
#include "absl/synchronization/notification.h"
#include "absl/strings/str_cat.h"

namespace mambabev::client {
namespace {

constexpr char kSessionIdMetadataKey[] = "x-session-id";
constexpr char kRetryDelayMetadataKey[] = "retry-delay-ms";

// `name`: the policy's field in ClientOptions, for the message.
absl::Status ValidateRetryPolicy(const std::string& name, const RetryPolicy& r) {
  auto invalid = [&name](const std::string& field, const std::string& rule, auto was) {
    return absl::InvalidArgumentError(
        absl::StrCat(name, ".", field, " must be ", rule, "; was ", was));
  };
  if (r.max_attempts <= 0) return invalid("max_attempts", "positive", r.max_attempts);
  if (r.initial_backoff_ms < 0) {
    return invalid("initial_backoff_ms", "non-negative", r.initial_backoff_ms);
  }
  if (!(r.multiplier >= 1.0)) return invalid("multiplier", ">= 1", r.multiplier);
  if (r.max_backoff_ms < r.initial_backoff_ms) {
    return invalid("max_backoff_ms", absl::StrCat(">= ", name, ".initial_backoff_ms"),
                   r.max_backoff_ms);
  }
  if (!(r.jitter >= 0.0 && r.jitter < 1.0)) return invalid("jitter", "in [0, 1)", r.jitter);
  return absl::OkStatus();
}

absl::Status ValidateOptions(const ClientOptions& o) {
  auto invalid = [](const std::string& field, const std::string& rule, auto was) {
    return absl::InvalidArgumentError(absl::StrCat(field, " must be ", rule, "; was ", was));
  };
  if (o.target.empty()) return absl::InvalidArgumentError("target must be set (host:port)");
  if (o.call_timeout_ms <= 0) return invalid("call_timeout_ms", "positive", o.call_timeout_ms);
  if (o.stream_timeout_ms <= 0) return invalid("stream_timeout_ms", "positive", o.stream_timeout_ms);
  if (o.max_message_bytes <= 0) return invalid("max_message_bytes", "positive", o.max_message_bytes);
  if (o.stream_window_frames <= 0) {
    return invalid("stream_window_frames", "positive", o.stream_window_frames);
  }
  if (o.tls_cert_file.empty() != o.tls_key_file.empty()) {
    return absl::InvalidArgumentError("tls_cert_file and tls_key_file must be given together");
  }
  if (o.connect_timeout_ms <= 0) {
    return invalid("connect_timeout_ms", "positive", o.connect_timeout_ms);
  }
  if (absl::Status retry = ValidateRetryPolicy("retry", o.retry); !retry.ok()) return retry;
  return ValidateRetryPolicy("stream_retry", o.stream_retry);
}

}  // namespace

std::optional<int64_t> RetryDelayHintMs(const grpc::ClientContext& context) {
  const auto& trailers = context.GetServerTrailingMetadata();
  auto it = trailers.find(kRetryDelayMetadataKey);
  int64_t ms = 0;
  if (it == trailers.end() ||
      !absl::SimpleAtoi(absl::string_view(it->second.data(), it->second.size()), &ms)) {
    return std::nullopt;
  }
  return std::max<int64_t>(ms, 0);
}

absl::Status MessageTooLargeError(const grpc::Status& status, int client_max_message_bytes) {
  return absl::ResourceExhaustedError(absl::StrCat(
      "message larger than a gRPC size limit: a frame over the server's --max_message_bytes, or a "
      "message over this client's max_message_bytes (", client_max_message_bytes,
      " bytes); not retried: the same frame will never fit (send smaller or fewer images, or "
      "raise the limit). gRPC: ",
      status.error_message()));
}

int64_t RetryBackoffMs(const RetryPolicy& policy, int failed_attempts, int64_t server_hint_ms) {
  const double exponential = static_cast<double>(policy.initial_backoff_ms) *
                             std::pow(policy.multiplier, failed_attempts - 1);
  const double base = std::max(std::min(exponential, static_cast<double>(policy.max_backoff_ms)),
                               static_cast<double>(server_hint_ms));
  thread_local std::mt19937_64 rng(std::random_device{}());
  std::uniform_real_distribution<double> spread(1.0 - policy.jitter, 1.0 + policy.jitter);
  return static_cast<int64_t>(base * spread(rng));
}

namespace {

// Runs `call(context, response)` with a fresh context per attempt, retrying as the header says.
template <typename Response, typename Call>
absl::StatusOr<Response> CallWithRetry(const ClientOptions& options,
                                       const std::string& session_id, Call call) {
  grpc::Status status;
  for (int attempt = 1;; ++attempt) {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() +
                         std::chrono::milliseconds(options.call_timeout_ms));
    AddCallMetadata(options, session_id, &context);
    Response response;
    status = call(&context, &response);
    if (status.ok()) return response;
    std::optional<int64_t> hint;
    if (status.error_code() == grpc::StatusCode::RESOURCE_EXHAUSTED) {
      hint = RetryDelayHintMs(context);
      // No hint: gRPC refused a message over a size limit; resending it cannot help.
      if (!hint.has_value()) return MessageTooLargeError(status, options.max_message_bytes);
    } else if (status.error_code() != grpc::StatusCode::UNAVAILABLE) {
      break;
    }
    if (attempt >= options.retry.max_attempts) break;
    std::this_thread::sleep_for(
        std::chrono::milliseconds(RetryBackoffMs(options.retry, attempt, hint.value_or(0))));
  }
  return FromGrpcStatus(status);
}

absl::StatusOr<std::string> ReadPem(const std::string& path, const char* what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat(what, " \"", path, "\" cannot be read"));
  std::stringstream bytes;
  bytes << in.rdbuf();
  return bytes.str();
}

absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> ChannelCredentialsFor(
    const ClientOptions& o) {
  if (!o.tls && o.tls_ca_file.empty() && o.tls_cert_file.empty()) {
    return grpc::InsecureChannelCredentials();
  }
  grpc::SslCredentialsOptions ssl;
  const std::pair<const std::string*, std::string*> files[] = {
      {&o.tls_ca_file, &ssl.pem_root_certs},
      {&o.tls_cert_file, &ssl.pem_cert_chain},
      {&o.tls_key_file, &ssl.pem_private_key}};
  for (const auto& [path, pem] : files) {
    if (path->empty()) continue;
    absl::StatusOr<std::string> bytes = ReadPem(*path, "TLS file");
    if (!bytes.ok()) return bytes.status();
    *pem = *std::move(bytes);
  }
  return grpc::SslCredentials(ssl);
}

}  // namespace

void AddCallMetadata(const ClientOptions& options, const std::string& session_id,
                     grpc::ClientContext* context) {
  if (!session_id.empty()) context->AddMetadata(kSessionIdMetadataKey, session_id);
  if (!options.bearer_token.empty()) {
    context->AddMetadata("authorization", "Bearer " + options.bearer_token);
  }
  if (!options.tenant.empty()) context->AddMetadata("x-mambabev-tenant", options.tenant);
}

absl::Status FromGrpcStatus(const grpc::Status& status) {
  if (status.ok()) return absl::OkStatus();
  return absl::Status(static_cast<absl::StatusCode>(status.error_code()), status.error_message());
}

absl::StatusOr<std::unique_ptr<MambaBevClient>> MambaBevClient::Create(
    const ClientOptions& options) {
  absl::Status valid = ValidateOptions(options);
  if (!valid.ok()) return valid;
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(options.max_message_bytes);
  args.SetMaxSendMessageSize(options.max_message_bytes);
  absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> credentials =
      ChannelCredentialsFor(options);
  if (!credentials.ok()) return credentials.status();
  std::shared_ptr<grpc::Channel> channel =
      grpc::CreateCustomChannel(options.target, *credentials, args);
  return std::unique_ptr<MambaBevClient>(new MambaBevClient(options, std::move(channel)));
}

MambaBevClient::MambaBevClient(const ClientOptions& options,
                               std::shared_ptr<grpc::Channel> channel)
    : options_(options), channel_(std::move(channel)), stub_(v1::MambaBEV::NewStub(channel_)) {}

absl::StatusOr<v1::FrameResult> MambaBevClient::Detect(const v1::Frame& frame) {
  return CallWithRetry<v1::FrameResult>(
      options_, frame.session_id(), [&](grpc::ClientContext* context, v1::FrameResult* result) {
        return stub_->Detect(context, frame, result);
      });
}

absl::StatusOr<v1::FrameResult> MambaBevClient::GetLatest(const std::string& session_id) {
  v1::GetLatestRequest request;
  request.set_session_id(session_id);
  return CallWithRetry<v1::FrameResult>(
      options_, session_id, [&](grpc::ClientContext* context, v1::FrameResult* result) {
        return stub_->GetLatest(context, request, result);
      });
}

absl::StatusOr<v1::SessionInfo> MambaBevClient::EndSession(const std::string& session_id) {
  v1::EndSessionRequest request;
  request.set_session_id(session_id);
  absl::StatusOr<v1::EndSessionResponse> response = CallWithRetry<v1::EndSessionResponse>(
      options_, session_id, [&](grpc::ClientContext* context, v1::EndSessionResponse* out) {
        return stub_->EndSession(context, request, out);
      });
  if (!response.ok()) return response.status();
  return response->session();
}

absl::StatusOr<v1::SessionInfo> MambaBevClient::DescribeSession(const std::string& session_id) {
  v1::DescribeSessionRequest request;
  request.set_session_id(session_id);
  return CallWithRetry<v1::SessionInfo>(
      options_, session_id, [&](grpc::ClientContext* context, v1::SessionInfo* out) {
        return stub_->DescribeSession(context, request, out);
      });
}

absl::StatusOr<v1::ListSessionsResponse> MambaBevClient::ListSessions() {
  return CallWithRetry<v1::ListSessionsResponse>(
      options_, "", [&](grpc::ClientContext* context, v1::ListSessionsResponse* out) {
        return stub_->ListSessions(context, v1::ListSessionsRequest(), out);
      });
}

absl::StatusOr<v1::ModelInfo> MambaBevClient::GetModelInfo() {
  return CallWithRetry<v1::ModelInfo>(
      options_, "", [&](grpc::ClientContext* context, v1::ModelInfo* out) {
        return stub_->GetModelInfo(context, v1::GetModelInfoRequest(), out);
      });
}

absl::StatusOr<bool> MambaBevClient::CheckHealth(const std::string& service) {
  // HealthCheckRequest { string service = 1; } and HealthCheckResponse { ServingStatus status = 1; }
  // (SERVING = 1), encoded by hand: the health proto ships inside gRPC, not as C++ stubs.
  std::string request_bytes;
  if (!service.empty()) {
    google::protobuf::io::StringOutputStream out(&request_bytes);
    google::protobuf::io::CodedOutputStream coded(&out);
    coded.WriteTag(0x0a);
    coded.WriteVarint32(static_cast<uint32_t>(service.size()));
    coded.WriteString(service);
  }
  grpc::Slice slice(request_bytes);
  grpc::ByteBuffer request(&slice, 1);
  grpc::ByteBuffer response;
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() +
                       std::chrono::milliseconds(options_.call_timeout_ms));
  AddCallMetadata(options_, "", &context);
  grpc::GenericStub stub(channel_);
  absl::Notification done;
  grpc::Status status;
  stub.UnaryCall(&context, "/grpc.health.v1.Health/Check", grpc::StubOptions(), &request,
                 &response, [&](grpc::Status s) {
                   status = std::move(s);
                   done.Notify();
                 });
  done.WaitForNotification();
  if (!status.ok()) return FromGrpcStatus(status);
  std::vector<grpc::Slice> slices;
  if (!response.Dump(&slices).ok()) return absl::InternalError("unreadable health response");
  std::string bytes;
  for (const grpc::Slice& s : slices) bytes.append(reinterpret_cast<const char*>(s.begin()), s.size());
  google::protobuf::io::CodedInputStream in(reinterpret_cast<const uint8_t*>(bytes.data()),
                                            static_cast<int>(bytes.size()));
  uint32_t serving_status = 0;
  while (uint32_t tag = in.ReadTag()) {
    if (tag == 0x08) {
      if (!in.ReadVarint32(&serving_status)) break;
    } else if (!google::protobuf::internal::WireFormatLite::SkipField(&in, tag)) {
      break;
    }
  }
  return serving_status == 1;
}

absl::Status MambaBevClient::WaitForConnected(int64_t timeout_ms) {
  const auto deadline = std::chrono::system_clock::now() + std::chrono::milliseconds(timeout_ms);
  if (channel_->WaitForConnected(deadline)) return absl::OkStatus();
  return absl::UnavailableError(
      absl::StrCat("could not connect to ", options_.target, " within ", timeout_ms, " ms"));
}

absl::StatusOr<v1::FrameResult> DetectSession::Detect(v1::Frame frame) {
  frame.set_session_id(session_id_);
  if (restart_pending_) frame.set_start_of_scene(true);
  absl::StatusOr<v1::FrameResult> result = client_->Detect(frame);
  if (result.ok()) {
    restart_pending_ = false;
  } else if (absl::IsFailedPrecondition(result.status())) {
    restart_pending_ = true;
  }
  return result;
}

}  // namespace mambabev::client
