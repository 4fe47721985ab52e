// build/bin/mambabev-loadgen: concurrent StreamScene sessions against a server (loadgen.h).
//
//   mambabev-loadgen --server=HOST:PORT --sessions=N --frames=M [--scene=DIR] [--fps=F]
//                    [--duration_s=T] [--sweep=1,2,4,8] [--window=K] [--json] [TLS / token flags]
// Prints a report per run (per sweep point) on stdout, or one JSON object per line with --json;
// a progress line on stderr when stderr is a terminal. Exit status 0 when every frame got an OK
// result, 1 when some did not, 2 for bad flags or a failed setup.
#include <unistd.h>

#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_split.h"
#include "base/command_line.h"
#include "client/apps/connection_flags.h"
#include "client/apps/loadgen.h"

ABSL_FLAG(int, sessions, 1, "concurrent sessions, one stream each");
ABSL_FLAG(int, frames, 20, "frames per session (0: until --duration_s)");
ABSL_FLAG(std::string, scene, "", "scene directory to send (cycled); empty: synthetic frames");
ABSL_FLAG(double, fps, 0.0, "frames per second per session; 0: closed loop");
ABSL_FLAG(double, duration_s, 0.0, "stop sending after this many seconds (0: no limit)");
ABSL_FLAG(std::string, sweep, "", "comma-separated session counts, one run each (overrides "
          "--sessions)");
ABSL_FLAG(bool, json, false, "one JSON object per run on stdout");
ABSL_FLAG(float, score_threshold, 0.0f, "frame option score_threshold");
ABSL_FLAG(int, window, 4, "frames a session keeps sent and unanswered (the server's "
          "--max_frames_in_flight_per_stream default); more push into the server's transport");

namespace mambabev::client {
namespace {

constexpr char kUsage[] =
    "  mambabev-loadgen --server=HOST:PORT --sessions=N --frames=M [--scene=DIR] [--fps=F]\n"
    "                   [--duration_s=T] [--sweep=1,2,4,8] [--window=K] [--json]\n"
    "                   [TLS / token flags]\n"
    "    Concurrent StreamScene sessions against a server: a report per run (per sweep point).\n"
    "    Exit codes: 0 every frame got an OK result, 1 some did not, 2 bad flags or setup.\n";

const CommandSpec& Spec() {
  static const CommandSpec* const kSpec = [] {
    auto* spec = new CommandSpec{"mambabev-loadgen", kUsage, ConnectionFlagNames(), {}};
    for (const char* name :
         {"sessions", "frames", "scene", "fps", "duration_s", "sweep", "json", "score_threshold",
          "window"}) {
      spec->flags.push_back(name);
    }
    return spec;
  }();
  return *kSpec;
}

int Run() {
  absl::StatusOr<ClientOptions> connection = ClientOptionsFromFlags();
  if (!connection.ok()) {
    std::fprintf(stderr, "mambabev-loadgen: %s\n", connection.status().ToString().c_str());
    return 2;
  }
  ClientOptions client_options = *std::move(connection);
  client_options.stream_window_frames = absl::GetFlag(FLAGS_window);
  if (client_options.stream_window_frames <= 0) {
    std::fprintf(stderr, "mambabev-loadgen: --window must be positive; was %d\n",
                 client_options.stream_window_frames);
    return 2;
  }
  std::vector<int> sweep;
  const std::string sweep_flag = absl::GetFlag(FLAGS_sweep);
  if (sweep_flag.empty()) {
    sweep.push_back(absl::GetFlag(FLAGS_sessions));
  } else {
    for (absl::string_view part : absl::StrSplit(sweep_flag, ',')) {
      int sessions = 0;
      if (!absl::SimpleAtoi(part, &sessions) || sessions <= 0) {
        std::fprintf(stderr, "mambabev-loadgen: --sweep: \"%s\" is not a positive count\n",
                     std::string(part).c_str());
        return 2;
      }
      sweep.push_back(sessions);
    }
  }
  absl::StatusOr<std::unique_ptr<MambaBevClient>> client = MambaBevClient::Create(client_options);
  if (!client.ok()) {
    std::fprintf(stderr, "mambabev-loadgen: %s\n", client.status().ToString().c_str());
    return 2;
  }
  const bool terminal = isatty(STDERR_FILENO) == 1;
  const bool json = absl::GetFlag(FLAGS_json);
  bool all_ok = true;
  for (size_t run = 0; run < sweep.size(); ++run) {
    LoadgenOptions options;
    options.client = client_options;
    options.sessions = sweep[run];
    options.frames = absl::GetFlag(FLAGS_frames);
    options.fps = absl::GetFlag(FLAGS_fps);
    options.duration_s = absl::GetFlag(FLAGS_duration_s);
    options.scene_dir = absl::GetFlag(FLAGS_scene);
    options.score_threshold = absl::GetFlag(FLAGS_score_threshold);
    options.session_prefix =
        "loadgen-" + std::to_string(getpid()) + "-r" + std::to_string(run);
    const int64_t expected =
        options.frames > 0 ? int64_t{options.frames} * options.sessions : 0;
    ProgressFn progress;
    if (terminal) {
      progress = [expected, sessions = options.sessions](int64_t sent, int64_t received) {
        constexpr int kWidth = 30;
        const int filled =
            expected > 0 ? static_cast<int>(kWidth * std::min<int64_t>(received, expected) /
                                            expected)
                         : 0;
        std::fprintf(stderr, "\r[%-*s] %d sessions  %lld/%lld sent  %lld answered ", kWidth,
                     std::string(filled, '#').c_str(), sessions, static_cast<long long>(sent),
                     static_cast<long long>(expected), static_cast<long long>(received));
        std::fflush(stderr);
      };
    }
    absl::StatusOr<LoadReport> report = RunLoad(client->get(), options, progress);
    if (terminal) std::fputs("\n", stderr);
    if (!report.ok()) {
      std::fprintf(stderr, "mambabev-loadgen: %s\n", report.status().ToString().c_str());
      return 2;
    }
    if (json) {
      std::printf("%s\n", report->ToJson().dump().c_str());
    } else {
      std::fputs(report->ToText().c_str(), stdout);
    }
    std::fflush(stdout);
    all_ok = all_ok && report->TotalErrors() == 0;
  }
  return all_ok ? 0 : 1;
}

}  // namespace
}  // namespace mambabev::client

int main(int argc, char** argv) {
  mambabev::ParsedCommandLine parsed;
  if (const std::optional<int> exit_code =
          mambabev::HandleCommandLine(mambabev::client::Spec(), mambabev::Arguments(argc, argv),
                                      std::cout, std::cerr, &parsed)) {
    return *exit_code;
  }
  return mambabev::client::Run();
}
