#include "train/lr_schedule.h"

#include <cmath>

namespace mambabev {

std::string LrScheduleOptions::Problem() const {
  if (!(base_lr > 0.0)) return "base_lr must be positive; was " + std::to_string(base_lr);
  if (warmup_iters < 0) return "warmup_iters must be >= 0; was " + std::to_string(warmup_iters);
  if (!(warmup_ratio > 0.0 && warmup_ratio <= 1.0))
    return "warmup_ratio must be in (0, 1]; was " + std::to_string(warmup_ratio);
  if (!(min_lr_ratio >= 0.0 && min_lr_ratio <= 1.0))
    return "min_lr_ratio must be in [0, 1]; was " + std::to_string(min_lr_ratio);
  if (total_iters <= 0) return "total_iters must be positive; was " + std::to_string(total_iters);
  return "";
}

double LearningRateAt(const LrScheduleOptions& options, int64_t iteration) {
  const double min_lr = options.base_lr * options.min_lr_ratio;
  const double progress = static_cast<double>(iteration) / static_cast<double>(options.total_iters);
  const double regular =
      min_lr + (options.base_lr - min_lr) * (1.0 + std::cos(M_PI * progress)) / 2.0;
  if (iteration >= options.warmup_iters) return regular;
  const double k = (1.0 - static_cast<double>(iteration) / static_cast<double>(options.warmup_iters)) *
                   (1.0 - options.warmup_ratio);
  return regular * (1.0 - k);
}

}  // namespace mambabev
