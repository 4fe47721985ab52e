// build/bin/mambabev-client: the unary and session calls of the MambaBEV service, printing JSON
// (proto field names) on stdout; errors go to stderr with the gRPC code, exit status 1.
//
//   mambabev-client info     --server=HOST:PORT
//   mambabev-client sessions --server=HOST:PORT [--session=ID [--end]]
//   mambabev-client detect   --server=HOST:PORT --session=ID [--timestamp_us=T] [--start]
//                            [--score_threshold=S] [--max_detections=K] [--global]
//   mambabev-client stream   --server=HOST:PORT --scene=DIR --out=DIR [--session=ID] [--video]
//                            [--score_threshold=S] [--max_detections=K] [--forecasts] [--plan]
//                            [--realtime]
// `detect` sends a synthetic frame built from the server's model info (synthetic_frame.h).
// `stream` sends a scene directory on one StreamScene call, prints a line per frame and writes
// results, a nuScenes submission and pictures under --out (client/apps/stream_command.h).
#include <google/protobuf/util/json_util.h>

#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "base/command_line.h"
#include "client/apps/connection_flags.h"
#include "client/apps/stream_command.h"
#include "client/mambabev_client.h"
#include "client/synthetic_frame.h"

ABSL_FLAG(std::string, session, "",
          "session id (detect: required; sessions: describe this one; stream: default from the "
          "scene's name)");
ABSL_FLAG(bool, end, false, "sessions: end --session");
ABSL_FLAG(int64_t, timestamp_us, 0, "detect: the frame's timestamp (us)");
ABSL_FLAG(bool, start, false, "detect: start_of_scene");
ABSL_FLAG(float, score_threshold, 0.0f, "detect, stream: drop detections scoring below");
ABSL_FLAG(int, max_detections, 0, "detect, stream: at most this many (0: the model's maximum)");
ABSL_FLAG(bool, global, false, "detect: also return boxes in the global frame");
ABSL_FLAG(std::string, scene, "", "stream: the scene directory to send");
ABSL_FLAG(std::string, out, "", "stream: directory for results, submission and pictures");
ABSL_FLAG(bool, video, false, "stream: also write bev.avi (MJPG) of the BEV plots");
ABSL_FLAG(std::string, mcap, "",
          "stream: also record the scene as served into this MCAP file (Foxglove, Rerun)");
ABSL_FLAG(bool, forecasts, false,
          "stream: ask for motion forecasts (needs a model with the motion head, e.g. small-e2e)");
ABSL_FLAG(bool, plan, false,
          "stream: ask for the planned ego trajectory (needs a model with the planning head)");
ABSL_FLAG(bool, realtime, false,
          "stream: send each frame at its scene timestamp (frame k at start + ts_k - ts_0) "
          "instead of as fast as the stream takes them");
ABSL_FLAG(int, attempts, 4,
          "attempts per unary call on UNAVAILABLE / RESOURCE_EXHAUSTED with a retry hint");
ABSL_FLAG(int, stream_attempts, 8,
          "stream: StreamScene calls in a row without an OK result before the scene gives up "
          "(a broken or refused stream is reopened with backoff)");

namespace mambabev::client {
namespace {

constexpr char kUsage[] =
    "  mambabev-client info     --server=HOST:PORT\n"
    "  mambabev-client sessions --server=HOST:PORT [--session=ID [--end]]\n"
    "  mambabev-client detect   --server=HOST:PORT --session=ID [--timestamp_us=T] [--start]\n"
    "                           [--score_threshold=S] [--max_detections=K] [--global]\n"
    "  mambabev-client stream   --server=HOST:PORT --scene=DIR --out=DIR [--session=ID] [--video]\n"
    "                           [--score_threshold=S] [--max_detections=K] [--forecasts] [--plan]\n"
    "                           [--realtime] [--stream_attempts=N] [--mcap=FILE]\n"
    "    The MambaBEV service's calls, printing JSON; each command takes the connection flags\n"
    "    (--server, --timeout_ms, --tls*, --token_file, --tenant) and --attempts.\n";

// The command's spec: the connection flags, --attempts and its own.
CommandSpec Spec(const std::string& command) {
  CommandSpec spec{absl::StrCat("mambabev-client ", command), kUsage, ConnectionFlagNames(), {}};
  spec.flags.push_back("attempts");
  spec.flags.push_back("stream_attempts");
  const std::vector<std::string> own =
      command == "sessions" ? std::vector<std::string>{"session", "end"}
      : command == "detect"
          ? std::vector<std::string>{"session",         "timestamp_us",   "start",
                                     "score_threshold", "max_detections", "global"}
      : command == "stream" ? std::vector<std::string>{"scene",           "out",
                                                       "session",         "video",
                                                       "score_threshold", "max_detections",
                                                       "forecasts",       "plan",
                                                       "realtime",        "mcap"}
                            : std::vector<std::string>{};
  spec.flags.insert(spec.flags.end(), own.begin(), own.end());
  if (command == "detect") spec.required = {"session"};
  if (command == "stream") spec.required = {"scene", "out"};
  return spec;
}

int PrintJson(const google::protobuf::Message& message) {
  google::protobuf::util::JsonPrintOptions options;
  options.preserve_proto_field_names = true;
  options.always_print_primitive_fields = true;
  options.add_whitespace = true;
  std::string json;
  if (!google::protobuf::util::MessageToJsonString(message, &json, options).ok()) return 1;
  std::fputs(json.c_str(), stdout);
  return 0;
}

template <typename T>
int PrintOrFail(const absl::StatusOr<T>& response) {
  if (!response.ok()) {
    std::fprintf(stderr, "mambabev-client: %s\n", response.status().ToString().c_str());
    return 1;
  }
  return PrintJson(*response);
}

int Detect(MambaBevClient& client) {
  const std::string session = absl::GetFlag(FLAGS_session);
  absl::StatusOr<v1::ModelInfo> model = client.GetModelInfo();
  if (!model.ok()) return PrintOrFail(model);
  SyntheticFrameOptions synthetic;
  synthetic.session_id = session;
  synthetic.timestamp_us = absl::GetFlag(FLAGS_timestamp_us);
  synthetic.start_of_scene = absl::GetFlag(FLAGS_start);
  v1::Frame frame = SyntheticFrame(*model, synthetic);
  frame.mutable_options()->set_score_threshold(absl::GetFlag(FLAGS_score_threshold));
  frame.mutable_options()->set_max_detections(absl::GetFlag(FLAGS_max_detections));
  frame.mutable_options()->set_want_global(absl::GetFlag(FLAGS_global));
  return PrintOrFail(client.Detect(frame));
}

int Sessions(MambaBevClient& client) {
  const std::string session = absl::GetFlag(FLAGS_session);
  if (session.empty()) return PrintOrFail(client.ListSessions());
  if (absl::GetFlag(FLAGS_end)) return PrintOrFail(client.EndSession(session));
  return PrintOrFail(client.DescribeSession(session));
}

int Stream(MambaBevClient& client) {
  StreamCommandOptions options;
  options.scene_dir = absl::GetFlag(FLAGS_scene);
  options.out_dir = absl::GetFlag(FLAGS_out);
  options.session_id = absl::GetFlag(FLAGS_session);
  options.video = absl::GetFlag(FLAGS_video);
  options.mcap_path = absl::GetFlag(FLAGS_mcap);
  options.score_threshold = absl::GetFlag(FLAGS_score_threshold);
  options.max_detections = absl::GetFlag(FLAGS_max_detections);
  options.forecasts = absl::GetFlag(FLAGS_forecasts);
  options.plan = absl::GetFlag(FLAGS_plan);
  options.realtime = absl::GetFlag(FLAGS_realtime);
  return RunStreamCommand(&client, options, std::cout, std::cerr);
}

int Run(const std::vector<std::string>& args) {
  const std::string command = args.empty() ? "" : args[0];
  if (command != "info" && command != "sessions" && command != "detect" && command != "stream") {
    if (command == "--help" || command == "-h" || command == "help") {
      std::cout << "usage:\n" << kUsage << "mambabev-client <command> --help lists its flags.\n";
      return 0;
    }
    std::cerr << "mambabev-client: "
              << (command.empty() ? "no command" : "unknown command \"" + command + "\"")
              << "\nusage:\n"
              << kUsage;
    return kExitUsageError;
  }
  ParsedCommandLine parsed;
  if (const std::optional<int> exit_code = HandleCommandLine(
          Spec(command), {args.begin() + 1, args.end()}, std::cout, std::cerr, &parsed)) {
    return *exit_code;
  }
  absl::StatusOr<ClientOptions> connection = ClientOptionsFromFlags();
  if (!connection.ok()) {
    std::fprintf(stderr, "mambabev-client: %s\n", connection.status().ToString().c_str());
    return 2;
  }
  ClientOptions options = *std::move(connection);
  options.retry.max_attempts = absl::GetFlag(FLAGS_attempts);
  options.stream_retry.max_attempts = absl::GetFlag(FLAGS_stream_attempts);
  absl::StatusOr<std::unique_ptr<MambaBevClient>> client = MambaBevClient::Create(options);
  if (!client.ok()) {
    std::fprintf(stderr, "mambabev-client: %s\n", client.status().ToString().c_str());
    return 2;
  }
  if (command == "info") return PrintOrFail((*client)->GetModelInfo());
  if (command == "sessions") return Sessions(**client);
  if (command == "detect") return Detect(**client);
  return Stream(**client);
}

}  // namespace
}  // namespace mambabev::client

int main(int argc, char** argv) { return mambabev::client::Run(mambabev::Arguments(argc, argv)); }
