#include "model/encoder/bev_encoder.h"

namespace mambabev {

EncoderLayerImpl::EncoderLayerImpl(const ModelConfig& config, int64_t levels) {
  const int64_t c = config.embed_dims;
  auto attentions = register_module("attentions", std::make_shared<torch::nn::Module>());
  auto norms = register_module("norms", std::make_shared<torch::nn::Module>());
  auto layer_norm = [c] { return torch::nn::LayerNorm(torch::nn::LayerNormOptions({c})); };
  if (config.temporal_fusion) {
    temporal = attentions->register_module("0", TemporalMamba(config));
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
  x = norm_spatial(spatial(x, context.bev_pos, context.features, context.shapes, context.projection));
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
  torch::Tensor x = bev_query;
  for (const auto& layer : *layers) x = layer->as<EncoderLayerImpl>()->forward(x, context);
  return x;
}

}  // namespace mambabev
