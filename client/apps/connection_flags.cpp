#include "client/apps/connection_flags.h"

#include <fstream>
#include <string>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"

ABSL_FLAG(std::string, server, "127.0.0.1:50051", "server address, HOST:PORT");
ABSL_FLAG(int64_t, timeout_ms, 30'000, "deadline of each unary call (ms)");
ABSL_FLAG(bool, tls, false, "TLS with the system's roots (implied by --tls_ca_file)");
ABSL_FLAG(std::string, tls_ca_file, "", "CA bundle (PEM) that signed the server's certificate");
ABSL_FLAG(std::string, tls_cert_file, "", "mutual TLS: this client's certificate chain (PEM)");
ABSL_FLAG(std::string, tls_key_file, "", "mutual TLS: this client's private key (PEM)");
ABSL_FLAG(std::string, token_file, "", "file holding the bearer token (sent as authorization)");
ABSL_FLAG(std::string, tenant, "", "x-mambabev-tenant metadata, for servers without tokens");

namespace mambabev::client {

absl::StatusOr<ClientOptions> ClientOptionsFromFlags() {
  ClientOptions options;
  options.target = absl::GetFlag(FLAGS_server);
  options.call_timeout_ms = absl::GetFlag(FLAGS_timeout_ms);
  options.tls = absl::GetFlag(FLAGS_tls);
  options.tls_ca_file = absl::GetFlag(FLAGS_tls_ca_file);
  options.tls_cert_file = absl::GetFlag(FLAGS_tls_cert_file);
  options.tls_key_file = absl::GetFlag(FLAGS_tls_key_file);
  options.tenant = absl::GetFlag(FLAGS_tenant);
  const std::string token_file = absl::GetFlag(FLAGS_token_file);
  if (!token_file.empty()) {
    std::ifstream in(token_file);
    if (!(in >> options.bearer_token)) {
      return absl::InvalidArgumentError(
          absl::StrCat("--token_file \"", token_file, "\" holds no token"));
    }
  }
  return options;
}

const std::vector<std::string>& ConnectionFlagNames() {
  static const auto* const kNames =
      new std::vector<std::string>{"server",        "timeout_ms",   "tls",        "tls_ca_file",
                                   "tls_cert_file", "tls_key_file", "token_file", "tenant"};
  return *kNames;
}

}  // namespace mambabev::client
