#include "train/training_optimizer.h"

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"

namespace mambabev {
namespace {

constexpr char kBackbonePrefix[] = "img_backbone.";

// The key LibTorch's AdamW files a parameter's state under.
std::string StateKey(const torch::Tensor& parameter) {
  return c10::guts::to_string(parameter.unsafeGetTensorImpl());
}

std::string Shape(const torch::Tensor& t) {
  std::string s = "[";
  for (int64_t d = 0; d < t.dim(); ++d) absl::StrAppend(&s, d ? ", " : "", t.size(d));
  return s + "]";
}

}  // namespace

std::string OptimizerOptions::Problem() const {
  if (!(lr > 0.0)) return absl::StrCat("lr must be positive; was ", lr);
  if (!(weight_decay >= 0.0)) return absl::StrCat("weight_decay must be >= 0; was ", weight_decay);
  if (!(backbone_lr_mult >= 0.0))
    return absl::StrCat("backbone_lr_mult must be >= 0; was ", backbone_lr_mult);
  return "";
}

TrainingOptimizer::TrainingOptimizer(torch::nn::Module& module, const OptimizerOptions& options)
    : options_(options) {
  std::vector<torch::Tensor> backbone, rest;
  for (const auto& item : module.named_parameters(/*recurse=*/true)) {
    if (!item.value().requires_grad()) continue;
    params_.emplace_back(item.key(), item.value());
    (absl::StartsWith(item.key(), kBackbonePrefix) ? backbone : rest).push_back(item.value());
  }
  const auto group_options = [&] {
    return std::make_unique<torch::optim::AdamWOptions>(
        torch::optim::AdamWOptions(options.lr).weight_decay(options.weight_decay));
  };
  std::vector<torch::optim::OptimizerParamGroup> groups;
  groups.emplace_back(rest, group_options());
  group_lr_mult_.push_back(1.0);
  if (!backbone.empty()) {
    groups.emplace_back(backbone, group_options());
    group_lr_mult_.push_back(options.backbone_lr_mult);
  }
  adamw_ = std::make_unique<torch::optim::AdamW>(
      std::move(groups), torch::optim::AdamWOptions(options.lr).weight_decay(options.weight_decay));
  SetLearningRate(options.lr);
}

void TrainingOptimizer::SetLearningRate(double lr) {
  auto& groups = adamw_->param_groups();
  for (size_t g = 0; g < groups.size(); ++g) groups[g].options().set_lr(lr * group_lr_mult_[g]);
}

double TrainingOptimizer::ClipGradients() {
  std::vector<torch::Tensor> tensors;
  tensors.reserve(params_.size());
  for (const auto& [name, p] : params_) tensors.push_back(p);
  if (options_.max_grad_norm > 0.0) {
    return torch::nn::utils::clip_grad_norm_(tensors, options_.max_grad_norm, 2.0);
  }
  return torch::nn::utils::clip_grad_norm_(tensors, std::numeric_limits<double>::infinity(), 2.0);
}

std::map<std::string, torch::Tensor> TrainingOptimizer::StateTensors() const {
  std::map<std::string, torch::Tensor> out;
  const auto& state = adamw_->state();
  for (const auto& [name, p] : params_) {
    const auto it = state.find(StateKey(p));
    if (it == state.end()) continue;
    const auto& s = static_cast<const torch::optim::AdamWParamState&>(*it->second);
    out["step/" + name] = torch::tensor({s.step()}, torch::kInt64);
    out["exp_avg/" + name] = s.exp_avg().detach().cpu().clone();
    out["exp_avg_sq/" + name] = s.exp_avg_sq().detach().cpu().clone();
  }
  return out;
}

absl::Status TrainingOptimizer::LoadStateTensors(const std::map<std::string, torch::Tensor>& tensors) {
  // Check everything first so that a failed load changes nothing.
  for (const auto& [name, p] : params_) {
    if (tensors.count("step/" + name) == 0) continue;  // never stepped
    for (const char* kind : {"exp_avg/", "exp_avg_sq/"}) {
      const auto it = tensors.find(kind + name);
      if (it == tensors.end())
        return absl::InvalidArgumentError(absl::StrCat("optimizer state: ", kind, name, " missing"));
      if (!it->second.sizes().equals(p.sizes()))
        return absl::InvalidArgumentError(absl::StrCat("optimizer state: ", kind, name, ": expected ",
                                                       Shape(p), ", got ", Shape(it->second)));
    }
  }
  auto& state = adamw_->state();
  state.clear();
  for (const auto& [name, p] : params_) {
    const auto step = tensors.find("step/" + name);
    if (step == tensors.end()) continue;
    auto s = std::make_unique<torch::optim::AdamWParamState>();
    s->step(step->second.item<int64_t>());
    s->exp_avg(tensors.at("exp_avg/" + name).to(p.device(), p.scalar_type()).clone());
    s->exp_avg_sq(tensors.at("exp_avg_sq/" + name).to(p.device(), p.scalar_type()).clone());
    state[StateKey(p)] = std::move(s);
  }
  return absl::OkStatus();
}

}  // namespace mambabev
