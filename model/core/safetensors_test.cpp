#include "model/core/safetensors.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include "model/core/strict_json.h"

namespace mambabev {
namespace {

std::string TempPath(const std::string& name) {
  return (std::filesystem::path(testing::TempDir()) / ("safetensors_test_" + name)).string();
}

std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

std::string LengthPrefix(uint64_t n) {
  std::string b(8, '\0');
  for (int i = 0; i < 8; ++i) b[i] = static_cast<char>((n >> (8 * i)) & 0xff);
  return b;
}

// A file with the given header text (unpadded) and data bytes.
std::string WriteRaw(const std::string& name, const std::string& header, const std::string& data) {
  const std::string path = TempPath(name);
  WriteBytes(path, LengthPrefix(header.size()) + header + data);
  return path;
}

// The WeightsError message of reading `path`; fails the test if the read succeeds.
std::string ReadError(const std::string& path) {
  try {
    ReadSafetensors(path);
  } catch (const WeightsError& e) {
    return e.what();
  }
  ADD_FAILURE() << "read succeeded: " << path;
  return "";
}

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "in: " << (text)

std::map<std::string, torch::Tensor> EveryDtype() {
  std::map<std::string, torch::Tensor> t;
  t["f32"] = torch::tensor({1.5f, -2.25f, 3.0f}).reshape({3, 1});
  t["f16"] = torch::tensor({0.5, -1.0, 65504.0}, torch::kHalf);
  t["bf16"] = torch::tensor({1.0, -3.5}, torch::kBFloat16);
  t["f64"] = torch::tensor({1.0 / 3.0, -1e300}, torch::kDouble);
  t["i64"] = torch::tensor({int64_t{1} << 62, int64_t{-7}}, torch::kLong);
  t["i32"] = torch::tensor({-2147483647, 5}, torch::kInt);
  t["i16"] = torch::tensor({-32768, 12}, torch::kShort);
  t["i8"] = torch::tensor({-128, 127, 0}, torch::kChar);
  t["u8"] = torch::tensor({0, 255, 9}, torch::kByte);
  t["bool"] = torch::tensor({true, false, true});
  t["scalar"] = torch::tensor(42.0f);
  t["empty"] = torch::zeros({0, 3});
  t["transposed"] = torch::arange(6, torch::kFloat).reshape({2, 3}).t();  // not contiguous
  return t;
}

TEST(SafetensorsTest, RoundTripsEveryDtypeAndMetadata) {
  const std::string path = TempPath("roundtrip.safetensors");
  const auto written = EveryDtype();
  WriteSafetensors(path, written, {{"format", "pt"}, {"note", "caf\xc3\xa9 \"q\""}});

  std::map<std::string, std::string> metadata = {{"stale", "x"}};
  const auto read = ReadSafetensors(path, &metadata);
  ASSERT_EQ(read.size(), written.size());
  for (const auto& [name, tensor] : written) {
    SCOPED_TRACE(name);
    ASSERT_EQ(read.count(name), 1u);
    const torch::Tensor& got = read.at(name);
    EXPECT_EQ(got.scalar_type(), tensor.scalar_type());
    EXPECT_EQ(got.sizes(), tensor.sizes());
    EXPECT_TRUE(torch::equal(got, tensor));
  }
  const std::map<std::string, std::string> expected = {{"format", "pt"},
                                                       {"note", "caf\xc3\xa9 \"q\""}};
  EXPECT_EQ(metadata, expected);
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp"));
}

TEST(SafetensorsTest, LayoutFollowsReferenceWriter) {
  const std::string path = TempPath("layout.safetensors");
  WriteSafetensors(path, EveryDtype(), {{"k", "v"}});
  const std::string bytes = ReadBytes(path);
  uint64_t n = 0;
  for (int i = 7; i >= 0; --i) n = (n << 8) | static_cast<unsigned char>(bytes[i]);
  EXPECT_EQ(n % 8, 0u);
  const std::string header_text = bytes.substr(8, n);
  const size_t json_end = header_text.find_last_of('}') + 1;
  EXPECT_EQ(header_text.find_first_not_of(' ', json_end), std::string::npos);  // space padding
  EXPECT_LT(n - json_end, 8u);

  const auto header = ParseStrictJson<nlohmann::ordered_json>(header_text);  // file order
  std::vector<std::string> members;
  for (auto it = header.begin(); it != header.end(); ++it) members.push_back(it.key());
  ASSERT_EQ(members.size(), EveryDtype().size() + 1);
  EXPECT_EQ(members[0], "__metadata__");
  for (size_t i = 2; i < members.size(); ++i) EXPECT_LT(members[i - 1], members[i]);
  EXPECT_EQ(header_text.substr(0, 48), R"({"__metadata__":{"k":"v"},"bf16":{"dtype":"BF16")");

  // Data: descending alignment (I64 before F64 before F32 ... before BOOL), each aligned.
  const auto begin_of = [&](const std::string& name) {
    return header.at(name).at("data_offsets")[0].get<int64_t>();
  };
  EXPECT_EQ(begin_of("i64"), 0);
  EXPECT_EQ(begin_of("f64"), 16);
  EXPECT_LT(begin_of("f64"), begin_of("f32"));
  EXPECT_LT(begin_of("bf16"), begin_of("f16"));  // reference order: BF16 above F16
  EXPECT_LT(begin_of("u8"), begin_of("bool"));
  EXPECT_EQ(begin_of("f32") % 4, 0);
  EXPECT_EQ(begin_of("i16") % 2, 0);
  EXPECT_EQ(header.at("f32").dump(), R"({"dtype":"F32","shape":[3,1],"data_offsets":[32,44]})");
  EXPECT_EQ(header.at("scalar").dump(), R"({"dtype":"F32","shape":[],"data_offsets":[44,48]})");
}

TEST(SafetensorsTest, ReadsAFileAsThePythonWriterLaysItOut) {
  // {"a": F32 [2] = {1, -2}, "b": U8 [] = 7} written by hand, header padded to 8.
  std::string header =
      R"({"__metadata__":{"format":"pt"},"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
      R"("b":{"dtype":"U8","shape":[],"data_offsets":[8,9]}})";
  header.append((8 - header.size() % 8) % 8, ' ');
  const float a[2] = {1.0f, -2.0f};
  std::string data(reinterpret_cast<const char*>(a), 8);
  data += '\x07';
  std::map<std::string, std::string> metadata;
  const auto t = ReadSafetensors(WriteRaw("python.safetensors", header, data), &metadata);
  EXPECT_TRUE(torch::equal(t.at("a"), torch::tensor({1.0f, -2.0f})));
  EXPECT_EQ(t.at("b").dim(), 0);
  EXPECT_EQ(t.at("b").item<uint8_t>(), 7);
  EXPECT_EQ(metadata.at("format"), "pt");
}

TEST(SafetensorsTest, RejectsTruncatedFileNamingTheTensor) {
  const std::string path = TempPath("truncated.safetensors");
  WriteSafetensors(path, {{"big", torch::ones({16})}, {"small", torch::ones({2}, torch::kByte)}});
  const std::string bytes = ReadBytes(path);
  WriteBytes(path, bytes.substr(0, bytes.size() - 1));  // cuts into the last tensor, small
  const std::string error = ReadError(path);
  EXPECT_CONTAINS(error, path);
  EXPECT_CONTAINS(error, "tensor 'small'");
  EXPECT_CONTAINS(error, "extend past the data section");

  WriteBytes(path, bytes.substr(0, 5));
  EXPECT_CONTAINS(ReadError(path), "shorter than the 8-byte header length");
}

TEST(SafetensorsTest, RejectsOverlappingAndGappedOffsets) {
  const std::string data(16, '\0');
  const std::string overlap =
      ReadError(WriteRaw("overlap.safetensors",
                         R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                         R"("b":{"dtype":"F32","shape":[2],"data_offsets":[4,12]}})",
                         data.substr(0, 12)));
  EXPECT_CONTAINS(overlap, "tensor 'b': data_offsets [4, 12] overlap tensor 'a' (ends at 8)");

  const std::string gap = ReadError(
      WriteRaw("gap.safetensors", R"({"a":{"dtype":"I32","shape":[1],"data_offsets":[4,8]}})",
               data.substr(0, 8)));
  EXPECT_CONTAINS(gap, "tensor 'a': data_offsets [4, 8] leave a gap of 4 bytes");

  const std::string trailing = ReadError(
      WriteRaw("trailing.safetensors", R"({"a":{"dtype":"I32","shape":[1],"data_offsets":[0,4]}})",
               data.substr(0, 6)));
  EXPECT_CONTAINS(trailing, "2 bytes after the last tensor");
}

TEST(SafetensorsTest, RejectsBadDtypeAndSizeNamingTheTensor) {
  const std::string data(8, '\0');
  const std::string dtype = ReadError(WriteRaw(
      "dtype.safetensors", R"({"w":{"dtype":"F8_E4M3","shape":[8],"data_offsets":[0,8]}})", data));
  EXPECT_CONTAINS(dtype, "tensor 'w': unsupported dtype 'F8_E4M3'");

  const std::string size = ReadError(
      WriteRaw("size.safetensors",
               R"({"conv.weight":{"dtype":"F32","shape":[2,2],"data_offsets":[0,8]}})", data));
  EXPECT_CONTAINS(
      size, "tensor 'conv.weight': data_offsets [0, 8] hold 8 bytes, but F32 [2, 2] needs 16");

  const std::string negative = ReadError(WriteRaw(
      "negative.safetensors", R"({"n":{"dtype":"U8","shape":[-1],"data_offsets":[0,8]}})", data));
  EXPECT_CONTAINS(negative, "tensor 'n': shape: must not be negative");

  const std::string field = ReadError(
      WriteRaw("field.safetensors",
               R"({"x":{"dtype":"U8","shape":[8],"data_offsets":[0,8],"extra":1}})", data));
  EXPECT_CONTAINS(field, "tensor 'x': unknown field 'extra'");

  const std::string reversed = ReadError(WriteRaw(
      "reversed.safetensors", R"({"r":{"dtype":"U8","shape":[0],"data_offsets":[8,0]}})", data));
  EXPECT_CONTAINS(reversed, "tensor 'r': data_offsets [8, 0] end before they begin");

  const std::string boolean = ReadError(
      WriteRaw("bool.safetensors", R"({"mask":{"dtype":"BOOL","shape":[2],"data_offsets":[0,2]}})",
               std::string("\x01\x05", 2)));
  EXPECT_CONTAINS(boolean, "tensor 'mask': BOOL element 1 is 5");
}

TEST(SafetensorsTest, RejectsBadHeaders) {
  const std::string huge = TempPath("huge.safetensors");
  WriteBytes(huge, LengthPrefix(uint64_t{1} << 40) + "{}");
  EXPECT_CONTAINS(ReadError(huge), "exceeds the limit of 100000000 bytes");

  const std::string beyond = TempPath("beyond.safetensors");
  WriteBytes(beyond, LengthPrefix(64) + "{}");
  EXPECT_CONTAINS(ReadError(beyond), "header length 64 exceeds the 2 bytes after the length field");

  EXPECT_CONTAINS(ReadError(WriteRaw("json.safetensors", "{\"a\":", "")),
                  "header is not valid JSON: line 1, column 6");
  EXPECT_CONTAINS(ReadError(WriteRaw("array.safetensors", "[]", "")),
                  "header: expected object, got array");
  EXPECT_CONTAINS(ReadError(WriteRaw("meta.safetensors", R"({"__metadata__":{"k":1}})", "")),
                  "__metadata__ 'k': expected string, got integer");
  EXPECT_CONTAINS(ReadError(TempPath("does_not_exist.safetensors")), "cannot read");
}

// What the strict parser adds to nlohmann's: a header cannot say one thing twice (a tensor, or an
// entry's field, whose last value nlohmann alone would keep), nest without bound, or carry
// integers nlohmann would keep as uint64.
TEST(SafetensorsTest, RejectsDuplicateKeysDeepNestingAndHugeIntegers) {
  const std::string data(8, '\0');
  const std::string tensor = ReadError(
      WriteRaw("dup_tensor.safetensors",
               R"({"a":{"dtype":"U8","shape":[4],"data_offsets":[0,4]},)"
               R"("a":{"dtype":"U8","shape":[8],"data_offsets":[0,8]}})",
               data));
  EXPECT_CONTAINS(tensor, "header is not valid JSON: line 1, column 54: duplicate key \"a\"");
  const std::string field = ReadError(WriteRaw(
      "dup_field.safetensors",
      R"({"a":{"dtype":"U8","shape":[8],"data_offsets":[0,8],"dtype":"BOOL"}})", data));
  EXPECT_CONTAINS(field, "header is not valid JSON: line 1, column 53: duplicate key \"dtype\"");
  EXPECT_CONTAINS(ReadError(WriteRaw("dup_meta.safetensors",
                                     R"({"__metadata__":{"k":"1","k":"2"}})", "")),
                  "duplicate key \"k\"");

  const std::string deep = "{\"__metadata__\":" + std::string(300, '[') + std::string(300, ']') + "}";
  EXPECT_CONTAINS(ReadError(WriteRaw("deep.safetensors", deep, "")),
                  "header is not valid JSON: line 1, column 272: nesting depth must be below 256");

  const std::string huge = ReadError(WriteRaw(
      "huge_offset.safetensors",
      R"({"a":{"dtype":"U8","shape":[8],"data_offsets":[0,18446744073709551615]}})", data));
  EXPECT_CONTAINS(huge, "tensor 'a': data_offsets: expected integer, got number");
  EXPECT_CONTAINS(ReadError(WriteRaw("bom.safetensors", "\xEF\xBB\xBF{}", "")),
                  "header is not valid JSON: line 1, column 1: unexpected byte order mark");
}

TEST(SafetensorsTest, WriteRejectsUnsupportedDtypeAndReservedNames) {
  const std::string path = TempPath("reject.safetensors");
  try {
    WriteSafetensors(path, {{"z", torch::zeros({2}, torch::kComplexFloat)}});
    FAIL() << "complex accepted";
  } catch (const WeightsError& e) {
    EXPECT_CONTAINS(e.what(), "tensor 'z': unsupported dtype");
  }
  EXPECT_THROW(WriteSafetensors(path, {{"__metadata__", torch::zeros({1})}}), WeightsError);
  EXPECT_THROW(WriteSafetensors(path, {{"", torch::zeros({1})}}), WeightsError);
  // JSON text is UTF-8: a name or metadata value that is not is refused, not written broken.
  try {
    WriteSafetensors(path, {{"bad\xff", torch::zeros({1})}});
    FAIL() << "invalid UTF-8 name accepted";
  } catch (const WeightsError& e) {
    EXPECT_CONTAINS(e.what(), "tensor names and metadata must be valid UTF-8");
  }
  EXPECT_THROW(WriteSafetensors(path, {{"ok", torch::zeros({1})}}, {{"k", "\xc0\xaf"}}),
               WeightsError);
  EXPECT_FALSE(std::filesystem::exists(path));
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp"));
}

}  // namespace
}  // namespace mambabev
