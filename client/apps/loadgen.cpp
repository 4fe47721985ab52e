#include "client/apps/loadgen.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "client/scene/scene_frames.h"
#include "client/scene_sender.h"
#include "client/synthetic_frame.h"
#include "scene/scene_io.h"

namespace mambabev::client {
namespace {

using Clock = std::chrono::steady_clock;

std::string CodeName(int code) {
  return absl::StatusCodeToString(static_cast<absl::StatusCode>(code));
}

double Ms(Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

// Where a session's frames come from: a converted scene, cycled with shifted timestamps, or
// synthetic frames.
class FrameSource {
 public:
  static absl::StatusOr<FrameSource> Create(MambaBevClient* client, const LoadgenOptions& options) {
    FrameSource source;
    if (options.scene_dir.empty()) {
      absl::StatusOr<v1::ModelInfo> model = client->GetModelInfo();
      if (!model.ok()) return model.status();
      source.model_ = *std::move(model);
      return source;
    }
    absl::StatusOr<Scene> scene = ReadScene(options.scene_dir);
    if (!scene.ok()) return scene.status();
    for (const Frame& frame : scene->frames) {
      absl::StatusOr<v1::Frame> wire = SceneFrameToWire(frame, options.scene_dir);
      if (!wire.ok()) return wire.status();
      source.scene_frames_.push_back(*std::move(wire));
    }
    const int64_t first = scene->frames.front().timestamp_us;
    const int64_t last = scene->frames.back().timestamp_us;
    const int64_t step = scene->frames.size() > 1
                             ? (last - first) / static_cast<int64_t>(scene->frames.size() - 1)
                             : 500'000;
    source.cycle_us_ = last - first + step;
    return source;
  }

  v1::Frame Get(const std::string& session, int64_t i, float score_threshold) const {
    v1::Frame frame;
    if (scene_frames_.empty()) {
      SyntheticFrameOptions o;
      o.session_id = session;
      o.timestamp_us = 1'000'000 + 500'000 * i;
      o.seed = static_cast<uint32_t>(i);
      frame = SyntheticFrame(model_, o);
    } else {
      const int64_t n = static_cast<int64_t>(scene_frames_.size());
      frame = scene_frames_[i % n];
      frame.set_timestamp_us(frame.timestamp_us() + (i / n) * cycle_us_);
    }
    frame.set_start_of_scene(i == 0);
    frame.mutable_options()->set_score_threshold(score_threshold);
    return frame;
  }

 private:
  v1::ModelInfo model_;
  std::vector<v1::Frame> scene_frames_;
  int64_t cycle_us_ = 0;
};

struct SessionRun {
  std::mutex mu;
  std::condition_variable answered;
  std::vector<Clock::time_point> sent_at;  // by frame index
  int64_t received = 0;
  SessionTally tally;
};

void RunSession(MambaBevClient* client, const LoadgenOptions& options, const FrameSource& source,
                const std::string& session, Clock::time_point start, SessionRun* run,
                std::atomic<int64_t>* sent_total, std::atomic<int64_t>* received_total) {
  const bool closed_loop = options.fps <= 0.0;
  const Clock::time_point deadline =
      options.duration_s > 0.0
          ? start + std::chrono::duration_cast<Clock::duration>(
                        std::chrono::duration<double>(options.duration_s))
          : Clock::time_point::max();
  // Frame i once its turn has come (closed loop: result i - 1 arrived; open loop: its due time).
  auto next_frame = [&](int64_t i) -> std::optional<v1::Frame> {
    if (options.frames != 0 && i >= options.frames) return std::nullopt;
    if (closed_loop) {
      std::unique_lock<std::mutex> lock(run->mu);
      run->answered.wait(lock, [&] { return run->received >= i; });
    } else {
      const Clock::time_point due =
          start + std::chrono::duration_cast<Clock::duration>(
                      std::chrono::duration<double>(static_cast<double>(i) / options.fps));
      if (due >= deadline) return std::nullopt;
      std::this_thread::sleep_until(due);
    }
    if (Clock::now() >= deadline) return std::nullopt;
    v1::Frame frame = source.Get(session, i, options.score_threshold);
    std::lock_guard<std::mutex> lock(run->mu);
    run->sent_at.push_back(Clock::now());
    ++run->tally.sent;
    sent_total->fetch_add(1);
    return frame;
  };
  auto on_result = [&](int64_t index, const v1::FrameResult& result) {
    const Clock::time_point now = Clock::now();
    SessionTally::Result r;
    r.code = result.status().code();
    r.batch_size = result.batch_size();
    r.queue_us = result.timings().queue_us();
    r.preprocess_us = result.timings().preprocess_us();
    r.inference_us = result.timings().inference_us();
    r.total_us = result.timings().total_us();
    {
      std::lock_guard<std::mutex> lock(run->mu);
      r.latency_ms = Ms(now - run->sent_at[index]);
      run->tally.results.push_back(r);
      ++run->received;
    }
    received_total->fetch_add(1);
    run->answered.notify_all();
  };
  SceneSender sender(client, session);
  run->tally.finish = sender.Run(next_frame, on_result);
  run->tally.without_history = sender.counts().without_history;
  run->tally.restored = sender.counts().restored;
  run->tally.stream_restarts = sender.counts().stream_restarts;
}

}  // namespace

int64_t LoadReport::TotalErrors() const {
  int64_t total = 0;
  for (const auto& [code, count] : errors) total += count;
  return total;
}

double Percentile(std::vector<double>& values, double p) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const double rank = std::ceil(p / 100.0 * static_cast<double>(values.size()));
  const size_t index = static_cast<size_t>(std::clamp(rank, 1.0, double(values.size()))) - 1;
  return values[index];
}

LoadReport Summarize(const std::vector<SessionTally>& sessions, double wall_s) {
  LoadReport report;
  report.sessions = static_cast<int>(sessions.size());
  report.wall_s = wall_s;
  std::vector<double> latencies;
  double queue = 0, preprocess = 0, inference = 0, total = 0, batch = 0;
  for (const SessionTally& session : sessions) {
    report.frames_sent += session.sent;
    report.without_history += session.without_history;
    report.restored += session.restored;
    report.stream_restarts += session.stream_restarts;
    ++report.stream_status[absl::StatusCodeToString(session.finish.code())];
    for (const SessionTally::Result& r : session.results) {
      if (r.code != 0) {
        ++report.errors[CodeName(r.code)];
        continue;
      }
      ++report.results;
      latencies.push_back(r.latency_ms);
      queue += r.queue_us;
      preprocess += r.preprocess_us;
      inference += r.inference_us;
      total += r.total_us;
      batch += r.batch_size;
      ++report.batch_sizes[r.batch_size];
    }
    const int64_t missing = session.sent - static_cast<int64_t>(session.results.size());
    if (missing > 0) {
      const std::string code = session.finish.ok()
                                   ? CodeName(static_cast<int>(absl::StatusCode::kUnknown))
                                   : absl::StatusCodeToString(session.finish.code());
      report.errors[code] += missing;
      report.unanswered += missing;
    }
  }
  if (report.results > 0) {
    const double n = static_cast<double>(report.results);
    report.queue_ms = queue / n / 1000.0;
    report.preprocess_ms = preprocess / n / 1000.0;
    report.inference_ms = inference / n / 1000.0;
    report.server_total_ms = total / n / 1000.0;
    report.mean_batch_size = batch / n;
    double sum = 0;
    for (double l : latencies) sum += l;
    report.latency_ms.mean = sum / n;
  }
  report.latency_ms.p50 = Percentile(latencies, 50);
  report.latency_ms.p90 = Percentile(latencies, 90);
  report.latency_ms.p99 = Percentile(latencies, 99);
  report.latency_ms.max = latencies.empty() ? 0.0 : latencies.back();
  report.throughput_fps = wall_s > 0 ? static_cast<double>(report.results) / wall_s : 0.0;
  return report;
}

nlohmann::ordered_json LoadReport::ToJson() const {
  nlohmann::ordered_json j;
  j["sessions"] = sessions;
  j["frames_sent"] = frames_sent;
  j["results"] = results;
  j["errors"] = nlohmann::ordered_json::object();
  for (const auto& [code, count] : errors) j["errors"][code] = count;
  j["unanswered"] = unanswered;
  j["without_history"] = without_history;
  j["restored"] = restored;
  j["stream_restarts"] = stream_restarts;
  j["wall_s"] = wall_s;
  j["throughput_fps"] = throughput_fps;
  j["latency_ms"] = {{"p50", latency_ms.p50}, {"p90", latency_ms.p90}, {"p99", latency_ms.p99},
                     {"max", latency_ms.max},  {"mean", latency_ms.mean}};
  j["server_ms"] = {{"queue", queue_ms},
                    {"preprocess", preprocess_ms},
                    {"inference", inference_ms},
                    {"total", server_total_ms}};
  j["batch_sizes"] = nlohmann::ordered_json::object();
  for (const auto& [size, count] : batch_sizes) j["batch_sizes"][std::to_string(size)] = count;
  j["mean_batch_size"] = mean_batch_size;
  j["stream_status"] = nlohmann::ordered_json::object();
  for (const auto& [code, count] : stream_status) j["stream_status"][code] = count;
  return j;
}

std::string LoadReport::ToText() const {
  std::string text = absl::StrFormat(
      "sessions %d: %d frames sent, %d results, %d errors (%d unanswered), %d without history, "
      "%d restored, %d stream restarts in %.2f s: %.2f frames/s\n",
      sessions, frames_sent, results, TotalErrors(), unanswered, without_history, restored,
      stream_restarts, wall_s, throughput_fps);
  absl::StrAppendFormat(&text,
                        "  client latency ms: p50 %.1f  p90 %.1f  p99 %.1f  max %.1f  mean %.1f\n",
                        latency_ms.p50, latency_ms.p90, latency_ms.p99, latency_ms.max,
                        latency_ms.mean);
  absl::StrAppendFormat(&text,
                        "  server means ms: queue %.1f  preprocess %.1f  inference %.1f  total "
                        "%.1f\n",
                        queue_ms, preprocess_ms, inference_ms, server_total_ms);
  absl::StrAppendFormat(&text, "  batch sizes (mean %.2f):", mean_batch_size);
  for (const auto& [size, count] : batch_sizes) absl::StrAppendFormat(&text, " %d:%d", size, count);
  text += "\n";
  if (!errors.empty()) {
    text += "  errors:";
    for (const auto& [code, count] : errors) absl::StrAppendFormat(&text, " %s:%d", code, count);
    text += "\n";
  }
  return text;
}

absl::StatusOr<LoadReport> RunLoad(MambaBevClient* client, const LoadgenOptions& options,
                                   const ProgressFn& progress) {
  if (options.sessions <= 0) return absl::InvalidArgumentError("sessions: must be positive");
  if (options.frames < 0) return absl::InvalidArgumentError("frames: must be >= 0");
  if (options.fps < 0.0) return absl::InvalidArgumentError("fps: must be >= 0");
  if (options.duration_s < 0.0) return absl::InvalidArgumentError("duration_s: must be >= 0");
  if (options.frames == 0 && options.duration_s == 0.0) {
    return absl::InvalidArgumentError("frames and duration_s: set at least one");
  }
  absl::StatusOr<FrameSource> source = FrameSource::Create(client, options);
  if (!source.ok()) return source.status();

  std::vector<std::unique_ptr<SessionRun>> runs;
  for (int k = 0; k < options.sessions; ++k) runs.push_back(std::make_unique<SessionRun>());
  std::atomic<int64_t> sent{0}, received{0};
  std::atomic<bool> done{false};
  const Clock::time_point start = Clock::now();
  std::thread monitor;
  if (progress) {
    monitor = std::thread([&] {
      while (!done.load()) {
        progress(sent.load(), received.load());
        std::this_thread::sleep_for(std::chrono::milliseconds(200));
      }
    });
  }
  std::vector<std::thread> threads;
  for (int k = 0; k < options.sessions; ++k) {
    threads.emplace_back([&, k] {
      RunSession(client, options, *source, absl::StrCat(options.session_prefix, "-", k), start,
                 runs[k].get(), &sent, &received);
    });
  }
  for (std::thread& t : threads) t.join();
  const double wall_s = std::chrono::duration<double>(Clock::now() - start).count();
  done.store(true);
  if (monitor.joinable()) monitor.join();
  if (progress) progress(sent.load(), received.load());
  std::vector<SessionTally> tallies;
  for (auto& run : runs) tallies.push_back(std::move(run->tally));
  return Summarize(tallies, wall_s);
}

}  // namespace mambabev::client
