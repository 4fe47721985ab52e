// build/bin/mambabev-server (MAMBABEV_SERVER_BINARY) as a subprocess for the end-to-end tests:
// started with the given flags, its stderr (the server's log, server/core/log.h) read until it
// reports its ports; and the lines and fields of a text log. Header-only.
#pragma once

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include "absl/time/clock.h"
#include "absl/time/time.h"

namespace mambabev::testing {

// The lines of `event` in a text log ("<time> <level> <event> key=value ...").
inline std::vector<std::string> LogLinesOf(const std::string& log, const std::string& event) {
  std::vector<std::string> lines;
  size_t start = 0;
  while (start < log.size()) {
    size_t end = log.find('\n', start);
    if (end == std::string::npos) end = log.size();
    const std::string line = log.substr(start, end - start);
    const size_t at = line.find(" " + event);
    if (at != std::string::npos &&
        (at + 1 + event.size() == line.size() || line[at + 1 + event.size()] == ' ')) {
      lines.push_back(line);
    }
    start = end + 1;
  }
  return lines;
}

// The value of field `key` in a text log line as written (quoted strings keep their quotes);
// "" when the line has no such field.
inline std::string LogField(const std::string& line, const std::string& key) {
  const size_t at = line.find(" " + key + "=");
  if (at == std::string::npos) return "";
  const size_t value = at + key.size() + 2;
  size_t end = value;
  if (end < line.size() && line[end] == '"') {
    for (++end; end < line.size() && line[end] != '"'; ++end) {
      if (line[end] == '\\') ++end;
    }
    ++end;
  } else {
    end = line.find(' ', value);
  }
  return line.substr(value, end == std::string::npos ? std::string::npos : end - value);
}

class ServerProcess {
 public:
  // Starts the binary with `flags` (plus --listen=127.0.0.1:0) and reads its stderr until the
  // `listening` log line (text or JSON); returns its port, or 0 when the process ended first. A
  // `metrics_listening` line before it sets metrics_port().
  int Start(const std::vector<std::string>& flags) {
    int fds[2];
    if (pipe(fds) != 0) return 0;
    std::vector<std::string> args = {MAMBABEV_SERVER_BINARY, "--listen=127.0.0.1:0"};
    args.insert(args.end(), flags.begin(), flags.end());
    pid_ = fork();
    if (pid_ == 0) {
      // Dies with the test, even when the test crashes (strictly: with the thread that started it).
      prctl(PR_SET_PDEATHSIG, SIGKILL);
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
    char line[kLineBytes];
    while (fgets(line, sizeof(line), stderr_) != nullptr) {
      log_ += line;
      if (const int port = PortOf(line, "metrics_listening"); port > 0) metrics_port_ = port;
      if (const int port = PortOf(line, "listening"); port > 0) return port;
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

  // Reads stderr up to and including the first line of `event`, text or JSON (kept in log());
  // false when the process ended first.
  bool AwaitLogLine(const std::string& event) {
    const std::string json = "\"event\":\"" + event + "\"";
    char line[kLineBytes];
    while (fgets(line, sizeof(line), stderr_) != nullptr) {
      log_ += line;
      if (!LogLinesOf(line, event).empty() || std::strstr(line, json.c_str()) != nullptr) {
        return true;
      }
    }
    return false;
  }

  // The rest of stderr, once the process has exited (Stop returned >= 0).
  std::string RestOfLog() {
    std::string rest;
    char line[kLineBytes];
    while (stderr_ != nullptr && fgets(line, sizeof(line), stderr_) != nullptr) rest += line;
    return rest;
  }

  int metrics_port() const { return metrics_port_; }
  // The process id; 0 once it has been waited for.
  pid_t pid() const { return pid_; }
  // stderr up to the port line (or AwaitLogLine's line).
  const std::string& log() const { return log_; }

 private:
  static constexpr int kLineBytes = 8192;

  // The port field of a line of `event`: "<time> info  <event> port=N" or
  // {"time":...,"event":"<event>","port":N}; 0 for any other line.
  static int PortOf(const char* line, const std::string& event) {
    const std::string text = " " + event + " port=";
    if (const char* at = std::strstr(line, text.c_str()); at != nullptr) {
      return std::atoi(at + text.size());
    }
    if (std::strstr(line, ("\"event\":\"" + event + "\"").c_str()) == nullptr) return 0;
    const char* port = std::strstr(line, "\"port\":");
    return port == nullptr ? 0 : std::atoi(port + std::strlen("\"port\":"));
  }

  pid_t pid_ = 0;
  FILE* stderr_ = nullptr;
  std::string log_;
  int metrics_port_ = 0;
};

}  // namespace mambabev::testing
