#include "model/mambabev.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <set>

#include "model/core/camera_rig.h"
#include "model/core/weights.h"

namespace mambabev {
namespace {

// A batch of B random frames seen by the nuScenes-like rig at the preset's image scale.
BatchInput RandomBatch(const ModelConfig& c, int64_t b, uint64_t seed) {
  torch::manual_seed(seed);
  BatchInput in = ZeroBatchInput(c, b, torch::kCPU);
  in.images = torch::randn_like(in.images);
  const double scale = static_cast<double>(c.content_width) / 1600.0;
  const auto rig = NuScenesLikeRig();
  for (int64_t s = 0; s < b; ++s)
    for (int64_t cam = 0; cam < c.num_cameras; ++cam) {
      const Mat4 m = EgoToImage(rig[static_cast<size_t>(cam)], scale);
      for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j) in.ego2img[s][cam][i][j] = static_cast<float>(m[i][j]);
    }
  in.can_bus = torch::randn_like(in.can_bus);
  in.prev_bev = torch::randn_like(in.prev_bev);
  // A small forward motion with a slight turn.
  in.cur_to_prev.select(2, 3).select(1, 0).fill_(1.5);
  return in;
}

BatchInput Slice(const BatchInput& in, int64_t i) {
  BatchInput out;
  out.images = in.images.narrow(0, i, 1);
  out.ego2img = in.ego2img.narrow(0, i, 1);
  out.can_bus = in.can_bus.narrow(0, i, 1);
  out.cur_to_prev = in.cur_to_prev.narrow(0, i, 1);
  out.prev_bev = in.prev_bev.narrow(0, i, 1);
  out.has_prev = in.has_prev.narrow(0, i, 1);
  return out;
}

TEST(MambaBEV, SmallPresetForwardShapes) {
  const ModelConfig c = Preset("small");
  torch::manual_seed(1);
  MambaBEV model(c);
  model->eval();
  torch::NoGradGuard no_grad;
  const BatchOutput out = model->forward(RandomBatch(c, 2, 2));
  EXPECT_EQ(out.bev.sizes(), (std::vector<int64_t>{2, 400, 64}));
  EXPECT_EQ(out.cls_logits.sizes(), (std::vector<int64_t>{2, 2, 100, 10}));
  EXPECT_EQ(out.box_codes.sizes(), (std::vector<int64_t>{2, 2, 100, 10}));
  ASSERT_EQ(out.detections.size(), 2u);
  EXPECT_EQ(out.detections[0].boxes.size(1), 9);
  EXPECT_LE(out.detections[0].boxes.size(0), c.max_detections);
  EXPECT_TRUE(torch::isfinite(out.bev).all().item<bool>());
}

TEST(MambaBEV, BatchOfThreeWithMixedHistoryEqualsThreeSingleRuns) {
  const ModelConfig c = Preset("small");
  torch::manual_seed(3);
  MambaBEV model(c);
  model->eval();
  torch::NoGradGuard no_grad;
  BatchInput batch = RandomBatch(c, 3, 4);
  batch.has_prev = torch::tensor({true, false, true});
  const BatchOutput together = model->forward(batch);
  for (int64_t i = 0; i < 3; ++i) {
    const BatchOutput alone = model->forward(Slice(batch, i));
    EXPECT_TRUE(torch::allclose(together.bev[i], alone.bev[0], 1e-4, 1e-4)) << "sample " << i;
    EXPECT_TRUE(torch::allclose(together.cls_logits.select(1, i), alone.cls_logits.select(1, 0), 1e-4, 1e-4))
        << "sample " << i;
    EXPECT_TRUE(torch::allclose(together.detections[i].boxes, alone.detections[0].boxes, 1e-4, 1e-3))
        << "sample " << i;
  }
}

TEST(MambaBEV, EncodeBevEqualsTheForwardMapWithAndWithoutHistory) {
  const ModelConfig c = Preset("small");
  torch::manual_seed(7);
  MambaBEV model(c);
  model->eval();
  torch::NoGradGuard no_grad;
  BatchInput batch = RandomBatch(c, 2, 8);
  batch.has_prev = torch::tensor({true, false});
  const torch::Tensor encoded = model->EncodeBev(batch);
  EXPECT_TRUE(torch::equal(encoded, model->forward(batch).bev));
  // The map carries the history: the sample with it differs from the same frame without.
  batch.has_prev = torch::tensor({false, false});
  EXPECT_GT((model->EncodeBev(batch)[0] - encoded[0]).abs().max().item<float>(), 1e-3);
}

// Reduced precision follows the weights: the model converted to bfloat16 (the reduced type this
// CPU LibTorch runs; float16 is the same path on CUDA) takes bfloat16 images and previous maps,
// keeps its outputs in bfloat16, decodes in float32, and stays close to the float32 model.
TEST(MambaBEV, RunsInTheDtypeOfItsWeightsCloseToFloat32) {
  const ModelConfig c = Preset("small");
  torch::manual_seed(9);
  MambaBEV reference(c);
  reference->eval();
  torch::manual_seed(9);
  MambaBEV reduced(c);
  reduced->to(torch::kBFloat16);
  reduced->eval();
  reduced->PrepareForInference();
  torch::NoGradGuard no_grad;
  BatchInput in = RandomBatch(c, 2, 10);
  in.has_prev = torch::tensor({true, false});
  const BatchOutput want = reference->forward(in);
  BatchInput low = in;
  low.images = in.images.to(torch::kBFloat16);
  low.prev_bev = in.prev_bev.to(torch::kBFloat16);
  const BatchOutput got = reduced->forward(low);
  EXPECT_EQ(got.bev.scalar_type(), torch::kBFloat16);
  EXPECT_EQ(got.cls_logits.scalar_type(), torch::kBFloat16);
  ASSERT_EQ(got.detections.size(), 2u);
  EXPECT_EQ(got.detections[0].boxes.scalar_type(), torch::kFloat32);
  const auto relative = [](const torch::Tensor& a, const torch::Tensor& b) {
    return ((a.to(torch::kFloat32) - b).norm() / b.norm()).item<double>();
  };
  std::printf("bfloat16 vs float32: bev %.4f, logits %.4f, boxes %.4f (relative L2)\n",
              relative(got.bev, want.bev), relative(got.cls_logits, want.cls_logits),
              relative(got.box_codes, want.box_codes));
  // Measured: bev 0.0086, logits 0.0022, boxes 0.0079; bfloat16 rounds each value by up to 2^-8.
  EXPECT_LT(relative(got.bev, want.bev), 0.015);
  EXPECT_LT(relative(got.cls_logits, want.cls_logits), 0.005);
  EXPECT_LT(relative(got.box_codes, want.box_codes), 0.015);
}

TEST(MambaBEV, HistoryChangesTheResultAndIsIgnoredWithoutTemporalFusion) {
  ModelConfig c = Preset("small");
  torch::manual_seed(5);
  MambaBEV model(c);
  model->eval();
  torch::NoGradGuard no_grad;
  BatchInput in = RandomBatch(c, 1, 6);
  const torch::Tensor without = model->forward(in).bev;
  in.has_prev = torch::tensor({true});
  const torch::Tensor with = model->forward(in).bev;
  EXPECT_GT((with - without).abs().max().item<float>(), 1e-3);

  c.temporal_fusion = false;
  MambaBEV static_model(c);
  static_model->eval();
  const torch::Tensor a = static_model->forward(in).bev;
  in.prev_bev = torch::randn_like(in.prev_bev);
  EXPECT_TRUE(torch::equal(a, static_model->forward(in).bev));
}

TEST(MambaBEV, ModuleNamesFollowBevFormer) {
  MambaBEV model(Preset("small"));
  std::set<std::string> names;
  for (const auto& p : model->named_parameters()) names.insert(p.key());
  for (const auto& b : model->named_buffers()) names.insert(b.key());
  for (const char* key : {
           "img_backbone.conv1.weight", "img_backbone.bn1.running_mean",
           "img_backbone.layer1.0.conv1.weight", "img_neck.lateral_convs.0.conv.weight",
           "img_neck.fpn_convs.0.conv.bias", "pts_bbox_head.bev_embedding.weight",
           "pts_bbox_head.query_embedding.weight", "pts_bbox_head.positional_encoding.row_embed.weight",
           "pts_bbox_head.positional_encoding.col_embed.weight",
           "pts_bbox_head.transformer.level_embeds", "pts_bbox_head.transformer.cams_embeds",
           "pts_bbox_head.transformer.reference_points.weight",
           "pts_bbox_head.transformer.can_bus_mlp.0.weight",
           "pts_bbox_head.transformer.can_bus_mlp.norm.weight",
           "pts_bbox_head.transformer.encoder.layers.0.attentions.0.mambas.0.A_log",
           "pts_bbox_head.transformer.encoder.layers.0.attentions.1.deformable_attention.sampling_offsets.weight",
           "pts_bbox_head.transformer.encoder.layers.0.attentions.1.output_proj.weight",
           "pts_bbox_head.transformer.encoder.layers.0.ffns.0.layers.0.0.weight",
           "pts_bbox_head.transformer.encoder.layers.0.ffns.0.layers.1.weight",
           "pts_bbox_head.transformer.encoder.layers.0.norms.2.weight",
           "pts_bbox_head.transformer.decoder.layers.1.attentions.1.value_proj.weight",
           "pts_bbox_head.cls_branches.1.6.bias", "pts_bbox_head.reg_branches.1.4.weight"}) {
    EXPECT_TRUE(names.count(key)) << "missing " << key;
  }
}

TEST(MambaBEV, TrainsEndToEnd) {
  const ModelConfig c = Preset("small");
  torch::manual_seed(7);
  MambaBEV model(c);
  model->train();
  BatchInput in = RandomBatch(c, 1, 8);
  in.has_prev = torch::tensor({true});
  const BatchOutput out = model->forward(in);
  EXPECT_TRUE(out.detections.empty());  // no decoding in training mode
  (out.cls_logits.sigmoid().mean() + out.box_codes.abs().mean()).backward();
  for (const auto& key : {"pts_bbox_head.transformer.encoder.layers.0.attentions.0.mambas.2.in_proj.weight",
                          "pts_bbox_head.transformer.encoder.layers.0.attentions.1.deformable_attention.value_proj.weight",
                          "img_backbone.layer3.0.conv1.weight", "pts_bbox_head.bev_embedding.weight"}) {
    const torch::Tensor g = model->named_parameters()[key].grad();
    ASSERT_TRUE(g.defined()) << key;
    EXPECT_GT(g.abs().sum().item<float>(), 0.0f) << key;
  }
}

TEST(MambaBEV, TinyPresetForwardOnSmallSyntheticInput) {
  const ModelConfig c = Preset("tiny");
  torch::manual_seed(9);
  MambaBEV model(c);
  model->eval();
  model->PrepareForInference();
  torch::NoGradGuard no_grad;
  const BatchOutput out = model->forward(RandomBatch(c, 1, 10));
  EXPECT_EQ(out.bev.sizes(), (std::vector<int64_t>{1, 2500, 256}));
  EXPECT_EQ(out.cls_logits.sizes(), (std::vector<int64_t>{6, 1, 900, 10}));
  EXPECT_EQ(out.detections[0].boxes.size(0), 300);
}

TEST(MambaBEV, BasePresetBuildsWithPaperShapes) {
  const ModelConfig c = Preset("base");
  MambaBEV model(c);
  auto params = model->named_parameters();
  EXPECT_EQ(params["pts_bbox_head.bev_embedding.weight"].sizes(), (std::vector<int64_t>{40000, 256}));
  EXPECT_EQ(params["img_backbone.layer3.22.conv2.weight"].sizes(), (std::vector<int64_t>{256, 256, 3, 3}));
  EXPECT_EQ(params["pts_bbox_head.transformer.level_embeds"].sizes(), (std::vector<int64_t>{4, 256}));
  EXPECT_TRUE(params.contains("pts_bbox_head.transformer.encoder.layers.5.attentions.0.mambas.3.D"));
  EXPECT_EQ(params["pts_bbox_head.query_embedding.weight"].sizes(), (std::vector<int64_t>{900, 512}));
}


// ---- End-to-end heads (motion forecasting, planning) ----------------------------------------

int64_t CountParameters(const torch::nn::Module& m, const std::string& contains) {
  int64_t n = 0;
  for (const auto& p : m.named_parameters())
    if (p.key().find(contains) != std::string::npos) n += p.value().numel();
  return n;
}

TEST(MambaBEV, EndToEndHeadsAreAbsentWhenOff) {
  MambaBEV model(Preset("small"));
  EXPECT_EQ(CountParameters(*model, "motion_head"), 0);
  EXPECT_EQ(CountParameters(*model, "planning_head"), 0);
  model->eval();
  torch::NoGradGuard no_grad;
  const BatchOutput out = model->forward(RandomBatch(Preset("small"), 1, 11));
  EXPECT_FALSE(out.agent_query_index.defined() || out.motion_positions.defined() || out.plan.defined());
  EXPECT_FALSE(out.detections[0].forecasts.defined());

  MambaBEV e2e(Preset("small-e2e"));
  EXPECT_GT(CountParameters(*e2e, "pts_bbox_head.motion_head.traj_branch"), 0);
  EXPECT_GT(CountParameters(*e2e, "pts_bbox_head.planning_head.plan_branch"), 0);
}

TEST(MambaBEV, EndToEndPresetKeepsTheDetectionsAndAddsForecastsAndPlans) {
  const ModelConfig c = Preset("small-e2e");
  torch::manual_seed(12);
  MambaBEV detection_only(Preset("small"));
  torch::manual_seed(12);
  MambaBEV model(c);
  detection_only->eval();
  model->eval();
  torch::NoGradGuard no_grad;
  const BatchInput in = RandomBatch(c, 2, 13);
  const BatchOutput ref = detection_only->forward(in);
  const BatchOutput out = model->forward(in);
  const int64_t a = c.motion_agents(), m = c.motion_modes, t = c.future_steps;
  ASSERT_EQ(out.agent_query_index.sizes(), (std::vector<int64_t>{2, a}));
  ASSERT_EQ(out.motion_positions.sizes(), (std::vector<int64_t>{2, a, m, t, 2}));
  ASSERT_EQ(out.motion_logits.sizes(), (std::vector<int64_t>{2, a, m}));
  ASSERT_EQ(out.plan.sizes(), (std::vector<int64_t>{2, kDrivingCommands, t, 2}));
  for (int64_t s = 0; s < 2; ++s) {
    SCOPED_TRACE(s);
    const Detections& d = out.detections[static_cast<size_t>(s)];
    // Same seed, same detection weights: the heads change no detection.
    EXPECT_TRUE(torch::equal(d.boxes, ref.detections[static_cast<size_t>(s)].boxes));
    EXPECT_TRUE(torch::equal(d.query_index, ref.detections[static_cast<size_t>(s)].query_index));
    const int64_t k = d.boxes.size(0);
    ASSERT_GT(k, 0);
    ASSERT_EQ(d.forecasts.sizes(), (std::vector<int64_t>{k, m, t, 2}));
    ASSERT_EQ(d.forecast_scores.sizes(), (std::vector<int64_t>{k, m}));
    EXPECT_TRUE(torch::allclose(d.forecast_scores.sum(1), torch::ones({k}), 1e-5, 1e-5));
    EXPECT_TRUE((d.forecast_scores.narrow(1, 0, m - 1) >= d.forecast_scores.narrow(1, 1, m - 1)).all().item<bool>());
    // Detection 0's best mode = its box centre + the raw offsets of its agent's likeliest mode.
    const int64_t query = d.query_index[0].item<int64_t>();
    const int64_t slot = (out.agent_query_index[s] == query).nonzero()[0][0].item<int64_t>();
    const int64_t best = out.motion_logits[s][slot].argmax().item<int64_t>();
    const torch::Tensor expected = out.motion_positions[s][slot][best] + d.boxes[0].narrow(0, 0, 2);
    EXPECT_TRUE(torch::allclose(d.forecasts[0][0], expected, 1e-5, 1e-5));
  }
}

TEST(MambaBEV, SkippingTheEndToEndHeadsLeavesTheDetectionOutputsAndNothingElse) {
  const ModelConfig c = Preset("small-e2e");
  torch::manual_seed(19);
  MambaBEV model(c);
  model->eval();
  torch::NoGradGuard no_grad;
  const BatchInput in = RandomBatch(c, 2, 20);
  const BatchOutput run = model->forward(in, EndToEndHeads::kRun);
  const BatchOutput skip = model->forward(in, EndToEndHeads::kSkip);
  EXPECT_TRUE(torch::equal(skip.bev, run.bev));
  EXPECT_TRUE(torch::equal(skip.cls_logits, run.cls_logits));
  EXPECT_TRUE(torch::equal(skip.box_codes, run.box_codes));
  EXPECT_TRUE(torch::equal(skip.query_features, run.query_features));
  EXPECT_TRUE(run.agent_query_index.defined() && run.motion_positions.defined() &&
              run.motion_logits.defined() && run.plan.defined());
  EXPECT_EQ(run.detections.size(), 2u);
  EXPECT_FALSE(skip.agent_query_index.defined());
  EXPECT_FALSE(skip.motion_positions.defined());
  EXPECT_FALSE(skip.motion_logits.defined());
  EXPECT_FALSE(skip.plan.defined());
  EXPECT_TRUE(skip.detections.empty());
}

TEST(MambaBEV, EndToEndHeadWeightsSaveAndLoadWithTheRest) {
  const ModelConfig c = Preset("small-e2e");
  torch::manual_seed(14);
  MambaBEV saved(c);
  torch::manual_seed(15);
  MambaBEV loaded(c);
  const std::string path = testing::TempDir() + "/e2e_weights.safetensors";
  SaveModule(*saved, path);
  ASSERT_TRUE(LoadModule(*loaded, path).ok());
  saved->eval();
  loaded->eval();
  torch::NoGradGuard no_grad;
  const BatchInput in = RandomBatch(c, 1, 16);
  const BatchOutput a = saved->forward(in), b = loaded->forward(in);
  EXPECT_TRUE(torch::equal(a.plan, b.plan));
  EXPECT_TRUE(torch::equal(a.detections[0].forecasts, b.detections[0].forecasts));
  // A detection-only checkpoint lacks exactly the heads' tensors.
  const std::string detection_path = testing::TempDir() + "/detection_weights.safetensors";
  SaveModule(*MambaBEV(Preset("small")), detection_path);
  const LoadReport report = LoadModule(*loaded, detection_path);
  EXPECT_FALSE(report.ok());
  ASSERT_FALSE(report.missing.empty());
  for (const std::string& name : report.missing)
    EXPECT_TRUE(name.rfind("pts_bbox_head.motion_head.", 0) == 0 ||
                name.rfind("pts_bbox_head.planning_head.", 0) == 0)
        << name;
  EXPECT_TRUE(report.unexpected.empty());
}

TEST(MambaBEV, EndToEndHeadsTrain) {
  const ModelConfig c = Preset("small-e2e");
  torch::manual_seed(17);
  MambaBEV model(c);
  model->train();
  const BatchOutput out = model->forward(RandomBatch(c, 1, 18));
  (out.plan.abs().mean() + out.motion_positions.abs().mean() + out.motion_logits.mean()).backward();
  for (const auto& key : {"pts_bbox_head.motion_head.traj_branch.4.weight",
                          "pts_bbox_head.motion_head.score_branch.2.weight",
                          "pts_bbox_head.motion_head.bev_attention.value_proj.weight",
                          "pts_bbox_head.planning_head.plan_branch.2.weight",
                          "pts_bbox_head.planning_head.ego_state_mlp.0.weight",
                          "pts_bbox_head.transformer.decoder.layers.1.attentions.1.value_proj.weight"}) {
    const torch::Tensor g = model->named_parameters()[key].grad();
    ASSERT_TRUE(g.defined()) << key;
    EXPECT_GT(g.abs().sum().item<float>(), 0.0f) << key;
  }
}

}  // namespace
}  // namespace mambabev
