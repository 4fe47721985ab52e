// The HTTP endpoint that serves a prometheus-cpp registry as Prometheus text at /metrics, over GNU
// libmicrohttpd (MHD). No client, however slow, idle, hostile or numerous, can stall scrapes or
// shutdown.
//
// Why not prometheus::Exposer: its civetweb threads get a fixed 100 KiB stack, and glibc carves
// static TLS out of every thread stack; LibTorch + OpenBLAS + glog need more than that (in this
// process a thread needs more than 100 KiB and less than 256 KiB), so civetweb's pthread_create
// fails. MHD takes the stack size as an option: its one thread is created with kThreadStackBytes
// (8 MiB, glibc's usual default), which is why it starts where civetweb's threads could not.
//
// Protocol: HTTP/1.1, one request per connection (every response carries `Connection: close`).
// GET or HEAD /metrics: 200 with the text format (version 0.0.4), serialized by
// prometheus::TextSerializer from the registry at that moment; GET /ready (with a readiness
// callback): 200 "SERVING" while it returns true, else 503 "NOT_SERVING", for proxies' health
// checks (deploy/haproxy); GET /: 200 with a link; other paths 404; other methods 405 (with `Allow: GET, HEAD`), answered without reading a body. What
// MHD cannot parse it answers itself and closes: 400 for a malformed request, 505 for an unknown
// HTTP version, 414/431 when the request line or headers outgrow kConnectionMemoryBytes; a first
// line without a space is closed unanswered.
//
// Threading: one MHD-internal thread polls every connection with epoll (poll where MHD lacks it)
// over non-blocking sockets, so thousands of idle connections cost no threads and a connection
// that is slow to send its request or to read its response never holds up another one. The
// response is serialized on that thread (registry Collect(), which takes the registry's locks).
//
// Timeouts and limits: a connection with no progress (nothing received, nothing sent) for
// kConnectionTimeoutSeconds is closed: idle, stopped in the middle of its request, or not reading
// the response. At most kConnectionLimit connections at once and kPerIpConnectionLimit from one
// IP address; a connection beyond either is accepted and closed at once, so one address cannot
// take the endpoint from the others. A client that trickles bytes keeps its connection until its
// request outgrows kConnectionMemoryBytes (then 414/431); the limits bound how many can.
//
// Lifecycle: Serve() binds and listens itself (so that errors name their cause), then hands the
// socket to MHD and starts its thread. The destructor calls MHD_stop_daemon, which closes every
// connection and the listen socket and joins the thread; it waits for no client (tested with one
// that never reads a response larger than the socket buffers).
#pragma once

#include <cstddef>
#include <functional>
#include <memory>
#include <string>

#include <prometheus/registry.h>

#include "absl/status/statusor.h"

struct MHD_Daemon;

namespace mambabev::server {

class MetricsHttpServer {
 public:
  // What the endpoint serves.
  struct Routes {
    std::shared_ptr<prometheus::Registry> registry;  // /metrics
    std::function<bool()> ready;                     // /ready; empty: no /ready (404)
  };
  static constexpr unsigned kConnectionTimeoutSeconds = 5;
  static constexpr unsigned kConnectionLimit = 1024;
  static constexpr unsigned kPerIpConnectionLimit = 64;
  // MHD's per-connection memory pool: the request line and headers must fit in it (with room
  // for the response headers), like the 8 KiB request limit before.
  static constexpr size_t kConnectionMemoryBytes = 8 << 10;
  static constexpr size_t kThreadStackBytes = 8 << 20;

  // `bind_address` is HOST:PORT (HOST an IPv4 address or "localhost"; port 0 picks a free one).
  // INVALID_ARGUMENT for a malformed address, UNAVAILABLE when it cannot be bound or the daemon
  // cannot start.
  // `ready`, when set, answers /ready; it runs on the daemon's thread and must be cheap and
  // thread-safe.
  static absl::StatusOr<std::unique_ptr<MetricsHttpServer>> Serve(
      const std::string& bind_address, std::shared_ptr<prometheus::Registry> registry,
      std::function<bool()> ready = nullptr);
  ~MetricsHttpServer();
  MetricsHttpServer(const MetricsHttpServer&) = delete;
  MetricsHttpServer& operator=(const MetricsHttpServer&) = delete;

  int port() const { return port_; }

 private:
  MetricsHttpServer(int port, Routes routes);

  const int port_;
  const Routes routes_;  // the access handler's closure, read on the daemon's thread
  MHD_Daemon* daemon_ = nullptr;
};

}  // namespace mambabev::server
