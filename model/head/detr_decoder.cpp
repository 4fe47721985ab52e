#include "model/head/detr_decoder.h"

#include <vector>

#include "model/attention/ms_deform_attn.h"
#include "model/head/prediction_branches.h"

namespace mambabev {

namespace nn = torch::nn;

namespace {

constexpr double kPi = 3.14159265358979323846;

void XavierLinear(const nn::Linear& linear) {
  nn::init::xavier_uniform_(linear->weight);
  nn::init::zeros_(linear->bias);
}

void CheckShape(const char* name, const torch::Tensor& t, std::vector<int64_t> expected) {
  TORCH_CHECK(t.sizes() == c10::IntArrayRef(expected), name, " must have shape ",
              c10::IntArrayRef(expected), "; has ", t.sizes());
}

}  // namespace

// ---- CustomMSDeformableAttention -----------------------------------------------------------

CustomMSDeformableAttentionImpl::CustomMSDeformableAttentionImpl(int64_t embed_dims,
                                                                 int64_t num_heads,
                                                                 int64_t num_points,
                                                                 double dropout_p)
    : embed_dims_(embed_dims), num_heads_(num_heads), num_points_(num_points) {
  TORCH_CHECK(embed_dims % num_heads == 0, "embed_dims (", embed_dims,
              ") must be a multiple of num_heads (", num_heads, ")");
  const int64_t samples = num_heads * kLevels * num_points;
  sampling_offsets = register_module("sampling_offsets", nn::Linear(embed_dims, samples * 2));
  attention_weights = register_module("attention_weights", nn::Linear(embed_dims, samples));
  value_proj = register_module("value_proj", nn::Linear(embed_dims, embed_dims));
  output_proj = register_module("output_proj", nn::Linear(embed_dims, embed_dims));
  dropout = register_module("dropout", nn::Dropout(dropout_p));
  ResetParameters();
}

void CustomMSDeformableAttentionImpl::ResetParameters() {
  torch::NoGradGuard no_grad;
  nn::init::zeros_(sampling_offsets->weight);
  const torch::Tensor thetas =
      torch::arange(num_heads_, torch::kFloat32) * (2.0 * kPi / static_cast<double>(num_heads_));
  torch::Tensor grid = torch::stack({thetas.cos(), thetas.sin()}, -1);  // [heads, 2]
  grid = grid / std::get<0>(grid.abs().max(-1, /*keepdim=*/true));
  grid = grid.view({num_heads_, 1, 1, 2}).repeat({1, kLevels, num_points_, 1});
  grid = grid * torch::arange(1, num_points_ + 1, torch::kFloat32).view({1, 1, num_points_, 1});
  sampling_offsets->bias.copy_(grid.flatten());
  nn::init::zeros_(attention_weights->weight);
  nn::init::zeros_(attention_weights->bias);
  XavierLinear(value_proj);
  XavierLinear(output_proj);
}

torch::Tensor CustomMSDeformableAttentionImpl::forward(const torch::Tensor& query,
                                                       const torch::Tensor& query_pos,
                                                       const torch::Tensor& bev, int64_t bev_h,
                                                       int64_t bev_w,
                                                       const torch::Tensor& reference_xy) {
  const int64_t batch = query.size(0);
  const int64_t queries = query.size(1);
  CheckShape("query_pos", query_pos, {batch, queries, embed_dims_});
  CheckShape("bev", bev, {batch, bev_h * bev_w, embed_dims_});
  CheckShape("reference_xy", reference_xy, {batch, queries, 2});

  const torch::Tensor q = query + query_pos;
  const torch::Tensor value =
      value_proj->forward(bev).view({batch, bev_h * bev_w, num_heads_, embed_dims_ / num_heads_});
  const torch::Tensor offsets = sampling_offsets->forward(q).view(
      {batch, queries, num_heads_, kLevels, num_points_, 2});
  const torch::Tensor weights = attention_weights->forward(q)
                                    .view({batch, queries, num_heads_, kLevels * num_points_})
                                    .softmax(-1)
                                    .view({batch, queries, num_heads_, kLevels, num_points_});
  // Offsets are in cells of the map; locations are normalised (x by width, y by height).
  const torch::Tensor cells =
      torch::tensor({static_cast<double>(bev_w), static_cast<double>(bev_h)}, q.options());
  const torch::Tensor locations = reference_xy.view({batch, queries, 1, 1, 1, 2}) + offsets / cells;
  const torch::Tensor sampled =
      MultiScaleDeformableSample(value, {{bev_h, bev_w}}, locations, weights);
  return query + dropout->forward(output_proj->forward(sampled));
}

// ---- Query interaction ---------------------------------------------------------------------

QuerySelfAttentionImpl::QuerySelfAttentionImpl(int64_t embed_dims, int64_t num_heads,
                                               double dropout_p) {
  attn = register_module(
      "attn", nn::MultiheadAttention(
                  nn::MultiheadAttentionOptions(embed_dims, num_heads).dropout(dropout_p)));
  dropout = register_module("dropout", nn::Dropout(dropout_p));
  torch::NoGradGuard no_grad;
  nn::init::xavier_uniform_(attn->out_proj->weight);
}

torch::Tensor QuerySelfAttentionImpl::forward(const torch::Tensor& query,
                                              const torch::Tensor& query_pos) {
  // LibTorch's MultiheadAttention is sequence-first: [Q, B, C].
  const torch::Tensor qk = (query + query_pos).transpose(0, 1);
  const torch::Tensor v = query.transpose(0, 1);
  const torch::Tensor out = std::get<0>(attn->forward(qk, qk, v, /*key_padding_mask=*/{},
                                                      /*need_weights=*/false));
  return query + dropout->forward(out.transpose(0, 1));
}

QueryMambaImpl::QueryMambaImpl(int64_t embed_dims, const Mamba2Config& config, double dropout_p) {
  mamba = register_module("mamba", Mamba2(embed_dims, config));
  dropout = register_module("dropout", nn::Dropout(dropout_p));
}

torch::Tensor QueryMambaImpl::forward(const torch::Tensor& query, const torch::Tensor& query_pos) {
  return query + dropout->forward(mamba->forward(query + query_pos));
}

// ---- layer, decoder -----------------------------------------------------------------------------

DecoderLayerImpl::DecoderLayerImpl(const ModelConfig& config) {
  const int64_t c = config.embed_dims;
  if (config.query_interaction == QueryInteraction::kMamba) {
    query_mamba = QueryMamba(c, config.mamba, config.dropout);
    attentions->push_back(query_mamba);
  } else {
    self_attn = QuerySelfAttention(c, config.decoder_heads, config.dropout);
    attentions->push_back(self_attn);
  }
  cross_attn = CustomMSDeformableAttention(c, config.decoder_heads, config.decoder_points,
                                           config.dropout);
  attentions->push_back(cross_attn);
  ffn = FeedForward(c, config.ffn_dims, config.dropout, /*xavier_init=*/true);
  ffns->push_back(ffn);
  for (int i = 0; i < 3; ++i) norms->push_back(nn::LayerNorm(nn::LayerNormOptions({c})));
  register_module("attentions", attentions);
  register_module("ffns", ffns);
  register_module("norms", norms);
}

torch::Tensor DecoderLayerImpl::forward(const torch::Tensor& query, const torch::Tensor& query_pos,
                                        const torch::Tensor& bev, int64_t bev_h, int64_t bev_w,
                                        const torch::Tensor& reference_xy) {
  const auto norm = [this](size_t i, const torch::Tensor& x) {
    return norms->ptr<nn::LayerNormImpl>(i)->forward(x);
  };
  torch::Tensor x = self_attn ? self_attn->forward(query, query_pos)
                              : query_mamba->forward(query, query_pos);
  x = norm(0, x);
  x = norm(1, cross_attn->forward(x, query_pos, bev, bev_h, bev_w, reference_xy));
  return norm(2, ffn->forward(x));
}

DetrDecoderImpl::DetrDecoderImpl(const ModelConfig& config) {
  for (int64_t l = 0; l < config.decoder_layers; ++l) layers->push_back(DecoderLayer(config));
  register_module("layers", layers);
}

DecoderOutput DetrDecoderImpl::forward(const torch::Tensor& query, const torch::Tensor& query_pos,
                                       const torch::Tensor& bev, int64_t bev_h, int64_t bev_w,
                                       const torch::Tensor& reference_points,
                                       const nn::ModuleList& reg_branches) {
  TORCH_CHECK(query.dim() == 3, "query must be [B, Q, C]; has shape ", query.sizes());
  CheckShape("reference_points", reference_points, {query.size(0), query.size(1), 3});
  TORCH_CHECK(static_cast<int64_t>(reg_branches->size()) == num_layers(), "reg_branches has ",
              reg_branches->size(), " branches; the decoder has ", num_layers(), " layers");
  std::vector<torch::Tensor> hidden, references, reg_outputs;
  torch::Tensor output = query;
  torch::Tensor reference = reference_points;
  for (size_t l = 0; l < layers->size(); ++l) {
    references.push_back(reference);
    output = layers->ptr<DecoderLayerImpl>(l)->forward(output, query_pos, bev, bev_h, bev_w,
                                                        reference.narrow(-1, 0, 2));
    const torch::Tensor tmp = ApplyBranch(reg_branches, l, output);
    hidden.push_back(output);
    reg_outputs.push_back(tmp);
    if (l + 1 < layers->size()) reference = RefineReference(tmp, reference).detach();
  }
  return DecoderOutput{torch::stack(hidden), torch::stack(references), torch::stack(reg_outputs)};
}

}  // namespace mambabev
