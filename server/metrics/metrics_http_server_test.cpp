// MetricsHttpServer against clients that misbehave: hundreds of idle connections, requests that
// trickle in, garbage, a client that never reads its response. Scrapes must stay fast, the
// timeout must close what stalls, the per-IP limit must refuse the excess of one address, and the
// destructor must return whatever the clients do. Clients are plain sockets; the 127.0.0.0/8
// source addresses they bind to are all loopback on Linux, so "other hosts" are other addresses.
#include "server/metrics/metrics_http_server.h"

#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <future>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <prometheus/gauge.h>
#include <prometheus/registry.h>

#include "absl/strings/str_cat.h"

namespace mambabev::server {
namespace {

using std::chrono::milliseconds;
using std::chrono::seconds;
using Clock = std::chrono::steady_clock;

constexpr char kGauge[] = "metrics_http_server_test_gauge";

milliseconds Since(Clock::time_point start) {
  return std::chrono::duration_cast<milliseconds>(Clock::now() - start);
}

// A connection to 127.0.0.1:port from `source` (any 127.x.y.z): the descriptor once connected
// within `wait`, else -1 (also when refused). `wait` 0: the descriptor at once, the handshake
// perhaps still pending (an idle client does not care). `rcvbuf` > 0 shrinks the receive buffer
// (and so the advertised window) before connecting.
int Connect(int port, const char* source = "127.0.0.1", milliseconds wait = milliseconds(2000),
            int rcvbuf = 0) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
  if (fd < 0) return -1;
  if (rcvbuf > 0) ::setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof(rcvbuf));
  sockaddr_in from{};
  from.sin_family = AF_INET;
  ::inet_pton(AF_INET, source, &from.sin_addr);
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(static_cast<uint16_t>(port));
  to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&from), sizeof(from)) != 0 ||
      (::connect(fd, reinterpret_cast<sockaddr*>(&to), sizeof(to)) != 0 && errno != EINPROGRESS)) {
    ::close(fd);
    return -1;
  }
  if (wait.count() == 0) return fd;
  pollfd writable{fd, POLLOUT, 0};
  int error = 0;
  socklen_t length = sizeof(error);
  if (::poll(&writable, 1, static_cast<int>(wait.count())) != 1 ||
      ::getsockopt(fd, SOL_SOCKET, SO_ERROR, &error, &length) != 0 || error != 0) {
    ::close(fd);
    return -1;
  }
  ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) & ~O_NONBLOCK);
  return fd;
}

bool SendAll(int fd, const std::string& bytes) {
  size_t sent = 0;
  while (sent < bytes.size()) {
    const ssize_t n = ::send(fd, bytes.data() + sent, bytes.size() - sent, MSG_NOSIGNAL);
    if (n <= 0) return false;
    sent += static_cast<size_t>(n);
  }
  return true;
}

// Reads until the peer closes (EOF or reset) or `limit` passes. `closed`: whether it closed.
std::string ReadUntilClosed(int fd, milliseconds limit, bool* closed = nullptr) {
  std::string bytes;
  const Clock::time_point deadline = Clock::now() + limit;
  char buffer[65536];
  if (closed != nullptr) *closed = false;
  while (Clock::now() < deadline) {
    pollfd readable{fd, POLLIN, 0};
    const int left = static_cast<int>(
        std::max<int64_t>(1, std::chrono::duration_cast<milliseconds>(deadline - Clock::now()).count()));
    if (::poll(&readable, 1, left) <= 0) continue;
    const ssize_t n = ::recv(fd, buffer, sizeof(buffer), 0);
    if (n <= 0) {
      if (n < 0 && errno == EINTR) continue;
      if (closed != nullptr) *closed = true;
      break;
    }
    bytes.append(buffer, static_cast<size_t>(n));
  }
  return bytes;
}

struct Reply {
  int status = 0;  // 0: no complete status line before the server closed or the limit passed
  std::string head;
  std::string body;
  bool closed = false;
  milliseconds took{0};
};

// `request` on a new connection from `source`; the reply read until the server closes it (every
// response is `Connection: close`) or `limit` passes.
Reply Exchange(int port, const std::string& request, milliseconds limit = milliseconds(1000),
               const char* source = "127.0.0.1") {
  Reply reply;
  const Clock::time_point start = Clock::now();
  const int fd = Connect(port, source, limit);
  reply.took = Since(start);
  if (fd < 0) return reply;
  SendAll(fd, request);
  const std::string bytes = ReadUntilClosed(fd, limit - Since(start), &reply.closed);
  ::close(fd);
  reply.took = Since(start);
  const size_t end = bytes.find("\r\n\r\n");
  reply.head = bytes.substr(0, end);
  if (end != std::string::npos) reply.body = bytes.substr(end + 4);
  if (bytes.rfind("HTTP/1.", 0) == 0 && bytes.size() >= 12) reply.status = std::atoi(bytes.c_str() + 9);
  return reply;
}

std::string Get(const std::string& path) {
  return absl::StrCat("GET ", path, " HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n");
}

struct Fixture {
  std::shared_ptr<prometheus::Registry> registry = std::make_shared<prometheus::Registry>();
  std::unique_ptr<MetricsHttpServer> server;

  explicit Fixture(int extra_series = 0) {
    auto& family = prometheus::BuildGauge().Name(kGauge).Help("a known value").Register(*registry);
    family.Add({}).Set(42);
    // Many series make a response far larger than the socket buffers.
    if (extra_series > 0) {
      auto& big = prometheus::BuildGauge()
                      .Name("metrics_http_server_test_series_with_a_long_name")
                      .Help("bulk")
                      .Register(*registry);
      for (int i = 0; i < extra_series; ++i) {
        big.Add({{"series", absl::StrCat("series-number-", i)}}).Set(i);
      }
    }
    server = MetricsHttpServer::Serve("127.0.0.1:0", registry).value();
  }
  int port() const { return server->port(); }
};

TEST(MetricsHttpServerHostileClientsTest, ScrapesStayFastWhileIdleSlowAndGarbageClientsHoldConnections) {
  Fixture f;
  std::vector<int> idle, slow, garbage;
  struct Closer {
    std::vector<std::vector<int>*> all;
    ~Closer() {
      for (std::vector<int>* fds : all) {
        for (int fd : *fds) ::close(fd);
      }
    }
  } closer{{&idle, &slow, &garbage}};
  // 200 idle connections, 40 from each of five addresses (below the per-IP limit), one of them
  // the scraper's own.
  for (int i = 0; i < 200; ++i) {
    const std::string source = absl::StrCat("127.0.0.", 1 + i / 40);
    idle.push_back(Connect(f.port(), source.c_str(), milliseconds(0)));
    ASSERT_GE(idle.back(), 0) << i;
  }
  // 20 that start a request and trickle it, a byte every 100 ms, never finishing the head.
  int unconnected = 0;  // counted, not asserted at once: the scrapes below say more
  for (int i = 0; i < 20; ++i) {
    const int fd = Connect(f.port(), "127.0.0.6", milliseconds(500));
    if (fd < 0 || !SendAll(fd, "GET /metrics HTTP/1.1\r\nHost: x\r\nX-Slow: ")) ++unconnected;
    if (fd >= 0) slow.push_back(fd);
  }
  // Joined and the descriptors closed also when an assertion ends the test early.
  struct Trickler {
    std::vector<int>* fds;
    std::atomic<bool> stop{false};
    std::thread thread{[this] {
      while (!stop.load()) {
        for (int fd : *fds) ::send(fd, "a", 1, MSG_NOSIGNAL);
        std::this_thread::sleep_for(milliseconds(100));
      }
    }};
    ~Trickler() {
      stop.store(true);
      thread.join();
    }
  } trickler{&slow};
  // 20 that send garbage: half binary without a line end (a TLS ClientHello's first bytes), half
  // a line that is no request.
  for (int i = 0; i < 20; ++i) {
    const int fd = Connect(f.port(), "127.0.0.7", milliseconds(500));
    const std::string junk = i % 2 == 0 ? std::string("\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03", 11)
                                        : std::string("garbage\r\n\r\n");
    if (fd < 0 || !SendAll(fd, junk)) ++unconnected;
    if (fd >= 0) garbage.push_back(fd);
  }

  std::vector<int64_t> took_ms;
  for (int scrape = 0; scrape < 20; ++scrape) {
    const Reply reply = Exchange(f.port(), Get("/metrics"), milliseconds(1000));
    ASSERT_EQ(reply.status, 200) << "scrape " << scrape << " after " << reply.took.count()
                                 << " ms: " << reply.head;
    EXPECT_TRUE(reply.closed) << scrape;
    EXPECT_NE(reply.body.find(absl::StrCat("\n", kGauge, " 42\n")), std::string::npos)
        << reply.body;
    took_ms.push_back(reply.took.count());
    std::this_thread::sleep_for(milliseconds(50));  // spread the scrapes over the trickle
  }
  std::sort(took_ms.begin(), took_ms.end());
  std::printf("scrape latency with 240 hostile connections open: median %lld ms, max %lld ms\n",
              static_cast<long long>(took_ms[took_ms.size() / 2]),
              static_cast<long long>(took_ms.back()));
  EXPECT_EQ(unconnected, 0);
}

TEST(MetricsHttpServerTest, ReadyFollowsItsCallbackAndIsAbsentWithoutOne) {
  auto registry = std::make_shared<prometheus::Registry>();
  std::atomic<bool> serving{false};
  auto server =
      MetricsHttpServer::Serve("127.0.0.1:0", registry, [&serving] { return serving.load(); }).value();
  const Reply loading = Exchange(server->port(), Get("/ready"));
  EXPECT_EQ(loading.status, 503) << loading.head;
  EXPECT_EQ(loading.body, "NOT_SERVING\n");
  serving = true;
  const Reply ready = Exchange(server->port(), Get("/ready"));
  EXPECT_EQ(ready.status, 200) << ready.head;
  EXPECT_EQ(ready.body, "SERVING\n");
  Fixture without;  // no callback
  EXPECT_EQ(Exchange(without.port(), Get("/ready")).status, 404);
}

TEST(MetricsHttpServerHostileClientsTest, AnswersOnlyGetAndHeadOfTheTwoPaths) {
  Fixture f;
  const Reply metrics = Exchange(f.port(), Get("/metrics?debug=1"));
  EXPECT_EQ(metrics.status, 200) << metrics.head;
  EXPECT_NE(metrics.head.find("Content-Type: text/plain; version=0.0.4"), std::string::npos)
      << metrics.head;
  EXPECT_NE(metrics.head.find("Connection: close"), std::string::npos) << metrics.head;
  const Reply head = Exchange(f.port(), "HEAD /metrics HTTP/1.1\r\nHost: x\r\n\r\n");
  EXPECT_EQ(head.status, 200);
  EXPECT_EQ(head.body, "");
  EXPECT_NE(head.head.find(absl::StrCat("Content-Length: ", metrics.body.size())), std::string::npos)
      << head.head;
  const Reply root = Exchange(f.port(), Get("/"));
  EXPECT_EQ(root.status, 200);
  EXPECT_NE(root.body.find("href=\"/metrics\""), std::string::npos) << root.body;

  for (const char* path : {"/sessions", "/metrics/", "/favicon.ico", "/metricsx"}) {
    EXPECT_EQ(Exchange(f.port(), Get(path)).status, 404) << path;
  }
  EXPECT_EQ(Exchange(f.port(), "HEAD /nothing HTTP/1.1\r\nHost: x\r\n\r\n").status, 404);
  for (const char* method : {"POST", "PUT", "DELETE", "OPTIONS", "BREW"}) {
    const Reply refused = Exchange(
        f.port(), absl::StrCat(method, " /metrics HTTP/1.1\r\nHost: x\r\nContent-Length: 3\r\n\r\nx=1"));
    EXPECT_EQ(refused.status, 405) << method << ": " << refused.head;
    EXPECT_NE(refused.head.find("Allow: GET, HEAD"), std::string::npos) << refused.head;
  }
  EXPECT_EQ(Exchange(f.port(), "garbage request\r\n\r\n").status, 400);
  // A line without a space is no request line at all: MHD closes at once, answering nothing.
  const Reply nonsense = Exchange(f.port(), "garbage\r\n\r\n");
  EXPECT_EQ(nonsense.status, 0) << nonsense.head;
  EXPECT_TRUE(nonsense.closed);
  // A request line larger than the connection's memory is refused, not waited for.
  const Reply huge = Exchange(f.port(), std::string(10 << 10, 'x'));
  EXPECT_TRUE(huge.status == 414 || huge.status == 431) << huge.head;
  EXPECT_LT(huge.took, milliseconds(1000));
}

TEST(MetricsHttpServerHostileClientsTest, TheTimeoutClosesIdleAndStalledConnections) {
  Fixture f;
  const int idle = Connect(f.port());
  const int partial = Connect(f.port());
  ASSERT_GE(idle, 0);
  ASSERT_GE(partial, 0);
  ASSERT_TRUE(SendAll(partial, "GET /metrics HTTP/1.1\r\nHost"));
  const Clock::time_point start = Clock::now();
  const milliseconds timeout = seconds(MetricsHttpServer::kConnectionTimeoutSeconds);
  // The server closes both (read returns 0); nothing is answered on them.
  for (int fd : {idle, partial}) {
    bool closed = false;
    const std::string bytes = ReadUntilClosed(fd, timeout + seconds(5), &closed);
    EXPECT_TRUE(closed) << "still open after " << Since(start).count() << " ms";
    EXPECT_EQ(bytes, "");
    ::close(fd);
  }
  const milliseconds took = Since(start);
  std::printf("idle and stalled connections closed after %lld ms\n",
              static_cast<long long>(took.count()));
  EXPECT_GE(took, timeout - milliseconds(1000));
  EXPECT_LE(took, timeout + milliseconds(3000));
}

TEST(MetricsHttpServerHostileClientsTest, OneAddressCannotTakeMoreThanItsShare) {
  Fixture f;
  std::vector<int> fds;
  for (unsigned i = 0; i < MetricsHttpServer::kPerIpConnectionLimit; ++i) {
    fds.push_back(Connect(f.port(), "127.0.0.9"));
    ASSERT_GE(fds.back(), 0);
  }
  // One more from the same address: accepted by the kernel, closed by the server at once.
  const int excess = Connect(f.port(), "127.0.0.9");
  ASSERT_GE(excess, 0);
  bool closed = false;
  ReadUntilClosed(excess, milliseconds(2000), &closed);
  EXPECT_TRUE(closed);
  ::close(excess);
  // The ones within the limit are still open, and other addresses are served.
  for (int fd : fds) {
    pollfd state{fd, POLLIN, 0};
    EXPECT_EQ(::poll(&state, 1, 0), 0) << "closed early";
  }
  const Reply scrape = Exchange(f.port(), Get("/metrics"));
  EXPECT_EQ(scrape.status, 200) << scrape.head;
  for (int fd : fds) ::close(fd);
}

// A client that asks for a response far larger than the socket buffers and never reads it.
int NonReadingClient(int port) {
  const int fd = Connect(port, "127.0.0.1", milliseconds(2000), /*rcvbuf=*/4096);
  if (fd < 0 || !SendAll(fd, Get("/metrics"))) return -1;
  // The first bytes arriving mean the server is sending the response.
  pollfd readable{fd, POLLIN, 0};
  if (::poll(&readable, 1, 10000) != 1) return -1;
  return fd;
}

TEST(MetricsHttpServerHostileClientsTest, AClientThatNeverReadsHoldsNeitherItsConnectionNorTheDestructor) {
  Fixture f(/*extra_series=*/100000);
  const size_t full_size = Exchange(f.port(), Get("/metrics"), milliseconds(10000)).body.size();
  ASSERT_GT(full_size, 5u << 20);

  // Stalled mid-response for longer than the timeout: the server gives up on it.
  const int stalled = NonReadingClient(f.port());
  ASSERT_GE(stalled, 0);
  std::this_thread::sleep_for(seconds(MetricsHttpServer::kConnectionTimeoutSeconds + 2));
  bool closed = false;
  std::string got = ReadUntilClosed(stalled, milliseconds(5000), &closed);
  EXPECT_TRUE(closed);
  EXPECT_LT(got.size(), full_size) << "the whole response arrived: the server never gave up";
  ::close(stalled);

  // Stalled when the server stops: the destructor returns anyway, and the port is released.
  const int client = NonReadingClient(f.port());
  ASSERT_GE(client, 0);
  const int port = f.port();
  const Clock::time_point start = Clock::now();
  std::future<void> stopped = std::async(std::launch::async, [&f] { f.server.reset(); });
  const bool returned = stopped.wait_for(seconds(3)) == std::future_status::ready;
  const milliseconds took = Since(start);
  EXPECT_TRUE(returned) << "the destructor is blocked on a client that does not read";
  if (!returned) ::shutdown(client, SHUT_RDWR);  // unblock it so that the test can end
  stopped.wait();
  std::printf("destructor returned after %lld ms with a non-reading client\n",
              static_cast<long long>(took.count()));
  got = ReadUntilClosed(client, milliseconds(5000), &closed);
  EXPECT_TRUE(closed);
  EXPECT_LT(got.size(), full_size);
  ::close(client);
  EXPECT_EQ(Connect(port), -1) << "still listening after the destructor";
  EXPECT_TRUE(MetricsHttpServer::Serve(absl::StrCat("127.0.0.1:", port), f.registry).ok())
      << "the port is not free again";
}

}  // namespace
}  // namespace mambabev::server
