// The memory bound against an overload from outside: build/bin/mambabev-server with the built-in
// model and limits sized down, and mambabev-loadgen offering far more frames than it can run
// (80 sessions at 5 frames/s each against ~30 frames/s of capacity). The server's peak resident
// memory (VmHWM) must stay under the bound it exports (mambabev_memory_bound_bytes{part="total"},
// docs/operations.md "Memory bound"). Before the transport was bounded, this overload grew the
// server by ~80 MB/s (unread frames in HTTP/2 buffers) past any such figure.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <memory>
#include <regex>
#include <string>

#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "client/mambabev_client.h"
#include "tests/server_process.h"
#include "tests/test_server.h"

namespace mambabev {
namespace {

// The body of GET /metrics on 127.0.0.1:`port`.
std::string Scrape(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  std::string response;
  if (connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0) {
    const std::string request = "GET /metrics HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n";
    if (write(fd, request.data(), request.size()) == static_cast<ssize_t>(request.size())) {
      char buf[65536];
      ssize_t n = 0;
      while ((n = read(fd, buf, sizeof buf)) > 0) response.append(buf, static_cast<size_t>(n));
    }
  }
  close(fd);
  return response;
}

// The value of the sample `series` (name and labels exactly as exposed); -1 when absent.
double Sample(const std::string& metrics, const std::string& series) {
  const size_t at = metrics.find("\n" + series + " ");
  if (at == std::string::npos) return -1;
  return std::stod(metrics.substr(at + series.size() + 2));
}

// A field of /proc/<pid>/status in bytes (its "kB" values); -1 when absent.
int64_t ProcStatusBytes(pid_t pid, const std::string& field) {
  std::ifstream status("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(status, line)) {
    if (line.rfind(field + ":", 0) == 0) return std::stoll(line.substr(field.size() + 1)) * 1024;
  }
  return -1;
}

std::string RunCommand(const std::string& command, int* exit_code) {
  std::string out;
  FILE* pipe = popen(command.c_str(), "r");
  char buf[4096];
  size_t n = 0;
  while ((n = fread(buf, 1, sizeof buf, pipe)) > 0) out.append(buf, n);
  const int status = pclose(pipe);
  *exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return out;
}

TEST(MemoryBoundTest, OverloadStaysUnderTheExportedBound) {
  testing::ServerProcess server;
  const int port = server.Start({"--metrics_listen=127.0.0.1:0", "--threads=2",
                                 "--max_message_bytes=8388608", "--max_sessions=96",
                                 "--max_frame_bytes_held=67108864",
                                 "--transport_memory_bytes=134217728"});
  ASSERT_GT(port, 0) << server.log();
  ASSERT_GT(server.metrics_port(), 0) << server.log();
  std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(port);
  ASSERT_TRUE(testing::AwaitServing(*client)) << "never SERVING";

  const std::string before = Scrape(server.metrics_port());
  const double bound = Sample(before, "mambabev_memory_bound_bytes{part=\"total\"}");
  const double base = Sample(before, "mambabev_memory_bound_bytes{part=\"base\"}");
  ASSERT_GT(bound, 0) << before;
  ASSERT_GT(base, 0);
  // The parts add up, and the sized-down limits are what they say.
  EXPECT_EQ(Sample(before, "mambabev_memory_bound_bytes{part=\"transport\"}"), 134217728.0);
  EXPECT_EQ(Sample(before, "mambabev_memory_bound_bytes{part=\"session_state\"}"),
            96.0 * client->GetModelInfo()->state_bytes_per_session());

  // --window far above the server's in-flight limit: every stream pushes frames into the
  // server's transport, as a client without a window of its own would.
  int exit_code = 0;
  const std::string report = RunCommand(std::string(MAMBABEV_LOADGEN_BINARY) + " --server=127.0.0.1:" +
                                     std::to_string(port) +
                                     " --sessions=80 --fps=5 --frames=0 --duration_s=15 "
                                     "--window=1000 --json",
                                 &exit_code);
  // Every stream ended OK; refused frames are counted, not failures of the run.
  EXPECT_NE(report.find("\"stream_status\":{\"OK\":80}"), std::string::npos) << report;
  const std::string after = Scrape(server.metrics_port());
  // It was an overload: frames were refused as the queue filled.
  EXPECT_GT(Sample(after, "mambabev_frames_rejected_total{reason=\"queue_full\"}") +
                Sample(after, "mambabev_frames_rejected_total{reason=\"session_queue_full\"}"),
            0)
      << report;
  const int64_t peak = ProcStatusBytes(server.pid(), "VmHWM");
  ASSERT_GT(peak, 0);
  std::printf("peak resident %.0f MB, bound %.0f MB (base %.0f MB)\n", peak / 1e6, bound / 1e6,
              base / 1e6);
  EXPECT_LT(static_cast<double>(peak), bound);
}

}  // namespace
}  // namespace mambabev
