#include "client/apps/stream_command.h"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include <google/protobuf/util/json_util.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "absl/strings/str_format.h"
#include "client/scene/e2e_predictions_writer.h"
#include "client/scene/scene_frames.h"
#include "client/scene/submission.h"
#include "client/mcap/scene_recorder.h"
#include "client/scene_sender.h"
#include "scene/scene_io.h"

namespace mambabev::client {
namespace {

using Clock = std::chrono::steady_clock;

std::string ResultJson(const v1::FrameResult& result) {
  google::protobuf::util::JsonPrintOptions options;
  options.preserve_proto_field_names = true;
  options.always_print_primitive_fields = true;
  std::string json;
  if (!google::protobuf::util::MessageToJsonString(result, &json, options).ok()) return "{}";
  return json;
}

std::string CodeName(int code) {
  return absl::StatusCodeToString(static_cast<absl::StatusCode>(code));
}

double FrameRate(const Scene& scene) {
  if (scene.frames.size() < 2) return 2.0;
  const double span_s =
      (scene.frames.back().timestamp_us - scene.frames.front().timestamp_us) * 1e-6;
  return span_s > 0 ? (scene.frames.size() - 1) / span_s : 2.0;
}

double Ms(Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

// The line printed for frame `index`. `client_ms`: from queuing the frame for sending to its
// result's arrival.
std::string ResultLine(int index, const v1::FrameResult& result, double client_ms) {
  if (result.status().code() != 0) {
    return absl::StrFormat("frame %06d  error %s: %s", index, CodeName(result.status().code()),
                           result.status().message());
  }
  float top = 0.0f;
  for (const v1::Detection& d : result.detections()) top = std::max(top, d.score());
  const v1::StageTimings& t = result.timings();
  const double server_ms = t.total_us() / 1e3;
  return absl::StrFormat(
      "frame %06d  detections %d  top %.3f  server %.1f ms  client %.1f ms  wait %.1f ms  "
      "batch %d  queue %.1f ms  preprocess %.1f ms  inference %.1f ms",
      index, result.detections_size(), top, server_ms, client_ms,
      std::max(0.0, client_ms - server_ms), result.batch_size(), t.queue_us() / 1e3,
      t.preprocess_us() / 1e3, t.inference_us() / 1e3);
}

// Mean and maximum of a series, for the summary.
struct Series {
  double sum = 0.0, max = 0.0;
  int count = 0;
  void Add(double v) {
    sum += v;
    max = count == 0 ? v : std::max(max, v);
    ++count;
  }
  std::string Text() const {
    return absl::StrFormat("mean %.1f ms max %.1f ms", count > 0 ? sum / count : 0.0, max);
  }
};

// The frame's camera images, BGR, decoded from their files (an empty Mat for one that fails).
std::vector<cv::Mat> ReadImages(const Frame& frame, const std::string& scene_dir) {
  std::vector<cv::Mat> images;
  for (const CameraFrame& camera : frame.cameras) {
    images.push_back(cv::imread(scene_dir + "/" + camera.image_path, cv::IMREAD_COLOR));
  }
  return images;
}

// OK when the served model has the heads `options` asks for.
absl::Status CheckHeads(MambaBevClient* client, const StreamCommandOptions& options) {
  if (!options.forecasts && !options.plan) return absl::OkStatus();
  absl::StatusOr<v1::ModelInfo> model = client->GetModelInfo();
  if (!model.ok()) return model.status();
  if (options.forecasts && !model->has_motion_head()) {
    return absl::FailedPreconditionError("--forecasts: the served model (" + model->preset() +
                                         ") has no motion head");
  }
  if (options.plan && !model->has_planning_head()) {
    return absl::FailedPreconditionError("--plan: the served model (" + model->preset() +
                                         ") has no planning head");
  }
  return absl::OkStatus();
}

}  // namespace

int RunStreamCommand(MambaBevClient* client, const StreamCommandOptions& options,
                     std::ostream& out, std::ostream& err) {
  if (const absl::Status heads = CheckHeads(client, options); !heads.ok()) {
    err << "mambabev-client stream: " << heads << "\n";
    return 2;
  }
  absl::StatusOr<Scene> scene = ReadScene(options.scene_dir);
  if (!scene.ok()) {
    err << "mambabev-client stream: " << scene.status() << "\n";
    return 2;
  }
  namespace fs = std::filesystem;
  const fs::path out_dir(options.out_dir);
  std::error_code ec;
  fs::create_directories(out_dir / "bev", ec);
  if (!ec) fs::create_directories(out_dir / "cameras", ec);
  std::ofstream jsonl(out_dir / "results.jsonl");
  if (ec || !jsonl) {
    err << "mambabev-client stream: cannot write under " << options.out_dir << "\n";
    return 2;
  }
  cv::VideoWriter video;
  if (options.video) {
    const int side = BevPlotSize(options.bev);
    video.open((out_dir / "bev.avi").string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'),
               FrameRate(*scene), cv::Size(side, side));
    if (!video.isOpened()) {
      err << "mambabev-client stream: cannot open " << (out_dir / "bev.avi").string() << "\n";
      return 2;
    }
  }

  SceneRecorder recorder;
  if (!options.mcap_path.empty() && !recorder.Open(options.mcap_path)) {
    err << "mambabev-client stream: cannot record: " << recorder.error() << "\n";
    return 2;
  }
  const bool recording = !options.mcap_path.empty();

  const std::string session =
      options.session_id.empty() ? SessionIdFromName(scene->name) : options.session_id;
  const int n = static_cast<int>(scene->frames.size());
  const int max_streams = client->options().stream_retry.max_attempts;

  // Per frame, set by the source: when it was queued for sending, and its size on the wire.
  struct Sent {
    Clock::time_point queued;
    size_t bytes = 0;
  };
  std::vector<Sent> sent(n);
  std::mutex mu;  // guards `sent`, `source_error` and `recorder`
  SubmissionBuilder submission;
  E2ePredictionsBuilder e2e;
  Series server_ms, client_ms, wait_ms;
  std::string source_error;
  const Clock::time_point t0 = Clock::now();
  // Frame i, at t0 + (ts_i - ts_0) with `realtime`. A frame that cannot be read ends the scene.
  auto source = [&](int64_t i) -> std::optional<v1::Frame> {
    if (i >= n) return std::nullopt;
    if (options.realtime) {
      std::this_thread::sleep_until(t0 + std::chrono::microseconds(
                                             scene->frames[i].timestamp_us -
                                             scene->frames.front().timestamp_us));
    }
    absl::StatusOr<v1::Frame> frame = SceneFrameToWire(scene->frames[i], options.scene_dir);
    std::lock_guard<std::mutex> lock(mu);
    if (!frame.ok()) {
      source_error = frame.status().ToString();
      return std::nullopt;
    }
    frame->set_start_of_scene(i == 0);
    frame->mutable_options()->set_score_threshold(options.score_threshold);
    frame->mutable_options()->set_max_detections(options.max_detections);
    frame->mutable_options()->set_want_forecasts(options.forecasts);
    frame->mutable_options()->set_want_plan(options.plan);
    sent[i] = {Clock::now(), frame->ByteSizeLong()};
    if (recording) recorder.RecordFrame(*frame);
    return *std::move(frame);
  };
  int received = 0;
  auto sink = [&](int64_t index, const v1::FrameResult& result) {
    const int i = static_cast<int>(index);
    Sent frame_sent;
    {
      std::lock_guard<std::mutex> lock(mu);
      frame_sent = sent[i];
      if (recording) recorder.RecordResult(result);
    }
    received = i + 1;
    const double round_trip_ms = Ms(Clock::now() - frame_sent.queued);
    out << ResultLine(i, result, round_trip_ms) << std::endl;
    jsonl << ResultJson(result) << "\n";
    const Frame& frame = scene->frames[i];
    if (result.status().code() == 0) {
      const double server = result.timings().total_us() / 1e3;
      server_ms.Add(server);
      client_ms.Add(round_trip_ms);
      wait_ms.Add(std::max(0.0, round_trip_ms - server));
      submission.Add(frame.sample_token, frame.ego_pose, result);
      e2e.Add(frame.sample_token, result);
    } else {
      submission.AddEmpty(frame.sample_token);
      e2e.Add(frame.sample_token, v1::FrameResult());
    }
    const std::vector<v1::Detection> detections(result.detections().begin(),
                                                result.detections().end());
    std::vector<BevBox> boxes, truth;
    for (const v1::Detection& d : detections) boxes.push_back(BevBoxFromDetection(d));
    if (frame.ground_truth) {
      for (const GroundTruthBox& b : frame.ground_truth->boxes) {
        truth.push_back(BevBoxFromGroundTruth(b));
      }
    }
    const cv::Mat bev = RenderBev(
        boxes, truth, absl::StrFormat("%s  frame %d  %d detections", scene->name, i, boxes.size()),
        options.bev, BevTrajectoriesFromResult(result));
    const std::string stem = absl::StrFormat("%06d", i);
    const bool written =
        cv::imwrite((out_dir / "bev" / (stem + ".png")).string(), bev) &&
        cv::imwrite((out_dir / "cameras" / (stem + ".jpg")).string(),
                    RenderCameraMosaic(frame.cameras, ReadImages(frame, options.scene_dir),
                                       detections, options.mosaic),
                    {cv::IMWRITE_JPEG_QUALITY, 90});
    if (!written) err << "mambabev-client stream: cannot write the pictures of frame " << i << "\n";
    if (video.isOpened()) video.write(bev);
  };
  auto on_restart = [&](int attempt, int64_t backoff_ms, const absl::Status& why) {
    err << "mambabev-client stream: stream "
        << (absl::IsResourceExhausted(why) ? "refused" : "broken") << " (" << why
        << "); reopening it in " << backoff_ms << " ms (call " << attempt << " of at most "
        << max_streams << " in a row without a result)" << std::endl;
  };
  SceneSender sender(client, session);
  const absl::Status finish = sender.Run(source, sink, on_restart);
  const SceneCounts& counts = sender.counts();
  for (int i = received; i < n; ++i) submission.AddEmpty(scene->frames[i].sample_token);
  jsonl.close();
  bool submission_ok = submission.Write((out_dir / "submission.json").string());
  if (options.forecasts || options.plan) {
    submission_ok = e2e.Write((out_dir / "e2e_predictions.json").string()) && submission_ok;
  }
  if (video.isOpened()) video.release();
  const bool recorded = !recording || recorder.Close();
  if (!recorded) err << "mambabev-client stream: recording failed: " << recorder.error() << "\n";

  const int64_t streams = counts.stream_restarts + 1;
  out << absl::StrFormat(
      "%s: %d frames, %d results (%d OK, %d failed, %d without history), %d stream call%s, "
      "stream %s",
      session, n, counts.frames, counts.ok, counts.failed, counts.without_history, streams,
      streams == 1 ? "" : "s", finish.ToString());
  if (counts.ok > 0) {
    out << absl::StrFormat("; server %s, client %s, wait %s", server_ms.Text(), client_ms.Text(),
                           wait_ms.Text());
  }
  out << "\n";
  if (!source_error.empty()) err << "mambabev-client stream: " << source_error << "\n";
  if (!finish.ok()) err << "mambabev-client stream: " << finish << "\n";
  if (absl::IsResourceExhausted(finish) && counts.frames > 0) {
    // gRPC refused a message over a size limit: name the largest frame it ended without a result.
    const int last = static_cast<int>(counts.frames) - 1;
    const int first = static_cast<int>(counts.ok);
    int largest = first;
    for (int i = first; i <= last; ++i) {
      if (sent[i].bytes > sent[largest].bytes) largest = i;
    }
    err << absl::StrFormat(
        "mambabev-client stream: frames %d to %d have no result from the server (frame %d is %d "
        "bytes); the largest, frame %d, is %d bytes; not resent\n",
        first, last, first, sent[first].bytes, largest, sent[largest].bytes);
  }
  if (!submission_ok || !jsonl) {
    err << "mambabev-client stream: cannot write under " << options.out_dir << "\n";
    return 2;
  }
  return counts.ok == n && finish.ok() && source_error.empty() && recorded ? 0 : 1;
}

}  // namespace mambabev::client
