// Scene directories (docs/scene_format.md) as MambaBEV training samples.
//
// A sample is a frame with ground truth that keeps at least one box after the target filters
// (detection_targets.h): BEVFormer's dataset drops frames without boxes (filter_empty_gt), and so
// does this one, counting them. Frames without ground truth serve only as history.
//
// Frames become network inputs exactly as the server prepares a streamed frame: the frame is
// checked by the server's FrameValidator, its images are decoded, resized, normalised and
// padded by the server's Preprocessor (server/core/preprocessor.h: also the ego -> image
// projections), and the CAN vector and ego motion come from CanBusVector and CurrentToPrevious
// (model/core/ego_motion.h) with the previous frame of the queue in the role of the session's
// previous frame (none at the start of a queue, as a stream's first frame).
//
// Temporal queue (BEVFormer's CustomNuScenesDataset.prepare_train_data with queue_length Q,
// projects/mmdet3d_plugin/datasets/nuscenes_dataset.py): of the Q frames before the sample,
// Q - 1 chosen at random (one left out) in time order, then the sample (QueueChoice::kDropOne);
// or the Q - 1 frames right before the sample (kLatest: the gaps a stream has, so the previous
// BEV map is always one frame old, as when served). Frames before the start
// of the scene are left out here (BEVFormer repeats the nearest frame of the scene instead), so
// the first frames of a scene have shorter queues.
//
// Threading: immutable after Open; LoadFrame may run on several threads at once.
#pragma once

#include <torch/torch.h>

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "base/rng.h"
#include "model/core/config.h"
#include "model/core/ego_motion.h"
#include "model/mambabev.h"
#include "scene/scene.h"
#include "server/core/frame_validator.h"
#include "server/core/preprocessor.h"
#include "train/detection_targets.h"

namespace mambabev {

// Which frames before a sample make its temporal queue (above).
enum class QueueChoice { kDropOne, kLatest };
// "drop_one" or "latest" (mambabev-train's --queue_frames), and back; nullopt for another name.
const char* QueueChoiceName(QueueChoice choice);
std::optional<QueueChoice> ParseQueueChoice(const std::string& name);

// One frame as the network sees it (one sample's share of a BatchInput).
struct FrameInput {
  torch::Tensor images;   // [Ncam, 3, image_height, image_width] float32, normalised, padded
  torch::Tensor ego2img;  // [Ncam, 4, 4] float32
  std::array<float, 18> can_bus{};
  Mat4 cur_to_prev = Identity4();  // current ego frame -> the previous frame's
};

struct SampleRef {
  size_t scene = 0;
  size_t frame = 0;
};

struct DatasetCounts {
  int64_t scenes = 0;
  int64_t frames = 0;
  int64_t samples = 0;
  int64_t frames_without_ground_truth = 0;
  int64_t frames_without_boxes = 0;  // ground truth present, no box kept by the filters
  int64_t scenes_without_samples = 0;
  TargetCounts boxes;                // over the frames with ground truth

  // One line: "3 scenes, 60 frames, 57 samples; skipped: 0 frames without ground truth, ...".
  std::string ToString() const;
};

class SceneDataset {
 public:
  // FindSceneDirs over `paths`, then ReadScene of each with its images checked: NotFound naming
  // the file for a missing image, InvalidArgument for a malformed manifest (the reader's
  // message). FailedPrecondition when no frame is a sample (the message gives the counts).
  // InvalidArgument for a config the server's preprocessing rejects.
  static absl::StatusOr<std::unique_ptr<SceneDataset>> Open(const std::vector<std::string>& paths,
                                                            const ModelConfig& config);

  const std::vector<SampleRef>& samples() const { return samples_; }
  const DatasetCounts& counts() const { return counts_; }
  const DetectionTargets& targets(size_t sample) const { return targets_[sample]; }
  const PlanningTarget& planning_target(size_t sample) const { return planning_targets_[sample]; }

  // The frames of `sample`'s temporal queue in time order, the sample's frame last.
  // queue_length >= 1; `rng` is drawn from only for QueueChoice::kDropOne.
  std::vector<size_t> QueueFrames(const SampleRef& sample, int64_t queue_length,
                                  QueueChoice choice, Rng& rng) const;

  // Frame `frame` of scene `scene` as input, `previous` the frame before it in the queue.
  // InvalidArgument naming the scene, frame and field when the server's validation or
  // preprocessing rejects it (an image that does not decode, for one).
  absl::StatusOr<FrameInput> LoadFrame(size_t scene, size_t frame,
                                       std::optional<size_t> previous) const;

  // "DIR frame N" for messages.
  std::string Describe(size_t scene, size_t frame) const;

  // Scenes in FindSceneDirs order, and the frames of each (samples or not).
  size_t num_scenes() const { return scenes_.size(); }
  size_t num_frames(size_t scene) const { return scenes_[scene].frames.size(); }

 private:
  SceneDataset(const ModelConfig& config, server::FrameValidator validator,
               server::Preprocessor preprocessor)
      : config_(config), validator_(std::move(validator)), preprocessor_(std::move(preprocessor)) {}
  absl::Status AddScene(std::string dir, Scene scene);

  ModelConfig config_;
  server::FrameValidator validator_;
  server::Preprocessor preprocessor_;
  std::vector<std::string> scene_dirs_;  // per scene, as FindSceneDirs named it
  std::vector<Scene> scenes_;
  std::vector<SampleRef> samples_;
  std::vector<DetectionTargets> targets_;  // per sample
  std::vector<PlanningTarget> planning_targets_;  // per sample
  DatasetCounts counts_;
};

// Frames with their previous BEV maps (undefined: none) as one batch for MambaBEV::forward.
BatchInput StackFrames(const std::vector<FrameInput>& frames,
                       const std::vector<torch::Tensor>& prev_bev, const ModelConfig& config);

}  // namespace mambabev
