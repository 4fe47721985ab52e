// Seeded pseudo-random numbers for the synthetic scene generator and the trainer.
// std::mt19937_64's raw output is fixed by the C++ standard, but std::uniform_real_distribution
// and friends are not (they differ between standard libraries), so the distributions are
// implemented here: a seed gives the same values everywhere. Not thread-safe (one Rng per thread).
#pragma once

#include <cstdint>
#include <random>
#include <string>
#include <vector>

namespace mambabev {

// SplitMix64's finaliser: a bijective 64-bit mix, for deriving seeds and tokens.
uint64_t SplitMix64(uint64_t x);
// A seed for sub-stream `index` of `seed` (e.g. scene k of a run, object i of a scene).
uint64_t DeriveSeed(uint64_t seed, uint64_t index);
// 32 lowercase hex digits (nuScenes-like token) from two 64-bit values.
std::string HexToken(uint64_t a, uint64_t b);

class Rng {
 public:
  explicit Rng(uint64_t seed) : engine_(seed) {}

  uint64_t NextU64() { return engine_(); }
  // Uniform in [0, 1) with 53 random bits.
  double Uniform01();
  // Uniform in [lo, hi).
  double Uniform(double lo, double hi);
  // Uniform integer in [lo, hi] (inclusive, unbiased). Requires lo <= hi.
  int64_t UniformInt(int64_t lo, int64_t hi);
  bool Bernoulli(double p);
  // An index i with probability weights[i] / sum(weights). Requires a positive sum.
  int Weighted(const std::vector<double>& weights);

 private:
  std::mt19937_64 engine_;
};

}  // namespace mambabev
