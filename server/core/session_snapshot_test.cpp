#include "server/core/session_snapshot.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace mambabev::server {
namespace {

SessionSnapshot Example() {
  SessionSnapshot s;
  s.tenant = "fleet-a";
  s.session_id = "scene-7";
  s.model_fingerprint = "f00d";
  s.scene_start_timestamp_us = 1'000'000;
  s.previous_timestamp_us = 1'500'000;
  s.frame_index = 5;
  s.frames_processed = 9;
  s.previous_pose.translation = {1.5, -2.25, 0.125};
  s.previous_pose.rotation = {0.5, 0.5, 0.5, 0.5};
  // Values float16 holds exactly, so the round trip is bit-equal.
  s.bev = torch::arange(12, torch::kFloat).reshape({6, 2}) * 0.25f - 1.0f;
  return s;
}

SnapshotExpectation Expect() { return {"fleet-a", "scene-7", "f00d", 6, 2}; }

TEST(SessionSnapshotTest, RoundTripsEveryField) {
  const SessionSnapshot in = Example();
  const DecodedSnapshot out = DecodeSnapshot(EncodeSnapshot(in), Expect());
  ASSERT_TRUE(out.snapshot.has_value()) << out.error.message;
  const SessionSnapshot& s = *out.snapshot;
  EXPECT_EQ(s.tenant, "fleet-a");
  EXPECT_EQ(s.session_id, "scene-7");
  EXPECT_EQ(s.model_fingerprint, "f00d");
  EXPECT_EQ(s.scene_start_timestamp_us, 1'000'000);
  EXPECT_EQ(s.previous_timestamp_us, 1'500'000);
  EXPECT_EQ(s.frame_index, 5);
  EXPECT_EQ(s.frames_processed, 9);
  EXPECT_EQ(s.previous_pose.translation, in.previous_pose.translation);
  EXPECT_EQ(s.previous_pose.rotation, in.previous_pose.rotation);
  EXPECT_EQ(s.bev.scalar_type(), torch::kFloat);
  EXPECT_TRUE(torch::equal(s.bev, in.bev));
}

TEST(SessionSnapshotTest, EveryMatchingSnapshotHasTheExpectedSize) {
  EXPECT_EQ(EncodeSnapshot(Example()).size(), EncodedSnapshotBytes(Expect()));
  SessionSnapshot longer = Example();
  longer.tenant = "a-much-longer-tenant-name";
  longer.bev = torch::zeros({50, 3});
  EXPECT_EQ(EncodeSnapshot(longer).size(),
            EncodedSnapshotBytes({longer.tenant, "scene-7", "f00d", 50, 3}));
}

TEST(SessionSnapshotTest, MapIsFloat16OnTheWire) {
  SessionSnapshot in = Example();
  const size_t small = EncodeSnapshot(in).size();
  in.bev = torch::zeros({60, 2});
  EXPECT_EQ(EncodeSnapshot(in).size() - small, 54u * 2u * 2u);  // 54 more cells x 2 dims x 2 bytes
}

TEST(SessionSnapshotTest, EveryChangedByteIsRefusedAsCorrupt) {
  const std::string bytes = EncodeSnapshot(Example());
  for (size_t i = 0; i < bytes.size(); ++i) {
    std::string changed = bytes;
    changed[i] = static_cast<char>(changed[i] ^ 0x01);
    const DecodedSnapshot out = DecodeSnapshot(changed, Expect());
    ASSERT_FALSE(out.snapshot.has_value()) << "byte " << i;
    EXPECT_EQ(out.error.refusal, SnapshotRefusal::kCorrupt) << "byte " << i;
  }
}

TEST(SessionSnapshotTest, TruncatedOrExtendedIsCorrupt) {
  const std::string bytes = EncodeSnapshot(Example());
  for (size_t size : {size_t{0}, size_t{5}, size_t{40}, bytes.size() - 1}) {
    EXPECT_EQ(DecodeSnapshot(bytes.substr(0, size), Expect()).error.refusal, SnapshotRefusal::kCorrupt);
    EXPECT_FALSE(DecodeSnapshot(bytes.substr(0, size), Expect()).snapshot.has_value());
  }
  EXPECT_FALSE(DecodeSnapshot(bytes + "x", Expect()).snapshot.has_value());
  EXPECT_FALSE(DecodeSnapshot("not a snapshot at all", Expect()).snapshot.has_value());
}

TEST(SessionSnapshotTest, AnotherModelsSnapshotIsRefused) {
  SnapshotExpectation other = Expect();
  other.model_fingerprint = "beef";
  const DecodedSnapshot out = DecodeSnapshot(EncodeSnapshot(Example()), other);
  EXPECT_FALSE(out.snapshot.has_value());
  EXPECT_EQ(out.error.refusal, SnapshotRefusal::kOtherModel);
  EXPECT_EQ(out.error.message, "made by model f00d; this server runs beef");
}

TEST(SessionSnapshotTest, AMapOfAnotherSizeIsRefused) {
  SnapshotExpectation bigger = Expect();
  bigger.cells = 12;
  bigger.embed_dims = 1;
  const DecodedSnapshot out = DecodeSnapshot(EncodeSnapshot(Example()), bigger);
  EXPECT_FALSE(out.snapshot.has_value());
  EXPECT_EQ(out.error.refusal, SnapshotRefusal::kWrongSize);
  EXPECT_EQ(out.error.message, "map 6x2; expected 12x1");
}

TEST(SessionSnapshotTest, AnotherTenantsOrSessionsSnapshotIsRefused) {
  const std::string bytes = EncodeSnapshot(Example());
  SnapshotExpectation tenant = Expect();
  tenant.tenant = "fleet-b";
  EXPECT_EQ(DecodeSnapshot(bytes, tenant).error.refusal, SnapshotRefusal::kOtherSession);
  EXPECT_FALSE(DecodeSnapshot(bytes, tenant).snapshot.has_value());
  SnapshotExpectation session = Expect();
  session.session_id = "scene-8";
  EXPECT_EQ(DecodeSnapshot(bytes, session).error.refusal, SnapshotRefusal::kOtherSession);
}

TEST(SessionSnapshotTest, FingerprintSeparatesConfigsAndWeights) {
  const ModelConfig small = Preset("small");
  const ModelConfig tiny = Preset("tiny");
  EXPECT_EQ(ModelFingerprint(small, "random-init:seed=1"), ModelFingerprint(small, "random-init:seed=1"));
  EXPECT_NE(ModelFingerprint(small, "random-init:seed=1"), ModelFingerprint(small, "random-init:seed=2"));
  EXPECT_NE(ModelFingerprint(small, "random-init:seed=1"), ModelFingerprint(tiny, "random-init:seed=1"));
  EXPECT_EQ(ModelFingerprint(small, "x").size(), 64u);
}

}  // namespace
}  // namespace mambabev::server
