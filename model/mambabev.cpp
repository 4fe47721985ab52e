#include "model/mambabev.h"

#include "model/encoder/bev_encoder.h"
#include "model/encoder/bev_geometry.h"
#include "model/grid_frame.h"
#include "model/head/agents.h"
#include "model/head/box_decoder.h"
#include "model/head/detr_decoder.h"
#include "model/head/motion_head.h"
#include "model/head/planning_head.h"
#include "model/head/prediction_branches.h"

namespace mambabev {

namespace {

constexpr int64_t kCanBusDims = 18;

// BEVFormer's can_bus_mlp: 0 Linear(18, C/2), 1 ReLU, 2 Linear(C/2, C), 3 ReLU, norm LayerNorm(C).
torch::nn::Sequential MakeCanBusMlp(int64_t c) {
  torch::nn::Sequential mlp;
  mlp->push_back("0", torch::nn::Linear(kCanBusDims, c / 2));
  mlp->push_back("1", torch::nn::ReLU());
  mlp->push_back("2", torch::nn::Linear(c / 2, c));
  mlp->push_back("3", torch::nn::ReLU());
  mlp->push_back("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({c})));
  return mlp;
}

// Decodes one sample's detections from its agents and attaches each detection's forecasts:
// absolute positions (agent centre + offsets), modes sorted by descending probability.
Detections DecodeAgentDetections(const BatchOutput& out, int64_t sample, const DecodeOptions& options) {
  const int64_t last = out.cls_logits.size(0) - 1;
  const torch::Tensor index = out.agent_query_index[sample];  // [A]
  const auto at_agents = [&](const torch::Tensor& per_query) {
    return per_query.index_select(0, index).to(torch::kFloat32);
  };
  Detections d = DecodeDetections(at_agents(out.cls_logits[last][sample]),
                                  at_agents(out.box_codes[last][sample]), options);
  const torch::Tensor slot = d.query_index;  // agent slots, before mapping back to queries
  d.query_index = index.index_select(0, slot);
  if (!out.motion_positions.defined()) return d;
  const torch::Tensor probs = out.motion_logits[sample].index_select(0, slot).to(torch::kFloat32).softmax(-1);
  const torch::Tensor order = probs.argsort(-1, /*descending=*/true);  // [K, M]
  d.forecast_scores = probs.gather(1, order);
  const torch::Tensor offsets = out.motion_positions[sample].index_select(0, slot).to(torch::kFloat32);
  const auto& shape = offsets.sizes();  // [K, M, T, 2]
  const torch::Tensor sorted =
      offsets.gather(1, order.view({shape[0], shape[1], 1, 1}).expand(shape));
  d.forecasts = sorted + d.boxes.narrow(1, 0, 2).view({shape[0], 1, 1, 2});
  return d;
}

}  // namespace

class PerceptionTransformerImpl : public torch::nn::Module {
 public:
  PerceptionTransformerImpl(const ModelConfig& config, int64_t levels) {
    const int64_t c = config.embed_dims;
    level_embeds = register_parameter("level_embeds", torch::randn({levels, c}));
    cams_embeds = register_parameter("cams_embeds", torch::randn({config.num_cameras, c}));
    reference_points = register_module("reference_points", torch::nn::Linear(c, 3));
    can_bus_mlp = register_module("can_bus_mlp", MakeCanBusMlp(c));
    encoder = register_module("encoder", BevEncoder(config, levels));
    decoder = register_module("decoder", DetrDecoder(config));
    torch::NoGradGuard no_grad;
    torch::nn::init::xavier_uniform_(reference_points->weight);
    reference_points->bias.zero_();
  }

  torch::Tensor level_embeds, cams_embeds;
  torch::nn::Linear reference_points{nullptr};
  torch::nn::Sequential can_bus_mlp{nullptr};
  BevEncoder encoder{nullptr};
  DetrDecoder decoder{nullptr};
};

class DetectionHeadImpl : public torch::nn::Module {
 public:
  DetectionHeadImpl(const ModelConfig& config, int64_t levels) : config_(config) {
    const int64_t c = config.embed_dims;
    bev_embedding = register_module("bev_embedding",
                                    torch::nn::Embedding(config.bev_h * config.bev_w, c));
    query_embedding = register_module("query_embedding", torch::nn::Embedding(config.num_queries, 2 * c));
    auto positional = register_module("positional_encoding", std::make_shared<torch::nn::Module>());
    row_embed = positional->register_module("row_embed", torch::nn::Embedding(config.bev_h, c / 2));
    col_embed = positional->register_module("col_embed", torch::nn::Embedding(config.bev_w, c / 2));
    transformer = register_module("transformer",
                                  std::make_shared<PerceptionTransformerImpl>(config, levels));
    cls_branches = register_module("cls_branches", MakeClsBranches(config));
    reg_branches = register_module("reg_branches", MakeRegBranches(config));
    {
      torch::NoGradGuard no_grad;
      torch::nn::init::uniform_(row_embed->weight);
      torch::nn::init::uniform_(col_embed->weight);
    }
    // Last, so that the detection weights drawn from a seed do not depend on these switches.
    if (config.motion_head) motion_head = register_module("motion_head", MotionHead(config));
    if (config.planning_head) planning_head = register_module("planning_head", PlanningHead(config));
  }

  // BEVFormer's LearnedPositionalEncoding flattened to query order: [HW, C] with
  // pos[iy * W + ix] = cat(col_embed[ix], row_embed[iy]).
  torch::Tensor BevPositions() {
    const int64_t h = config_.bev_h, w = config_.bev_w;
    const torch::Tensor x = col_embed->weight.unsqueeze(0).expand({h, w, -1});
    const torch::Tensor y = row_embed->weight.unsqueeze(1).expand({h, w, -1});
    return torch::cat({x, y}, -1).reshape({h * w, -1});
  }

  // The BEV encoder alone: [B, bev_h * bev_w, embed_dims].
  torch::Tensor EncodeBev(const torch::Tensor& features, const LevelShapes& shapes,
                          const BatchInput& input);
  BatchOutput forward(const torch::Tensor& features, const LevelShapes& shapes,
                      const BatchInput& input, EndToEndHeads heads);

  torch::nn::Embedding bev_embedding{nullptr}, query_embedding{nullptr};
  torch::nn::Embedding row_embed{nullptr}, col_embed{nullptr};
  std::shared_ptr<PerceptionTransformerImpl> transformer;
  torch::nn::ModuleList cls_branches{nullptr}, reg_branches{nullptr};
  MotionHead motion_head{nullptr};      // registered only with config.motion_head
  PlanningHead planning_head{nullptr};  // registered only with config.planning_head

 private:
  // Runs the motion and planning heads on the top-scoring agents (no-op when both are off).
  void RunEndToEndHeads(const BatchInput& input, BatchOutput& out);
  std::vector<Detections> Decode(const BatchOutput& out) const;

  ModelConfig config_;
};

void DetectionHeadImpl::RunEndToEndHeads(const BatchInput& input, BatchOutput& out) {
  if (!config_.motion_head && !config_.planning_head) return;
  const int64_t last = out.cls_logits.size(0) - 1;
  const Agents agents = SelectAgents(out.cls_logits[last], out.box_codes[last], out.query_features,
                                     config_.motion_agents());
  out.agent_query_index = agents.query_index;
  if (motion_head) {
    MotionOutput motion = motion_head->forward(agents, out.bev);
    out.motion_positions = motion.positions;
    out.motion_logits = motion.mode_logits;
  }
  if (planning_head) out.plan = planning_head->forward(agents, out.bev, input.can_bus);
}

std::vector<Detections> DetectionHeadImpl::Decode(const BatchOutput& out) const {
  const DecodeOptions options = DecodeOptions::FromConfig(config_);
  const int64_t last = out.cls_logits.size(0) - 1;
  if (!out.agent_query_index.defined()) {
    return DecodeDetectionsBatch(out.cls_logits[last].to(torch::kFloat32),
                                 out.box_codes[last].to(torch::kFloat32), options);
  }
  std::vector<Detections> per_sample;
  for (int64_t s = 0; s < out.cls_logits.size(1); ++s)
    per_sample.push_back(DecodeAgentDetections(out, s, options));
  return per_sample;
}

torch::Tensor DetectionHeadImpl::EncodeBev(const torch::Tensor& features, const LevelShapes& shapes,
                                           const BatchInput& input) {
  const int64_t b = features.size(0);
  const auto dtype = features.scalar_type();
  const torch::Tensor can = transformer->can_bus_mlp->forward(input.can_bus.to(dtype));  // [B, C]
  const torch::Tensor bev_query = bev_embedding->weight.unsqueeze(0) + can.unsqueeze(1);
  EncoderContext context;
  context.bev_pos = BevPositions().unsqueeze(0).expand({b, -1, -1});
  context.features = features;
  context.shapes = shapes;
  SetPreviousBev(context, bev_query, input.prev_bev, input.has_prev, input.cur_to_prev, config_);
  return transformer->encoder(bev_query, context, input.ego2img);
}

BatchOutput DetectionHeadImpl::forward(const torch::Tensor& features, const LevelShapes& shapes,
                                       const BatchInput& input, EndToEndHeads heads) {
  const int64_t b = features.size(0), c = config_.embed_dims;
  const torch::Tensor bev = EncodeBev(features, shapes, input);

  // Decoder: query_embedding = [positional | content].
  const auto halves = query_embedding->weight.split(c, 1);
  const torch::Tensor query_pos = halves[0].unsqueeze(0).expand({b, -1, -1});
  const torch::Tensor query = halves[1].unsqueeze(0).expand({b, -1, -1});
  const torch::Tensor reference = transformer->reference_points(query_pos).sigmoid();
  const DecoderOutput decoded = transformer->decoder(query, query_pos, bev, config_.bev_h,
                                                     config_.bev_w, reference, reg_branches);

  BatchOutput out;
  out.bev = bev;
  out.cls_logits = ApplyBranchPerLayer(cls_branches, decoded.hidden_states);
  out.box_codes = BoxCodesFromBranch(decoded.reg_outputs, decoded.references, config_.pc_range);
  out.query_features = decoded.hidden_states[decoded.hidden_states.size(0) - 1];
  if (heads == EndToEndHeads::kSkip) return out;
  RunEndToEndHeads(input, out);
  if (!is_training()) out.detections = Decode(out);
  return out;
}

MambaBEVImpl::MambaBEVImpl(const ModelConfig& config) : config_(config) {
  config_.Validate();
  img_backbone_ = register_module("img_backbone", ResNet(config_).ptr());
  img_neck_ = register_module("img_neck", FPN(config_).ptr());
  head_ = register_module("pts_bbox_head",
                          std::make_shared<DetectionHeadImpl>(config_, config_.fpn_levels));
}

MambaBEVImpl::ImageFeatures MambaBEVImpl::EncodeImages(const BatchInput& input) {
  const int64_t b = input.images.size(0), cams = input.images.size(1);
  TORCH_CHECK(cams == config_.num_cameras, "images: expected ", config_.num_cameras,
              " cameras, got ", cams);
  TORCH_CHECK(input.images.size(3) == config_.image_height && input.images.size(4) == config_.image_width,
              "images: expected ", config_.image_height, "x", config_.image_width, ", got ",
              input.images.size(3), "x", input.images.size(4));
  const std::vector<torch::Tensor> levels =
      img_neck_->forward(img_backbone_->forward(input.images.flatten(0, 1)));
  // Each level [B*Ncam, C, h, w] -> [B, Ncam, h*w, C] + camera and level embeddings.
  const auto& transformer = head_->transformer;
  std::vector<torch::Tensor> flat;
  ImageFeatures features;
  for (size_t l = 0; l < levels.size(); ++l) {
    const torch::Tensor& f = levels[l];
    features.shapes.emplace_back(f.size(2), f.size(3));
    torch::Tensor x = f.flatten(2).transpose(1, 2).reshape({b, cams, -1, f.size(1)});
    x = x + transformer->cams_embeds.view({1, cams, 1, -1}).to(x.scalar_type()) +
        transformer->level_embeds[static_cast<int64_t>(l)].view({1, 1, 1, -1}).to(x.scalar_type());
    flat.push_back(x);
  }
  features.flat = torch::cat(flat, 2);
  return features;
}

BatchOutput MambaBEVImpl::forward(const BatchInput& input, EndToEndHeads heads) {
  const ImageFeatures features = EncodeImages(input);
  BatchOutput out = head_->forward(features.flat, features.shapes, InGridFrame(input, config_), heads);
  if (config_.bev_frame == BevFrame::kLidar) {
    for (Detections& d : out.detections) d = DetectionsToEgo(d, config_);
    if (out.plan.defined()) out.plan = GroundPointsToEgo(out.plan, config_);
  }
  return out;
}

torch::Tensor MambaBEVImpl::EncodeBev(const BatchInput& input) {
  const ImageFeatures features = EncodeImages(input);
  return head_->EncodeBev(features.flat, features.shapes, InGridFrame(input, config_));
}

void MambaBEVImpl::PrepareForInference() { img_backbone_->PrepareForInference(); }

BatchInput ZeroBatchInput(const ModelConfig& config, int64_t batch, const torch::Device& device) {
  const auto f32 = torch::TensorOptions().dtype(torch::kFloat32).device(device);
  BatchInput in;
  in.images = torch::zeros({batch, config.num_cameras, 3, config.image_height, config.image_width}, f32);
  in.ego2img = torch::eye(4, f32).expand({batch, config.num_cameras, 4, 4}).clone();
  in.can_bus = torch::zeros({batch, 18}, f32);
  in.cur_to_prev = torch::eye(4, f32).expand({batch, 4, 4}).clone();
  in.prev_bev = torch::zeros({batch, config.bev_h * config.bev_w, config.embed_dims}, f32);
  in.has_prev = torch::zeros({batch}, torch::TensorOptions().dtype(torch::kBool).device(device));
  return in;
}

}  // namespace mambabev
