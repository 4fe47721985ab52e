#include "model/head/motion_head.h"

namespace mambabev {

namespace nn = torch::nn;

nn::Sequential MakeMlp(int64_t in_dims, int64_t embed_dims, int64_t out_dims, int hidden) {
  nn::Sequential mlp;
  int64_t width = in_dims;
  for (int i = 0; i < hidden; ++i) {
    mlp->push_back(nn::Linear(width, embed_dims));
    mlp->push_back(nn::ReLU());
    width = embed_dims;
  }
  mlp->push_back(nn::Linear(width, out_dims));
  return mlp;
}

nn::Sequential MakeBevPositionMlp(int64_t embed_dims) { return MakeMlp(2, embed_dims, embed_dims, 1); }

nn::Sequential MakeFfn(int64_t embed_dims, int64_t ffn_dims, double dropout) {
  return nn::Sequential(nn::Linear(embed_dims, ffn_dims), nn::ReLU(), nn::Dropout(dropout),
                        nn::Linear(ffn_dims, embed_dims));
}

MotionHeadImpl::MotionHeadImpl(const ModelConfig& config) : config_(config) {
  const int64_t c = config.embed_dims;
  mode_embedding = register_module("mode_embedding", nn::Embedding(config.motion_modes, c));
  pos_mlp = register_module("pos_mlp", MakeBevPositionMlp(c));
  agent_interaction = register_module(
      "agent_interaction", QuerySelfAttention(c, config.decoder_heads, config.dropout));
  bev_attention = register_module(
      "bev_attention",
      CustomMSDeformableAttention(c, config.decoder_heads, config.decoder_points, config.dropout));
  ffn = register_module("ffn", MakeFfn(c, config.ffn_dims, config.dropout));
  norms = register_module("norms", nn::ModuleList(nn::LayerNorm(nn::LayerNormOptions({c})),
                                                  nn::LayerNorm(nn::LayerNormOptions({c})),
                                                  nn::LayerNorm(nn::LayerNormOptions({c}))));
  traj_branch = register_module("traj_branch", MakeMlp(c, c, 2 * config.future_steps, 2));
  score_branch = register_module("score_branch", MakeMlp(c, c, 1, 1));
}

MotionOutput MotionHeadImpl::forward(const Agents& agents, const torch::Tensor& bev) {
  const int64_t b = agents.features.size(0), a = agents.features.size(1);
  const int64_t m = config_.motion_modes, c = config_.embed_dims, t = config_.future_steps;
  const auto dtype = agents.features.scalar_type();
  const torch::Tensor xy = NormalisedBevXy(agents.centres.to(dtype), config_.pc_range);  // [B, A, 2]
  const torch::Tensor pos = pos_mlp->forward(xy).unsqueeze(2).expand({b, a, m, c});

  // [B, A, M, C] mode queries; agents interact within each mode: [B * M, A, C].
  torch::Tensor x = agents.features.unsqueeze(2) + mode_embedding->weight.to(dtype).view({1, 1, m, c});
  const auto by_mode = [&](const torch::Tensor& y) {
    return y.permute({0, 2, 1, 3}).reshape({b * m, a, c});
  };
  x = agent_interaction->forward(by_mode(x), by_mode(pos));
  x = norms[0]->as<nn::LayerNorm>()->forward(x);
  x = x.view({b, m, a, c}).permute({0, 2, 1, 3}).reshape({b, a * m, c});  // back to agent-major

  const torch::Tensor flat_pos = pos.reshape({b, a * m, c});
  const torch::Tensor ref = xy.unsqueeze(2).expand({b, a, m, 2}).reshape({b, a * m, 2});
  x = bev_attention->forward(x, flat_pos, bev, config_.bev_h, config_.bev_w, ref);
  x = norms[1]->as<nn::LayerNorm>()->forward(x);
  x = norms[2]->as<nn::LayerNorm>()->forward(x + ffn->forward(x));

  MotionOutput out;
  out.positions = traj_branch->forward(x).view({b, a, m, t, 2}).cumsum(3);
  out.mode_logits = score_branch->forward(x).view({b, a, m});
  return out;
}

}  // namespace mambabev
