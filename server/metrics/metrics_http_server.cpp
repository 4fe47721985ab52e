#include "server/metrics/metrics_http_server.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <microhttpd.h>

#include <cerrno>
#include <cstring>
#include <utility>

#include <prometheus/text_serializer.h>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"

namespace mambabev::server {
namespace {

constexpr char kTextFormat[] = "text/plain; version=0.0.4; charset=utf-8";

// Queues `body` (handed to MHD, which frees it after the last send) with `status`. HEAD: MHD
// sends the headers (Content-Length of the body included) and no body.
MHD_Result Reply(MHD_Connection* connection, unsigned status, const char* content_type,
                 std::string body, const char* allow = nullptr) {
  auto* owned = new std::string(std::move(body));
  MHD_Response* response = MHD_create_response_from_buffer_with_free_callback_cls(
      owned->size(), owned->data(), [](void* cls) { delete static_cast<std::string*>(cls); },
      owned);
  if (response == nullptr) {
    delete owned;
    return MHD_NO;  // MHD closes the connection
  }
  MHD_add_response_header(response, MHD_HTTP_HEADER_CONTENT_TYPE, content_type);
  MHD_add_response_header(response, MHD_HTTP_HEADER_CONNECTION, "close");
  if (allow != nullptr) MHD_add_response_header(response, MHD_HTTP_HEADER_ALLOW, allow);
  const MHD_Result queued = MHD_queue_response(connection, status, response);
  MHD_destroy_response(response);
  return queued;
}

// MHD's access handler, on the daemon's thread, once the request line and headers are in. It
// answers on that first call, so a request body (POST ...) is never read: the connection closes.
MHD_Result Handle(void* cls, MHD_Connection* connection, const char* url, const char* method,
                  const char* /*version*/, const char* /*upload_data*/,
                  size_t* /*upload_data_size*/, void** /*request_state*/) {
  const auto* routes = static_cast<const MetricsHttpServer::Routes*>(cls);
  if (std::strcmp(method, MHD_HTTP_METHOD_GET) != 0 &&
      std::strcmp(method, MHD_HTTP_METHOD_HEAD) != 0) {
    return Reply(connection, MHD_HTTP_METHOD_NOT_ALLOWED, "text/plain", "GET or HEAD only\n",
                 "GET, HEAD");
  }
  // `url` is the path, the query string already split off.
  if (std::strcmp(url, "/metrics") == 0) {
    return Reply(connection, MHD_HTTP_OK, kTextFormat,
                 prometheus::TextSerializer().Serialize(routes->registry->Collect()));
  }
  if (std::strcmp(url, "/ready") == 0 && routes->ready) {
    return routes->ready() ? Reply(connection, MHD_HTTP_OK, "text/plain", "SERVING\n")
                           : Reply(connection, MHD_HTTP_SERVICE_UNAVAILABLE, "text/plain",
                                   "NOT_SERVING\n");
  }
  if (std::strcmp(url, "/") == 0) {
    return Reply(connection, MHD_HTTP_OK, "text/html", "<a href=\"/metrics\">/metrics</a>\n");
  }
  return Reply(connection, MHD_HTTP_NOT_FOUND, "text/plain",
               "not found; metrics are at /metrics\n");
}

absl::StatusOr<sockaddr_in> ParseAddress(const std::string& bind_address) {
  const size_t colon = bind_address.rfind(':');
  int port = -1;
  if (colon == std::string::npos ||
      !absl::SimpleAtoi(bind_address.substr(colon + 1), &port) || port < 0 || port > 65535) {
    return absl::InvalidArgumentError(absl::StrCat(
        "metrics address must be HOST:PORT with an IPv4 host; was \"", bind_address, "\""));
  }
  std::string host = bind_address.substr(0, colon);
  if (host == "localhost") host = "127.0.0.1";
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<uint16_t>(port));
  if (::inet_pton(AF_INET, host.c_str(), &address.sin_addr) != 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "metrics address must be HOST:PORT with an IPv4 host; was \"", bind_address, "\""));
  }
  return address;
}

}  // namespace

absl::StatusOr<std::unique_ptr<MetricsHttpServer>> MetricsHttpServer::Serve(
    const std::string& bind_address, std::shared_ptr<prometheus::Registry> registry,
    std::function<bool()> ready) {
  absl::StatusOr<sockaddr_in> address = ParseAddress(bind_address);
  if (!address.ok()) return address.status();
  // The listen socket is opened here rather than by MHD so that a failure names its cause.
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
  if (fd < 0) return absl::UnavailableError(absl::StrCat("metrics: socket: ", std::strerror(errno)));
  const int one = 1;
  ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
  socklen_t length = sizeof(*address);
  if (::bind(fd, reinterpret_cast<const sockaddr*>(&*address), sizeof(*address)) != 0 ||
      ::listen(fd, SOMAXCONN) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&*address), &length) != 0) {
    const std::string why = std::strerror(errno);
    ::close(fd);
    return absl::UnavailableError(absl::StrCat("metrics: could not listen on ", bind_address, ": ", why));
  }
  std::unique_ptr<MetricsHttpServer> server(
      new MetricsHttpServer(ntohs(address->sin_port), Routes{std::move(registry), std::move(ready)}));
  const unsigned poller = MHD_is_feature_supported(MHD_FEATURE_EPOLL) == MHD_YES
                              ? MHD_USE_EPOLL
                              : MHD_USE_POLL;
  // From here on MHD owns `fd`: MHD_stop_daemon closes it, and so does a failed start.
  server->daemon_ = MHD_start_daemon(
      MHD_USE_INTERNAL_POLLING_THREAD | poller, /*port=*/0, /*apc=*/nullptr, nullptr, &Handle,
      const_cast<Routes*>(&server->routes_),
      MHD_OPTION_LISTEN_SOCKET, static_cast<MHD_socket>(fd),
      MHD_OPTION_CONNECTION_TIMEOUT, static_cast<unsigned int>(kConnectionTimeoutSeconds),
      MHD_OPTION_CONNECTION_LIMIT, static_cast<unsigned int>(kConnectionLimit),
      MHD_OPTION_PER_IP_CONNECTION_LIMIT, static_cast<unsigned int>(kPerIpConnectionLimit),
      MHD_OPTION_CONNECTION_MEMORY_LIMIT, static_cast<size_t>(kConnectionMemoryBytes),
      MHD_OPTION_THREAD_STACK_SIZE, static_cast<size_t>(kThreadStackBytes),
      MHD_OPTION_END);
  if (server->daemon_ == nullptr) {
    return absl::UnavailableError(
        absl::StrCat("metrics: could not start the HTTP daemon on ", bind_address));
  }
  return server;
}

MetricsHttpServer::MetricsHttpServer(int port, Routes routes)
    : port_(port), routes_(std::move(routes)) {}

MetricsHttpServer::~MetricsHttpServer() {
  if (daemon_ != nullptr) MHD_stop_daemon(daemon_);
}

}  // namespace mambabev::server
