#include "server/core/batcher.h"

#include <torch/torch.h>

#include <algorithm>
#include <utility>

#include "absl/strings/str_cat.h"
#include "server/core/detection_postprocess.h"
#include "server/core/inference_model.h"
#include "server/core/log.h"
#include "server/core/session_persistence.h"
#include "server/core/thread_pool.h"

namespace mambabev::server {

struct Batcher::PendingFrame {
  uint64_t sequence = 0;
  FrameRequest request;  // image bytes released once preprocessed
  Callback done;
  DecodedCallback decoded;  // may be null
  SessionHandle session;
  absl::Time admitted;    // clock_
  absl::Time ready_real;  // real time it became ready (for max_queue_delay_us)
  // Written by the preprocessing task before `preprocessed` is set under mu_; read-only after.
  bool preprocessed = false;
  absl::Status preprocess_status;
  PreprocessedFrame input;
  int64_t preprocess_us = 0;
};

absl::Status CancelledBeforeRunning() {
  return absl::CancelledError("the call was cancelled before this frame ran");
}

namespace {

int64_t Micros(absl::Duration d) { return std::max<int64_t>(0, absl::ToInt64Microseconds(d)); }

// A failed model call, and the worker's break when it was the last one in a row allowed.
void LogModelFailure(const absl::Status& failure, size_t batch_size, int in_a_row, bool breaks) {
  Log(LogLevel::kError, "model_failure",
      {{"batch_size", batch_size}, {"consecutive_failures", in_a_row},
       {"code", absl::StatusCodeToString(failure.code())}, {"error", std::string(failure.message())}});
  if (breaks) {
    Log(LogLevel::kError, "worker_broken",
        {{"consecutive_failures", in_a_row}, {"reason", std::string(failure.message())}});
  }
}

absl::Status CheckOptions(const BatcherOptions& o) {
  auto invalid = [](const std::string& m) { return absl::InvalidArgumentError(m); };
  if (o.max_batch_size <= 0) return invalid(absl::StrCat("max_batch_size must be positive; was ", o.max_batch_size));
  if (o.max_queue_delay_us < 0) {
    return invalid(absl::StrCat("max_queue_delay_us must be non-negative; was ", o.max_queue_delay_us));
  }
  if (o.max_queued_frames <= 0) {
    return invalid(absl::StrCat("max_queued_frames must be positive; was ", o.max_queued_frames));
  }
  if (o.max_queued_frames_per_session <= 0) {
    return invalid(absl::StrCat("max_queued_frames_per_session must be positive; was ",
                                o.max_queued_frames_per_session));
  }
  if (o.preprocess_threads <= 0) {
    return invalid(absl::StrCat("preprocess_threads must be positive; was ", o.preprocess_threads));
  }
  if (o.max_consecutive_failures <= 0) {
    return invalid(absl::StrCat("max_consecutive_failures must be positive; was ",
                                o.max_consecutive_failures));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::unique_ptr<Batcher>> Batcher::Create(const BatcherOptions& options,
                                                         FrameValidator validator,
                                                         Preprocessor preprocessor,
                                                         std::unique_ptr<InferenceModel> model,
                                                         SessionStore* sessions,
                                                         ServerObserver* observer, Clock* clock,
                                                         SessionPersistence* persistence) {
  absl::Status valid = CheckOptions(options);
  if (!valid.ok()) return valid;
  if (model == nullptr || sessions == nullptr || observer == nullptr || clock == nullptr) {
    return absl::InvalidArgumentError("model, sessions, observer and clock must be non-null");
  }
  return std::unique_ptr<Batcher>(new Batcher(options, std::move(validator), std::move(preprocessor),
                                              std::move(model), sessions, observer, clock,
                                              persistence));
}

Batcher::Batcher(const BatcherOptions& options, FrameValidator validator, Preprocessor preprocessor,
                 std::unique_ptr<InferenceModel> model, SessionStore* sessions,
                 ServerObserver* observer, Clock* clock, SessionPersistence* persistence)
    : options_(options),
      validator_(std::move(validator)),
      preprocessor_(std::move(preprocessor)),
      model_(std::move(model)),
      sessions_(sessions),
      observer_(observer),
      clock_(clock),
      persistence_(persistence),
      pool_(std::make_unique<ThreadPool>(options.preprocess_threads)),
      restore_pool_(persistence != nullptr ? std::make_unique<ThreadPool>(1) : nullptr),
      worker_([this] { WorkerLoop(); }) {}

Batcher::~Batcher() { Drain(absl::InfiniteFuture()); }

absl::Status Batcher::status() const {
  absl::MutexLock lock(&mu_);
  return status_;
}

int Batcher::queued_frames() const {
  absl::MutexLock lock(&mu_);
  return queued_;
}

absl::Status Batcher::Submit(FrameRequest frame, Callback done, DecodedCallback decoded) {
  if (!done) return absl::InvalidArgumentError("Submit: the done callback must be set");
  absl::Status valid = validator_.Validate(frame);
  if (!valid.ok()) {
    observer_->OnRejected(absl::IsFailedPrecondition(valid) ? RejectReason::kMissingHead
                                                            : RejectReason::kInvalidFrame);
    return valid;
  }
  return Admit(std::move(frame), std::move(done), std::move(decoded), persistence_ != nullptr);
}

absl::Status Batcher::Admit(FrameRequest frame, Callback done, DecodedCallback decoded,
                            bool may_restore) {
  absl::MutexLock lock(&mu_);
  if (draining_ || !status_.ok()) {
    observer_->OnRejected(RejectReason::kUnavailable);
    return absl::UnavailableError(draining_ ? "the server is shutting down; retry on another replica"
                                            : absl::StrCat("the inference worker failed: ",
                                                           status_.message()));
  }
  if (queued_ >= options_.max_queued_frames) {
    observer_->OnRejected(RejectReason::kQueueFull);
    return absl::ResourceExhaustedError(absl::StrCat("the server's frame queue is full (",
                                                     queued_, " frames, max_queued_frames); "
                                                     "retry shortly"));
  }
  const int tenant_queue = sessions_->options().quotas.For(frame.tenant).max_queued_frames;
  auto tenant_queued = queued_by_tenant_.find(frame.tenant);
  if (tenant_queue > 0 && tenant_queued != queued_by_tenant_.end() &&
      tenant_queued->second >= tenant_queue) {
    observer_->OnRejected(RejectReason::kTenantQueueFull);
    return absl::ResourceExhaustedError(absl::StrCat(
        "tenant \"", frame.tenant, "\" has ", tenant_queue,
        " frames queued (its max_queued_frames quota); retry shortly"));
  }
  RejectReason reason = RejectReason::kUnavailable;
  absl::StatusOr<SessionHandle> session =
      sessions_->Admit(frame, options_.max_queued_frames_per_session, &reason);
  if (!session.ok() && reason == RejectReason::kUnknownSession && may_restore) {
    TakeForRestoreLocked(std::move(frame), std::move(done), std::move(decoded));
    return absl::OkStatus();
  }
  if (!session.ok()) {
    observer_->OnRejected(reason);
    return session.status();
  }
  auto pending = std::make_unique<PendingFrame>();
  pending->sequence = next_sequence_++;
  pending->request = std::move(frame);
  pending->done = std::move(done);
  pending->decoded = std::move(decoded);
  pending->session = *std::move(session);
  pending->admitted = clock_->Now();
  PendingFrame* raw = pending.get();
  queues_[raw->session.get()].frames.push_back(std::move(pending));
  ++queued_;
  ++queued_by_tenant_[raw->request.tenant];
  ++unfinished_;
  observer_->OnQueueDepth(queued_);
  observer_->OnFramesInFlight(unfinished_);
  observer_->OnFrameAdmitted(raw->request);
  pool_->Schedule([this, raw] { Preprocess(raw); });
  return absl::OkStatus();
}

void Batcher::TakeForRestoreLocked(FrameRequest frame, Callback done, DecodedCallback decoded) {
  ++queued_;
  ++queued_by_tenant_[frame.tenant];
  ++unfinished_;
  observer_->OnQueueDepth(queued_);
  observer_->OnFramesInFlight(unfinished_);
  // The task owns the frame until it is admitted or answered; std::function needs a copyable
  // callable, so the move-only parts travel in a shared holder.
  struct Taken {
    FrameRequest frame;
    Callback done;
    DecodedCallback decoded;
  };
  auto taken = std::make_shared<Taken>(Taken{std::move(frame), std::move(done), std::move(decoded)});
  restore_pool_->Schedule([this, taken] {
    RestoreAndAdmit(std::move(taken->frame), std::move(taken->done), std::move(taken->decoded));
  });
}

void Batcher::RestoreAndAdmit(FrameRequest frame, Callback done, DecodedCallback decoded) {
  std::optional<SessionSnapshot> snapshot = persistence_->Load(frame.tenant, frame.session_id);
  if (snapshot.has_value()) {
    RejectReason no_room = RejectReason::kSessionsFull;
    const absl::Status restored = sessions_->Restore(*std::move(snapshot), &no_room);
    if (restored.ok()) {
      observer_->OnSessionStateLoad(StateLoadOutcome::kRestored);
    } else if (absl::IsResourceExhausted(restored)) {
      observer_->OnSessionStateLoad(StateLoadOutcome::kNoRoom);
    }
  }
  {
    absl::MutexLock lock(&mu_);
    --queued_;  // admission counts the frame again
    auto tenant = queued_by_tenant_.find(frame.tenant);
    if (--tenant->second == 0) queued_by_tenant_.erase(tenant);
    observer_->OnQueueDepth(queued_);
  }
  // Admit keeps the callbacks only when it takes the frame; on a refusal these copies answer it.
  Callback answer = done;
  DecodedCallback verdict = decoded;
  absl::Status admitted = Admit(std::move(frame), std::move(done), std::move(decoded), false);
  if (!admitted.ok()) {
    if (verdict) verdict();
    answer(std::move(admitted));
  }
  // Last: Drain waits for this, so the batcher outlives everything above.
  absl::MutexLock lock(&mu_);
  --unfinished_;
  observer_->OnFramesInFlight(unfinished_);
}

void Batcher::Preprocess(PendingFrame* frame) {
  if (frame->request.is_cancelled()) {
    frame->preprocess_status = CancelledBeforeRunning();
  } else {
    const absl::Time start = clock_->Now();
    absl::StatusOr<PreprocessedFrame> input = preprocessor_.Run(frame->request);
    frame->preprocess_us = Micros(clock_->Now() - start);
    if (input.ok()) {
      frame->input = *std::move(input);
    } else {
      frame->preprocess_status = input.status();
    }
  }
  for (CameraInput& camera : frame->request.cameras) std::string().swap(camera.data);
  if (!frame->preprocess_status.ok()) sessions_->Retract(frame->session, frame->request.timestamp_us);
  // Before the frame is marked ready, so `done` (on the worker) cannot have started.
  if (frame->decoded) frame->decoded();
  absl::MutexLock lock(&mu_);
  frame->preprocessed = true;
  MarkReadyLocked(frame->session.get());
  observer_->OnPreprocessed(frame->preprocess_status, frame->preprocess_us);
}

void Batcher::MarkReadyLocked(const SessionState* session) {
  auto it = queues_.find(session);
  if (it == queues_.end()) return;
  SessionQueue& q = it->second;
  if (q.running || q.frames.empty() || !q.frames.front()->preprocessed) return;
  PendingFrame* head = q.frames.front().get();
  if (ready_.emplace(head->sequence, head).second) head->ready_real = absl::Now();
}

bool Batcher::HasWorkOrStop() const { return !ready_.empty() || (stop_ && unfinished_ == 0); }

bool Batcher::BatchFullOrDraining() const {
  // A session contributes at most one frame to a batch, so once every live session has a ready
  // frame no other frame can join: waiting longer would only add latency.
  const int can_join = std::min(options_.max_batch_size, std::max(1, sessions_->live_sessions()));
  return static_cast<int>(ready_.size()) >= can_join || draining_;
}

bool Batcher::AllFinished() const { return unfinished_ == 0; }

void Batcher::WorkerLoop() {
  while (true) {
    Batch batch = NextBatch();
    if (batch.empty()) return;
    RunBatch(std::move(batch));
  }
}

Batcher::Batch Batcher::NextBatch() {
  absl::MutexLock lock(&mu_);
  mu_.Await(absl::Condition(this, &Batcher::HasWorkOrStop));
  if (ready_.empty()) return {};
  if (options_.max_queue_delay_us > 0 && status_.ok() && !cancel_queued_) {
    absl::Time earliest = absl::InfiniteFuture();
    for (const auto& [sequence, frame] : ready_) earliest = std::min(earliest, frame->ready_real);
    mu_.AwaitWithDeadline(absl::Condition(this, &Batcher::BatchFullOrDraining),
                          earliest + absl::Microseconds(options_.max_queue_delay_us));
  }
  Batch batch;
  while (!ready_.empty() && static_cast<int>(batch.size()) < options_.max_batch_size) {
    PendingFrame* frame = ready_.begin()->second;
    ready_.erase(ready_.begin());
    SessionQueue& q = queues_[frame->session.get()];
    batch.push_back(std::move(q.frames.front()));
    q.frames.pop_front();
    q.running = true;
    --queued_;
    auto tenant = queued_by_tenant_.find(frame->request.tenant);
    if (--tenant->second == 0) queued_by_tenant_.erase(tenant);
  }
  observer_->OnQueueDepth(queued_);
  return batch;
}

void Batcher::RunBatch(Batch batch) {
  const absl::Time picked = clock_->Now();
  absl::Status refuse;
  {
    absl::MutexLock lock(&mu_);
    if (!status_.ok()) {
      refuse = absl::UnavailableError(absl::StrCat("the inference worker failed before this frame "
                                                   "ran: ", status_.message()));
    } else if (cancel_queued_) {
      refuse = absl::UnavailableError("the server shut down before this frame ran");
      // The frames `refuse` answers below: those whose images were decoded.
      for (const auto& f : batch) unstarted_ += f->preprocess_status.ok() ? 1 : 0;
    }
  }
  std::vector<absl::StatusOr<FrameResult>> outcomes(batch.size(), absl::UnknownError("not run"));
  std::vector<SessionStep> steps(batch.size());
  std::vector<size_t> runnable;
  std::vector<ModelSample> samples;
  for (size_t i = 0; i < batch.size(); ++i) {
    PendingFrame& f = *batch[i];
    absl::Status blocked = f.preprocess_status.ok() ? refuse : f.preprocess_status;
    if (blocked.ok() && f.request.is_cancelled()) blocked = CancelledBeforeRunning();
    if (!blocked.ok()) {
      outcomes[i] = blocked;
      continue;
    }
    absl::StatusOr<SessionStep> step = sessions_->BeginStep(f.session, f.request);
    if (!step.ok()) {
      outcomes[i] = step.status();
      continue;
    }
    steps[i] = *std::move(step);
    ModelSample sample;
    sample.session_id = f.request.session_id;
    sample.frame_index = steps[i].frame_index;
    sample.images = f.input.images;
    sample.ego2img = f.input.ego2img;
    sample.can_bus = steps[i].can_bus;
    sample.cur_to_prev = steps[i].cur_to_prev;
    sample.prev_bev = steps[i].prev_bev;
    samples.push_back(std::move(sample));
    runnable.push_back(i);
  }
  int64_t inference_us = 0;
  if (!samples.empty()) {
    const absl::Time start = clock_->Now();
    absl::StatusOr<std::vector<ModelResult>> results = model_->Run(samples);
    inference_us = Micros(clock_->Now() - start);
    std::vector<FrameResult> frame_results;
    absl::Status failure = results.ok() ? absl::OkStatus() : results.status();
    if (failure.ok() && results->size() != samples.size()) {
      failure = absl::InternalError(absl::StrCat("the model returned ", results->size(),
                                                 " results for ", samples.size(), " frames"));
    }
    if (failure.ok()) {
      try {
        for (size_t k = 0; k < runnable.size(); ++k) {
          const PendingFrame& f = *batch[runnable[k]];
          FrameResult r;
          r.session_id = f.request.session_id;
          r.frame_index = steps[runnable[k]].frame_index;
          r.timestamp_us = f.request.timestamp_us;
          const ModelResult& out = (*results)[k];
          const FutureClock clock{f.request.timestamp_us, out.future_step_us};
          r.detections = ToFrameDetections(out.detections, f.request.options, f.request.ego_pose, clock);
          AttachPlans(out.plan, f.request, clock, r);
          r.used_history = steps[runnable[k]].use_history;
          r.restored_history = steps[runnable[k]].restored;
          r.batch_size = static_cast<int>(samples.size());
          r.server_id = options_.server_id;
          frame_results.push_back(std::move(r));
        }
      } catch (const std::exception& e) {
        failure = absl::InternalError(absl::StrCat("decoding detections failed: ", e.what()));
      }
    }
    if (!failure.ok()) {
      int in_a_row = 0;
      bool breaks = false;
      {
        absl::MutexLock lock(&mu_);
        in_a_row = ++consecutive_failures_;
        breaks = status_.ok() && consecutive_failures_ >= options_.max_consecutive_failures;
        if (breaks) status_ = failure;
        observer_->OnModelFailure(failure, breaks);
      }
      LogModelFailure(failure, samples.size(), in_a_row, breaks);
      for (size_t i : runnable) {
        outcomes[i] = absl::InternalError(absl::StrCat("inference failed for this frame's batch of ",
                                                       samples.size(), ": ", failure.message()));
      }
    } else {
      {
        absl::MutexLock lock(&mu_);
        consecutive_failures_ = 0;
      }
      observer_->OnBatch(static_cast<int>(samples.size()), inference_us);
      for (size_t k = 0; k < runnable.size(); ++k) {
        PendingFrame& f = *batch[runnable[k]];
        FrameResult& r = frame_results[k];
        r.timings = Timings(f, picked, inference_us);
        outcomes[runnable[k]] = r;
        sessions_->CommitStep(f.session, f.request, steps[runnable[k]], (*results)[k].bev, std::move(r));
        SyncToTier(f.session);
      }
    }
  }
  for (size_t i = 0; i < batch.size(); ++i) {
    PendingFrame& f = *batch[i];
    if (outcomes[i].ok()) {
      observer_->OnFrameResult(f.request.tenant, *outcomes[i]);
      observer_->OnFrameFinished(absl::OkStatus(), outcomes[i]->timings);
    } else {
      sessions_->AbortStep(f.session);
      observer_->OnFrameFinished(outcomes[i].status(), Timings(f, picked, 0));
    }
    f.done(std::move(outcomes[i]));
  }
  FinishBatch(batch);
}

void Batcher::SyncToTier(const SessionHandle& session) {
  if (persistence_ == nullptr || persistence_->options().sync_every_frames == 0) return;
  std::optional<SessionSnapshot> snapshot = sessions_->Snapshot(session);
  if (snapshot.has_value() && persistence_->SyncDue(snapshot->frames_processed)) {
    persistence_->Save(*std::move(snapshot));
  }
}

StageTimings Batcher::Timings(const PendingFrame& frame, absl::Time picked, int64_t inference_us) const {
  StageTimings t;
  t.preprocess_us = frame.preprocess_us;
  t.queue_us = std::max<int64_t>(0, Micros(picked - frame.admitted) - frame.preprocess_us);
  t.inference_us = inference_us;
  t.total_us = Micros(clock_->Now() - frame.admitted);
  return t;
}

void Batcher::FinishBatch(const Batch& batch) {
  absl::MutexLock lock(&mu_);
  for (const auto& frame : batch) {
    const SessionState* key = frame->session.get();
    auto it = queues_.find(key);
    it->second.running = false;
    if (it->second.frames.empty()) {
      queues_.erase(it);
    } else {
      MarkReadyLocked(key);
    }
  }
  unfinished_ -= static_cast<int>(batch.size());
  observer_->OnFramesInFlight(unfinished_);
}

bool Batcher::Drain(absl::Time deadline, DrainReport* report) {
  bool in_time = false;
  DrainReport counts;
  {
    absl::MutexLock lock(&mu_);
    counts.frames_pending = unfinished_;
    draining_ = true;
    // A deadline already past cancels in the same critical section, before the worker can
    // take another frame.
    in_time = deadline <= absl::Now()
                  ? AllFinished()
                  : mu_.AwaitWithDeadline(absl::Condition(this, &Batcher::AllFinished), deadline);
    if (!in_time) cancel_queued_ = true;
    mu_.Await(absl::Condition(this, &Batcher::AllFinished));
    counts.frames_unstarted = std::exchange(unstarted_, 0);
    stop_ = true;
  }
  absl::MutexLock join(&join_mu_);
  if (worker_.joinable()) worker_.join();
  if (report != nullptr) {
    counts.in_time = in_time;
    counts.frames_finished = counts.frames_pending - counts.frames_unstarted;
    *report = counts;
  }
  return in_time;
}

}  // namespace mambabev::server
