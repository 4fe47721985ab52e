// The whole bevformer-tiny network against the PyTorch reference written from BEVFormer's code
// (model/encoder/bevformer_reference.py, `network`): random weights under BEVFormer's names, six
// random images, a first frame without history and a second after a turn that reads the first
// frame's BEV map. The reference gets what BEVFormer's pipeline makes (lidar2img from the LiDAR
// extrinsic and the cameras, BEVFormer's can_bus with its prev-delta step); the network gets what
// the server makes (ego2img from cam_to_ego and the intrinsics, CanBusVector and
// CurrentToPrevious of the ego poses). The BEV maps and the boxes, the reference's turned into
// the ego frame as a nuScenes evaluation turns them, must agree to 1e-4 (relative).
//
// Under CTest the images are 128 x 224 (the network is bevformer-tiny's otherwise); with
// MAMBABEV_BEVFORMER_IMAGE=480x800 the check runs at bevformer-tiny's own size (docs/weights.md).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <array>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "model/core/camera_rig.h"
#include "model/core/ego_motion.h"
#include "model/core/weights.h"
#include "model/mambabev.h"

namespace mambabev {
namespace {

using TensorMap = std::map<std::string, torch::Tensor>;

struct ImageSize {
  int64_t height = 128, width = 224;
};

ImageSize RequestedSize() {
  ImageSize size;
  if (const char* env = std::getenv("MAMBABEV_BEVFORMER_IMAGE")) {
    if (std::sscanf(env, "%ldx%ld", &size.height, &size.width) != 2)
      ADD_FAILURE() << "MAMBABEV_BEVFORMER_IMAGE must be HEIGHTxWIDTH; was " << env;
  }
  return size;
}

struct Reference {
  TensorMap tensors;
  std::string error;
};

const Reference& GetReference() {
  static const Reference reference = [] {
    Reference r;
    const ImageSize size = RequestedSize();
    const auto script =
        std::filesystem::path(__FILE__).parent_path() / "encoder" / "bevformer_reference.py";
    const auto dir = std::filesystem::current_path() / "bevformer_network_reference";
    const std::string command = "/usr/bin/python3 '" + script.string() + "' network '" + dir.string() +
                                "' " + std::to_string(size.height) + " " + std::to_string(size.width) + " 2>&1";
    std::string output;
    FILE* pipe = popen(command.c_str(), "r");
    if (pipe == nullptr) {
      r.error = "cannot run: " + command;
      return r;
    }
    char buffer[512];
    while (fgets(buffer, sizeof(buffer), pipe) != nullptr) output += buffer;
    if (const int status = pclose(pipe); status != 0) {
      r.error = "the reference failed (status " + std::to_string(status) +
                "); /usr/bin/python3 needs torch and torchvision.\ncommand: " + command +
                "\noutput:\n" + output;
      return r;
    }
    r.tensors = ReadSafetensors((dir / "bevformer_network.safetensors").string());
    return r;
  }();
  return reference;
}

const torch::Tensor& At(const std::string& name) { return GetReference().tensors.at(name); }

double RelativeError(const torch::Tensor& actual, const torch::Tensor& expected) {
  return ((actual - expected).abs().max() / expected.abs().max()).item<double>();
}

// Measured (128 x 224 images): 3.5e-6 (BEV map) and 3.0e-5 (boxes, scores) for the first frame,
// 3.1e-6 and 5.4e-6 after the turn.
constexpr double kTolerance = 1e-4;

// Row `frame` of the fixture's ego poses (x, y, z, yaw): a pose turned about z only.
Pose EgoPose(int64_t frame) {
  const torch::Tensor p = At("input.ego_poses")[frame];
  const double yaw = p[3].item<double>();
  Pose pose;
  pose.translation = {p[0].item<double>(), p[1].item<double>(), p[2].item<double>()};
  pose.rotation = {std::cos(yaw / 2), 0.0, 0.0, std::sin(yaw / 2)};
  return pose;
}

torch::Tensor ToTensor(const Mat4& m) {
  torch::Tensor t = torch::empty({4, 4}, torch::kFloat32);
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) t[i][j] = static_cast<float>(m[i][j]);
  return t;
}

// ego2img of every camera as the server's preprocessing computes it: K * inv(cam_to_ego).
torch::Tensor EgoToImages() {
  const torch::Tensor poses = At("input.cam_to_ego").to(torch::kFloat64);
  const torch::Tensor intrinsics = At("input.intrinsics").to(torch::kFloat64);
  std::vector<torch::Tensor> mats;
  for (int64_t cam = 0; cam < poses.size(0); ++cam) {
    CameraCalibration camera;
    for (int i = 0; i < 3; ++i) {
      camera.cam_to_ego.translation[i] = poses[cam][i].item<double>();
      for (int j = 0; j < 3; ++j) camera.intrinsics[i][j] = intrinsics[cam][i][j].item<double>();
    }
    for (int i = 0; i < 4; ++i) camera.cam_to_ego.rotation[i] = poses[cam][3 + i].item<double>();
    mats.push_back(ToTensor(EgoToImage(camera, 1.0)));
  }
  return torch::stack(mats);
}

// CanBusVector of frame `frame` after `previous` (or none), with the fixture's CAN signals.
torch::Tensor CanBus(int64_t frame, const Pose* previous) {
  const torch::Tensor s = At("input.can_signals").to(torch::kFloat64);
  CanSignals signals;
  for (int i = 0; i < 3; ++i) {
    signals.acceleration_mps2[i] = s[i].item<double>();
    signals.rotation_rate_radps[i] = s[3 + i].item<double>();
    signals.velocity_mps[i] = s[6 + i].item<double>();
  }
  const std::array<float, 18> can = CanBusVector(EgoPose(frame), previous, signals);
  return torch::tensor(std::vector<float>(can.begin(), can.end()));
}

MambaBEV LoadedNetwork() {
  const ImageSize size = RequestedSize();
  ModelConfig config = Preset("bevformer-tiny");
  config.image_height = config.content_height = size.height;
  config.image_width = config.content_width = size.width;
  MambaBEV net(config);
  TensorMap weights;
  for (const auto& [name, tensor] : GetReference().tensors)
    if (name.rfind("weights.", 0) == 0) weights[name.substr(8)] = tensor;
  // BEVFormer's checkpoints hold four level embeddings; one FPN level reads the first.
  torch::Tensor& level_embeds = weights.at("pts_bbox_head.transformer.level_embeds");
  level_embeds = level_embeds.narrow(0, 0, 1).clone();
  LoadModule(*net, weights).ThrowIfNotOk();
  net->eval();
  net->PrepareForInference();
  return net;
}

// Detections are compared per (query, label) candidate: the top-k's order among scores equal to
// within float rounding is not defined, and yaw is compared modulo 2 pi (atan2 at sin = 0).
void ExpectSameDetections(const Detections& d, const std::string& frame, const char* label) {
  const int64_t classes = static_cast<int64_t>(ClassNames().size());
  const auto sorted = [classes](const torch::Tensor& queries, const torch::Tensor& labels) {
    return (queries * classes + labels).argsort();
  };
  const torch::Tensor ours = sorted(d.query_index, d.labels);
  const torch::Tensor theirs = sorted(At(frame + ".queries"), At(frame + ".labels"));
  ASSERT_EQ(d.boxes.size(0), At(frame + ".boxes").size(0)) << label;
  EXPECT_TRUE(torch::equal(d.query_index.index_select(0, ours), At(frame + ".queries").index_select(0, theirs)))
      << label << ": not the same candidates";
  EXPECT_TRUE(torch::equal(d.labels.index_select(0, ours), At(frame + ".labels").index_select(0, theirs)));
  torch::Tensor boxes = d.boxes.index_select(0, ours);
  const torch::Tensor expected = At(frame + ".boxes").index_select(0, theirs);
  const torch::Tensor yaw_difference = boxes.select(1, 6) - expected.select(1, 6);
  boxes.select(1, 6).copy_(expected.select(1, 6) +
                           torch::atan2(yaw_difference.sin(), yaw_difference.cos()));
  const double box_error = RelativeError(boxes, expected);
  const double score_error =
      RelativeError(d.scores.index_select(0, ours), At(frame + ".scores").index_select(0, theirs));
  std::printf("%s: %ld boxes, relative error %.3g (boxes), %.3g (scores)\n", label,
              static_cast<long>(expected.size(0)), box_error, score_error);
  EXPECT_LT(box_error, kTolerance) << label;
  EXPECT_LT(score_error, kTolerance) << label;
}

TEST(BevFormerNetworkTest, FirstFrameAndATurnMatchTheReference) {
  ASSERT_TRUE(GetReference().error.empty()) << GetReference().error;
  torch::NoGradGuard no_grad;
  MambaBEV net = LoadedNetwork();

  // The reference's LiDAR extrinsic is the preset's.
  const ModelConfig& config = net->config();
  const torch::Tensor lidar_to_ego = At("input.lidar_to_ego");
  for (int i = 0; i < 3; ++i) EXPECT_FLOAT_EQ(config.lidar_to_ego_translation[i], lidar_to_ego[i].item<float>());
  for (int i = 0; i < 4; ++i) EXPECT_FLOAT_EQ(config.lidar_to_ego_rotation[i], lidar_to_ego[3 + i].item<float>());

  BatchInput first;
  first.images = At("input.images").unsqueeze(0);
  first.ego2img = EgoToImages().unsqueeze(0);
  first.can_bus = CanBus(0, nullptr).unsqueeze(0);
  first.cur_to_prev = torch::eye(4).unsqueeze(0);
  first.has_prev = torch::tensor({false});
  const BatchOutput one = net->forward(first);
  const double first_bev = RelativeError(one.bev[0], At("first.bev"));
  std::printf("first frame: BEV map relative error %.3g\n", first_bev);
  EXPECT_LT(first_bev, kTolerance);
  ExpectSameDetections(one.detections[0], "first", "first frame");

  BatchInput turn = first;
  const Pose previous = EgoPose(0);
  turn.can_bus = CanBus(1, &previous).unsqueeze(0);
  turn.cur_to_prev = ToTensor(CurrentToPrevious(previous, EgoPose(1))).unsqueeze(0);
  turn.prev_bev = one.bev;
  turn.has_prev = torch::tensor({true});
  const BatchOutput two = net->forward(turn);
  const double turn_bev = RelativeError(two.bev[0], At("turn.bev"));
  std::printf("after the turn: BEV map relative error %.3g\n", turn_bev);
  EXPECT_LT(turn_bev, kTolerance);
  ExpectSameDetections(two.detections[0], "turn", "after the turn");
  // The previous map changes the result (the turn's comparison is not the first frame's again).
  EXPECT_GT(RelativeError(At("turn.bev"), At("first.bev")), 0.01);
}

}  // namespace
}  // namespace mambabev
