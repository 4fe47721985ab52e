#include "model/core/weights.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "base/sha256.h"

namespace mambabev {
namespace {

std::string TempPath(const std::string& name) {
  return (std::filesystem::path(testing::TempDir()) / ("weights_test_" + name)).string();
}

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "in: " << (text)

// Parameters fc.weight [4, 3], fc.bias [4], bn.weight, bn.bias [4], scale [2]; buffers
// bn.running_mean, bn.running_var [4], bn.num_batches_tracked [] (int64), steps [1] (int64).
struct NetImpl : torch::nn::Module {
  NetImpl() {
    fc = register_module("fc", torch::nn::Linear(3, 4));
    bn = register_module("bn", torch::nn::BatchNorm1d(4));
    scale = register_parameter("scale", torch::ones({2}));
    steps = register_buffer("steps", torch::zeros({1}, torch::kLong));
  }
  torch::nn::Linear fc{nullptr};
  torch::nn::BatchNorm1d bn{nullptr};
  torch::Tensor scale, steps;
};
TORCH_MODULE(Net);

// A net whose every tensor differs from a default-constructed one.
Net Randomised(int seed) {
  torch::manual_seed(seed);
  Net net;
  torch::NoGradGuard no_grad;
  for (auto& [name, t] : NamedTensors(*net)) {
    if (t.is_floating_point()) {
      t.copy_(torch::randn(t.sizes()));
    } else {
      t.fill_(seed);
    }
  }
  return net;
}

std::map<std::string, torch::Tensor> Snapshot(const torch::nn::Module& m) {
  std::map<std::string, torch::Tensor> s;
  for (auto& [name, t] : NamedTensors(m)) s.emplace(name, t.clone());
  return s;
}

void ExpectEqualTensors(const std::map<std::string, torch::Tensor>& a,
                        const std::map<std::string, torch::Tensor>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (const auto& [name, t] : a) {
    ASSERT_EQ(b.count(name), 1u) << name;
    EXPECT_TRUE(torch::equal(t, b.at(name))) << name;
  }
}

TEST(WeightsTest, SaveThenLoadRestoresEveryTensor) {
  const std::string path = TempPath("roundtrip.safetensors");
  Net source = Randomised(3);
  SaveModule(*source, path, {{"preset", "test"}});
  std::map<std::string, std::string> metadata;
  const auto file = ReadSafetensors(path, &metadata);
  EXPECT_EQ(file.size(), 9u);
  EXPECT_EQ(file.count("bn.num_batches_tracked"), 1u);
  EXPECT_EQ(metadata.at("preset"), "test");

  Net target;
  const LoadReport report = LoadModule(*target, path);
  EXPECT_TRUE(report.ok()) << report.ToString();
  EXPECT_EQ(report.loaded.size(), 9u);
  EXPECT_EQ(report.source, path);
  ExpectEqualTensors(Snapshot(*target), Snapshot(*source));
  EXPECT_EQ(report.ToString(),
            path +
                ": 9 loaded (0 converted), 0 missing, 0 unexpected, 0 shape mismatches, "
                "0 dtype mismatches");
}

TEST(WeightsTest, StrictLoadReportsEveryProblemByNameAndCopiesNothing) {
  auto tensors = Snapshot(*Randomised(5));
  tensors.erase("fc.bias");
  tensors["scale"] = torch::zeros({3});
  tensors["fc.weight"] = tensors["fc.weight"].to(torch::kHalf);
  tensors["head.extra"] = torch::zeros({1});

  Net target = Randomised(7);
  const auto before = Snapshot(*target);
  const LoadReport report = LoadModule(*target, tensors, {}, "ckpt");
  EXPECT_FALSE(report.ok());
  EXPECT_EQ(report.missing, std::vector<std::string>{"fc.bias"});
  EXPECT_EQ(report.unexpected, std::vector<std::string>{"head.extra"});
  ASSERT_EQ(report.shape_mismatches.size(), 1u);
  EXPECT_EQ(report.shape_mismatches[0].name, "scale");
  EXPECT_EQ(report.shape_mismatches[0].expected, std::vector<int64_t>{2});
  EXPECT_EQ(report.shape_mismatches[0].got, std::vector<int64_t>{3});
  ASSERT_EQ(report.dtype_mismatches.size(), 1u);
  EXPECT_EQ(report.dtype_mismatches[0].name, "fc.weight");
  EXPECT_EQ(report.dtype_mismatches[0].got, torch::kHalf);
  EXPECT_TRUE(report.loaded.empty());

  const std::string text = report.ToString();
  EXPECT_CONTAINS(text,
                  "ckpt: 0 loaded (0 converted), 1 missing, 1 unexpected, 1 shape mismatches");
  EXPECT_CONTAINS(text, "\n  missing: fc.bias");
  EXPECT_CONTAINS(text, "\n  unexpected: head.extra");
  EXPECT_CONTAINS(text, "\n  shape mismatch: scale: expected [2], got [3]");
  EXPECT_CONTAINS(text, "\n  dtype mismatch: fc.weight: expected Float, got Half");
  ExpectEqualTensors(Snapshot(*target), before);  // untouched

  try {
    report.ThrowIfNotOk();
    FAIL() << "no WeightsError";
  } catch (const WeightsError& e) {
    EXPECT_CONTAINS(e.what(), "missing: fc.bias");
  }
}

TEST(WeightsTest, PartialLoadCopiesOnlyMatchingTensors) {
  const auto source = Snapshot(*Randomised(11));
  auto tensors = source;
  tensors.erase("fc.bias");
  tensors["scale"] = torch::zeros({3});

  Net target = Randomised(13);
  const auto before = Snapshot(*target);
  LoadOptions options;
  options.allow_partial = true;
  const LoadReport report = LoadModule(*target, tensors, options);
  EXPECT_FALSE(report.ok());
  EXPECT_EQ(report.missing, std::vector<std::string>{"fc.bias"});
  ASSERT_EQ(report.shape_mismatches.size(), 1u);
  EXPECT_EQ(report.loaded.size(), 7u);
  const auto after = Snapshot(*target);
  EXPECT_TRUE(torch::equal(after.at("fc.weight"), source.at("fc.weight")));
  EXPECT_TRUE(torch::equal(after.at("bn.running_var"), source.at("bn.running_var")));
  EXPECT_TRUE(torch::equal(after.at("fc.bias"), before.at("fc.bias")));
  EXPECT_TRUE(torch::equal(after.at("scale"), before.at("scale")));
}

TEST(WeightsTest, DtypeConversionOnlyWhenAllowedAndOnlyBetweenFloats) {
  auto tensors = Snapshot(*Randomised(17));
  tensors["fc.weight"] = tensors["fc.weight"].to(torch::kHalf);
  tensors["steps"] = tensors["steps"].to(torch::kInt);

  LoadOptions options;
  options.allow_dtype_conversion = true;
  Net target;
  LoadReport report = LoadModule(*target, tensors, options);
  ASSERT_EQ(report.dtype_mismatches.size(), 1u);
  EXPECT_EQ(report.dtype_mismatches[0].name, "steps");
  EXPECT_TRUE(report.loaded.empty());

  tensors["steps"] = tensors["steps"].to(torch::kLong);
  report = LoadModule(*target, tensors, options);
  EXPECT_TRUE(report.ok()) << report.ToString();
  EXPECT_EQ(report.converted, std::vector<std::string>{"fc.weight"});
  EXPECT_EQ(target->fc->weight.scalar_type(), torch::kFloat);
  EXPECT_TRUE(torch::equal(target->fc->weight, tensors["fc.weight"].to(torch::kFloat)));
}

TEST(WeightsTest, OptionalNamesMayBeAbsent) {
  auto tensors = Snapshot(*Randomised(19));
  tensors.erase("bn.num_batches_tracked");
  Net target;
  LoadReport report = LoadModule(*target, tensors);
  EXPECT_TRUE(report.ok()) << report.ToString();
  EXPECT_EQ(report.absent_optional, std::vector<std::string>{"bn.num_batches_tracked"});

  LoadOptions strict_names;
  strict_names.optional_names.clear();
  report = LoadModule(*target, tensors, strict_names);
  EXPECT_EQ(report.missing, std::vector<std::string>{"bn.num_batches_tracked"});
}

TEST(WeightsTest, LoadFromBadFileThrowsWithPath) {
  const std::string path = TempPath("missing.safetensors");
  Net target;
  try {
    LoadModule(*target, path);
    FAIL() << "no WeightsError";
  } catch (const WeightsError& e) {
    EXPECT_CONTAINS(e.what(), path);
  }
}

// base/sha256.h (OpenSSL) is tested here, beside FileSha256, its user in model/: the FIPS 180-2
// known answers, one-shot and streamed in pieces that straddle the 64-byte blocks.
TEST(WeightsTest, Sha256KnownVectors) {
  const std::string two_blocks = "abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq";
  const std::string two_blocks_sha =
      "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1";
  EXPECT_EQ(Sha256Hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(Sha256Hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(Sha256Hex(two_blocks), two_blocks_sha);
  EXPECT_EQ(Sha256Hex(std::string_view("a\0b", 3)), Sha256Hex(std::string("a\0b", 3)));  // NUL kept
  EXPECT_NE(Sha256Hex(std::string_view("a\0b", 3)), Sha256Hex("a"));

  for (size_t piece : {1, 3, 55, 56, 63, 64, 65}) {
    Sha256 sha;
    for (size_t at = 0; at < two_blocks.size(); at += piece)
      sha.Update(std::string_view(two_blocks).substr(at, piece));
    EXPECT_EQ(sha.HexDigest(), two_blocks_sha) << "pieces of " << piece;
  }
  Sha256 nothing;
  EXPECT_EQ(nothing.HexDigest(), Sha256Hex(""));
}

TEST(WeightsTest, FileSha256StreamsTheWholeFile) {
  const std::string path = TempPath("million_a.bin");
  {
    std::ofstream out(path, std::ios::binary);
    out << std::string(1000000, 'a');
  }
  EXPECT_EQ(FileSha256(path), "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
  // Longer than FileSha256's 1 MiB read chunk: the stream goes on across reads.
  const std::string long_path = TempPath("chunks.bin");
  const std::string long_bytes = std::string((1 << 20) + 100, 'x') + "tail";
  {
    std::ofstream out(long_path, std::ios::binary);
    out << long_bytes;
  }
  EXPECT_EQ(FileSha256(long_path), Sha256Hex(long_bytes));
  const std::string empty = TempPath("empty.bin");
  { std::ofstream out(empty, std::ios::binary); }
  EXPECT_EQ(FileSha256(empty), Sha256Hex(""));
  EXPECT_THROW(FileSha256(TempPath("nope.bin")), WeightsError);
}

}  // namespace
}  // namespace mambabev
