#include "model/encoder/bev_encoder.h"

namespace mambabev {

void SetPreviousBev(EncoderContext& context, const torch::Tensor& bev_query,
                    const torch::Tensor& prev_bev, const torch::Tensor& has_prev,
                    const torch::Tensor& cur_to_prev, const ModelConfig& config) {
  const int64_t b = bev_query.size(0);
  const bool any_history =
      prev_bev.defined() && has_prev.defined() && has_prev.any().item<bool>();
  context.has_prev =
      any_history ? has_prev.to(torch::kBool)
                  : torch::zeros({b}, torch::TensorOptions().dtype(torch::kBool).device(bev_query.device()));
  context.aligned_prev = torch::zeros_like(bev_query);
  const bool bevformer = config.alignment == PrevBevAlignment::kBevFormer;
  if (any_history && config.temporal_fusion) {
    const torch::Tensor prev = prev_bev.to(bev_query.scalar_type());
    context.aligned_prev = bevformer ? RotatePreviousBev(prev, YawChangeDegrees(cur_to_prev), config)
                                     : AlignPreviousBev(prev, cur_to_prev, config);
  }
  if (!config.temporal_fusion || config.temporal_module != TemporalModule::kSelfAttention) return;
  torch::Tensor reference = BevReferencePoints(config, bev_query.device()).unsqueeze(0).expand({b, -1, -1});
  if (any_history && bevformer) {
    // BEVFormer shifts without history too, by the motion it has zeroed then: no shift.
    const torch::Tensor shift =
        BevFormerShift(cur_to_prev, config) * context.has_prev.unsqueeze(-1).to(torch::kFloat32);
    reference = reference + shift.unsqueeze(1);
  }
  context.tsa_reference = reference;
}

EncoderLayerImpl::EncoderLayerImpl(const ModelConfig& config, int64_t levels)
    : sca_query_pos_(config.sca_query_pos) {
  const int64_t c = config.embed_dims;
  auto attentions = register_module("attentions", std::make_shared<torch::nn::Module>());
  auto norms = register_module("norms", std::make_shared<torch::nn::Module>());
  auto layer_norm = [c] { return torch::nn::LayerNorm(torch::nn::LayerNormOptions({c})); };
  if (config.temporal_fusion) {
    if (config.temporal_module == TemporalModule::kMamba) {
      temporal = attentions->register_module("0", TemporalMamba(config));
    } else {
      temporal_self_attention = attentions->register_module("0", TemporalSelfAttention(config));
    }
    norm_temporal = norms->register_module("0", layer_norm());
  }
  spatial = attentions->register_module("1", SpatialCrossAttention(config, levels));
  norm_spatial = norms->register_module("1", layer_norm());
  norm_ffn = norms->register_module("2", layer_norm());
  ffns->push_back(FeedForward(c, config.ffn_dims, config.dropout, /*xavier_init=*/false));
  register_module("ffns", ffns);
}

torch::Tensor EncoderLayerImpl::forward(const torch::Tensor& query, const EncoderContext& context) {
  torch::Tensor x = query;
  if (temporal) {
    x = norm_temporal(temporal(x, context.bev_pos, context.aligned_prev, context.has_prev));
  }
  if (temporal_self_attention) {
    // BEVFormer's queue: [aligned previous map, encoder input] with history, else [x, x].
    const torch::Tensor with_prev = context.has_prev.view({-1, 1, 1});
    const torch::Tensor previous = torch::where(with_prev, context.aligned_prev, x);
    const torch::Tensor current = torch::where(with_prev, context.bev_query, x);
    x = norm_temporal(temporal_self_attention(x, context.bev_pos, previous, current, context.tsa_reference));
  }
  const torch::Tensor sca_pos = sca_query_pos_ ? context.bev_pos : torch::Tensor();
  x = norm_spatial(spatial(x, sca_pos, context.features, context.shapes, context.projection));
  return norm_ffn(ffns[0]->as<FeedForwardImpl>()->forward(x));
}

BevEncoderImpl::BevEncoderImpl(const ModelConfig& config, int64_t levels) : config_(config) {
  for (int64_t i = 0; i < config.encoder_layers; ++i) layers->push_back(EncoderLayer(config, levels));
  register_module("layers", layers);
}

torch::Tensor BevEncoderImpl::forward(const torch::Tensor& bev_query, EncoderContext context,
                                      const torch::Tensor& ego2img) {
  const torch::Tensor anchors = PillarAnchors(config_, bev_query.device());
  context.projection = ProjectPillars(anchors, ego2img.to(torch::kFloat32), config_.image_height,
                                      config_.image_width);
  context.projection.uv = context.projection.uv.to(bev_query.scalar_type());
  context.bev_query = bev_query;
  torch::Tensor x = bev_query;
  for (const auto& layer : *layers) x = layer->as<EncoderLayerImpl>()->forward(x, context);
  return x;
}

}  // namespace mambabev
