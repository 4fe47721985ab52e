#include "model/mamba2/mamba2.h"

#include <gtest/gtest.h>

#include <string>
#include <tuple>
#include <utility>
#include <vector>

namespace mambabev {
namespace {

struct ScanInputs {
  torch::Tensor x, dt, A, Bm, Cm, D;
};

// x [b, l, h, p], dt > 0 [b, l, h], A in [-4, -0.5], Bm/Cm [b, l, g, n], D around 1.
ScanInputs RandomScanInputs(int64_t b, int64_t l, int64_t h, int64_t p, int64_t g, int64_t n) {
  ScanInputs in;
  in.x = torch::randn({b, l, h, p});
  in.dt = torch::softplus(torch::randn({b, l, h}) - 1.0);
  in.A = -torch::empty({h}).uniform_(0.5, 4.0);
  in.Bm = torch::randn({b, l, g, n});
  in.Cm = torch::randn({b, l, g, n});
  in.D = 1.0 + 0.1 * torch::randn({h});
  return in;
}

// max |actual - expected| / max |expected|.
double MaxRelDiff(const torch::Tensor& actual, const torch::Tensor& expected) {
  const double scale = expected.abs().max().item<double>();
  return (actual - expected).abs().max().item<double>() / std::max(scale, 1e-12);
}

class ScanPathTest : public ::testing::TestWithParam<std::tuple<int64_t, int64_t>> {};

TEST_P(ScanPathTest, FusedAndChunkedMatchSequential) {
  const auto [length, groups] = GetParam();
  torch::manual_seed(7 + length);
  const ScanInputs in = RandomScanInputs(2, length, 4, 16, groups, 32);
  const torch::Tensor ref = SsdScanSequential(in.x, in.dt, in.A, in.Bm, in.Cm, in.D);
  ASSERT_EQ(ref.sizes(), in.x.sizes());
  const torch::Tensor chunked = SsdScanChunked(in.x, in.dt, in.A, in.Bm, in.Cm, in.D, 64);
  const torch::Tensor fused = SsdScanFused(in.x, in.dt, in.A, in.Bm, in.Cm, in.D);
  EXPECT_LT(MaxRelDiff(chunked, ref), 1e-4) << "L=" << length << " G=" << groups;
  EXPECT_LT(MaxRelDiff(fused, ref), 1e-5) << "L=" << length << " G=" << groups;
}

INSTANTIATE_TEST_SUITE_P(Lengths, ScanPathTest,
                         ::testing::Combine(::testing::Values(1, 7, 64, 100, 300),
                                            ::testing::Values(1, 2)));

TEST(SsdScanTest, SequentialFollowsTheRecurrenceByHand) {
  // One head, headdim 1, d_state 1: S_t = exp(dt A) S_{t-1} + dt x B; y = S C + D x.
  const torch::Tensor x = torch::tensor({1.0f, 2.0f}).view({1, 2, 1, 1});
  const torch::Tensor dt = torch::tensor({0.5f, 0.25f}).view({1, 2, 1});
  const torch::Tensor A = torch::tensor({-2.0f});
  const torch::Tensor Bm = torch::tensor({3.0f, -1.0f}).view({1, 2, 1, 1});
  const torch::Tensor Cm = torch::tensor({2.0f, 4.0f}).view({1, 2, 1, 1});
  const torch::Tensor D = torch::tensor({0.5f});
  const float s1 = 0.5f * 1.0f * 3.0f;
  const float s2 = std::exp(-0.5f) * s1 + 0.25f * 2.0f * -1.0f;
  const torch::Tensor y = SsdScanSequential(x, dt, A, Bm, Cm, D).flatten();
  EXPECT_NEAR(y[0].item<float>(), s1 * 2.0f + 0.5f, 1e-6);
  EXPECT_NEAR(y[1].item<float>(), s2 * 4.0f + 1.0f, 1e-6);
  for (const torch::Tensor& fast : {SsdScanFused(x, dt, A, Bm, Cm, D).flatten(),
                                    SsdScanChunked(x, dt, A, Bm, Cm, D, 1).flatten()}) {
    EXPECT_NEAR(fast[0].item<float>(), y[0].item<float>(), 1e-6);
    EXPECT_NEAR(fast[1].item<float>(), y[1].item<float>(), 1e-6);
  }
}

// The gradients of sum(y * weight) for the six inputs, through `scan`.
template <typename Scan>
std::vector<torch::Tensor> ScanGradients(const ScanInputs& base, const torch::Tensor& weight,
                                         Scan scan) {
  std::vector<torch::Tensor> leaves = {base.x, base.dt, base.A, base.Bm, base.Cm, base.D};
  for (auto& t : leaves) t = t.detach().clone().requires_grad_(true);
  (scan(leaves[0], leaves[1], leaves[2], leaves[3], leaves[4], leaves[5]) * weight)
      .sum()
      .backward();
  std::vector<torch::Tensor> out;
  for (auto& t : leaves) out.push_back(t.grad());
  return out;
}

void ExpectGradientsMatchSequential(int64_t length, int64_t groups, bool fused, double tol) {
  torch::manual_seed(3 + length);
  const ScanInputs base = RandomScanInputs(2, length, 4, 8, groups, 16);
  const torch::Tensor weight = torch::randn({2, length, 4, 8});
  const auto ref = ScanGradients(base, weight, [](auto... t) { return SsdScanSequential(t...); });
  const auto got = ScanGradients(base, weight, [fused](auto... t) {
    return fused ? SsdScanFused(t...) : SsdScanChunked(t..., 16);
  });
  const char* names[] = {"x", "dt", "A", "Bm", "Cm", "D"};
  for (size_t i = 0; i < ref.size(); ++i) {
    ASSERT_TRUE(got[i].defined()) << names[i];
    ASSERT_EQ(got[i].sizes(), ref[i].sizes()) << names[i];
    EXPECT_LT(MaxRelDiff(got[i], ref[i]), tol)
        << "gradient of " << names[i] << " L=" << length << " G=" << groups;
  }
}

TEST(SsdScanTest, ChunkedGradientsMatchSequential) {
  ExpectGradientsMatchSequential(37, 2, /*fused=*/false, 1e-4);
}

TEST(SsdScanTest, FusedGradientsMatchSequential) {
  // 1: a single step; 37: one partial checkpoint block; 64: exactly one; 150: three, the last
  // partial. Two groups: the heads sharing B and C sum their gradients.
  for (int64_t length : {1, 37, 64, 150}) {
    for (int64_t groups : {1, 2}) ExpectGradientsMatchSequential(length, groups, true, 1e-4);
  }
}

TEST(SsdScanTest, FusedConvertsDtypeAndKeepsItsGradientsDtype) {
  torch::manual_seed(5);
  const ScanInputs in = RandomScanInputs(1, 20, 2, 8, 1, 8);
  const torch::Tensor ref = SsdScanSequential(in.x, in.dt, in.A, in.Bm, in.Cm, in.D);
  const torch::Tensor y64 =
      SsdScanFused(in.x.to(torch::kDouble), in.dt, in.A, in.Bm, in.Cm, in.D);
  EXPECT_EQ(y64.scalar_type(), torch::kDouble);
  EXPECT_LT(MaxRelDiff(y64.to(torch::kFloat), ref), 1e-5);

  const torch::Tensor x = in.x.to(torch::kDouble).requires_grad_(true);
  const torch::Tensor y = SsdScanFused(x, in.dt, in.A, in.Bm, in.Cm, in.D);
  ASSERT_TRUE(y.requires_grad());
  EXPECT_LT(MaxRelDiff(y.detach().to(torch::kFloat), ref), 1e-5);
  y.sum().backward();
  EXPECT_EQ(x.grad().scalar_type(), torch::kDouble);
  const torch::Tensor dispatched =
      SsdScan(ScanPath::kSequential, x, in.dt, in.A, in.Bm, in.Cm, in.D, 8);
  EXPECT_TRUE(dispatched.requires_grad());
}

// bfloat16 inputs over a long sequence whose state only grows: decay ~1 (A = -1e-3, dt = 0.05)
// and positive x, B and C, so after t steps the state is ~t times each step's input. A state held
// in bfloat16 (8 significant bits) stops absorbing inputs once it is ~2^8 of them: by L = 2048
// its output is off by most of its value (the sequential scan computing in its input dtype: 0.71
// of the largest output; the chunked one, 16-step chunks: 0.11). Accumulating in float32, every
// scan is within the rounding of its bfloat16 output, 2^-8 of the largest value (0.0027 here).
TEST(SsdScanTest, BFloat16InputsAccumulateTheStateInFloat32) {
  torch::manual_seed(31);
  constexpr int64_t kLength = 2048, kHeads = 2, kHeaddim = 8, kState = 8;
  const auto bf16 = [](const torch::Tensor& t) { return t.to(torch::kBFloat16); };
  const torch::Tensor x = bf16(torch::empty({1, kLength, kHeads, kHeaddim}).uniform_(0.5, 1.0));
  const torch::Tensor dt = bf16(torch::full({1, kLength, kHeads}, 0.05));
  const torch::Tensor A = bf16(torch::full({kHeads}, -1e-3));
  const torch::Tensor Bm = bf16(torch::empty({1, kLength, 1, kState}).uniform_(0.5, 1.0));
  const torch::Tensor Cm = bf16(torch::empty({1, kLength, 1, kState}).uniform_(0.5, 1.0));
  const torch::Tensor D = bf16(torch::ones({kHeads}));
  const auto f32 = [](const torch::Tensor& t) { return t.to(torch::kFloat); };
  // The same bfloat16 values, scanned in float32: the inputs' rounding is not the scan's error.
  const torch::Tensor ref = SsdScanSequential(f32(x), f32(dt), f32(A), f32(Bm), f32(Cm), f32(D));
  const std::pair<const char*, torch::Tensor> scans[] = {
      {"sequential", SsdScanSequential(x, dt, A, Bm, Cm, D)},
      {"chunked", SsdScanChunked(x, dt, A, Bm, Cm, D, 16)},
      {"fused", SsdScanFused(x, dt, A, Bm, Cm, D)}};
  for (const auto& [name, y] : scans) {
    EXPECT_EQ(y.scalar_type(), torch::kBFloat16) << name;
    EXPECT_LT(MaxRelDiff(f32(y), ref), 1.0 / 256) << name;
  }
}

// The device decision needs no GPU: "auto" runs the fused kernel on the CPU and the chunked scan
// on CUDA; "fused" is refused off the CPU (and the kernel itself refuses other devices' tensors);
// the sequential reference trains through the chunked scan.
TEST(SsdScanTest, EachScanPathResolvesToAKernelForTheDevice) {
  constexpr c10::DeviceType kCpu = c10::DeviceType::CPU, kCuda = c10::DeviceType::CUDA;
  for (bool differentiable : {false, true}) {
    EXPECT_EQ(ResolveScanKernel(ScanPath::kAuto, kCpu, differentiable), ScanKernel::kFused);
    EXPECT_EQ(ResolveScanKernel(ScanPath::kAuto, kCuda, differentiable), ScanKernel::kChunked);
    EXPECT_EQ(ResolveScanKernel(ScanPath::kFused, kCpu, differentiable), ScanKernel::kFused);
    EXPECT_EQ(ResolveScanKernel(ScanPath::kChunked, kCpu, differentiable), ScanKernel::kChunked);
    EXPECT_EQ(ResolveScanKernel(ScanPath::kChunked, kCuda, differentiable), ScanKernel::kChunked);
  }
  EXPECT_EQ(ResolveScanKernel(ScanPath::kSequential, kCuda, false), ScanKernel::kSequential);
  EXPECT_EQ(ResolveScanKernel(ScanPath::kSequential, kCpu, true), ScanKernel::kChunked);
  try {
    ResolveScanKernel(ScanPath::kFused, kCuda, false);
    FAIL() << "fused resolved on CUDA";
  } catch (const ConfigError& e) {
    EXPECT_EQ(std::string(e.what()),
              "mamba.scan: \"fused\" is a CPU kernel and cannot run on cuda; \"auto\" runs it on a "
              "CPU and the chunked scan elsewhere");
  }
  const ScanInputs in = RandomScanInputs(1, 5, 2, 4, 1, 4);
  const auto meta = [](const torch::Tensor& t) { return t.to(torch::kMeta); };
  try {
    SsdScanFused(meta(in.x), meta(in.dt), meta(in.A), meta(in.Bm), meta(in.Cm), meta(in.D));
    FAIL() << "the fused kernel took tensors on the meta device";
  } catch (const c10::Error& e) {
    EXPECT_NE(std::string(e.what()).find("the fused scan is a CPU kernel; the inputs are on meta"),
              std::string::npos)
        << e.what();
  }
}

TEST(SsdScanTest, RejectsMisshapenInputsNamingThem) {
  const ScanInputs in = RandomScanInputs(1, 5, 4, 8, 2, 8);
  try {
    SsdScanFused(in.x, in.dt.narrow(1, 0, 4), in.A, in.Bm, in.Cm, in.D);
    FAIL() << "expected an error for dt";
  } catch (const c10::Error& e) {
    EXPECT_NE(std::string(e.what()).find("dt must be [B, L, H] = [1, 5, 4]"), std::string::npos)
        << e.what();
  }
  const torch::Tensor b3 = torch::randn({1, 5, 3, 8});
  EXPECT_THROW(SsdScanChunked(in.x, in.dt, in.A, b3, b3, in.D, 8), c10::Error);
}

TEST(GatedRmsNormTest, InferenceLoopMatchesTheTensorExpression) {
  torch::manual_seed(29);
  GatedRmsNorm norm(37);  // not a multiple of the loop's lane count
  torch::NoGradGuard no_grad;
  norm->weight.uniform_(0.5, 2.0);
  const torch::Tensor y = torch::randn({3, 5, 37}), z = torch::randn({3, 5, 37});
  const torch::Tensor gated = y * torch::silu(z);
  const torch::Tensor expected =
      gated * torch::rsqrt(gated.square().mean(-1, true) + 1e-5) * norm->weight;
  EXPECT_LT(MaxRelDiff(norm(y, z), expected), 1e-5);
  // The strided (non-contiguous) inputs the block passes take the same path.
  const torch::Tensor wide = torch::randn({3, 5, 74});
  const torch::Tensor z_view = wide.narrow(-1, 0, 37);
  const torch::Tensor g2 = y * torch::silu(z_view);
  EXPECT_LT(MaxRelDiff(norm(y, z_view),
                       g2 * torch::rsqrt(g2.square().mean(-1, true) + 1e-5) * norm->weight),
            1e-5);
}

TEST(GatedRmsNormTest, NormalisesTheGatedInput) {
  GatedRmsNorm norm(2);
  // silu(10) is the same factor on both entries, so it cancels in the normalisation.
  const torch::Tensor out = norm(torch::tensor({{1.0f, 2.0f}}), torch::tensor({{10.0f, 10.0f}}));
  EXPECT_NEAR(out[0][0].item<float>(), 1.0 / std::sqrt(2.5), 1e-5);
  EXPECT_NEAR(out[0][1].item<float>(), 2.0 / std::sqrt(2.5), 1e-5);
  // A zero gate: silu(0) = 0, and eps keeps the result finite (zero).
  const torch::Tensor zero = norm(torch::tensor({{1.0f, 2.0f}}), torch::zeros({1, 2}));
  EXPECT_EQ(zero.abs().max().item<float>(), 0.0f);
}

Mamba2Config SmallChunks(ScanPath path) {
  Mamba2Config c;
  c.chunk_size = 8;
  c.scan = path;
  return c;
}

TEST(Mamba2Test, ParameterNamesAndShapesFollowStateSpacesMamba2) {
  Mamba2 block(256, Mamba2Config{});
  EXPECT_EQ(block->d_inner(), 512);
  EXPECT_EQ(block->nheads(), 8);
  const std::map<std::string, std::vector<int64_t>> expected = {{"in_proj.weight", {1288, 256}},
                                                                {"conv1d.weight", {768, 1, 4}},
                                                                {"conv1d.bias", {768}},
                                                                {"dt_bias", {8}},
                                                                {"A_log", {8}},
                                                                {"D", {8}},
                                                                {"norm.weight", {512}},
                                                                {"out_proj.weight", {256, 512}}};
  const auto params = block->named_parameters();
  EXPECT_EQ(params.size(), expected.size());
  for (const auto& [name, shape] : expected) {
    ASSERT_TRUE(params.contains(name)) << name;
    EXPECT_EQ(params[name].sizes(), torch::IntArrayRef(shape)) << name;
  }
}

TEST(Mamba2Test, SsmInitialisationRanges) {
  torch::manual_seed(11);
  Mamba2 block(512, Mamba2Config{});  // 16 heads
  const torch::Tensor dt = torch::softplus(block->dt_bias.detach().to(torch::kDouble));
  EXPECT_GE(dt.min().item<double>(), 1e-4 * (1 - 1e-6));
  EXPECT_LE(dt.max().item<double>(), 0.1 * (1 + 1e-6));
  const torch::Tensor A = -torch::exp(block->A_log.detach());
  EXPECT_GE(A.min().item<float>(), -16.0f * (1 + 1e-6f));
  EXPECT_LE(A.max().item<float>(), -1.0f);
  EXPECT_TRUE(torch::equal(block->D.detach(), torch::ones({16})));
  EXPECT_TRUE(torch::equal(block->norm->weight.detach(), torch::ones({1024})));
}

TEST(Mamba2Test, RejectsHeaddimThatDoesNotDivideDInner) {
  Mamba2Config c;
  c.headdim = 48;
  try {
    Mamba2 block(256, c);
    FAIL() << "expected ConfigError";
  } catch (const ConfigError& e) {
    EXPECT_EQ(std::string(e.what()),
              "Mamba2Config.headdim must divide d_inner = expand * d_model (512); was 48");
  }
}

TEST(Mamba2Test, ScanPathsAgreeOnTheWholeBlock) {
  torch::manual_seed(13);
  Mamba2 block(256, SmallChunks(ScanPath::kSequential));
  block->eval();
  torch::NoGradGuard no_grad;
  const torch::Tensor x = torch::randn({2, 21, 256});
  const torch::Tensor ref = block(x);
  ASSERT_EQ(ref.sizes(), x.sizes());
  for (ScanPath path : {ScanPath::kChunked, ScanPath::kFused, ScanPath::kAuto}) {
    Mamba2 other(256, SmallChunks(path));
    for (const auto& p : block->named_parameters())
      other->named_parameters()[p.key()].copy_(p.value());
    EXPECT_LT(MaxRelDiff(other(x), ref), 1e-4) << "path " << static_cast<int>(path);
  }
}

TEST(Mamba2Test, InferenceLoopsMatchTheAutogradPath) {
  // No grad: raw conv loop + fused scan. Grad on: torch conv1d + the fused scan's autograd node.
  torch::manual_seed(23);
  Mamba2 block(128, SmallChunks(ScanPath::kFused));
  const torch::Tensor x = torch::randn({2, 19, 128});
  const torch::Tensor with_grad = block(x);
  ASSERT_TRUE(with_grad.requires_grad());
  torch::NoGradGuard no_grad;
  EXPECT_LT(MaxRelDiff(block(x), with_grad.detach()), 1e-4);
}

TEST(Mamba2Test, BlockIsCausal) {
  torch::manual_seed(17);
  for (ScanPath path : {ScanPath::kFused, ScanPath::kChunked}) {
    Mamba2 block(256, SmallChunks(path));
    torch::NoGradGuard no_grad;
    const int64_t k = 11;
    const torch::Tensor x = torch::randn({1, 20, 256});
    torch::Tensor changed = x.clone();
    changed.narrow(1, k, 20 - k).copy_(torch::randn({1, 20 - k, 256}));
    const torch::Tensor y = block(x), y_changed = block(changed);
    EXPECT_LT((y - y_changed).narrow(1, 0, k).abs().max().item<float>(), 1e-6)
        << "path " << static_cast<int>(path);
    EXPECT_GT((y - y_changed).narrow(1, k, 1).abs().max().item<float>(), 1e-3)
        << "path " << static_cast<int>(path);
  }
}

TEST(Mamba2Test, TrainsThroughTheFusedPath) {
  torch::manual_seed(19);
  Mamba2 block(64, SmallChunks(ScanPath::kFused));
  const torch::Tensor x = torch::randn({1, 12, 64});
  block(x).square().sum().backward();
  for (const auto& p : block->named_parameters()) {
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
    EXPECT_GT(p.value().grad().abs().sum().item<float>(), 0.0f) << p.key();
  }
}

}  // namespace
}  // namespace mambabev
