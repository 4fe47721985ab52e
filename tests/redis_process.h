// A real redis-server (Debian's) on a loopback port for the tests of the session state tier:
// started by the test, with no persistence, dying with the test. Header-only.
#pragma once

#include <csignal>
#include <cstdio>
#include <string>

#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "tests/shell.h"

namespace mambabev::testing {

class RedisProcess {
 public:
  RedisProcess() : port_(FreePort()) {}
  ~RedisProcess() { Kill(); }
  RedisProcess(const RedisProcess&) = delete;
  RedisProcess& operator=(const RedisProcess&) = delete;

  // Starts redis-server on port() and waits (up to 10 s) until it answers PING; false if not.
  bool Start() {
    pid_ = fork();
    if (pid_ == 0) {
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      freopen("/dev/null", "w", stdout);  // its start-up banner and warnings
      const std::string port = std::to_string(port_);
      execlp("redis-server", "redis-server", "--port", port.c_str(), "--bind", "127.0.0.1",
             "--save", "", "--appendonly", "no", "--loglevel", "warning", "--dir", "/tmp",
             static_cast<char*>(nullptr));
      _exit(127);
    }
    const absl::Time deadline = absl::Now() + absl::Seconds(10);
    while (absl::Now() < deadline) {
      if (Cli("PING") == "PONG") return true;
      absl::SleepFor(absl::Milliseconds(50));
    }
    return false;
  }

  // SIGKILL, as a crash would; nothing is kept.
  void Kill() {
    if (pid_ <= 0) return;
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
    pid_ = 0;
  }

  // redis-cli's answer to `command` (its last newline removed).
  std::string Cli(const std::string& command) const {
    std::string out = Shell("redis-cli -p " + std::to_string(port_) + " " + command + " 2>/dev/null");
    if (!out.empty() && out.back() == '\n') out.pop_back();
    return out;
  }

  int port() const { return port_; }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }

 private:
  const int port_;
  pid_t pid_ = 0;
};

}  // namespace mambabev::testing
