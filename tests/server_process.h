// build/bin/mambabev-server (MAMBABEV_SERVER_BINARY) as a subprocess for the end-to-end tests:
// started with the given flags, its stderr read until it reports its ports. Header-only.
#pragma once

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include <sys/wait.h>
#include <unistd.h>

#include "absl/time/clock.h"
#include "absl/time/time.h"

namespace mambabev::testing {

class ServerProcess {
 public:
  // Starts the binary with `flags` (plus --listen=127.0.0.1:0) and reads its stderr until the
  // "listening on port N" line; returns N, or 0 when the process ended first. A
  // "metrics on port M" line before it sets metrics_port().
  int Start(const std::vector<std::string>& flags) {
    int fds[2];
    if (pipe(fds) != 0) return 0;
    std::vector<std::string> args = {MAMBABEV_SERVER_BINARY, "--listen=127.0.0.1:0"};
    args.insert(args.end(), flags.begin(), flags.end());
    pid_ = fork();
    if (pid_ == 0) {
      dup2(fds[1], STDERR_FILENO);
      close(fds[0]);
      std::vector<char*> argv;
      for (std::string& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      execv(MAMBABEV_SERVER_BINARY, argv.data());
      _exit(127);
    }
    close(fds[1]);
    stderr_ = fdopen(fds[0], "r");
    char line[512];
    while (fgets(line, sizeof(line), stderr_) != nullptr) {
      log_ += line;
      if (const char* at = std::strstr(line, kMetricsLine); at != nullptr) {
        metrics_port_ = std::atoi(at + std::strlen(kMetricsLine));
      }
      if (const char* at = std::strstr(line, kPortLine); at != nullptr) {
        return std::atoi(at + std::strlen(kPortLine));
      }
    }
    return 0;
  }

  // Sends `signal_number`, then waits up to `timeout`; returns the exit status (128 + signal
  // when killed by one), or -1 when it is still running.
  int Stop(int signal_number, absl::Duration timeout) {
    kill(pid_, signal_number);
    const absl::Time deadline = absl::Now() + timeout;
    int status = 0;
    while (absl::Now() < deadline) {
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = 0;
        return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      }
      absl::SleepFor(absl::Milliseconds(20));
    }
    return -1;
  }

  ~ServerProcess() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
    if (stderr_ != nullptr) fclose(stderr_);
  }

  // The rest of stderr, once the process has exited (Stop returned >= 0).
  std::string RestOfLog() {
    std::string rest;
    char line[512];
    while (stderr_ != nullptr && fgets(line, sizeof(line), stderr_) != nullptr) rest += line;
    return rest;
  }

  int metrics_port() const { return metrics_port_; }
  // The process id; 0 once it has been waited for.
  pid_t pid() const { return pid_; }
  // stderr up to the port line.
  const std::string& log() const { return log_; }

 private:
  static constexpr char kPortLine[] = "listening on port ";
  static constexpr char kMetricsLine[] = "metrics on port ";

  pid_t pid_ = 0;
  FILE* stderr_ = nullptr;
  std::string log_;
  int metrics_port_ = 0;
};

}  // namespace mambabev::testing
