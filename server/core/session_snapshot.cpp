#include "server/core/session_snapshot.h"

#include <torch/torch.h>
#include <zlib.h>

#include <cstring>
#include <limits>
#include <type_traits>

#include "absl/strings/str_cat.h"
#include "base/sha256.h"
#include "model/core/config_json.h"

namespace mambabev::server {
namespace {

constexpr std::string_view kMagic = "MBEVSS";
constexpr uint16_t kVersion = 1;

static_assert(sizeof(double) == 8 && std::numeric_limits<double>::is_iec559, "IEEE doubles");
static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "the encoding is the host's byte order");

// Host-order (little-endian) writes.
template <typename T>
void Put(std::string& out, T value) {
  static_assert(std::is_arithmetic_v<T>);
  char bytes[sizeof(T)];
  std::memcpy(bytes, &value, sizeof(T));
  out.append(bytes, sizeof(T));
}

void PutString(std::string& out, std::string_view s) {
  Put<uint32_t>(out, static_cast<uint32_t>(s.size()));
  out.append(s);
}

uint32_t Crc32(std::string_view bytes) {
  uLong crc = crc32(0L, Z_NULL, 0);
  // zlib takes uInt lengths: feed large maps in pieces.
  constexpr size_t kPiece = size_t{1} << 30;
  for (size_t at = 0; at < bytes.size(); at += kPiece) {
    const size_t n = std::min(kPiece, bytes.size() - at);
    crc = crc32(crc, reinterpret_cast<const Bytef*>(bytes.data() + at), static_cast<uInt>(n));
  }
  return static_cast<uint32_t>(crc);
}

// Reads fields in order; any read past the end leaves ok() false.
class Reader {
 public:
  explicit Reader(std::string_view bytes) : bytes_(bytes) {}
  template <typename T>
  T Get() {
    T value{};
    if (!Take(sizeof(T))) return value;
    std::memcpy(&value, bytes_.data() + at_ - sizeof(T), sizeof(T));
    return value;
  }
  std::string GetString() {
    const uint32_t size = Get<uint32_t>();
    if (!Take(size)) return {};
    return std::string(bytes_.substr(at_ - size, size));
  }
  std::string_view GetBytes(size_t size) {
    if (!Take(size)) return {};
    return bytes_.substr(at_ - size, size);
  }
  bool ok() const { return ok_; }
  size_t remaining() const { return bytes_.size() - at_; }

 private:
  bool Take(size_t size) {
    if (!ok_ || size > remaining()) {
      ok_ = false;
      return false;
    }
    at_ += size;
    return true;
  }

  std::string_view bytes_;
  size_t at_ = 0;
  bool ok_ = true;
};

DecodedSnapshot Refuse(SnapshotRefusal refusal, std::string message) {
  DecodedSnapshot out;
  out.error = SnapshotDecodeError{refusal, std::move(message)};
  return out;
}

}  // namespace

const char* ToString(SnapshotRefusal refusal) {
  switch (refusal) {
    case SnapshotRefusal::kCorrupt: return "corrupt";
    case SnapshotRefusal::kOtherModel: return "other_model";
    case SnapshotRefusal::kWrongSize: return "wrong_size";
    case SnapshotRefusal::kOtherSession: return "other_session";
  }
  return "unknown";
}

std::string EncodeSnapshot(const SessionSnapshot& s) {
  const at::Tensor map = s.bev.to(torch::kCPU, torch::kHalf).contiguous();
  std::string out;
  out.reserve(128 + s.tenant.size() + s.session_id.size() + map.nbytes());
  out.append(kMagic);
  Put<uint16_t>(out, kVersion);
  PutString(out, s.model_fingerprint);
  PutString(out, s.tenant);
  PutString(out, s.session_id);
  Put<int64_t>(out, s.scene_start_timestamp_us);
  Put<int64_t>(out, s.previous_timestamp_us);
  Put<int64_t>(out, s.frame_index);
  Put<int64_t>(out, s.frames_processed);
  for (double t : s.previous_pose.translation) Put<double>(out, t);
  for (double q : s.previous_pose.rotation) Put<double>(out, q);
  Put<int64_t>(out, map.size(0));
  Put<int64_t>(out, map.size(1));
  out.append(static_cast<const char*>(map.data_ptr()), map.nbytes());
  Put<uint32_t>(out, Crc32(out));
  return out;
}

size_t EncodedSnapshotBytes(const SnapshotExpectation& e) {
  return kMagic.size() + sizeof(uint16_t) +                                   // magic, version
         3 * sizeof(uint32_t) + e.model_fingerprint.size() + e.tenant.size() +
         e.session_id.size() +                                                // three strings
         4 * sizeof(int64_t) + 7 * sizeof(double) + 2 * sizeof(int64_t) +     // fields, shape
         static_cast<size_t>(e.cells * e.embed_dims) * sizeof(uint16_t) +    // the map
         sizeof(uint32_t);                                                    // CRC
}

DecodedSnapshot DecodeSnapshot(std::string_view bytes, const SnapshotExpectation& expect) {
  if (bytes.size() < kMagic.size() + sizeof(uint32_t) || bytes.substr(0, kMagic.size()) != kMagic) {
    return Refuse(SnapshotRefusal::kCorrupt, "not a session snapshot (magic)");
  }
  const std::string_view body = bytes.substr(0, bytes.size() - sizeof(uint32_t));
  uint32_t stored_crc = 0;
  std::memcpy(&stored_crc, bytes.data() + body.size(), sizeof(uint32_t));
  if (Crc32(body) != stored_crc) return Refuse(SnapshotRefusal::kCorrupt, "CRC mismatch");
  Reader in(body.substr(kMagic.size()));
  const uint16_t version = in.Get<uint16_t>();
  if (in.ok() && version != kVersion) {
    return Refuse(SnapshotRefusal::kCorrupt, absl::StrCat("unknown version ", version));
  }
  SessionSnapshot s;
  s.model_fingerprint = in.GetString();
  s.tenant = in.GetString();
  s.session_id = in.GetString();
  s.scene_start_timestamp_us = in.Get<int64_t>();
  s.previous_timestamp_us = in.Get<int64_t>();
  s.frame_index = in.Get<int64_t>();
  s.frames_processed = in.Get<int64_t>();
  for (double& t : s.previous_pose.translation) t = in.Get<double>();
  for (double& q : s.previous_pose.rotation) q = in.Get<double>();
  const int64_t cells = in.Get<int64_t>();
  const int64_t dims = in.Get<int64_t>();
  if (!in.ok()) return Refuse(SnapshotRefusal::kCorrupt, "truncated header");
  if (s.model_fingerprint != expect.model_fingerprint) {
    return Refuse(SnapshotRefusal::kOtherModel,
                  absl::StrCat("made by model ", s.model_fingerprint, "; this server runs ",
                               expect.model_fingerprint));
  }
  if (s.tenant != expect.tenant || s.session_id != expect.session_id) {
    return Refuse(SnapshotRefusal::kOtherSession, "the snapshot names another tenant or session");
  }
  if (cells != expect.cells || dims != expect.embed_dims) {
    return Refuse(SnapshotRefusal::kWrongSize,
                  absl::StrCat("map ", cells, "x", dims, "; expected ", expect.cells, "x",
                               expect.embed_dims));
  }
  const size_t map_bytes = static_cast<size_t>(cells * dims) * sizeof(uint16_t);
  if (in.remaining() != map_bytes) {
    return Refuse(SnapshotRefusal::kCorrupt,
                  absl::StrCat("map holds ", in.remaining(), " bytes; expected ", map_bytes));
  }
  if (s.frame_index < 0 || s.frames_processed <= 0 || s.previous_timestamp_us < 0) {
    return Refuse(SnapshotRefusal::kCorrupt, "no committed frame");
  }
  const std::string_view data = in.GetBytes(map_bytes);
  s.bev = torch::empty({cells, dims}, torch::kHalf);
  std::memcpy(s.bev.data_ptr(), data.data(), map_bytes);
  s.bev = s.bev.to(torch::kFloat);
  DecodedSnapshot out;
  out.snapshot = std::move(s);
  return out;
}

std::string ModelFingerprint(const ModelConfig& config, const std::string& weights_identity) {
  return Sha256Hex(absl::StrCat(ConfigToJson(config).dump(), "\n", weights_identity));
}

}  // namespace mambabev::server
