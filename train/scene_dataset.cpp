#include "train/scene_dataset.h"

#include <algorithm>
#include <fstream>
#include <iterator>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "base/status_macros.h"
#include "scene/scene_io.h"

namespace mambabev {
namespace {

torch::Tensor Mat4Tensor(const Mat4& m) {
  torch::Tensor t = torch::empty({4, 4});
  auto a = t.accessor<float, 2>();
  for (size_t i = 0; i < 4; ++i)
    for (size_t j = 0; j < 4; ++j)
      a[static_cast<int64_t>(i)][static_cast<int64_t>(j)] = static_cast<float>(m[i][j]);
  return t;
}


absl::StatusOr<std::string> ReadFileBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read image file ", path));
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// JPEG (FF D8 FF) or PNG (89 'P' 'N' 'G') from the file's first bytes, as the streaming client
// labels scene images.
absl::StatusOr<server::ImageEncoding> EncodingOf(const std::string& bytes, const std::string& path) {
  if (bytes.size() >= 3 && static_cast<unsigned char>(bytes[0]) == 0xFF &&
      static_cast<unsigned char>(bytes[1]) == 0xD8 && static_cast<unsigned char>(bytes[2]) == 0xFF)
    return server::ImageEncoding::kJpeg;
  if (bytes.size() >= 4 && bytes.compare(0, 4, "\x89PNG") == 0) return server::ImageEncoding::kPng;
  return absl::InvalidArgumentError(absl::StrCat(path, ": neither a JPEG nor a PNG file"));
}

// The frame as the streaming client sends it (client/scene/scene_frames.cpp): the yaw rate as
// rotation_rate z, image paths joined to the scene directory.
absl::StatusOr<server::FrameRequest> RequestOf(const Frame& frame, const std::string& dir) {
  server::FrameRequest request;
  request.session_id = "train";
  request.timestamp_us = frame.timestamp_us;
  request.ego_pose = frame.ego_pose;
  request.can = CanSignals{frame.can.velocity_mps, frame.can.acceleration_mps2,
                           {0.0, 0.0, frame.can.yaw_rate_radps}};
  for (const CameraFrame& c : frame.cameras) {
    const std::string file = dir + "/" + c.image_path;
    server::CameraInput camera;
    camera.name = c.name;
    MAMBABEV_ASSIGN_OR_RETURN(camera.data, ReadFileBytes(file));
    MAMBABEV_ASSIGN_OR_RETURN(camera.encoding, EncodingOf(camera.data, file));
    camera.width = c.width;
    camera.height = c.height;
    camera.intrinsics = c.intrinsics;
    camera.cam_to_ego = c.camera_to_ego;
    request.cameras.push_back(std::move(camera));
  }
  return request;
}

std::string FrameName(const std::string& dir, size_t frame) {
  return absl::StrCat(dir, " frame ", frame);
}

}  // namespace

std::string DatasetCounts::ToString() const {
  return absl::StrCat(scenes, " scenes, ", frames, " frames, ", samples, " samples, ", boxes.kept,
                      " boxes; skipped: ", frames_without_ground_truth,
                      " frames without ground truth, ", frames_without_boxes,
                      " frames without boxes in range, ", scenes_without_samples,
                      " scenes without samples, ", boxes.out_of_range, " boxes out of range, ",
                      boxes.without_points, " boxes without points; ", boxes.unknown_velocity,
                      " boxes with unknown velocity (set to 0)");
}

absl::StatusOr<std::unique_ptr<SceneDataset>> SceneDataset::Open(
    const std::vector<std::string>& paths, const ModelConfig& config) {
  server::FrameValidatorOptions validator_options;
  const auto& names = server::NuScenesCameraNames();
  if (config.num_cameras > static_cast<int64_t>(names.size()))
    return absl::InvalidArgumentError(absl::StrCat("num_cameras: at most ", names.size(),
                                                   " (the nuScenes cameras); was ", config.num_cameras));
  validator_options.camera_names.assign(names.begin(), names.begin() + config.num_cameras);
  validator_options.max_detections = static_cast<int>(config.max_detections);
  MAMBABEV_ASSIGN_OR_RETURN(server::FrameValidator validator,
                            server::FrameValidator::Create(validator_options));
  MAMBABEV_ASSIGN_OR_RETURN(
      server::Preprocessor preprocessor,
      server::Preprocessor::Create(server::PreprocessorOptions::FromModelConfig(config)));
  std::unique_ptr<SceneDataset> dataset(
      new SceneDataset(config, std::move(validator), std::move(preprocessor)));

  MAMBABEV_ASSIGN_OR_RETURN(std::vector<std::string> dirs, FindSceneDirs(paths));
  std::vector<Scene> scenes;
  for (const std::string& dir : dirs) {
    MAMBABEV_ASSIGN_OR_RETURN(Scene scene, ReadScene(dir));
    scenes.push_back(std::move(scene));
  }
  for (size_t s = 0; s < scenes.size(); ++s) {
    MAMBABEV_RETURN_IF_ERROR(dataset->AddScene(std::move(dirs[s]), std::move(scenes[s])));
  }
  if (dataset->samples_.empty()) {
    return absl::FailedPreconditionError(
        absl::StrCat("no training samples in the scenes: ", dataset->counts_.ToString()));
  }
  return dataset;
}

absl::Status SceneDataset::AddScene(std::string dir, Scene scene) {
  const size_t index = scenes_.size();
  const int64_t samples_before = counts_.samples;
  ++counts_.scenes;
  for (size_t f = 0; f < scene.frames.size(); ++f) {
    ++counts_.frames;
    const Frame& frame = scene.frames[f];
    if (!frame.ground_truth.has_value()) {
      ++counts_.frames_without_ground_truth;
      continue;
    }
    TargetCounts box_counts;
    absl::StatusOr<DetectionTargets> targets =
        MakeDetectionTargets(frame.ground_truth->boxes, config_, &box_counts);
    if (!targets.ok()) {
      return absl::InvalidArgumentError(absl::StrCat(FrameName(dir, f), ": ground_truth.",
                                                     targets.status().message()));
    }
    counts_.boxes += box_counts;
    if (targets->size() == 0) {
      ++counts_.frames_without_boxes;
      continue;
    }
    samples_.push_back(SampleRef{index, f});
    targets_.push_back(*std::move(targets));
    planning_targets_.push_back(MakePlanningTarget(frame));
    ++counts_.samples;
  }
  if (counts_.samples == samples_before) ++counts_.scenes_without_samples;
  scene_dirs_.push_back(std::move(dir));
  scenes_.push_back(std::move(scene));
  return absl::OkStatus();
}

const char* QueueChoiceName(QueueChoice choice) {
  return choice == QueueChoice::kLatest ? "latest" : "drop_one";
}

std::optional<QueueChoice> ParseQueueChoice(const std::string& name) {
  if (name == "drop_one") return QueueChoice::kDropOne;
  if (name == "latest") return QueueChoice::kLatest;
  return std::nullopt;
}

std::vector<size_t> SceneDataset::QueueFrames(const SampleRef& sample, int64_t queue_length,
                                              QueueChoice choice, Rng& rng) const {
  // Candidates: with kDropOne the queue_length frames before the sample, one of them left out;
  // with kLatest the queue_length - 1 frames right before it.
  const auto current = static_cast<int64_t>(sample.frame);
  const int64_t first = choice == QueueChoice::kDropOne ? current - queue_length
                                                        : current - (queue_length - 1);
  const int64_t dropped = choice == QueueChoice::kDropOne && queue_length > 0
                              ? first + rng.UniformInt(0, queue_length - 1)
                              : -1;
  std::vector<size_t> queue;
  for (int64_t i = std::max<int64_t>(first, 0); i < current; ++i) {
    if (i != dropped) queue.push_back(static_cast<size_t>(i));
  }
  queue.push_back(sample.frame);
  return queue;
}

absl::StatusOr<FrameInput> SceneDataset::LoadFrame(size_t scene, size_t frame,
                                                   std::optional<size_t> previous) const {
  const Frame& f = scenes_[scene].frames[frame];
  const auto fail = [&](const absl::Status& status) {
    return absl::Status(status.code(), absl::StrCat(Describe(scene, frame), ": ", status.message()));
  };
  absl::StatusOr<server::FrameRequest> request = RequestOf(f, scene_dirs_[scene]);
  if (!request.ok()) return fail(request.status());
  if (absl::Status s = validator_.Validate(*request); !s.ok()) return fail(s);
  absl::StatusOr<server::PreprocessedFrame> pre = preprocessor_.Run(*request);
  if (!pre.ok()) return fail(pre.status());

  FrameInput input;
  input.images = pre->images;
  input.ego2img = pre->ego2img;
  const Pose* previous_pose =
      previous.has_value() ? &scenes_[scene].frames[*previous].ego_pose : nullptr;
  if (previous_pose != nullptr) input.cur_to_prev = CurrentToPrevious(*previous_pose, f.ego_pose);
  input.can_bus = CanBusVector(f.ego_pose, previous_pose, *request->can);
  return input;
}

BatchInput StackFrames(const std::vector<FrameInput>& frames, const std::vector<torch::Tensor>& prev_bev,
                 const ModelConfig& config) {
  std::vector<torch::Tensor> images, ego2img, can, motion, prev;
  std::vector<uint8_t> has_prev;
  for (size_t i = 0; i < frames.size(); ++i) {
    images.push_back(frames[i].images);
    ego2img.push_back(frames[i].ego2img);
    can.push_back(torch::tensor(std::vector<float>(frames[i].can_bus.begin(), frames[i].can_bus.end())));
    motion.push_back(Mat4Tensor(frames[i].cur_to_prev));
    has_prev.push_back(prev_bev[i].defined() ? 1 : 0);
    prev.push_back(prev_bev[i].defined() ? prev_bev[i]
                                         : torch::zeros({config.bev_h * config.bev_w, config.embed_dims}));
  }
  BatchInput in;
  in.images = torch::stack(images);
  in.ego2img = torch::stack(ego2img);
  in.can_bus = torch::stack(can);
  in.cur_to_prev = torch::stack(motion);
  in.prev_bev = torch::stack(prev);
  in.has_prev = torch::tensor(has_prev).to(torch::kBool);
  return in;
}

std::string SceneDataset::Describe(size_t scene, size_t frame) const {
  return FrameName(scene_dirs_[scene], frame);
}

}  // namespace mambabev
