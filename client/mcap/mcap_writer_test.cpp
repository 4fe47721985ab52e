#include "client/mcap/mcap_writer.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>

#include <nlohmann/json.hpp>

namespace mambabev::client {
namespace {

// stdout of `command`, and its exit status.
std::string RunCommand(const std::string& command, int* status) {
  std::string out;
  FILE* pipe = popen(command.c_str(), "r");
  char buffer[4096];
  size_t n = 0;
  while (pipe != nullptr && (n = fread(buffer, 1, sizeof(buffer), pipe)) > 0) out.append(buffer, n);
  const int rc = pipe == nullptr ? -1 : pclose(pipe);
  *status = WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  return out;
}

// What the independent reader (@mcap/core, tests/mcap/read_mcap.mjs) finds in `path`.
nlohmann::json ReadBack(const std::string& path) {
  int status = -1;
  const std::string out = RunCommand(std::string("node ") + MAMBABEV_SOURCE_DIR +
                                  "/tests/mcap/read_mcap.mjs " + path + " 2>&1",
                              &status);
  EXPECT_EQ(status, 0) << out;
  return status == 0 ? nlohmann::json::parse(out) : nlohmann::json();
}

class McapWriterTest : public ::testing::Test {
 protected:
  void SetUp() override {
    char pattern[] = "/tmp/mambabev-mcap-XXXXXX";
    ASSERT_NE(mkdtemp(pattern), nullptr);
    dir_ = pattern;
  }
  void TearDown() override { std::system(("rm -rf " + dir_).c_str()); }
  std::string dir_;
};

TEST_F(McapWriterTest, AnIndependentReaderFindsEveryRecordThroughTheIndexesAndTheCrcsHold) {
  const std::string path = dir_ + "/scene.mcap";
  McapWriter writer;
  McapWriter::Options options;
  options.profile = "";
  options.chunk_bytes = 2048;  // several chunks
  ASSERT_TRUE(writer.Open(path, options)) << writer.error();
  const uint16_t scene = writer.AddSchema("foxglove.SceneUpdate", "jsonschema", "{\"type\":\"object\"}");
  const uint16_t transform = writer.AddSchema("foxglove.FrameTransform", "jsonschema", "{}");
  const uint16_t boxes = writer.AddChannel("/scene-1/detections", "json", scene, {{"session", "scene-1"}});
  const uint16_t ego = writer.AddChannel("/scene-1/ego", "json", transform);
  ASSERT_EQ(scene, 1);
  ASSERT_EQ(transform, 2);
  ASSERT_EQ(boxes, 1);
  ASSERT_EQ(ego, 2);
  constexpr int kFrames = 60;
  for (int i = 0; i < kFrames; ++i) {
    const uint64_t t = 1'000'000'000ull + static_cast<uint64_t>(i) * 500'000'000ull;
    ASSERT_TRUE(writer.Write(boxes, t, t, "{\"frame\":" + std::to_string(i) + ",\"pad\":\"" +
                                              std::string(40, 'x') + "\"}"));
    ASSERT_TRUE(writer.Write(ego, t, t, "{\"ego\":" + std::to_string(i) + "}"));
  }
  ASSERT_TRUE(writer.Close()) << writer.error();

  const nlohmann::json got = ReadBack(path);
  ASSERT_FALSE(got.is_null());
  EXPECT_EQ(got["library"], "mambabev");
  ASSERT_EQ(got["schemas"].size(), 2u);
  EXPECT_EQ(got["schemas"][0]["name"], "foxglove.SceneUpdate");
  EXPECT_EQ(got["schemas"][0]["encoding"], "jsonschema");
  EXPECT_EQ(got["schemas"][0]["data"], "{\"type\":\"object\"}");
  ASSERT_EQ(got["channels"].size(), 2u);
  EXPECT_EQ(got["channels"][0]["topic"], "/scene-1/detections");
  EXPECT_EQ(got["channels"][0]["messageEncoding"], "json");
  EXPECT_EQ(got["channels"][0]["schemaId"], 1);
  EXPECT_EQ(got["channels"][0]["metadata"]["session"], "scene-1");
  EXPECT_EQ(got["channels"][1]["schemaId"], 2);

  const nlohmann::json& stats = got["statistics"];
  EXPECT_EQ(stats["messageCount"], std::to_string(2 * kFrames));
  EXPECT_EQ(stats["schemaCount"], 2);
  EXPECT_EQ(stats["channelCount"], 2);
  EXPECT_EQ(stats["messageStartTime"], "1000000000");
  EXPECT_EQ(stats["messageEndTime"], std::to_string(1'000'000'000ull + (kFrames - 1) * 500'000'000ull));
  const int chunks = stats["chunkCount"];
  EXPECT_GT(chunks, 2);
  EXPECT_EQ(got["chunkIndexes"], chunks);

  // Linear (the stream reader opens each chunk and yields its messages): the layout the header
  // comment gives, every chunk's CRC checked.
  std::map<std::string, int> records;
  for (const auto& r : got["records"]) ++records[r.get<std::string>()];
  EXPECT_EQ(got["records"].front(), "Header");
  EXPECT_EQ(got["records"].back(), "Footer");
  EXPECT_EQ(records["Message"], 2 * kFrames);
  EXPECT_EQ(records["MessageIndex"], 2 * chunks);  // both channels in every chunk
  EXPECT_EQ(records["ChunkIndex"], chunks);
  EXPECT_EQ(records["Schema"], 2 * 2);              // in the data section and the summary
  EXPECT_EQ(records["Channel"], 2 * 2);
  EXPECT_EQ(records["Statistics"], 1);
  EXPECT_EQ(records["DataEnd"], 1);
  EXPECT_EQ(records["SummaryOffset"], 4);  // schemas, channels, statistics, chunk indexes

  // Through the indexes: every message once, in log-time order, with its sequence and bytes.
  const nlohmann::json& messages = got["messages"];
  ASSERT_EQ(messages.size(), 2u * kFrames);
  for (int i = 0; i < kFrames; ++i) {
    const nlohmann::json& b = messages[2 * i];
    const nlohmann::json& e = messages[2 * i + 1];
    EXPECT_EQ(b["channelId"], boxes);
    EXPECT_EQ(b["sequence"], i);
    EXPECT_EQ(b["data"], "{\"frame\":" + std::to_string(i) + ",\"pad\":\"" + std::string(40, 'x') + "\"}");
    EXPECT_EQ(e["channelId"], ego);
    EXPECT_EQ(e["data"], "{\"ego\":" + std::to_string(i) + "}");
    EXPECT_EQ(b["logTime"], std::to_string(1'000'000'000ull + static_cast<uint64_t>(i) * 500'000'000ull));
  }
}

TEST_F(McapWriterTest, OneChangedByteInAMessageFailsTheIndependentReadersChunkCrc) {
  const std::string path = dir_ + "/scene.mcap";
  McapWriter writer;
  ASSERT_TRUE(writer.Open(path, {}));
  const uint16_t channel = writer.AddChannel("/t", "json", writer.AddSchema("s", "jsonschema", "{}"));
  for (int i = 0; i < 10; ++i) ASSERT_TRUE(writer.Write(channel, i, i, "{\"value\":12345}"));
  ASSERT_TRUE(writer.Close());
  std::string bytes;
  {
    FILE* f = std::fopen(path.c_str(), "rb");
    char buffer[4096];
    size_t n = 0;
    while ((n = std::fread(buffer, 1, sizeof(buffer), f)) > 0) bytes.append(buffer, n);
    std::fclose(f);
  }
  bytes[bytes.find("12345")] = '9';
  FILE* f = std::fopen(path.c_str(), "wb");
  std::fwrite(bytes.data(), 1, bytes.size(), f);
  std::fclose(f);
  int status = -1;
  const std::string out = RunCommand(std::string("node ") + MAMBABEV_SOURCE_DIR +
                                  "/tests/mcap/read_mcap.mjs " + path + " 2>&1",
                              &status);
  EXPECT_NE(status, 0);
  EXPECT_NE(out.find("Incorrect chunk CRC"), std::string::npos) << out;
}

TEST_F(McapWriterTest, AFileThatCannotBeCreatedIsAnErrorAndNothingElseIsWritten) {
  McapWriter writer;
  EXPECT_FALSE(writer.Open(dir_ + "/absent/dir/scene.mcap", {}));
  EXPECT_NE(writer.error().find("absent/dir/scene.mcap"), std::string::npos) << writer.error();
  EXPECT_EQ(writer.AddSchema("s", "jsonschema", "{}"), 0);
  EXPECT_FALSE(writer.Write(1, 0, 0, "{}"));
  EXPECT_FALSE(writer.Close());
}

}  // namespace
}  // namespace mambabev::client
