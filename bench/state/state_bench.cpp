// mambabev-bench-state: the cost of the session state tier per session, by preset (small, tiny,
// base: their BEV maps of bev_h * bev_w * embed_dims floats), against the Redis at --redis.
//
// Prints one JSON line per preset with the median wall time in milliseconds of each step:
//   encode_ms   EncodeSnapshot (float32 map -> float16 + header + CRC)
//   set_ms      RedisStateBackend::Set of the encoded value (SET ... PX)
//   get_ms      RedisStateBackend::Get of it (GETRANGE up to its size)
//   decode_ms   DecodeSnapshot (checks, CRC, float16 -> float32)
//   save_ms     encode + set: what the tier's writer spends per snapshot
//   restore_ms  get + decode: what a replica taking a session over waits before its frame runs
// and the value's size in bytes.
// Usage: mambabev-bench-state --redis=HOST:PORT [--repeats=15] [--presets=small,tiny,base]
#include <torch/torch.h>

#include <iostream>
#include <optional>

#include "absl/flags/flag.h"
#include "absl/strings/str_split.h"
#include "base/command_line.h"
#include "bench/bench_util.h"
#include "model/core/allocator.h"
#include "model/core/config.h"
#include "server/core/session_snapshot.h"
#include "server/state/redis_state_backend.h"

ABSL_FLAG(std::string, redis, "", "HOST:PORT of the Redis server to measure against (required)");
ABSL_FLAG(int, repeats, 15, "timed runs per measurement (median); at least 1");
ABSL_FLAG(std::string, presets, "small,tiny,base", "model presets whose state sizes to measure");

namespace mambabev::server {
namespace {

int BenchPreset(const std::string& preset, RedisStateBackend& redis, int repeats) {
  const ModelConfig config = Preset(preset);
  SessionSnapshot s;
  s.tenant = "bench";
  s.session_id = preset;
  s.model_fingerprint = ModelFingerprint(config, "random-init:seed=0");
  s.previous_timestamp_us = 1'000'000;
  s.frame_index = 0;
  s.frames_processed = 1;
  s.bev = torch::randn({config.bev_h * config.bev_w, config.embed_dims});
  const SnapshotExpectation expect{s.tenant, s.session_id, s.model_fingerprint,
                                   config.bev_h * config.bev_w, config.embed_dims};
  const std::string key = "mambabev:bench:" + preset;
  std::string encoded;
  const double encode_ms = bench::MedianMs([&] { encoded = EncodeSnapshot(s); }, repeats);
  absl::Status set = absl::OkStatus();
  const double set_ms = bench::MedianMs([&] { set = redis.Set(key, encoded, 60'000); }, repeats);
  if (!set.ok()) {
    std::cerr << "redis SET failed: " << set << "\n";
    return 1;
  }
  absl::StatusOr<std::optional<std::string>> got = std::optional<std::string>();
  const double get_ms = bench::MedianMs([&] { got = redis.Get(key, encoded.size()); }, repeats);
  if (!got.ok() || !got->has_value() || **got != encoded) {
    std::cerr << "redis GET did not return the value: " << got.status() << "\n";
    return 1;
  }
  bool decoded = false;
  const double decode_ms = bench::MedianMs(
      [&] { decoded = DecodeSnapshot(**got, expect).snapshot.has_value(); }, repeats);
  if (!decoded) {
    std::cerr << "the snapshot did not decode\n";
    return 1;
  }
  bench::Record("session_state")
      .Add("preset", preset)
      .Add("bev", std::to_string(config.bev_w) + "x" + std::to_string(config.bev_h) + "x" +
                      std::to_string(config.embed_dims))
      .Add("value_bytes", static_cast<int64_t>(encoded.size()))
      .Add("encode_ms", encode_ms)
      .Add("set_ms", set_ms)
      .Add("get_ms", get_ms)
      .Add("decode_ms", decode_ms)
      .Add("save_ms", encode_ms + set_ms)
      .Add("restore_ms", get_ms + decode_ms)
      .Print();
  return 0;
}

int Main(int argc, char** argv) {
  const CommandSpec spec{"mambabev-bench-state",
                         "  mambabev-bench-state --redis=HOST:PORT [--repeats=15] "
                         "[--presets=small,tiny,base]\n"
                         "Session state tier costs per preset; one JSON object per line.\n",
                         FlagsDefinedIn(__FILE__),
                         {"redis"}};
  ParsedCommandLine parsed;
  if (const std::optional<int> exit_code =
          HandleCommandLine(spec, Arguments(argc, argv), std::cout, std::cerr, &parsed)) {
    return *exit_code;
  }
  KeepLargeAllocationsInHeap();  // as the server does: maps are reused, not faulted in afresh
  RedisStateOptions options;
  if (!ParseRedisAddress(absl::GetFlag(FLAGS_redis), &options).ok()) {
    std::cerr << "--redis: expected HOST:PORT\n";
    return 2;
  }
  options.timeout_ms = 5000;
  RedisStateBackend redis(options);
  at::set_num_threads(1);
  const int repeats = std::max(1, absl::GetFlag(FLAGS_repeats));
  for (const std::string& preset :
       std::vector<std::string>(absl::StrSplit(absl::GetFlag(FLAGS_presets), ','))) {
    if (const int failed = BenchPreset(preset, redis, repeats); failed != 0) return failed;
  }
  return 0;
}

}  // namespace
}  // namespace mambabev::server

int main(int argc, char** argv) { return mambabev::server::Main(argc, argv); }
