// The learning-rate schedule of BEVFormer's lr_config (projects/configs/bevformer/
// bevformer_tiny.py: policy CosineAnnealing, warmup linear, warmup_iters 500, warmup_ratio 1/3,
// min_lr_ratio 1e-3), as mmcv's CosineAnnealingLrUpdaterHook computes it, stepped per iteration:
//   regular(i) = min_lr + (base_lr - min_lr) * (1 + cos(pi * i / total_iters)) / 2,
//                min_lr = base_lr * min_lr_ratio
//   lr(i)      = regular(i) * (1 - (1 - i / warmup_iters) * (1 - warmup_ratio))  for i < warmup_iters
//              = regular(i)                                                      otherwise
// BEVFormer's runner is epoch-based, so its cosine moves once per epoch; here it moves every
// iteration (mmcv's by_epoch=False). Iterations count from 0. Threading: pure functions.
#pragma once

#include <cstdint>
#include <string>

namespace mambabev {

struct LrScheduleOptions {
  double base_lr = 2e-4;
  int64_t warmup_iters = 500;      // 0: no warm-up
  double warmup_ratio = 1.0 / 3.0;  // lr(0) = regular(0) * warmup_ratio
  double min_lr_ratio = 1e-3;
  int64_t total_iters = 1;          // the iteration at which the cosine reaches min_lr

  // "" when valid, else the first problem ("total_iters must be positive; was 0").
  std::string Problem() const;
};

double LearningRateAt(const LrScheduleOptions& options, int64_t iteration);

}  // namespace mambabev
