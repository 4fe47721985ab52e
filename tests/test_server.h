// An in-process MambaBEV server on 127.0.0.1 (ephemeral port) over the real core, and a client
// connected to it, for the end-to-end tests. Header-only; tests/ only.
#pragma once

#include <gtest/gtest.h>

#include <map>
#include <memory>
#include <string>
#include <utility>

#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>
#include <grpcpp/support/channel_arguments.h>

#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "client/mambabev_client.h"
#include "client/synthetic_frame.h"
#include "model/core/config.h"
#include "server/core/frame_validator.h"
#include "server/core/server_observer.h"
#include "server/core/testing/fake_model.h"
#include "server/grpc/mambabev_server.h"

namespace mambabev::testing {

// Options for a loopback server: no reaper thread, quick housekeeping, one preprocess thread.
inline server::ServerOptions LoopbackOptions(int cameras) {
  server::ServerOptions o;
  o.listen_address = "127.0.0.1:0";
  o.housekeeping_interval_ms = 20;
  o.batcher.max_queue_delay_us = 0;
  o.batcher.preprocess_threads = 1;
  o.sessions.reap_interval_us = 0;
  const auto& names = server::NuScenesCameraNames();
  o.validator.camera_names.assign(names.begin(), names.begin() + cameras);
  return o;
}

// Attaches a FakeModel shaped like the small preset with `cameras` cameras to `server` and
// returns it (owned by the server); nullptr when AttachModel fails (the test's assertion says why).
inline server::FakeModel* AttachFakeModel(server::MambaBevServer& server, int cameras) {
  ModelConfig config = Preset("small");
  config.num_cameras = cameras;
  server::FakeModelOptions fake;
  fake.bev_cells = config.bev_h * config.bev_w;
  fake.embed_dims = config.embed_dims;
  auto model = std::make_unique<server::FakeModel>(fake);
  server::FakeModel* raw = model.get();
  const absl::Status attached = server.AttachModel(std::move(model), config, "fake-weights");
  EXPECT_TRUE(attached.ok()) << attached;
  return attached.ok() ? raw : nullptr;
}

// Counts refusals and open streams as the server reports them.
class CountingObserver : public server::ServerObserver {
 public:
  void OnRejected(server::RejectReason reason) override {
    absl::MutexLock lock(&mu_);
    ++rejected_[reason];
  }
  void OnStreamCount(int streams) override {
    absl::MutexLock lock(&mu_);
    streams_ = streams;
  }
  int rejected(server::RejectReason reason) {
    absl::MutexLock lock(&mu_);
    return rejected_[reason];
  }
  void AwaitNoStreams() {
    absl::MutexLock lock(&mu_);
    auto none = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return streams_ == 0; };
    mu_.Await(absl::Condition(&none));
  }

 private:
  absl::Mutex mu_;
  std::map<server::RejectReason, int> rejected_ ABSL_GUARDED_BY(mu_);
  int streams_ ABSL_GUARDED_BY(mu_) = 0;
};

// Waits until the server reports SERVING (its model is loaded); false after `timeout`.
inline bool AwaitServing(client::MambaBevClient& client,
                         absl::Duration timeout = absl::Seconds(60)) {
  const absl::Time deadline = absl::Now() + timeout;
  while (absl::Now() < deadline) {
    if (client.CheckHealth().value_or(false)) return true;
    absl::SleepFor(absl::Milliseconds(100));
  }
  return false;
}

// A stub on a channel of its own whose HTTP/2 receive window stays at 1 KiB (no BDP probing):
// the server's writes to it stall as soon as its reader stops reading.
inline std::unique_ptr<v1::MambaBEV::Stub> TinyWindowStub(int port) {
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
  args.SetInt(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, 1024);
  return v1::MambaBEV::NewStub(grpc::CreateCustomChannel(
      "127.0.0.1:" + std::to_string(port), grpc::InsecureChannelCredentials(), args));
}

inline std::unique_ptr<client::MambaBevClient> ConnectTo(int port, int max_attempts = 1) {
  client::ClientOptions options;
  options.target = "127.0.0.1:" + std::to_string(port);
  options.retry.max_attempts = max_attempts;
  options.retry.initial_backoff_ms = 1;
  options.retry.max_backoff_ms = 10;
  return client::MambaBevClient::Create(options).value();
}

inline v1::Frame SceneFrame(const v1::ModelInfo& model, const std::string& session, int index,
                            bool start) {
  client::SyntheticFrameOptions o;
  o.session_id = session;
  o.timestamp_us = 1'000'000 + int64_t{500'000} * index;  // 2 Hz
  o.start_of_scene = start;
  o.seed = static_cast<uint32_t>(index);
  return client::SyntheticFrame(model, o);
}

}  // namespace mambabev::testing
