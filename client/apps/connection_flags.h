// The command-line flags every client binary shares for reaching a server: --server,
// --timeout_ms, --tls, --tls_ca_file, --tls_cert_file, --tls_key_file, --token_file, --tenant.
// Defined once here (mambabev-client and mambabev-loadgen link it).
#pragma once

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "client/mambabev_client.h"

namespace mambabev::client {

// ClientOptions from those flags (retry policy left at its defaults). INVALID_ARGUMENT when
// --token_file cannot be read or holds no token.
absl::StatusOr<ClientOptions> ClientOptionsFromFlags();

// The names of those flags, for a CommandSpec (base/command_line.h).
const std::vector<std::string>& ConnectionFlagNames();

}  // namespace mambabev::client
