// FoxgloveViewer against Boost.Beast WebSocket clients in the test: the protocol's messages and
// their order (scenes, transforms, camera images), tenants and tokens, the viewer limit, read-only
// clients, a viewer that stops reading (skipped messages counted, the others served every one),
// no image copied while nobody subscribes to it; ViewerObserver's place in the observer chain.
#include "server/viewer/foxglove_viewer.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <map>
#include <optional>
#include <memory>
#include <string>
#include <vector>

#include <unistd.h>

#include <cmath>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <nlohmann/json.hpp>

#include "absl/strings/escaping.h"
#include "server/viewer/viewer_observer.h"
#include "server/viewer/viewer_page.h"

namespace mambabev::server {
namespace {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;
using nlohmann::json;

FrameResult MakeResult(const std::string& session, int64_t frame_index, int detections) {
  FrameResult r;
  r.session_id = session;
  r.frame_index = frame_index;
  r.timestamp_us = 1'000'000 + frame_index * 500'000;
  r.timings.total_us = 1000 + frame_index;
  for (int i = 0; i < detections; ++i) {
    Detection d;
    d.label = i % 10;
    d.class_name = "car";
    d.score = 0.9f - 0.001f * i;
    d.ego.center = {1.5 * i + frame_index, -0.5 * i, 0.8};
    d.ego.size = {1.9, 4.5, 1.6};
    d.ego.yaw = 0.1 * i;
    r.detections.push_back(d);
  }
  return r;
}

// Bytes that stand for a camera's encoded image (the viewer never decodes them).
std::string ImageBytes(const std::string& camera, int64_t timestamp_us) {
  return std::string("\xFF\xD8\x00\x01", 4) + camera + std::to_string(timestamp_us);
}

// An admitted frame: the ego turned by 0.4 rad at (10.5, -3.25, 0.5); a JPEG front camera, a PNG
// back camera and a raw one (which has no image channel).
FrameRequest MakeFrame(const std::string& tenant, const std::string& session, int64_t timestamp_us) {
  FrameRequest frame;
  frame.tenant = tenant;
  frame.session_id = session;
  frame.timestamp_us = timestamp_us;
  frame.ego_pose.translation = {10.5, -3.25, 0.5};
  frame.ego_pose.rotation = {std::cos(0.2), 0.0, 0.0, std::sin(0.2)};
  const std::vector<std::pair<std::string, ImageEncoding>> cameras = {
      {"CAM_FRONT", ImageEncoding::kJpeg},
      {"CAM_BACK", ImageEncoding::kPng},
      {"CAM_RAW", ImageEncoding::kRawRgb8}};
  for (size_t i = 0; i < cameras.size(); ++i) {
    CameraInput& camera = frame.cameras.emplace_back();
    camera.name = cameras[i].first;
    camera.encoding = cameras[i].second;
    camera.data = ImageBytes(camera.name, timestamp_us);
    camera.cam_to_ego.translation = {1.0 + static_cast<double>(i), 0.0, 1.5};
  }
  return frame;
}

// Topic -> channel id of an advertisement.
std::map<std::string, uint32_t> ChannelsOf(const json& advertise) {
  EXPECT_EQ(advertise["op"], "advertise");
  std::map<std::string, uint32_t> channels;
  for (const json& channel : advertise["channels"]) channels[channel["topic"]] = channel["id"];
  return channels;
}

// A binary message-data frame.
struct MessageData {
  uint32_t subscription = 0;
  uint64_t receive_time_ns = 0;
  json message;
};

// A synchronous viewer. Reads block: a missing message shows as the test's CTest timeout.
class Client {
 public:
  // 101 when it connected (a refusal's status is HttpGet's to see). `receive_buffer_bytes` > 0 shrinks the
  // socket's receive buffer before connecting, so a client that stops reading backs up soon.
  int Connect(int port, const std::string& target = "/", const std::string& authorization = "",
              int receive_buffer_bytes = 0) {
    tcp::socket& socket = ws_.next_layer();
    socket.open(tcp::v4());
    if (receive_buffer_bytes > 0) {
      socket.set_option(asio::socket_base::receive_buffer_size(receive_buffer_bytes));
    }
    socket.connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port));
    ws_.set_option(websocket::stream_base::decorator([authorization](websocket::request_type& r) {
      r.set(http::field::sec_websocket_protocol, "foxglove.websocket.v1");
      if (!authorization.empty()) r.set(http::field::authorization, authorization);
    }));
    websocket::response_type response;
    beast::error_code ec;
    ws_.handshake(response, "127.0.0.1", target, ec);
    return ec ? 0 : static_cast<int>(response.result_int());
  }

  void Send(const json& message) {
    ws_.text(true);
    ws_.write(asio::buffer(message.dump()));
  }
  void SendBinary(const std::string& bytes) {
    ws_.binary(true);
    ws_.write(asio::buffer(bytes));
  }

  // The next text message.
  json ReadText() {
    beast::flat_buffer buffer;
    ws_.read(buffer);
    EXPECT_TRUE(ws_.got_text());
    return json::parse(beast::buffers_to_string(buffer.data()));
  }
  // The next message, which must be message data.
  MessageData ReadData() {
    beast::flat_buffer buffer;
    ws_.read(buffer);
    EXPECT_TRUE(ws_.got_binary());
    return ParseData(beast::buffers_to_string(buffer.data()));
  }
  // The next message: message data, or nullopt for a text message (stored in *text).
  std::optional<MessageData> ReadAny(json* text) {
    beast::flat_buffer buffer;
    ws_.read(buffer);
    const std::string bytes = beast::buffers_to_string(buffer.data());
    if (ws_.got_text()) {
      *text = json::parse(bytes);
      return std::nullopt;
    }
    return ParseData(bytes);
  }

 private:
  static MessageData ParseData(const std::string& bytes) {
    MessageData data;
    EXPECT_GE(bytes.size(), 13u);
    EXPECT_EQ(bytes[0], 1);
    for (int i = 0; i < 4; ++i) data.subscription |= uint32_t{uint8_t(bytes[1 + i])} << (8 * i);
    for (int i = 0; i < 8; ++i) data.receive_time_ns |= uint64_t{uint8_t(bytes[5 + i])} << (8 * i);
    data.message = json::parse(bytes.substr(13));
    return data;
  }

  asio::io_context io_;
  websocket::stream<tcp::socket> ws_{io_};
};

// What an upgrade request may offer.
struct Upgrade {
  bool subprotocol = true;
  std::string authorization;
};

// GET `target` over plain HTTP, or as a WebSocket upgrade request: status and body (Beast's
// client handshake keeps a refusal's response to itself).
std::pair<int, std::string> HttpGet(int port, const std::string& target,
                                    std::optional<Upgrade> upgrade = std::nullopt) {
  asio::io_context io;
  tcp::socket socket(io);
  socket.connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port));
  http::request<http::empty_body> request(http::verb::get, target, 11);
  request.set(http::field::host, "127.0.0.1");
  if (upgrade) {
    request.set(http::field::connection, "Upgrade");
    request.set(http::field::upgrade, "websocket");
    request.set(http::field::sec_websocket_key, "dGhlIHNhbXBsZSBub25jZQ==");
    request.set(http::field::sec_websocket_version, "13");
    if (upgrade->subprotocol) {
      request.set(http::field::sec_websocket_protocol, "foxglove.websocket.v1");
    }
    if (!upgrade->authorization.empty()) {
      request.set(http::field::authorization, upgrade->authorization);
    }
  }
  http::write(socket, request);
  beast::flat_buffer buffer;
  http::response<http::string_body> response;
  http::read(socket, buffer, response);
  return {static_cast<int>(response.result_int()), response.body()};
}

class FoxgloveViewerTest : public ::testing::Test {
 protected:
  void StartViewer(ViewerOptions options = {}) {
    options.listen_address = "127.0.0.1:0";
    absl::StatusOr<std::unique_ptr<FoxgloveViewer>> started =
        FoxgloveViewer::Start(options, &registry_);
    ASSERT_TRUE(started.ok()) << started.status();
    viewer_ = *std::move(started);
  }
  // A tokens file: tok-a names tenant alpha, tok-b tenant beta.
  std::string TokensFile() {
    const std::string path = ::testing::TempDir() + "viewer_tokens_" + std::to_string(getpid());
    std::ofstream(path) << "tok-a alpha\ntok-b beta\n";
    return path;
  }
  // Connects and reads serverInfo.
  void Join(Client& client, const std::string& target = "/", const std::string& auth = "") {
    ASSERT_EQ(client.Connect(viewer_->port(), target, auth), 101);
    const json info = client.ReadText();
    ASSERT_EQ(info["op"], "serverInfo");
    EXPECT_EQ(info["name"], "mambabev-server");
    EXPECT_EQ(info["capabilities"], json::array());
  }

  // Returns once the viewer has handled every message `client` sent before (they are handled in
  // order, and an unknown channel is answered).
  static void Sync(Client& client) {
    client.Send({{"op", "subscribe"}, {"subscriptions", {{{"id", 999}, {"channelId", 999}}}}});
    ASSERT_EQ(client.ReadText()["message"], "subscribe: no channel 999");
  }
  static void Subscribe(Client& client, uint32_t subscription, uint32_t channel) {
    client.Send({{"op", "subscribe"},
                 {"subscriptions", {{{"id", subscription}, {"channelId", channel}}}}});
  }

  prometheus::Registry registry_;
  std::unique_ptr<FoxgloveViewer> viewer_;
};

TEST_F(FoxgloveViewerTest, AdvertisesASessionStreamsItsScenesInOrderAndUnadvertisesIt) {
  StartViewer();
  Client client;
  Join(client);
  viewer_->Publish("", MakeResult("s1", 0, 3));
  const json advertise = client.ReadText();
  ASSERT_EQ(advertise["op"], "advertise");
  ASSERT_EQ(advertise["channels"].size(), 1u);
  const json& channel = advertise["channels"][0];
  EXPECT_EQ(channel["topic"], "/sessions/s1/scene");
  EXPECT_EQ(channel["encoding"], "json");
  EXPECT_EQ(channel["schemaName"], "foxglove.SceneUpdate");
  EXPECT_EQ(channel["schemaEncoding"], "jsonschema");
  EXPECT_EQ(json::parse(channel["schema"].get<std::string>())["title"], "foxglove.SceneUpdate");
  const uint32_t channel_id = channel["id"];

  client.Send({{"op", "subscribe"}, {"subscriptions", {{{"id", 7}, {"channelId", channel_id}}}}});
  // The session's latest result first, then one per result in order.
  for (int frame = 0; frame < 5; ++frame) {
    if (frame > 0) viewer_->Publish("", MakeResult("s1", frame, 3 + frame));
    const MessageData data = client.ReadData();
    EXPECT_EQ(data.subscription, 7u);
    EXPECT_EQ(data.receive_time_ns, uint64_t(1'000'000 + frame * 500'000) * 1000);
    const json& entities = data.message["entities"];
    ASSERT_EQ(entities.size(), size_t(3 + frame + 1));  // the detections, then the ego
    for (int i = 0; i < 3 + frame; ++i) {
      const json& cube = entities[i]["cubes"][0];
      EXPECT_DOUBLE_EQ(cube["pose"]["position"]["x"].get<double>(), 1.5 * i + frame);
      EXPECT_DOUBLE_EQ(cube["pose"]["position"]["y"].get<double>(), -0.5 * i);
    }
    EXPECT_EQ(entities.back()["id"], "ego");
    EXPECT_EQ(entities.back()["metadata"][0]["value"], std::to_string(frame));
  }
  viewer_->EndSession("", "s1");
  const json unadvertise = client.ReadText();
  EXPECT_EQ(unadvertise["op"], "unadvertise");
  EXPECT_EQ(unadvertise["channelIds"], json::array({channel_id}));
}

TEST_F(FoxgloveViewerTest, ServesTheEgoAndCameraTransformsAndASubscribedCamerasBytesAsSent) {
  StartViewer();
  Client client;
  Join(client);
  viewer_->PublishAdmitted(MakeFrame("", "s1", 1'000'000));
  // The session's first frame: its scene channel, then the others (none for the raw camera).
  const std::map<std::string, uint32_t> scene = ChannelsOf(client.ReadText());
  ASSERT_EQ(scene.size(), 1u);
  ASSERT_EQ(scene.count("/sessions/s1/scene"), 1u);
  const json advertise = client.ReadText();
  std::map<std::string, uint32_t> channels = ChannelsOf(advertise);
  std::vector<std::string> topics;
  for (const auto& [topic, id] : channels) topics.push_back(topic);
  EXPECT_EQ(topics, (std::vector<std::string>{"/sessions/s1/CAM_BACK/image",
                                              "/sessions/s1/CAM_FRONT/image", "/sessions/s1/tf"}));
  EXPECT_EQ(advertise["channels"][0]["schemaName"], "foxglove.FrameTransform");
  EXPECT_EQ(advertise["channels"][1]["schemaName"], "foxglove.CompressedImage");
  EXPECT_EQ(json::parse(advertise["channels"][1]["schema"].get<std::string>())["title"],
            "foxglove.CompressedImage");
  viewer_->PublishAdmitted(MakeFrame("", "s1", 1'500'000));  // nobody subscribes: nothing sent
  EXPECT_EQ(viewer_->image_bytes_copied(), 0);

  Subscribe(client, 1, channels["/sessions/s1/tf"]);
  Subscribe(client, 2, channels["/sessions/s1/CAM_FRONT/image"]);
  Sync(client);
  const FrameRequest frame = MakeFrame("", "s1", 2'000'000);
  viewer_->PublishAdmitted(frame);
  // world -> ego, then ego -> each camera, then the subscribed camera's image.
  const MessageData ego = client.ReadData();
  EXPECT_EQ(ego.subscription, 1u);
  EXPECT_EQ(ego.receive_time_ns, 2'000'000'000u);
  EXPECT_EQ(ego.message["parent_frame_id"], "world");
  EXPECT_EQ(ego.message["child_frame_id"], "ego");
  EXPECT_EQ(ego.message["timestamp"], json({{"sec", 2}, {"nsec", 0}}));
  EXPECT_EQ(ego.message["translation"], json({{"x", 10.5}, {"y", -3.25}, {"z", 0.5}}));
  EXPECT_EQ(ego.message["rotation"],
            json({{"x", 0.0}, {"y", 0.0}, {"z", std::sin(0.2)}, {"w", std::cos(0.2)}}));
  for (const CameraInput& camera : frame.cameras) {
    const MessageData transform = client.ReadData();
    EXPECT_EQ(transform.subscription, 1u);
    EXPECT_EQ(transform.message["parent_frame_id"], "ego");
    EXPECT_EQ(transform.message["child_frame_id"], camera.name);
    EXPECT_EQ(transform.message["translation"]["x"], camera.cam_to_ego.translation[0]);
  }
  const MessageData image = client.ReadData();
  EXPECT_EQ(image.subscription, 2u);
  EXPECT_EQ(image.receive_time_ns, 2'000'000'000u);
  EXPECT_EQ(image.message["frame_id"], "CAM_FRONT");
  EXPECT_EQ(image.message["format"], "jpeg");
  std::string decoded;
  ASSERT_TRUE(absl::Base64Unescape(image.message["data"].get<std::string>(), &decoded));
  EXPECT_EQ(decoded, frame.cameras[0].data);
  // Only the subscribed camera's bytes were copied.
  EXPECT_EQ(viewer_->image_bytes_copied(), static_cast<int64_t>(frame.cameras[0].data.size()));

  viewer_->EndSession("", "s1");
  const json unadvertise = client.ReadText();  // no other message came before it
  EXPECT_EQ(unadvertise["op"], "unadvertise");
  std::vector<uint32_t> ids = {scene.begin()->second};
  for (const auto& [topic, id] : channels) ids.push_back(id);
  std::sort(ids.begin(), ids.end());
  EXPECT_EQ(unadvertise["channelIds"], json(ids));
}

TEST_F(FoxgloveViewerTest, NoImageIsCopiedOrSentWhileNobodySubscribesToItsCamera) {
  StartViewer();
  viewer_->PublishAdmitted(MakeFrame("", "s1", 1'000'000));  // no viewer
  Client client;
  Join(client);
  viewer_->PublishAdmitted(MakeFrame("", "s1", 2'000'000));
  ASSERT_EQ(ChannelsOf(client.ReadText()).count("/sessions/s1/scene"), 1u);
  std::map<std::string, uint32_t> channels = ChannelsOf(client.ReadText());
  Subscribe(client, 1, channels["/sessions/s1/tf"]);
  Subscribe(client, 2, channels["/sessions/s1/CAM_BACK/image"]);
  client.Send({{"op", "unsubscribe"}, {"subscriptionIds", {2}}});
  Sync(client);
  for (int64_t t = 3'000'000; t <= 5'000'000; t += 1'000'000) {
    viewer_->PublishAdmitted(MakeFrame("", "s1", t));
    for (int transform = 0; transform < 4; ++transform) {
      EXPECT_EQ(client.ReadData().receive_time_ns, static_cast<uint64_t>(t) * 1000);
    }
  }
  viewer_->EndSession("", "s1");
  EXPECT_EQ(client.ReadText()["op"], "unadvertise");  // no image came before it
  EXPECT_EQ(viewer_->image_bytes_copied(), 0);
}

TEST_F(FoxgloveViewerTest, AdmittedFramesPastThePendingLimitAreSkippedAndCountedNeverLost) {
  ViewerOptions options;
  options.max_pending_frames = 1;
  options.max_queued_messages = 4096;  // the viewer's queue skips nothing here
  StartViewer(options);
  Client client;
  Join(client);
  viewer_->PublishAdmitted(MakeFrame("", "s1", 1'000'000));
  client.ReadText();  // the scene channel
  std::map<std::string, uint32_t> channels = ChannelsOf(client.ReadText());
  Subscribe(client, 1, channels["/sessions/s1/tf"]);
  Subscribe(client, 2, channels["/sessions/s1/CAM_FRONT/image"]);
  Sync(client);
  constexpr int kFrames = 200;
  for (int i = 1; i <= kFrames; ++i) viewer_->PublishAdmitted(MakeFrame("", "s1", 1'000'000 + i));
  viewer_->EndSession("", "s1");
  // Each frame handed over arrives whole (four transforms, then its image), in order.
  int received = 0;
  int64_t image_bytes = 0;
  uint64_t last_time = 0;
  json text;
  while (std::optional<MessageData> data = client.ReadAny(&text)) {
    EXPECT_GT(data->receive_time_ns, last_time);
    for (int transform = 1; transform < 4; ++transform) {
      EXPECT_EQ(client.ReadData().receive_time_ns, data->receive_time_ns);
    }
    const MessageData image = client.ReadData();
    EXPECT_EQ(image.subscription, 2u);
    EXPECT_EQ(image.receive_time_ns, data->receive_time_ns);
    image_bytes += static_cast<int64_t>(
        ImageBytes("CAM_FRONT", static_cast<int64_t>(data->receive_time_ns / 1000)).size());
    last_time = data->receive_time_ns;
    ++received;
  }
  EXPECT_EQ(text["op"], "unadvertise");
  EXPECT_EQ(received + viewer_->skipped_messages(), kFrames);
  EXPECT_EQ(viewer_->image_bytes_copied(), image_bytes);  // a skipped frame copies nothing
}

TEST_F(FoxgloveViewerTest, AViewerSeesOnlyItsTenantsTransformAndCameraChannels) {
  ViewerOptions options;
  options.auth_tokens_file = TokensFile();
  StartViewer(options);
  Client alpha, beta;
  Join(alpha, "/?token=tok-a");
  Join(beta, "/?token=tok-b");
  viewer_->PublishAdmitted(MakeFrame("beta", "b1", 1'000'000));
  viewer_->PublishAdmitted(MakeFrame("alpha", "a1", 1'000'000));
  ASSERT_EQ(ChannelsOf(beta.ReadText()).count("/tenants/beta/sessions/b1/scene"), 1u);
  std::map<std::string, uint32_t> beta_channels = ChannelsOf(beta.ReadText());
  ASSERT_EQ(beta_channels.count("/tenants/beta/sessions/b1/CAM_FRONT/image"), 1u);
  // beta's session came first: alpha's first advertisements are its own.
  ASSERT_EQ(ChannelsOf(alpha.ReadText()).count("/tenants/alpha/sessions/a1/scene"), 1u);
  ASSERT_EQ(ChannelsOf(alpha.ReadText()).count("/tenants/alpha/sessions/a1/tf"), 1u);
  for (const auto& [topic, id] : beta_channels) {
    Subscribe(alpha, id, id);
    EXPECT_EQ(alpha.ReadText()["message"], "subscribe: no channel " + std::to_string(id));
  }
  Sync(alpha);
  viewer_->PublishAdmitted(MakeFrame("beta", "b1", 2'000'000));
  viewer_->EndSession("beta", "b1");
  viewer_->EndSession("alpha", "a1");
  EXPECT_EQ(alpha.ReadText()["op"], "unadvertise");  // alpha got nothing of beta's frame
  EXPECT_EQ(beta.ReadText()["op"], "unadvertise");
  EXPECT_EQ(viewer_->image_bytes_copied(), 0);
}

TEST_F(FoxgloveViewerTest, AViewerSeesOnlyItsTenantsSessionsAndAnUnknownTokenIsRefused) {
  ViewerOptions options;
  options.auth_tokens_file = TokensFile();
  StartViewer(options);
  EXPECT_EQ(HttpGet(viewer_->port(), "/", Upgrade{}).first, 401);
  EXPECT_EQ(HttpGet(viewer_->port(), "/?token=tok-x", Upgrade{}).first, 401);
  EXPECT_EQ(HttpGet(viewer_->port(), "/", Upgrade{true, "Bearer tok-x"}).first, 401);
  EXPECT_EQ(viewer_->refused_upgrades("unauthenticated"), 3);

  Client alpha, beta;
  Join(alpha, "/?token=tok-a");
  Join(beta, "/", "Bearer tok-b");
  viewer_->Publish("beta", MakeResult("b1", 0, 1));
  viewer_->Publish("alpha", MakeResult("a1", 0, 2));
  const json beta_channel = beta.ReadText()["channels"][0];
  EXPECT_EQ(beta_channel["topic"], "/tenants/beta/sessions/b1/scene");
  // beta's session came first: alpha's first advertisement is its own.
  const json alpha_channel = alpha.ReadText()["channels"][0];
  EXPECT_EQ(alpha_channel["topic"], "/tenants/alpha/sessions/a1/scene");

  alpha.Send({{"op", "subscribe"},
              {"subscriptions", {{{"id", 1}, {"channelId", beta_channel["id"]}}}}});
  const json refused = alpha.ReadText();
  EXPECT_EQ(refused["op"], "status");
  EXPECT_EQ(refused["level"], 2);
  EXPECT_EQ(refused["message"], "subscribe: no channel " + beta_channel["id"].dump());
  alpha.Send({{"op", "subscribe"},
              {"subscriptions", {{{"id", 2}, {"channelId", alpha_channel["id"]}}}}});
  EXPECT_EQ(alpha.ReadData().message["entities"].size(), 3u);
  viewer_->EndSession("beta", "b1");
  viewer_->EndSession("alpha", "a1");
  EXPECT_EQ(alpha.ReadText()["channelIds"], json::array({alpha_channel["id"]}));
  EXPECT_EQ(beta.ReadText()["channelIds"], json::array({beta_channel["id"]}));
}

TEST_F(FoxgloveViewerTest, RefusesViewersPastTheLimitAndUpgradesWithoutTheSubprotocol) {
  ViewerOptions options;
  options.max_viewers = 2;
  StartViewer(options);
  Client first, second;
  Join(first);
  Join(second);
  EXPECT_EQ(HttpGet(viewer_->port(), "/", Upgrade{}).first, 503);
  EXPECT_EQ(viewer_->refused_upgrades("viewer_limit"), 1);
  EXPECT_EQ(HttpGet(viewer_->port(), "/", Upgrade{false, ""}).first, 400);
  EXPECT_EQ(viewer_->refused_upgrades("bad_request"), 1);
}

TEST_F(FoxgloveViewerTest, ClientsOnlyReadEveryOtherOperationIsAnsweredWithAnError) {
  StartViewer();
  Client client;
  Join(client);
  client.Send({{"op", "advertise"}, {"channels", {{{"id", 1}, {"topic", "/x"}}}}});
  EXPECT_EQ(client.ReadText()["message"], "advertise is not supported: this server is read-only");
  client.Send({{"op", "setParameters"}, {"parameters", json::array()}});
  EXPECT_EQ(client.ReadText()["message"],
            "setParameters is not supported: this server is read-only");
  client.SendBinary(std::string("\x01\x01\x00\x00\x00{}", 7));
  EXPECT_EQ(client.ReadText()["message"],
            "binary client messages are not supported: this server is read-only");
  client.Send({{"op", "subscribe"}, {"subscriptions", {{{"id", 1}, {"channelId", 99}}}}});
  EXPECT_EQ(client.ReadText()["message"], "subscribe: no channel 99");
  client.Send(json("not an object"));
  const json status = client.ReadText();
  EXPECT_EQ(status["op"], "status");
  EXPECT_EQ(status["level"], 2);
  // Still served.
  viewer_->Publish("", MakeResult("s1", 0, 1));
  EXPECT_EQ(client.ReadText()["op"], "advertise");
}

TEST_F(FoxgloveViewerTest, AViewerThatStopsReadingSkipsMessagesAndTheOthersGetEveryOne) {
  ViewerOptions options;
  options.max_queued_messages = 2;
  StartViewer(options);
  Client fast, slow;
  Join(fast);
  ASSERT_EQ(slow.Connect(viewer_->port(), "/", "", 4096), 101);
  ASSERT_EQ(slow.ReadText()["op"], "serverInfo");
  constexpr int kDetections = 300;  // ~200 KB a message
  viewer_->Publish("", MakeResult("s1", 0, kDetections));
  const uint32_t channel = fast.ReadText()["channels"][0]["id"];
  ASSERT_EQ(slow.ReadText()["channels"][0]["id"], channel);
  for (Client* client : {&fast, &slow}) {
    client->Send({{"op", "subscribe"}, {"subscriptions", {{{"id", 1}, {"channelId", channel}}}}});
    ASSERT_EQ(client->ReadData().message["entities"].size(), size_t(kDetections + 1));
  }
  // The slow viewer reads nothing more while the fast one takes every message (each result is
  // published once the fast viewer has the previous one).
  constexpr int kFrames = 60;  // ~12 MB: more than both sockets' buffers hold
  for (int frame = 1; frame <= kFrames; ++frame) {
    viewer_->Publish("", MakeResult("s1", frame, kDetections));
    const MessageData data = fast.ReadData();
    ASSERT_EQ(data.message["entities"].back()["metadata"][0]["value"], std::to_string(frame));
  }
  viewer_->EndSession("", "s1");
  EXPECT_EQ(fast.ReadText()["op"], "unadvertise");
  const int64_t skipped = viewer_->skipped_messages();
  EXPECT_GT(skipped, 0);
  // Every message the slow viewer did not skip arrives, in order, then the unadvertisement.
  int received = 0;
  int64_t last_frame = 0;
  json text;
  while (std::optional<MessageData> data = slow.ReadAny(&text)) {
    const int64_t frame =
        std::stoll(data->message["entities"].back()["metadata"][0]["value"].get<std::string>());
    EXPECT_GT(frame, last_frame);
    last_frame = frame;
    ++received;
  }
  EXPECT_EQ(text["op"], "unadvertise");
  EXPECT_EQ(received + skipped, kFrames);
}

// The queue's byte limit binds where its message count would not: a viewer that stops reading
// holds at most max_queued_bytes of messages, and a message larger than the limit is never sent.
TEST_F(FoxgloveViewerTest, AViewersQueueHoldsAtMostItsBytesAndNoMessageLargerIsSent) {
  ViewerOptions options;
  options.max_queued_messages = 1000;
  options.max_queued_bytes = 600'000;  // about three 200 KB scenes
  StartViewer(options);
  Client slow;
  ASSERT_EQ(slow.Connect(viewer_->port(), "/", "", 4096), 101);
  ASSERT_EQ(slow.ReadText()["op"], "serverInfo");
  constexpr int kDetections = 300;
  viewer_->Publish("", MakeResult("s1", 0, kDetections));
  const uint32_t channel = slow.ReadText()["channels"][0]["id"];
  Subscribe(slow, 1, channel);
  ASSERT_EQ(slow.ReadData().message["entities"].size(), size_t(kDetections + 1));
  constexpr int kFrames = 60;
  for (int frame = 1; frame <= kFrames; ++frame) {
    viewer_->Publish("", MakeResult("s1", frame, kDetections));
  }
  viewer_->EndSession("", "s1");
  int received = 0;
  json text;
  while (slow.ReadAny(&text).has_value()) ++received;
  EXPECT_EQ(text["op"], "unadvertise");
  const int64_t skipped = viewer_->skipped_messages();
  EXPECT_EQ(received + skipped, kFrames);
  // Its socket buffers (4 KB asked) and the queue hold far fewer than 60 messages of ~200 KB.
  EXPECT_GT(skipped, kFrames / 2);

  viewer_->Publish("", MakeResult("s2", 0, 10));
  const uint32_t big = slow.ReadText()["channels"][0]["id"];
  Subscribe(slow, 2, big);
  ASSERT_EQ(slow.ReadData().message["entities"].size(), size_t(11));
  // A scene far larger than the limit (4000 detections, ~2.7 MB) is skipped with the queue empty.
  const int64_t before = viewer_->skipped_messages();
  viewer_->Publish("", MakeResult("s2", 1, 4000));
  viewer_->Publish("", MakeResult("s2", 2, 10));
  const MessageData next = slow.ReadData();
  EXPECT_EQ(next.message["entities"].size(), size_t(11));  // the large one never came
  EXPECT_EQ(viewer_->skipped_messages(), before + 1);
}

TEST(ViewerMessageBytesBoundTest, IsEveryViewersQueueAndThePendingFrames) {
  ViewerOptions options;
  options.max_viewers = 3;
  options.max_queued_bytes = 1000;
  options.max_pending_frame_bytes = 500;
  EXPECT_EQ(ViewerMessageBytesBound(options), 3500);
}

// Whether a GET on a fresh connection is answered at all (false: closed without a response).
bool Answered(int port) {
  asio::io_context io;
  tcp::socket socket(io);
  socket.connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port));
  http::request<http::empty_body> request(http::verb::get, "/", 11);
  beast::error_code ec;
  http::write(socket, request, ec);
  beast::flat_buffer buffer;
  http::response<http::string_body> response;
  http::read(socket, buffer, response, ec);
  return !ec;
}

TEST_F(FoxgloveViewerTest, ConnectionsPastTheOpenRequestLimitAreClosedAtOnce) {
  StartViewer();
  asio::io_context io;
  std::vector<std::unique_ptr<tcp::socket>> idle;  // connected, never sending
  for (int i = 0; i < 64; ++i) {
    idle.push_back(std::make_unique<tcp::socket>(io));
    idle.back()->connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), viewer_->port()));
  }
  // Accepted after the 64 (in connection order), while they hold every slot.
  EXPECT_FALSE(Answered(viewer_->port()));
  idle.clear();
  bool answered = false;
  for (int attempt = 0; attempt < 100 && !answered; ++attempt) {
    answered = Answered(viewer_->port());
    if (!answered) usleep(20'000);  // the viewer is still closing the idle ones
  }
  EXPECT_TRUE(answered);
}

TEST_F(FoxgloveViewerTest, ServesThePageAtTheRoot) {
  StartViewer();
  const auto [status, body] = HttpGet(viewer_->port(), "/");
  EXPECT_EQ(status, 200);
  EXPECT_EQ(body, std::string(ViewerPage()));
  EXPECT_NE(body.find("foxglove.websocket.v1"), std::string::npos);
  EXPECT_EQ(HttpGet(viewer_->port(), "/metrics").first, 404);
}

TEST_F(FoxgloveViewerTest, PublishKeepsNothingWithoutViewersAndAdvertisesLiveSessionsToANewOne) {
  StartViewer();
  viewer_->Publish("", MakeResult("before", 0, 1));  // nobody watches: dropped
  Client first;
  Join(first);
  viewer_->Publish("", MakeResult("s1", 0, 1));
  const uint32_t channel = first.ReadText()["channels"][0]["id"];
  Client second;
  Join(second);  // sees s1 (advertised at once), never "before"
  const json advertise = second.ReadText();
  ASSERT_EQ(advertise["channels"].size(), 1u);
  EXPECT_EQ(advertise["channels"][0]["topic"], "/sessions/s1/scene");
  EXPECT_EQ(advertise["channels"][0]["id"], channel);
}

// Counts the events the viewer's link acts on (ForwardingObserver's test covers the rest).
class ResultAndEndCounter final : public ServerObserver {
 public:
  void OnFrameAdmitted(const FrameRequest&) override { ++admitted; }
  void OnFrameResult(const std::string&, const FrameResult&) override { ++results; }
  void OnSessionEnded(const std::string&, const std::string&, SessionEndReason) override {
    ++ends;
  }
  int admitted = 0;
  int results = 0;
  int ends = 0;
};

TEST_F(FoxgloveViewerTest, TheObserverPassesEventsOnAndKeepsARestartedScenesChannel) {
  StartViewer();
  ResultAndEndCounter next;
  ViewerObserver observer(viewer_.get(), &next);
  Client client;
  Join(client);
  observer.OnFrameResult("", MakeResult("s1", 0, 1));
  const uint32_t channel = client.ReadText()["channels"][0]["id"];
  observer.OnSessionEnded("", "s1", SessionEndReason::kSceneRestart);
  client.Send({{"op", "subscribe"}, {"subscriptions", {{{"id", 1}, {"channelId", channel}}}}});
  EXPECT_EQ(client.ReadData().subscription, 1u);  // the channel outlived the restart
  observer.OnFrameAdmitted(MakeFrame("", "s1", 3'000'000));
  EXPECT_EQ(ChannelsOf(client.ReadText()).count("/sessions/s1/tf"), 1u);
  observer.OnSessionEnded("", "s1", SessionEndReason::kIdleTtl);
  EXPECT_EQ(client.ReadText()["channelIds"].size(), 4u);  // scene, tf, two cameras
  EXPECT_EQ(next.admitted, 1);
  EXPECT_EQ(next.results, 1);
  EXPECT_EQ(next.ends, 2);
}

}  // namespace
}  // namespace mambabev::server
