// mambabev-bench-serving: the server against the bare model, side by side in one run.
//
// Bare: the small preset's network in a loop (MambaBevInferenceModel::Run on ready inputs, with
// history) at batch sizes 1, 2, 4: the median time per call and frames/s, measured again right
// before and right after each server point; a point is compared with the mean of the two.
// Server: an in-process MambaBevServer on 127.0.0.1 over the same network (same seed), and N
// sessions (--sessions) each streaming --frames synthetic frames over gRPC with K frames in
// flight (--in_flight; K = 1 is closed loop: send, wait for the result, send the next; K = 2 is a
// camera stream that sends the next frame while the previous one runs): throughput, client
// latency percentiles, mean batch size, the server's inference time and its own time per frame
// (its total minus inference), and the ratios to the bare loop: throughput / bare throughput at
// the batch size the server reached, and at one session the latency added over a bare batch of
// one. Both report the process's voluntary context switches per call / per frame (a bare call
// whose OpenMP threads spin makes almost none; see openmp_pools.h). Server points also report
// the CPU time the client's session threads spent per frame (serialising, sending, reading and
// parsing over gRPC) and their share of the machine's cores: the client runs on the cores the
// network uses, so that share is taken from the server's throughput; and the whole process's CPU
// time per frame (user + system, every thread's: a pool that spins shows there, and it moves far
// less than wall time when other processes load the machine).
// Every point gets a server of its own, and the bare loop and the model loading run on threads
// that exit, so that only the pool of the thread running the network exists at a time
// (openmp_pools.h: a second OpenMP pool makes the running one sleep at every barrier).
// Prints one JSON object per line. Frames carry raw RGB at the model's content size, so image
// decoding (measured by mambabev-bench-preprocess) is not part of the comparison; or, with
// --camera_size=WxH, a JPEG of that size per camera (quality 90), which the server decodes (at a
// reduced scale where it fits) and resizes to the content size. Every frame is made before its
// session's timed part starts, so making them is not part of it either.
// --opencv_threads=1,0 runs every point once per OpenCV thread count (SetOpenCvThreads, as the
// server's flag sets it), one after the other: the records say which, with the process's threads.
#include <sys/resource.h>
#include <time.h>

#include <filesystem>

#include <algorithm>
#include <cstdio>
#include <deque>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include "absl/flags/flag.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/synchronization/barrier.h"
#include "absl/time/clock.h"
#include "base/command_line.h"
#include "client/mambabev_client.h"
#include "client/scene_stream.h"
#include "client/synthetic_frame.h"
#include "model/core/allocator.h"
#include "server/core/mambabev_inference_model.h"
#include "server/core/model_loader.h"
#include "server/core/openmp_pools.h"
#include "server/core/preprocessor.h"
#include "server/grpc/convert.h"
#include "server/grpc/mambabev_server.h"

ABSL_FLAG(std::string, preset, "small", "model preset");
ABSL_FLAG(std::string, config, "", "model config JSON file (overrides --preset; random weights)");
ABSL_FLAG(std::string, sessions, "1,2,4,8", "concurrent sessions to measure, comma-separated");
ABSL_FLAG(std::string, in_flight, "1,2",
          "frames each session keeps in flight, comma-separated (1: closed loop)");
ABSL_FLAG(int, frames, 16, "frames per session per measurement (after one warm-up frame)");
ABSL_FLAG(int, threads, 2, "LibTorch intra-op threads");
ABSL_FLAG(int, max_batch_size, 4, "the server's max_batch_size; bare batches 1..this (powers of 2)");
ABSL_FLAG(int, repeats, 7, "bare-loop timed calls per batch size (median)");
ABSL_FLAG(std::string, camera_size, "",
          "WxH: each camera a JPEG of this size, decoded and resized by the server; empty: raw RGB "
          "at the content size");
ABSL_FLAG(std::string, opencv_threads, "1",
          "OpenCV thread counts of the server points, comma-separated (each point once per count; "
          "0: OpenCV's default)");

namespace mambabev::bench {
namespace {

using server::ModelSample;

// Voluntary context switches of the whole process so far (a thread that blocks: a sleeping
// OpenMP helper, a gRPC thread waiting for work).
long VoluntarySwitches() {
  struct rusage usage = {};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_nvcsw;
}

// CPU time (user + system) of the whole process so far, ms: every thread's, a spinning pool's
// included.
double ProcessCpuMs() {
  struct rusage usage = {};
  getrusage(RUSAGE_SELF, &usage);
  auto ms = [](const timeval& t) { return 1e3 * static_cast<double>(t.tv_sec) + 1e-3 * t.tv_usec; };
  return ms(usage.ru_utime) + ms(usage.ru_stime);
}

// CPU time of the calling thread so far, ms.
double ThreadCpuMs() {
  timespec t = {};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return 1e3 * static_cast<double>(t.tv_sec) + 1e-6 * static_cast<double>(t.tv_nsec);
}

double Percentile(std::vector<double> values, double q) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const size_t i = std::min(values.size() - 1, static_cast<size_t>(q * (values.size() - 1) + 0.5));
  return values[i];
}

std::unique_ptr<server::MambaBevInferenceModel> LoadNetwork(ModelConfig* config) {
  server::ModelLoaderOptions loader;
  loader.preset = absl::GetFlag(FLAGS_preset);
  loader.config_path = absl::GetFlag(FLAGS_config);
  server::LoadedModel loaded = server::LoadModel(loader).value();
  *config = loaded.config;
  server::MambaBevModelOptions options;
  options.intra_op_threads = absl::GetFlag(FLAGS_threads);
  return server::MambaBevInferenceModel::Create(std::move(loaded), options).value();
}

// Threads of this process now (OpenCV's TBB workers among them once started).
int ProcessThreads() {
  int threads = 0;
  for (const auto& entry : std::filesystem::directory_iterator("/proc/self/task")) {
    (void)entry;
    ++threads;
  }
  return threads;
}

// Each camera of `frame` (raw RGB at the content size) as a quality-90 JPEG of width x height:
// the texture scaled up (nearest pixel), the intrinsics those of the same pinhole at the new
// size. Scaled by a loop of its own and encoded by libjpeg through cv::imencode, both serial, so
// making frames starts no OpenCV pool threads.
void ToJpegCameras(int width, int height, v1::Frame* frame) {
  for (v1::Camera& camera : *frame->mutable_cameras()) {
    const std::string& rgb = camera.data();
    cv::Mat bgr(height, width, CV_8UC3);
    for (int y = 0; y < height; ++y) {
      const size_t row = static_cast<size_t>(y * camera.height() / height) * camera.width();
      for (int x = 0; x < width; ++x) {
        const auto* p = reinterpret_cast<const uchar*>(rgb.data()) +
                        3 * (row + static_cast<size_t>(x * camera.width() / width));
        bgr.at<cv::Vec3b>(y, x) = cv::Vec3b(p[2], p[1], p[0]);
      }
    }
    std::vector<uchar> jpeg;
    cv::imencode(".jpg", bgr, jpeg, {cv::IMWRITE_JPEG_QUALITY, 90});
    camera.set_encoding(v1::IMAGE_ENCODING_JPEG);
    camera.set_data(std::string(jpeg.begin(), jpeg.end()));
    camera.set_width(width);
    camera.set_height(height);
    camera.clear_intrinsics();
    const double f = width / 2.0;
    for (double k : {f, 0.0, width / 2.0, 0.0, f, height / 2.0, 0.0, 0.0, 1.0}) {
      camera.add_intrinsics(k);
    }
  }
}

v1::Frame Frame(const v1::ModelInfo& info, const std::string& session, int index) {
  client::SyntheticFrameOptions o;
  o.session_id = session;
  o.timestamp_us = 1'000'000 + int64_t{500'000} * index;
  o.start_of_scene = index == 0;
  o.seed = static_cast<uint32_t>(index);
  v1::Frame frame = client::SyntheticFrame(info, o);
  const std::string size = absl::GetFlag(FLAGS_camera_size);
  if (!size.empty()) {
    const std::vector<std::string> wh = absl::StrSplit(size, 'x');
    ToJpegCameras(std::stoi(wh.at(0)), std::stoi(wh.at(1)), &frame);
  }
  return frame;
}

using BareTable = std::vector<std::pair<int, double>>;  // (batch size, median ms per call)

// Median ms per Run() of `batch` ready samples (with history) at batch 1, 2, 4, ...; prints the
// records, tagged with the server point (`round`) and whether they precede or follow it (`when`).
BareTable BareLoop(server::InferenceModel& model, const ModelConfig& config,
                   const v1::ModelInfo& info, int round, const char* when) {
  const server::Preprocessor preprocessor =
      server::Preprocessor::Create(server::PreprocessorOptions::FromModelConfig(config)).value();
  const server::FrameRequest request =
      server::FrameFromProto(Frame(info, "bare", 1), "", "").value();
  const server::PreprocessedFrame input = preprocessor.Run(request).value();
  BareTable ms_by_batch;
  for (int batch = 1; batch <= absl::GetFlag(FLAGS_max_batch_size); batch *= 2) {
    std::vector<ModelSample> samples(batch);
    for (ModelSample& s : samples) {
      s.images = input.images;
      s.ego2img = input.ego2img;
      s.prev_bev = torch::zeros({config.bev_h * config.bev_w, config.embed_dims});
    }
    std::vector<double> ms;
    long switches = 0;
    for (int r = 0; r <= absl::GetFlag(FLAGS_repeats); ++r) {
      const long switches_before = VoluntarySwitches();
      const absl::Time start = absl::Now();
      if (!model.Run(samples).ok()) std::abort();
      if (r > 0) {  // r 0: warm-up
        ms.push_back(absl::ToDoubleMilliseconds(absl::Now() - start));
        switches += VoluntarySwitches() - switches_before;
      }
    }
    const double median = Percentile(ms, 0.5);
    ms_by_batch.emplace_back(batch, median);
    std::printf("{\"bench\": \"bare_model\", \"preset\": \"%s\", \"round\": %d, \"when\": \"%s\", "
                "\"batch\": %d, \"ms\": %.2f, \"fps\": %.2f, \"switches_per_call\": %.1f}\n",
                config.name.c_str(), round, when, batch, median, 1000.0 * batch / median,
                static_cast<double>(switches) / static_cast<double>(ms.size()));
    std::fflush(stdout);
  }
  return ms_by_batch;
}

// One answered frame, ms.
struct FrameSample {
  double latency = 0;     // client: sent -> result read
  double queue = 0;       // server: admitted -> picked into a batch, less preprocessing
  double preprocess = 0;  // server: normalising the raw images
  double inference = 0;   // server: the model call of its batch
  double overhead = 0;    // server: total - inference
  int batch_size = 0;
};

// Bare frames/s at a (mean) batch size, interpolated between the measured ones.
double BareFpsAt(const BareTable& bare_ms, double batch) {
  double fps_lo = 1000.0 / bare_ms.front().second, b_lo = 1;
  for (const auto& [b, ms] : bare_ms) {
    const double fps = 1000.0 * b / ms;
    if (b >= batch) return b == b_lo ? fps : fps_lo + (fps - fps_lo) * (batch - b_lo) / (b - b_lo);
    fps_lo = fps;
    b_lo = b;
  }
  return fps_lo;
}

struct SessionRun {
  std::vector<FrameSample> frames;
  int errors = 0;
  double client_cpu_ms = 0;  // the session's thread over its timed frames (send, read, parse)
};

double Median(const std::vector<FrameSample>& frames, double FrameSample::*field) {
  std::vector<double> values;
  for (const FrameSample& f : frames) values.push_back(f.*field);
  return Percentile(std::move(values), 0.5);
}

// One session: frame 0 warms up, then (once every session is warm: `warm`) `frames` timed frames
// with up to `in_flight` sent and not yet answered.
void RunSession(client::MambaBevClient* client, const v1::ModelInfo& info,
                const std::string& session, int frames, int in_flight, absl::Barrier* warm,
                SessionRun* out) {
  std::deque<v1::Frame> unsent;
  for (int i = 1; i <= frames; ++i) unsent.push_back(Frame(info, session, i));
  client::SceneStream stream(client, session);
  v1::FrameResult r;
  const bool warmed = stream.Send(Frame(info, session, 0)) && stream.Read(&r);
  if (warm->Block()) delete warm;  // the last to arrive deletes it
  const double cpu_start_ms = ThreadCpuMs();
  std::deque<absl::Time> sent;     // send times of the unanswered frames, oldest first
  auto send_next = [&] {
    sent.push_back(absl::Now());
    const bool ok = stream.Send(std::move(unsent.front()));
    unsent.pop_front();
    return ok;
  };
  bool ok = warmed;
  while (ok && !unsent.empty() && static_cast<int>(sent.size()) < in_flight) ok = send_next();
  while (ok && !sent.empty()) {
    if (!stream.Read(&r)) break;
    const absl::Time received = absl::Now();
    const absl::Time sent_at = sent.front();
    sent.pop_front();
    if (!unsent.empty()) ok = send_next();
    if (r.status().code() != 0) {
      ++out->errors;
      continue;
    }
    const v1::StageTimings& t = r.timings();
    out->frames.push_back({absl::ToDoubleMilliseconds(received - sent_at), t.queue_us() / 1e3,
                           t.preprocess_us() / 1e3, t.inference_us() / 1e3,
                           (t.total_us() - t.inference_us()) / 1e3, r.batch_size()});
  }
  out->client_cpu_ms = ThreadCpuMs() - cpu_start_ms;
  if (!ok || !sent.empty()) ++out->errors;
  stream.CloseSend();
  while (stream.Read(&r)) {
  }
  if (!stream.Finish().ok()) ++out->errors;
  if (!client->EndSession(session).ok()) ++out->errors;  // as a finished scene does
}

// One server point's measurements, before the bare loop it is compared with.
struct ServerPoint {
  int sessions = 0;
  int in_flight = 0;
  int opencv_threads = 1;
  std::vector<FrameSample> frames;
  int errors = 0;
  double wall_s = 0;
  long switches = 0;
  double process_cpu_ms = 0;
  double client_cpu_ms = 0;
};

// Runs `sessions` concurrent sessions with `in_flight` frames each.
ServerPoint MeasureServer(client::MambaBevClient* client, const v1::ModelInfo& info, int sessions,
                          int in_flight, int round) {
  std::vector<SessionRun> runs(sessions);
  std::vector<std::thread> threads;
  auto* warm = new absl::Barrier(sessions + 1);  // deleted by the last Block()
  for (int s = 0; s < sessions; ++s) {
    threads.emplace_back(RunSession, client, info, absl::StrFormat("bench-%d-%d", round, s),
                         absl::GetFlag(FLAGS_frames), in_flight, warm, &runs[s]);
  }
  if (warm->Block()) delete warm;
  const long switches_before = VoluntarySwitches();
  const double cpu_before_ms = ProcessCpuMs();
  const absl::Time start = absl::Now();
  for (std::thread& t : threads) t.join();
  ServerPoint point;
  point.sessions = sessions;
  point.in_flight = in_flight;
  point.wall_s = absl::ToDoubleSeconds(absl::Now() - start);
  point.switches = VoluntarySwitches() - switches_before;
  point.process_cpu_ms = ProcessCpuMs() - cpu_before_ms;
  for (const SessionRun& r : runs) {
    point.frames.insert(point.frames.end(), r.frames.begin(), r.frames.end());
    point.errors += r.errors;
    point.client_cpu_ms += r.client_cpu_ms;
  }
  return point;
}

// The bare loop's reference for a point: per batch size, the mean of the calls' medians right
// before and right after it (the machine's speed drifts; bracketing cancels a linear drift).
BareTable Bracket(const BareTable& before, const BareTable& after) {
  BareTable mean = before;
  for (size_t i = 0; i < mean.size(); ++i) mean[i].second = 0.5 * (before[i].second + after[i].second);
  return mean;
}

// Prints a point's record against the bare loop measured before and after it.
void PrintServerPoint(const std::string& preset, const ServerPoint& p, const BareTable& before,
                      const BareTable& after) {
  const BareTable bare_ms = Bracket(before, after);
  std::vector<double> latency;
  double batch_sum = 0;
  for (const FrameSample& f : p.frames) {
    latency.push_back(f.latency);
    batch_sum += f.batch_size;
  }
  const double n = static_cast<double>(p.frames.size());
  const double fps = n / p.wall_s;
  const double mean_batch = p.frames.empty() ? 0.0 : batch_sum / n;
  const double batch = std::max(1.0, mean_batch);
  const double bare_fps = BareFpsAt(bare_ms, batch);
  std::printf("{\"bench\": \"server\", \"preset\": \"%s\", \"sessions\": %d, \"in_flight\": %d, "
              "\"opencv_threads\": %d, \"process_threads\": %d, \"frames\": %zu, \"errors\": %d, "
              "\"fps\": %.2f, \"p50_ms\": %.1f, \"p90_ms\": %.1f, "
              "\"p99_ms\": %.1f, \"mean_batch\": %.2f, \"queue_p50_ms\": %.2f, "
              "\"preprocess_p50_ms\": %.2f, \"inference_p50_ms\": %.2f, "
              "\"server_overhead_p50_ms\": %.2f, \"bare_fps_before\": %.2f, "
              "\"bare_fps_after\": %.2f, \"bare_fps_at_mean_batch\": %.2f, "
              "\"throughput_ratio\": %.3f, \"switches_per_frame\": %.1f, "
              "\"process_cpu_ms_per_frame\": %.1f, "
              "\"client_cpu_ms_per_frame\": %.2f, \"client_cpu_share\": %.3f",
              preset.c_str(), p.sessions, p.in_flight, p.opencv_threads, ProcessThreads(),
              p.frames.size(), p.errors, fps,
              Percentile(latency, 0.5), Percentile(latency, 0.9), Percentile(latency, 0.99),
              mean_batch, Median(p.frames, &FrameSample::queue),
              Median(p.frames, &FrameSample::preprocess), Median(p.frames, &FrameSample::inference),
              Median(p.frames, &FrameSample::overhead), BareFpsAt(before, batch),
              BareFpsAt(after, batch), bare_fps, fps / bare_fps,
              p.frames.empty() ? 0.0 : static_cast<double>(p.switches) / n,
              p.frames.empty() ? 0.0 : p.process_cpu_ms / n,
              p.frames.empty() ? 0.0 : p.client_cpu_ms / n,
              p.client_cpu_ms / (1e3 * p.wall_s * std::thread::hardware_concurrency()));
  if (p.sessions == 1 && p.in_flight == 1) {
    const double bare1 = bare_ms.front().second;
    std::printf(", \"bare_batch1_ms\": %.2f, \"latency_added_pct\": %.1f", bare1,
                100.0 * (Percentile(latency, 0.5) - bare1) / bare1);
  }
  std::printf("}\n");
  std::fflush(stdout);
}

// One server point's server: started before the point's bare loop and shut down after the point
// (so that while each runs, its OpenMP pool is the process's only one: openmp_pools.h).
struct ServedModel {
  std::unique_ptr<server::MambaBevServer> server;
  std::unique_ptr<client::MambaBevClient> client;
  v1::ModelInfo info;
};

ServedModel StartServer(int in_flight) {
  ModelConfig config;
  std::unique_ptr<server::MambaBevInferenceModel> model =
      server::RunOnExitingThread([&config] { return LoadNetwork(&config); });
  server::ServerOptions options;
  options.listen_address = "127.0.0.1:0";
  options.batcher.max_batch_size = absl::GetFlag(FLAGS_max_batch_size);
  options.batcher.preprocess_threads = 1;
  options.sessions.max_frames_per_second = 0;
  ServedModel served;
  served.server = server::MambaBevServer::Start(options).value();
  if (!served.server->AttachModel(std::move(model), config, "random-init:seed=0").ok()) std::abort();
  client::ClientOptions client_options;
  client_options.target = absl::StrFormat("127.0.0.1:%d", served.server->port());
  client_options.stream_window_frames = in_flight;  // the sessions keep that many unanswered
  served.client = client::MambaBevClient::Create(client_options).value();
  served.info = served.client->GetModelInfo().value();
  return served;
}

// One server point with `opencv_threads` (SetOpenCvThreads) between two runs of the bare loop;
// prints its record.
void RunPoint(server::InferenceModel& bare, const ModelConfig& config, int sessions, int in_flight,
              int opencv_threads, int round) {
  server::SetOpenCvThreads(opencv_threads).value();
  // Its worker has no OpenMP pool until its first frame.
  ServedModel served = StartServer(in_flight);
  // The bare loop right before and right after each server point (once the server's worker,
  // and with it its OpenMP pool, is gone): this machine's speed drifts by 10-20% within a
  // minute, so each ratio compares neighbours in time.
  auto bare_loop = [&](const char* when) {
    return server::RunOnExitingThread(
        [&] { return BareLoop(bare, config, served.info, round, when); });
  };
  const BareTable before = bare_loop("before");
  ServerPoint point = MeasureServer(served.client.get(), served.info, sessions, in_flight, round);
  point.opencv_threads = opencv_threads;
  served.client.reset();
  served.server->Shutdown(absl::Now() + absl::Seconds(5));
  served.server.reset();
  const BareTable after = bare_loop("after");
  PrintServerPoint(config.name, point, before, after);
}

int Run() {
  ModelConfig config;
  std::unique_ptr<server::MambaBevInferenceModel> bare =
      server::RunOnExitingThread([&config] { return LoadNetwork(&config); });
  int round = 0;
  const std::vector<std::string> counts = absl::StrSplit(absl::GetFlag(FLAGS_sessions), ',');
  const std::vector<std::string> windows = absl::StrSplit(absl::GetFlag(FLAGS_in_flight), ',');
  const std::vector<std::string> opencv = absl::StrSplit(absl::GetFlag(FLAGS_opencv_threads), ',');
  for (const std::string& window : windows) {
    for (const std::string& sessions : counts) {
      for (const std::string& opencv_threads : opencv) {
        RunPoint(*bare, config, std::stoi(sessions), std::stoi(window), std::stoi(opencv_threads),
                 round++);
      }
    }
  }
  return 0;
}

}  // namespace
}  // namespace mambabev::bench

int main(int argc, char** argv) {
  mambabev::KeepLargeAllocationsInHeap();  // as the server does
  const mambabev::CommandSpec spec{
      "mambabev-bench-serving",
      "  mambabev-bench-serving [--sessions=1,2,4,8] [--in_flight=1,2] [--frames=16] ...\n"
      "The server against the bare network, side by side; one JSON object per line.\n",
      mambabev::FlagsDefinedIn(__FILE__),
      {}};
  mambabev::ParsedCommandLine parsed;
  if (const std::optional<int> exit_code = mambabev::HandleCommandLine(
          spec, mambabev::Arguments(argc, argv), std::cout, std::cerr, &parsed)) {
    return *exit_code;
  }
  return mambabev::bench::Run();
}
