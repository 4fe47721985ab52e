#include "client/scene_sender.h"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <thread>
#include <utility>
#include <vector>

#include "absl/strings/match.h"
#include "client/scene_stream.h"

namespace mambabev::client {
namespace {

// A per-frame result that means the frame never ran, so it is resent on the next stream.
bool FrameNeverRan(const v1::FrameResult& result) {
  const auto code = static_cast<absl::StatusCode>(result.status().code());
  return code == absl::StatusCode::kFailedPrecondition || code == absl::StatusCode::kUnavailable;
}

absl::Status ResultStatus(const v1::FrameResult& result) {
  return absl::Status(static_cast<absl::StatusCode>(result.status().code()),
                      result.status().message());
}

// The result this client gives a frame that no server answered.
v1::FrameResult ErrorResult(const v1::Frame& frame, const absl::Status& status) {
  v1::FrameResult result;
  result.set_session_id(frame.session_id());
  result.set_timestamp_us(frame.timestamp_us());
  result.mutable_status()->set_code(static_cast<int>(status.code()));
  result.mutable_status()->set_message(std::string(status.message()));
  return result;
}

// One Run: the frames between the source and the sink, and the stream calls that carry them.
// Threads: the feeder (calls the source), one writer per stream call, and the calling thread
// (reads results, calls the sink). Everything below mu_ is shared by them.
class SceneRun {
 public:
  SceneRun(MambaBevClient* client, const std::string& session_id,
           const SceneSender::FrameSource& source, const SceneSender::ResultSink& sink,
           const SceneSender::RestartSink& on_restart, SceneCounts* counts)
      : client_(client), session_id_(session_id), source_(source), sink_(sink),
        on_restart_(on_restart), counts_(counts) {}

  absl::Status Run() {
    std::thread feeder([this] { Feed(); });
    const RetryPolicy& policy = client_->options().stream_retry;
    absl::Status ended;
    bool restart_scene = false;
    int calls_without_ok = 0;
    for (int call = 0;; ++call) {
      if (call > 0) ++counts_->stream_restarts;
      const StreamOutcome outcome = RunStream(restart_scene);
      if (AllAnswered()) break;
      calls_without_ok = outcome.ok_results > 0 ? 0 : calls_without_ok + 1;
      restart_scene = outcome.session_unknown;
      int64_t backoff_ms = 0;
      absl::Status why = outcome.status;
      if (why.ok()) {
        // Half-closed after a frame that never ran, or (unexpectedly) ended early: resend.
        why = outcome.frame_error.ok()
                  ? absl::UnavailableError("the stream ended before answering every frame")
                  : outcome.frame_error;
        if (!outcome.session_unknown) backoff_ms = RetryBackoffMs(policy, calls_without_ok, 0);
      } else if (IsBrokenStream(why, outcome.retry_hint)) {
        backoff_ms = RetryBackoffMs(policy, std::max(calls_without_ok, 1),
                                    outcome.retry_hint.value_or(0));
      } else {
        ended = why;
        break;
      }
      if (calls_without_ok >= policy.max_attempts) {
        ended = why;
        break;
      }
      if (on_restart_) on_restart_(calls_without_ok + 1, backoff_ms, why);
      std::this_thread::sleep_for(std::chrono::milliseconds(backoff_ms));
    }
    if (!ended.ok()) {
      // The frames without a result get the error before the feeder is joined: a source that
      // waits for a result (a closed loop) must see it to return.
      GiveUp(ended);
      changed_.notify_all();
    }
    feeder.join();
    if (!ended.ok()) GiveUp(ended);  // a frame the source gave while it was being stopped
    return ended;
  }

 private:
  struct Entry {
    v1::Frame frame;
    std::optional<v1::FrameResult> result;  // final, not yet given to the sink
    int sends = 0;
  };
  struct StreamOutcome {
    absl::Status status;  // Finish's (or the failed connect's)
    std::optional<int64_t> retry_hint;
    int64_t ok_results = 0;
    bool session_unknown = false;  // a frame was answered FAILED_PRECONDITION
    absl::Status frame_error;      // the first per-frame error of a frame that never ran
  };

  // Feeder thread: takes frames from the source, one ahead of the frames sent, until it ends or
  // Run stops it.
  void Feed() {
    for (int64_t index = 0;; ++index) {
      {
        std::unique_lock<std::mutex> lock(mu_);
        changed_.wait(lock, [&] { return stop_source_ || index <= ever_sent_; });
        if (stop_source_) break;
      }
      std::optional<v1::Frame> frame = source_(index);
      std::lock_guard<std::mutex> lock(mu_);
      if (!frame) break;
      frame->set_session_id(session_id_);
      frames_[index].frame = *std::move(frame);
      ++counts_->frames;
      if (stop_source_) break;  // Run gave up meanwhile: this frame gets the error too
      changed_.notify_all();
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      source_done_ = true;
    }
    changed_.notify_all();
  }

  // Stops the source and gives every frame without a result one with `status`.
  void GiveUp(const absl::Status& status) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      stop_source_ = true;
      for (auto& [index, entry] : frames_) {
        if (!entry.result) entry.result = ErrorResult(entry.frame, status);
      }
    }
    Deliver();
  }

  // Every frame the source gave has a result, and the source has ended.
  bool AllAnswered() {
    std::lock_guard<std::mutex> lock(mu_);
    if (!source_done_) return false;
    return std::all_of(frames_.begin(), frames_.end(),
                       [](const auto& e) { return e.second.result.has_value(); });
  }

  // The next frame to send on the current stream, or end().
  std::map<int64_t, Entry>::iterator NextToSendLocked() {
    auto it = frames_.lower_bound(send_cursor_);
    while (it != frames_.end() && it->second.result) ++it;
    return it;
  }

  // Writer thread of one stream: sends the frames without a result in order, then new ones,
  // until the source ends or the stream is stopping; then half-closes.
  void Write(SceneStream* stream, bool restart_scene) {
    bool first = true;
    for (;;) {
      v1::Frame frame;
      int64_t index = 0;
      {
        std::unique_lock<std::mutex> lock(mu_);
        changed_.wait(lock, [&] {
          return stream_stopping_ || NextToSendLocked() != frames_.end() || source_done_;
        });
        auto it = NextToSendLocked();
        if (stream_stopping_ || it == frames_.end()) break;
        index = it->first;
        frame = it->second.frame;
        if (it->second.sends++ > 0) ++counts_->resent;
        send_cursor_ = index + 1;
        ever_sent_ = std::max(ever_sent_, index + 1);
        in_flight_.push_back(index);
      }
      changed_.notify_all();
      if (first && restart_scene) frame.set_start_of_scene(true);
      first = false;
      if (!stream->Send(std::move(frame))) break;  // the stream ended: the reader sees why
    }
    stream->CloseSend();
  }

  // One StreamScene call, on the calling thread (reading) and a writer thread.
  StreamOutcome RunStream(bool restart_scene) {
    StreamOutcome outcome;
    outcome.status = client_->WaitForConnected(client_->options().connect_timeout_ms);
    if (!outcome.status.ok()) return outcome;
    {
      std::lock_guard<std::mutex> lock(mu_);
      stream_stopping_ = false;
      send_cursor_ = frames_.empty() ? 0 : frames_.begin()->first;
      in_flight_.clear();
    }
    SceneStream stream(client_, session_id_, /*mark_restarts=*/false);
    std::thread writer([&] { Write(&stream, restart_scene); });
    v1::FrameResult result;
    while (stream.Read(&result)) {
      {
        std::lock_guard<std::mutex> lock(mu_);
        if (in_flight_.empty()) continue;  // more results than frames: not the server's contract
        Entry& entry = frames_[in_flight_.front()];
        in_flight_.pop_front();
        if (FrameNeverRan(result)) {
          stream_stopping_ = true;
          if (result.status().code() == static_cast<int>(absl::StatusCode::kFailedPrecondition)) {
            outcome.session_unknown = true;
          }
          if (outcome.frame_error.ok()) outcome.frame_error = ResultStatus(result);
        } else {
          if (result.status().code() == 0) ++outcome.ok_results;
          entry.result = std::move(result);
        }
      }
      changed_.notify_all();
      result.Clear();
      Deliver();
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      stream_stopping_ = true;
    }
    changed_.notify_all();
    writer.join();
    outcome.status = stream.Finish();
    outcome.retry_hint = stream.retry_delay_ms();
    return outcome;
  }

  // Gives the sink the leading frames that have their result, in order (outside the lock).
  void Deliver() {
    std::vector<std::pair<int64_t, v1::FrameResult>> ready;
    {
      std::lock_guard<std::mutex> lock(mu_);
      while (!frames_.empty() && frames_.begin()->second.result) {
        ready.emplace_back(frames_.begin()->first, *std::move(frames_.begin()->second.result));
        frames_.erase(frames_.begin());
      }
    }
    for (const auto& [index, result] : ready) {
      if (result.status().code() == 0) {
        ++counts_->ok;
        if (index > 0 && !result.used_history()) ++counts_->without_history;
        if (result.restored_history()) ++counts_->restored;
      } else {
        ++counts_->failed;
      }
      sink_(index, result);
    }
  }

  MambaBevClient* const client_;
  const std::string& session_id_;
  const SceneSender::FrameSource& source_;
  const SceneSender::ResultSink& sink_;
  const SceneSender::RestartSink& on_restart_;
  SceneCounts* const counts_;  // frames under mu_; the rest on the calling thread

  std::mutex mu_;
  std::condition_variable changed_;
  std::map<int64_t, Entry> frames_;  // given by the source, not yet given to the sink
  bool source_done_ = false;         // the feeder has stopped
  bool stop_source_ = false;         // Run gave up: the feeder takes no more frames
  int64_t ever_sent_ = 0;            // frames [0, ever_sent_) were sent at least once
  // The current stream call.
  bool stream_stopping_ = false;  // send no more on it
  int64_t send_cursor_ = 0;       // frames before it were sent on it (or have a result)
  std::deque<int64_t> in_flight_;  // frames sent on it without a result, in order
};

}  // namespace

bool IsBrokenStream(const absl::Status& status, const std::optional<int64_t>& retry_hint) {
  switch (status.code()) {
    case absl::StatusCode::kUnavailable:
    case absl::StatusCode::kCancelled:  // SceneSender never cancels: the peer reset the stream
      return true;
    case absl::StatusCode::kUnknown:
    case absl::StatusCode::kInternal:
      // gRPC's names for an HTTP/2 stream that was reset or removed under the call, or that a
      // proxy ended without the server's status (HAProxy, when the replica died).
      return absl::StrContains(status.message(), "Stream removed") ||
             absl::StrContains(status.message(), "RST_STREAM") ||
             absl::StrContains(status.message(), "No status received");
    case absl::StatusCode::kResourceExhausted:
      return retry_hint.has_value();  // the server's stream limit
    default:
      return false;
  }
}

absl::Status SceneSender::Run(const FrameSource& source, const ResultSink& sink,
                              const RestartSink& on_restart) {
  counts_ = SceneCounts();
  SceneRun run(client_, session_id_, source, sink, on_restart, &counts_);
  return run.Run();
}

}  // namespace mambabev::client
