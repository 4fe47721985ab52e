#include "model/head/planning_head.h"

#include "model/head/motion_head.h"

namespace mambabev {

namespace nn = torch::nn;

PlanningHeadImpl::PlanningHeadImpl(const ModelConfig& config) : config_(config) {
  const int64_t c = config.embed_dims;
  ego_query = register_module("ego_query", nn::Embedding(1, c));
  ego_state_mlp = register_module("ego_state_mlp", MakeMlp(kEgoStateDims, c, c, 1));
  agent_pos_mlp = register_module("agent_pos_mlp", MakeBevPositionMlp(c));
  agent_attention = register_module(
      "agent_attention",
      nn::MultiheadAttention(nn::MultiheadAttentionOptions(c, config.decoder_heads).dropout(config.dropout)));
  bev_attention = register_module(
      "bev_attention",
      CustomMSDeformableAttention(c, config.decoder_heads, config.decoder_points, config.dropout));
  norms = register_module("norms", nn::ModuleList(nn::LayerNorm(nn::LayerNormOptions({c})),
                                                  nn::LayerNorm(nn::LayerNormOptions({c}))));
  plan_branch = register_module("plan_branch",
                                MakeMlp(2 * c, c, kDrivingCommands * config.future_steps * 2, 1));
  dropout = register_module("dropout", nn::Dropout(config.dropout));
}

torch::Tensor PlanningHeadImpl::forward(const Agents& agents, const torch::Tensor& bev,
                                        const torch::Tensor& can_bus) {
  const int64_t b = agents.features.size(0), t = config_.future_steps;
  const auto dtype = agents.features.scalar_type();
  const torch::Tensor state =
      ego_state_mlp->forward(can_bus.narrow(1, kEgoStateOffset, kEgoStateDims).to(dtype));  // [B, C]
  torch::Tensor ego = (ego_query->weight.to(dtype) + state).unsqueeze(1);                  // [B, 1, C]

  // LibTorch's MultiheadAttention is sequence-first: [L, B, C].
  const torch::Tensor agent_xy = NormalisedBevXy(agents.centres.to(dtype), config_.pc_range);
  const torch::Tensor key = (agents.features + agent_pos_mlp->forward(agent_xy)).transpose(0, 1);
  const torch::Tensor attended = std::get<0>(agent_attention->forward(
      ego.transpose(0, 1), key, agents.features.transpose(0, 1), /*key_padding_mask=*/{},
      /*need_weights=*/false));
  ego = norms[0]->as<nn::LayerNorm>()->forward(ego + dropout->forward(attended.transpose(0, 1)));

  const torch::Tensor origin = NormalisedBevXy(torch::zeros({b, 1, 2}, ego.options()), config_.pc_range);
  ego = bev_attention->forward(ego, torch::zeros_like(ego), bev, config_.bev_h, config_.bev_w, origin);
  ego = norms[1]->as<nn::LayerNorm>()->forward(ego).squeeze(1);  // [B, C]

  return plan_branch->forward(torch::cat({ego, state}, -1)).view({b, kDrivingCommands, t, 2}).cumsum(2);
}

}  // namespace mambabev
