#include "model/core/safetensors.h"

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <vector>

#include "model/core/strict_json.h"

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "safetensors I/O assumes a little-endian host"
#endif

namespace mambabev {
namespace {

using Json = nlohmann::json;  // std::map objects: a huge header costs O(log n) per key

constexpr char kMetadataKey[] = "__metadata__";

struct DtypeInfo {
  const char* name;
  torch::ScalarType type;
  int64_t itemsize;
};

// In the reference implementation's dtype order (increasing alignment); the index is the rank
// used to order data on write.
constexpr DtypeInfo kDtypes[] = {
    {"BOOL", torch::kBool, 1}, {"U8", torch::kByte, 1},   {"I8", torch::kChar, 1},
    {"I16", torch::kShort, 2}, {"F16", torch::kHalf, 2},  {"BF16", torch::kBFloat16, 2},
    {"I32", torch::kInt, 4},   {"F32", torch::kFloat, 4}, {"F64", torch::kDouble, 8},
    {"I64", torch::kLong, 8},
};
constexpr int kNumDtypes = sizeof(kDtypes) / sizeof(kDtypes[0]);

int DtypeRankByName(const std::string& name) {
  for (int i = 0; i < kNumDtypes; ++i)
    if (name == kDtypes[i].name) return i;
  return -1;
}

int DtypeRankByType(torch::ScalarType type) {
  for (int i = 0; i < kNumDtypes; ++i)
    if (type == kDtypes[i].type) return i;
  return -1;
}

std::string Quoted(const std::string& name) { return "tensor '" + name + "'"; }

std::string OffsetsString(uint64_t begin, uint64_t end) {
  return "data_offsets [" + std::to_string(begin) + ", " + std::to_string(end) + "]";
}

// One validated header entry.
struct Entry {
  std::string name;
  int dtype_rank = 0;
  std::vector<int64_t> shape;
  uint64_t begin = 0;
  uint64_t end = 0;
};

// Reads a non-negative JSON integer field of a tensor entry (ParseStrictJson keeps every
// integer within int64).
uint64_t NonNegative(const Json& v, const std::string& where, const std::string& path) {
  if (!v.is_number_integer())
    throw WeightsError(path, where + ": expected integer, got " + JsonTypeName(v));
  const int64_t i = v.get<int64_t>();
  if (i < 0) throw WeightsError(path, where + ": must not be negative; was " + std::to_string(i));
  return static_cast<uint64_t>(i);
}

Entry ParseEntry(const std::string& name, const Json& info, const std::string& path) {
  const std::string what = Quoted(name);
  if (!info.is_object())
    throw WeightsError(path, what + ": expected object, got " + JsonTypeName(info));
  for (auto it = info.begin(); it != info.end(); ++it)
    if (it.key() != "dtype" && it.key() != "shape" && it.key() != "data_offsets")
      throw WeightsError(path, what + ": unknown field '" + it.key() + "'");
  const auto dtype = info.find("dtype");
  const auto shape = info.find("shape");
  const auto offsets = info.find("data_offsets");
  if (dtype == info.end() || shape == info.end() || offsets == info.end())
    throw WeightsError(path, what + ": needs dtype, shape and data_offsets");

  Entry e;
  e.name = name;
  if (!dtype->is_string())
    throw WeightsError(path, what + ": dtype: expected string, got " + JsonTypeName(*dtype));
  const std::string& dtype_name = dtype->get_ref<const std::string&>();
  e.dtype_rank = DtypeRankByName(dtype_name);
  if (e.dtype_rank < 0)
    throw WeightsError(path, what + ": unsupported dtype '" + dtype_name +
                                 "' (supported: F32, F16, BF16, F64, I64, I32, I16, I8, U8, BOOL)");

  if (!shape->is_array())
    throw WeightsError(path, what + ": shape: expected array, got " + JsonTypeName(*shape));
  uint64_t numel = 1;
  for (const Json& d : *shape) {
    const uint64_t dim = NonNegative(d, what + ": shape", path);
    if (dim != 0 && numel > std::numeric_limits<uint64_t>::max() / 16 / dim)
      throw WeightsError(path, what + ": shape overflows");
    numel *= dim;
    e.shape.push_back(static_cast<int64_t>(dim));
  }

  if (!offsets->is_array() || offsets->size() != 2)
    throw WeightsError(path, what + ": data_offsets: expected array of 2 integers");
  e.begin = NonNegative((*offsets)[0], what + ": data_offsets", path);
  e.end = NonNegative((*offsets)[1], what + ": data_offsets", path);
  if (e.begin > e.end)
    throw WeightsError(path,
                       what + ": " + OffsetsString(e.begin, e.end) + " end before they begin");
  const uint64_t needed = numel * static_cast<uint64_t>(kDtypes[e.dtype_rank].itemsize);
  if (e.end - e.begin != needed)
    throw WeightsError(path, what + ": " + OffsetsString(e.begin, e.end) + " hold " +
                                 std::to_string(e.end - e.begin) + " bytes, but " +
                                 kDtypes[e.dtype_rank].name + " " + ShapeString(e.shape) +
                                 " needs " + std::to_string(needed));
  return e;
}

void ParseMetadata(const Json& v, const std::string& path,
                   std::map<std::string, std::string>* metadata) {
  if (!v.is_object())
    throw WeightsError(path,
                       std::string(kMetadataKey) + ": expected object, got " + JsonTypeName(v));
  for (auto it = v.begin(); it != v.end(); ++it) {
    if (!it->is_string())
      throw WeightsError(path, std::string(kMetadataKey) + " '" + it.key() +
                                   "': expected string, got " + JsonTypeName(*it));
    if (metadata) (*metadata)[it.key()] = it->get<std::string>();
  }
}

// Every entry within the data section; together they cover it exactly, in order, no overlap.
void CheckLayout(std::vector<Entry>& entries, uint64_t data_bytes, const std::string& path) {
  for (const Entry& e : entries)
    if (e.end > data_bytes)
      throw WeightsError(path, Quoted(e.name) + ": " + OffsetsString(e.begin, e.end) +
                                   " extend past the data section (" + std::to_string(data_bytes) +
                                   " bytes; file truncated?)");
  std::sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) {
    return a.begin != b.begin ? a.begin < b.begin : a.end < b.end;
  });
  uint64_t covered = 0;
  const Entry* previous = nullptr;
  for (const Entry& e : entries) {
    if (e.begin < covered)
      throw WeightsError(path, Quoted(e.name) + ": " + OffsetsString(e.begin, e.end) + " overlap " +
                                   Quoted(previous->name) + " (ends at " + std::to_string(covered) +
                                   ")");
    if (e.begin > covered)
      throw WeightsError(path, Quoted(e.name) + ": " + OffsetsString(e.begin, e.end) +
                                   " leave a gap of " + std::to_string(e.begin - covered) +
                                   " bytes before them");
    covered = e.end;
    previous = &e;
  }
  if (covered != data_bytes)
    throw WeightsError(path, "data section has " + std::to_string(data_bytes - covered) +
                                 " bytes after the last tensor");
}

uint64_t DecodeLength(const unsigned char* b) {
  uint64_t n = 0;
  for (int i = 7; i >= 0; --i) n = (n << 8) | b[i];
  return n;
}

std::ifstream OpenForRead(const std::string& path, uint64_t* file_bytes) {
  std::error_code ec;
  *file_bytes = std::filesystem::file_size(path, ec);
  if (ec) throw WeightsError(path, "cannot read: " + ec.message());
  std::ifstream in(path, std::ios::binary);
  if (!in) throw WeightsError(path, std::string("cannot open: ") + std::strerror(errno));
  return in;
}

// The header, parsed strictly (ParseStrictJson: no duplicate keys, nesting below 256).
Json ReadHeader(std::ifstream& in, uint64_t file_bytes, const std::string& path,
                uint64_t* header_bytes) {
  if (file_bytes < 8)
    throw WeightsError(path, "file is " + std::to_string(file_bytes) +
                                 " bytes, shorter than the 8-byte header length");
  unsigned char length[8];
  in.read(reinterpret_cast<char*>(length), 8);
  const uint64_t n = DecodeLength(length);
  if (n > kMaxSafetensorsHeaderBytes)
    throw WeightsError(path, "header length " + std::to_string(n) + " exceeds the limit of " +
                                 std::to_string(kMaxSafetensorsHeaderBytes) + " bytes");
  if (n > file_bytes - 8)
    throw WeightsError(path, "header length " + std::to_string(n) + " exceeds the " +
                                 std::to_string(file_bytes - 8) + " bytes after the length field");
  std::string text(n, '\0');
  in.read(text.data(), static_cast<std::streamsize>(n));
  if (!in) throw WeightsError(path, "cannot read the header");
  *header_bytes = n;
  try {
    Json header = ParseStrictJson<Json>(text);
    if (!header.is_object())
      throw WeightsError(path,
                         std::string("header: expected object, got ") + JsonTypeName(header));
    return header;
  } catch (const JsonParseError& e) {
    throw WeightsError(path, std::string("header is not valid JSON: ") + e.what());
  }
}

void CheckBoolBytes(const torch::Tensor& t, const std::string& name, const std::string& path) {
  const auto* bytes = static_cast<const unsigned char*>(t.data_ptr());
  for (int64_t i = 0; i < t.numel(); ++i)
    if (bytes[i] > 1)
      throw WeightsError(path, Quoted(name) + ": BOOL element " + std::to_string(i) + " is " +
                                   std::to_string(bytes[i]) + ", not 0 or 1");
}

}  // namespace

std::string ShapeString(c10::IntArrayRef shape) {
  std::ostringstream s;
  s << "[";
  for (size_t i = 0; i < shape.size(); ++i) s << (i ? ", " : "") << shape[i];
  s << "]";
  return s.str();
}

std::map<std::string, torch::Tensor> ReadSafetensors(const std::string& path,
                                                     std::map<std::string, std::string>* metadata) {
  if (metadata) metadata->clear();
  uint64_t file_bytes = 0, header_bytes = 0;
  std::ifstream in = OpenForRead(path, &file_bytes);
  const Json header = ReadHeader(in, file_bytes, path, &header_bytes);

  std::vector<Entry> entries;
  for (auto it = header.begin(); it != header.end(); ++it) {  // in name order
    if (it.key() == kMetadataKey) {
      ParseMetadata(*it, path, metadata);
    } else {
      entries.push_back(ParseEntry(it.key(), *it, path));
    }
  }
  const uint64_t data_start = 8 + header_bytes;
  CheckLayout(entries, file_bytes - data_start, path);

  std::map<std::string, torch::Tensor> tensors;
  for (const Entry& e : entries) {
    const DtypeInfo& dtype = kDtypes[e.dtype_rank];
    torch::Tensor t = torch::empty(e.shape, torch::TensorOptions().dtype(dtype.type));
    in.seekg(static_cast<std::streamoff>(data_start + e.begin));
    in.read(static_cast<char*>(t.data_ptr()), static_cast<std::streamsize>(e.end - e.begin));
    if (!in) throw WeightsError(path, Quoted(e.name) + ": cannot read its data");
    if (dtype.type == torch::kBool) CheckBoolBytes(t, e.name, path);
    tensors.emplace(e.name, std::move(t));
  }
  return tensors;
}

void WriteSafetensors(const std::string& path, const std::map<std::string, torch::Tensor>& tensors,
                      const std::map<std::string, std::string>& metadata) {
  struct Item {
    const std::string* name;
    torch::Tensor data;  // CPU, contiguous
    int dtype_rank;
  };
  std::vector<Item> items;
  for (const auto& [name, tensor] : tensors) {
    if (name.empty() || name == kMetadataKey)
      throw WeightsError(path, "tensor name '" + name + "' is reserved or empty");
    if (!tensor.defined()) throw WeightsError(path, Quoted(name) + " is undefined");
    const int rank = DtypeRankByType(tensor.scalar_type());
    if (rank < 0)
      throw WeightsError(path, Quoted(name) + ": unsupported dtype " +
                                   std::string(c10::toString(tensor.scalar_type())));
    items.push_back({&name, tensor.detach().to(torch::kCPU).contiguous(), rank});
  }
  std::stable_sort(items.begin(), items.end(), [](const Item& a, const Item& b) {
    return a.dtype_rank > b.dtype_rank;  // names already ascending (map order)
  });

  std::map<std::string, std::pair<uint64_t, uint64_t>> offsets;
  uint64_t offset = 0;
  for (const Item& item : items) {
    const uint64_t bytes =
        static_cast<uint64_t>(item.data.numel()) * kDtypes[item.dtype_rank].itemsize;
    offsets[*item.name] = {offset, offset + bytes};
    offset += bytes;
  }

  // Compact JSON, members in this order (the reference writer's): "__metadata__", then tensors
  // by name, each {"dtype", "shape", "data_offsets"}. Joined by hand: an ordered_json object
  // would search its members on every insert.
  std::string text = "{";
  try {
    if (!metadata.empty()) text += Json(kMetadataKey).dump() + ":" + Json(metadata).dump();
    for (const auto& [name, tensor] : tensors) {
      nlohmann::ordered_json info;
      info["dtype"] = kDtypes[DtypeRankByType(tensor.scalar_type())].name;
      info["shape"] = tensor.sizes().vec();
      const auto [begin, end] = offsets.at(name);
      info["data_offsets"] = {begin, end};
      text += (text.size() > 1 ? "," : "") + Json(name).dump() + ":" + info.dump();
    }
  } catch (const nlohmann::json::type_error& e) {  // dump() refuses invalid UTF-8
    throw WeightsError(path, std::string("tensor names and metadata must be valid UTF-8: ") +
                                 e.what());
  }
  text += "}";
  text.append((8 - text.size() % 8) % 8, ' ');

  const std::string tmp_path = path + ".tmp";
  {
    std::ofstream out(tmp_path, std::ios::binary | std::ios::trunc);
    if (!out) throw WeightsError(path, "cannot create " + tmp_path + ": " + std::strerror(errno));
    unsigned char length[8];
    for (int i = 0; i < 8; ++i) length[i] = static_cast<unsigned char>(text.size() >> (8 * i));
    out.write(reinterpret_cast<const char*>(length), 8);
    out.write(text.data(), static_cast<std::streamsize>(text.size()));
    for (const Item& item : items)
      out.write(
          static_cast<const char*>(item.data.data_ptr()),
          static_cast<std::streamsize>(item.data.numel() * kDtypes[item.dtype_rank].itemsize));
    out.close();
    if (!out) {
      std::filesystem::remove(tmp_path);
      throw WeightsError(path, "write failed: " + std::string(std::strerror(errno)));
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp_path, path, ec);
  if (ec) {
    std::filesystem::remove(tmp_path);
    throw WeightsError(path, "cannot rename " + tmp_path + ": " + ec.message());
  }
}

}  // namespace mambabev
