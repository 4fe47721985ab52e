// Temporal self-attention, BEVFormer's alignment and BEVFormer encoder layers against the PyTorch
// reference written from BEVFormer's code (bevformer_reference.py, next to this file), on random
// weights under BEVFormer's names and fixed inputs: without history, and after a turn of the ego.
#include "model/encoder/temporal_self_attention.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <map>
#include <string>

#include "model/core/ego_motion.h"
#include "model/core/weights.h"
#include "model/encoder/bev_encoder.h"
#include "model/encoder/bev_geometry.h"

namespace mambabev {
namespace {

using TensorMap = std::map<std::string, torch::Tensor>;

// The reference's tensors, written into the working directory (the build tree under CTest) once
// per test process; error is empty when the script succeeded.
struct Reference {
  TensorMap tensors;
  std::string error;
};

const Reference& GetReference() {
  static const Reference reference = [] {
    Reference r;
    const auto script = std::filesystem::path(__FILE__).parent_path() / "bevformer_reference.py";
    const auto dir = std::filesystem::current_path() / "bevformer_reference";
    const std::string command = "/usr/bin/python3 '" + script.string() + "' layer '" + dir.string() + "' 2>&1";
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
    r.tensors = ReadSafetensors((dir / "bevformer_layer.safetensors").string());
    return r;
  }();
  return reference;
}

const torch::Tensor& At(const std::string& name) { return GetReference().tensors.at(name); }

int64_t Size(const std::string& name) { return At("config." + name).item<int64_t>(); }

// The reference's sizes in a BEVFormer configuration (its rig, its rotate_center).
ModelConfig ReferenceConfig() {
  ModelConfig c = Preset("bevformer-tiny");
  c.bev_h = Size("bev_h");
  c.bev_w = Size("bev_w");
  c.embed_dims = Size("embed_dims");
  c.ffn_dims = Size("ffn_dims");
  c.tsa_heads = Size("tsa_heads");
  c.tsa_points = Size("tsa_points");
  c.sca_heads = Size("sca_heads");
  c.sca_points = Size("sca_points");
  c.pillar_points = Size("pillar_points");
  c.num_cameras = Size("cams");
  c.image_height = c.content_height = Size("image_height");
  c.image_width = c.content_width = Size("image_width");
  c.rotate_center = {10.0f, 8.0f};
  c.encoder_layers = 2;
  c.Validate();
  return c;
}

// The tensors under `prefix`, renamed to what follows it.
TensorMap Under(const std::string& prefix, const std::string& renamed = "") {
  TensorMap out;
  for (const auto& [name, tensor] : GetReference().tensors)
    if (name.rfind(prefix, 0) == 0) out[renamed + name.substr(prefix.size())] = tensor;
  return out;
}

// max |actual - expected| / max |expected|.
double RelativeError(const torch::Tensor& actual, const torch::Tensor& expected) {
  return ((actual - expected).abs().max() / expected.abs().max()).item<double>();
}

// Measured: 0 for TSA (the same operations in the same order), 4.4e-6 for two layers; the
// equivalence bar is 1e-4.
constexpr double kTolerance = 1e-5;

// The global ego pose (x, y, yaw) the reference gives, as BEVFormer's LiDAR frame: x to the
// right, y forward (yaw - 90 degrees), which is the grid frame BEVFormer's shift formula assumes.
Pose LidarPose(const torch::Tensor& xy_yaw) {
  const double yaw = xy_yaw[2].item<double>() - M_PI / 2;
  Pose p;
  p.translation = {xy_yaw[0].item<double>(), xy_yaw[1].item<double>(), 0.0};
  p.rotation = {std::cos(yaw / 2), 0.0, 0.0, std::sin(yaw / 2)};
  return p;
}

torch::Tensor CurrentToPreviousTensor() {
  const Mat4 m = CurrentToPrevious(LidarPose(At("input.prev_pose")), LidarPose(At("input.cur_pose")));
  torch::Tensor t = torch::empty({1, 4, 4}, torch::kFloat32);
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) t[0][i][j] = static_cast<float>(m[i][j]);
  return t;
}

class BevFormerReferenceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(GetReference().error.empty()) << GetReference().error;
    config_ = ReferenceConfig();
    query_ = At("input.bev_query").unsqueeze(0);
    pos_ = At("input.bev_pos").unsqueeze(0);
  }

  TemporalSelfAttention LoadedTsa() {
    TemporalSelfAttention tsa(config_);
    LoadModule(*tsa, Under("layer.attentions.0.")).ThrowIfNotOk();
    tsa->eval();
    return tsa;
  }

  torch::Tensor Reference2d() const { return BevReferencePoints(config_, torch::kCPU).unsqueeze(0); }

  ModelConfig config_;
  torch::Tensor query_, pos_;
};

TEST_F(BevFormerReferenceTest, TemporalSelfAttentionWithoutHistory) {
  torch::NoGradGuard no_grad;
  const torch::Tensor out = LoadedTsa()(query_, pos_, query_, query_, Reference2d());
  const double error = RelativeError(out[0], At("tsa_no_prev.output"));
  std::printf("TSA without history: relative error %.3g\n", error);
  EXPECT_LT(error, kTolerance);
}

TEST_F(BevFormerReferenceTest, RotationAndShiftAfterATurnAreBevFormers) {
  const torch::Tensor cur_to_prev = CurrentToPreviousTensor();
  const torch::Tensor rotated =
      RotatePreviousBev(At("input.prev_bev").unsqueeze(0), YawChangeDegrees(cur_to_prev), config_);
  // Nearest-neighbour: every cell picks the same source cell (or zero) as torchvision.
  EXPECT_TRUE(torch::equal(rotated[0], At("tsa_turn.rotated_prev")));
  const torch::Tensor zeros = (At("tsa_turn.rotated_prev").abs().sum(-1) == 0).sum();
  EXPECT_GT(zeros.item<int64_t>(), 0);  // the turn moves part of the grid outside the old map
  EXPECT_LT(zeros.item<int64_t>(), config_.bev_h * config_.bev_w / 2);
  const torch::Tensor shift = BevFormerShift(cur_to_prev, config_)[0];
  EXPECT_LT(RelativeError(shift, At("tsa_turn.shift")), 1e-5) << shift << At("tsa_turn.shift");
}

TEST_F(BevFormerReferenceTest, TemporalSelfAttentionAfterATurn) {
  torch::NoGradGuard no_grad;
  const torch::Tensor cur_to_prev = CurrentToPreviousTensor();
  const torch::Tensor rotated =
      RotatePreviousBev(At("input.prev_bev").unsqueeze(0), YawChangeDegrees(cur_to_prev), config_);
  const torch::Tensor reference = Reference2d() + BevFormerShift(cur_to_prev, config_).unsqueeze(1);
  const torch::Tensor out = LoadedTsa()(query_, pos_, rotated, query_, reference);
  const double error = RelativeError(out[0], At("tsa_turn.output"));
  std::printf("TSA after a turn: relative error %.3g\n", error);
  EXPECT_LT(error, kTolerance);
}

// Two BEVFormer encoder layers (TSA, LN, SCA without positional encoding, LN, FFN, LN) run by
// BevEncoder on a batch of two: the first sample after the turn, the second without history.
TEST_F(BevFormerReferenceTest, EncoderLayersWithAndWithoutHistoryInOneBatch) {
  torch::NoGradGuard no_grad;
  BevEncoder encoder(config_, /*levels=*/1);
  TensorMap weights = Under("layer.", "layers.0.");
  for (const auto& [name, tensor] : Under("layer.", "layers.1.")) weights[name] = tensor;
  LoadModule(*encoder, weights).ThrowIfNotOk();
  encoder->eval();

  const torch::Tensor bev_query = query_.expand({2, -1, -1});
  EncoderContext context;
  context.bev_pos = pos_.expand({2, -1, -1});
  context.features = At("input.features").unsqueeze(0).expand({2, -1, -1, -1});
  context.shapes = {{8, 14}};
  const torch::Tensor prev = At("input.prev_bev").unsqueeze(0).expand({2, -1, -1});
  const torch::Tensor has_prev = torch::tensor({true, false});
  SetPreviousBev(context, bev_query, prev, has_prev, CurrentToPreviousTensor().expand({2, -1, -1}),
                 config_);
  const torch::Tensor ego2img = At("input.lidar2img").unsqueeze(0).expand({2, -1, -1, -1});
  const torch::Tensor out = encoder(bev_query, context, ego2img);

  const double turn = RelativeError(out[0], At("layer_turn.output"));
  const double no_prev = RelativeError(out[1], At("layer_no_prev.output"));
  std::printf("two encoder layers: relative error %.3g after the turn, %.3g without history\n",
              turn, no_prev);
  EXPECT_LT(turn, kTolerance);
  EXPECT_LT(no_prev, kTolerance);
  // The history changes the map (the comparison above is not of two equal things).
  EXPECT_GT(RelativeError(At("layer_turn.output"), At("layer_no_prev.output")), 0.01);
}

TEST(TemporalSelfAttentionTest, BevFormerShapesAndNames) {
  const ModelConfig c = Preset("bevformer-tiny");
  TemporalSelfAttention tsa(c);
  const auto params = tsa->named_parameters();
  // BEVFormer: Linear(C * 2, 2 * heads * levels * points * 2), Linear(C * 2, 2 * heads * ...).
  EXPECT_EQ(params["sampling_offsets.weight"].sizes(), (std::vector<int64_t>{128, 512}));
  EXPECT_EQ(params["attention_weights.weight"].sizes(), (std::vector<int64_t>{64, 512}));
  EXPECT_EQ(params["value_proj.weight"].sizes(), (std::vector<int64_t>{256, 256}));
  EXPECT_EQ(params["output_proj.weight"].sizes(), (std::vector<int64_t>{256, 256}));
  EXPECT_EQ(params.size(), 8u);
}

}  // namespace
}  // namespace mambabev
