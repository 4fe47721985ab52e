#include "server/viewer/foxglove_viewer.h"

#include <array>
#include <chrono>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <string_view>
#include <utility>
#include <vector>

#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <nlohmann/json.hpp>
#include <prometheus/counter.h>
#include <prometheus/gauge.h>

#include "foxglove/scene_messages.h"
#include "server/grpc/convert.h"
#include "server/grpc/tenant_auth.h"
#include "server/grpc/watch_hub.h"
#include "server/viewer/viewer_page.h"

namespace mambabev::server {
namespace {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;
using nlohmann::json;
using Request = http::request<http::string_body>;

constexpr char kSubprotocol[] = "foxglove.websocket.v1";
constexpr uint8_t kMessageDataOpcode = 0x01;
// A message-data frame's header: opcode, subscription id (u32 LE), receive time (u64 LE, ns).
constexpr size_t kMessageDataHeaderBytes = 1 + 4 + 8;
constexpr size_t kMaxClientMessageBytes = 64 * 1024;
constexpr size_t kMaxRequestHeaderBytes = 8 * 1024;
constexpr auto kRequestTimeout = std::chrono::seconds(10);
// Connections not yet answered or upgraded; more are closed at once.
constexpr int kMaxOpenRequests = 64;
// Past max_queued_messages * this (+ kControlSlack), a viewer's queue of advertisements and
// statuses overflows and the viewer is disconnected.
constexpr size_t kControlFactor = 4;
constexpr size_t kControlSlack = 64;

// The topics of a session's channels begin with this.
std::string SessionTopic(const std::string& tenant, const std::string& session_id) {
  const std::string session = "/sessions/" + session_id;
  return tenant.empty() ? session : "/tenants/" + tenant + session;
}

// The receive time of a message about the frame at `timestamp_us`.
uint64_t ReceiveTimeNs(int64_t timestamp_us) { return static_cast<uint64_t>(timestamp_us) * 1000u; }

const char* CompressedImageFormat(ImageEncoding encoding) {
  switch (encoding) {
    case ImageEncoding::kJpeg: return "jpeg";
    case ImageEncoding::kPng: return "png";
    case ImageEncoding::kRawRgb8: return nullptr;
  }
  return nullptr;
}

v1::Pose WirePose(const Pose& pose) {
  v1::Pose wire;
  wire.mutable_translation()->set_x(pose.translation[0]);
  wire.mutable_translation()->set_y(pose.translation[1]);
  wire.mutable_translation()->set_z(pose.translation[2]);
  wire.mutable_rotation()->set_w(pose.rotation[0]);
  wire.mutable_rotation()->set_x(pose.rotation[1]);
  wire.mutable_rotation()->set_y(pose.rotation[2]);
  wire.mutable_rotation()->set_z(pose.rotation[3]);
  return wire;
}

// What PublishAdmitted hands the io thread of one admitted frame.
struct AdmittedFrame {
  struct Camera {
    std::string name;
    const char* format = nullptr;  // CompressedImage's; nullptr: a raw camera (no image channel)
    Pose cam_to_ego;
    std::optional<std::string> data;  // the bytes as sent, when some viewer subscribes
  };
  SessionKey key;
  int64_t timestamp_us = 0;
  Pose ego_pose;
  std::vector<Camera> cameras;
  // The session's tf and camera channels are to be created (its first frame seen).
  bool describes = false;
};

int HexDigit(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

// A query component with its %XX escapes and '+' decoded.
std::string PercentDecoded(std::string_view text) {
  std::string out;
  for (size_t i = 0; i < text.size(); ++i) {
    if (text[i] == '%' && i + 2 < text.size() && HexDigit(text[i + 1]) >= 0 &&
        HexDigit(text[i + 2]) >= 0) {
      out.push_back(static_cast<char>(HexDigit(text[i + 1]) * 16 + HexDigit(text[i + 2])));
      i += 2;
    } else {
      out.push_back(text[i] == '+' ? ' ' : text[i]);
    }
  }
  return out;
}

std::string_view PathOf(std::string_view target) { return target.substr(0, target.find('?')); }

// The decoded value of `name` in the target's query; nullopt when absent.
std::optional<std::string> QueryParameter(std::string_view target, std::string_view name) {
  const size_t question = target.find('?');
  if (question == std::string_view::npos) return std::nullopt;
  std::string_view query = target.substr(question + 1);
  while (!query.empty()) {
    const size_t amp = query.find('&');
    const std::string_view pair = query.substr(0, amp);
    const size_t eq = pair.find('=');
    if (PercentDecoded(pair.substr(0, eq)) == name) {
      return eq == std::string_view::npos ? std::string() : PercentDecoded(pair.substr(eq + 1));
    }
    if (amp == std::string_view::npos) break;
    query.remove_prefix(amp + 1);
  }
  return std::nullopt;
}

// Whether the upgrade request offers the Foxglove subprotocol.
bool OffersSubprotocol(const Request& request) {
  const beast::string_view header = request[http::field::sec_websocket_protocol];
  const std::string_view offered(header.data(), header.size());
  size_t start = 0;
  while (start <= offered.size()) {
    size_t end = offered.find(',', start);
    if (end == std::string_view::npos) end = offered.size();
    std::string_view item = offered.substr(start, end - start);
    while (!item.empty() && item.front() == ' ') item.remove_prefix(1);
    while (!item.empty() && item.back() == ' ') item.remove_suffix(1);
    if (item == kSubprotocol) return true;
    start = end + 1;
  }
  return false;
}

json StatusMessage(int level, const std::string& message) {
  return {{"op", "status"}, {"level", level}, {"message", message}};
}
constexpr int kStatusError = 2;

class ViewerSession;
class HttpSession;

}  // namespace

// The viewer's state; everything but Publish, EndSession, Stop and the counters runs on the io
// thread only.
class FoxgloveViewer::Impl {
 public:
  Impl(const ViewerOptions& options, TenantAuthenticator auth, prometheus::Registry* registry);

  absl::Status Listen();
  void StartThread();

  // Any thread.
  void Publish(const std::string& tenant, const FrameResult& result);
  void PublishAdmitted(const FrameRequest& frame);
  int64_t image_bytes_copied() const { return static_cast<int64_t>(image_bytes_.Value()); }
  void EndSession(const std::string& tenant, const std::string& session_id);
  void Stop();
  int port() const { return port_; }
  int64_t skipped_messages() const {
    return static_cast<int64_t>(skipped_viewer_queue_.Value() + skipped_pending_.Value());
  }
  int64_t refused(const std::string& reason) const;

  // Io thread: the connections' calls.
  void OnRequest(const std::shared_ptr<HttpSession>& http, Request request);
  void OnJoined(const std::shared_ptr<ViewerSession>& viewer);
  void OnLeft(ViewerSession* viewer);
  void OnClientText(ViewerSession& viewer, const std::string& text);
  void CountSkipped() { skipped_viewer_queue_.Increment(); }
  void CountSlowDisconnect() { slow_disconnects_.Increment(); }
  size_t max_queued_messages() const { return options_.max_queued_messages; }
  int64_t max_queued_bytes() const { return options_.max_queued_bytes; }
  const std::string& server_name() const { return options_.server_name; }

 private:
  struct Channel {
    uint32_t id = 0;
    std::string topic;
    const char* schema_name = nullptr;
  };
  // A live session's channels.
  struct LiveSession {
    std::string tenant;
    Channel scene;
    // From the session's first admitted frame seen on.
    std::optional<Channel> transforms;
    std::map<std::string, Channel> cameras;  // by camera name: the JPEG and PNG cameras
    // The session's latest result (a new scene subscription's first message) and, once a
    // subscriber needed it, its message.
    std::shared_ptr<const FrameResult> latest;
    std::shared_ptr<const std::string> latest_message;
  };
  // What the viewers subscribe to of a session's tf and camera channels (PublishAdmitted's
  // question, asked on the admitting thread).
  struct Interest {
    bool transforms = false;
    std::set<std::string> cameras;
    bool any() const { return transforms || !cameras.empty(); }
  };

  void Accept();
  void OnResult(const std::string& tenant, const std::shared_ptr<const FrameResult>& result);
  void OnAdmitted(const AdmittedFrame& frame);
  void OnSessionEnded(const SessionKey& key);
  // The session's entry, created (and its scene channel advertised) when new.
  LiveSession& Session(const SessionKey& key);
  // Creates the session's tf and camera channels from its first admitted frame and advertises them.
  void Describe(LiveSession& session, const AdmittedFrame& frame);
  void Advertise(const LiveSession& session, const std::vector<const Channel*>& channels);
  // `payload` to every subscriber of the session's channel.
  void SendToSubscribers(const LiveSession& session, uint32_t channel_id, uint64_t receive_time_ns,
                         const std::shared_ptr<const std::string>& payload);
  // Publishes to PublishAdmitted what the viewers subscribe to, after any change.
  void UpdateInterest();
  json Advertisement(const Channel& channel) const;
  // The SceneUpdate of the session's latest result, built on first use.
  static const std::shared_ptr<const std::string>& LatestMessage(LiveSession& session);
  // The channel and its session, when the viewer may see it; {nullptr, nullptr} otherwise.
  std::pair<LiveSession*, const Channel*> VisibleChannel(const ViewerSession& viewer,
                                                         uint32_t channel_id);
  void Subscribe(ViewerSession& viewer, const json& subscriptions);
  void Unsubscribe(ViewerSession& viewer, const json& subscription_ids);
  void Refuse(const std::shared_ptr<HttpSession>& http, http::status status,
              prometheus::Counter& counter, const std::string& why);
  void UpdateViewerCount();

  const ViewerOptions options_;
  const TenantAuthenticator auth_;
  const std::map<std::string, std::string> schemas_ = {
      {foxglove::kSceneUpdateSchema, foxglove::SchemaText(foxglove::kSceneUpdateSchema)},
      {foxglove::kFrameTransformSchema, foxglove::SchemaText(foxglove::kFrameTransformSchema)},
      {foxglove::kCompressedImageSchema, foxglove::SchemaText(foxglove::kCompressedImageSchema)}};

  prometheus::Gauge& viewers_gauge_;
  prometheus::Family<prometheus::Counter>& refused_;
  prometheus::Counter& refused_unauthenticated_;
  prometheus::Counter& refused_limit_;
  prometheus::Counter& refused_bad_request_;
  prometheus::Family<prometheus::Counter>& skipped_;
  prometheus::Counter& skipped_viewer_queue_;
  prometheus::Counter& skipped_pending_;
  prometheus::Counter& slow_disconnects_;
  prometheus::Counter& image_bytes_;

  // Destroyed after the members below (the acceptor, the viewer table); the handlers it still
  // holds then (connections, posted results) touch none of this class's members.
  asio::io_context io_{1};
  asio::executor_work_guard<asio::io_context::executor_type> work_ = asio::make_work_guard(io_);
  tcp::acceptor acceptor_{io_};
  int port_ = 0;
  std::thread thread_;
  std::atomic<bool> stopped_{false};
  // Viewers connected or in their handshake (Publish reads it without the io thread).
  std::atomic<int> viewer_count_{0};
  std::atomic<int> pending_results_{0};
  std::atomic<int> pending_frames_{0};
  std::atomic<int64_t> pending_frame_bytes_{0};  // camera bytes the pending frames hold
  // Sessions whose tf and camera channels exist or are being created (by a frame handed over),
  // with what the viewers subscribe to of them. Written by the io thread, and by PublishAdmitted
  // for a session's first frame.
  std::mutex interest_mu_;
  std::map<SessionKey, Interest> interest_;
  // HttpSessions alive (kMaxOpenRequests).
  const std::shared_ptr<std::atomic<int>> open_requests_ = std::make_shared<std::atomic<int>>(0);

  // Io thread only.
  std::map<ViewerSession*, std::shared_ptr<ViewerSession>> viewers_;
  std::map<SessionKey, LiveSession> sessions_;
  uint32_t next_channel_id_ = 1;
};

namespace {

// One Foxglove WebSocket connection, from its upgrade on. Io thread only; kept alive by its
// pending operations and by the viewer's table.
class ViewerSession : public std::enable_shared_from_this<ViewerSession> {
 public:
  // `sees_all`: open server (every tenant's sessions); else only `tenant`'s.
  ViewerSession(tcp::socket socket, std::string tenant, bool sees_all, FoxgloveViewer::Impl* viewer)
      : ws_(std::move(socket)), tenant_(std::move(tenant)), sees_all_(sees_all), viewer_(viewer) {}

  void Accept(Request request) {
    upgrade_ = std::move(request);
    ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
    const std::string server_name = viewer_->server_name();
    ws_.set_option(websocket::stream_base::decorator([server_name](websocket::response_type& r) {
      r.set(http::field::sec_websocket_protocol, kSubprotocol);
      r.set(http::field::server, server_name);
    }));
    ws_.read_message_max(kMaxClientMessageBytes);
    ws_.async_accept(upgrade_, [self = shared_from_this()](beast::error_code ec) {
      if (ec) return self->Close();
      self->joined_ = true;
      self->viewer_->OnJoined(self);
      self->Read();
    });
  }

  bool joined() const { return joined_; }
  bool Sees(const std::string& tenant) const { return sees_all_ || tenant == tenant_; }
  // Subscription id -> channel id.
  std::map<uint32_t, uint32_t>& subscriptions() { return subscriptions_; }

  // A JSON text message; disconnects the viewer when its queue overflows.
  void SendText(const json& message) {
    if (closed_) return;
    if (queue_.size() >= viewer_->max_queued_messages() * kControlFactor + kControlSlack) {
      viewer_->CountSlowDisconnect();
      return Close();
    }
    queue_.push_back({false, {}, std::make_shared<const std::string>(message.dump())});
    Write();
  }

  // A message-data frame; false (nothing queued) when the queue is full.
  bool SendData(uint32_t subscription_id, uint64_t receive_time_ns,
                const std::shared_ptr<const std::string>& payload) {
    if (closed_) return true;
    if (queue_.size() >= viewer_->max_queued_messages()) return false;
    const int64_t bytes = static_cast<int64_t>(payload->size());
    if (queued_bytes_ + bytes > viewer_->max_queued_bytes()) return false;
    queued_bytes_ += bytes;
    Outgoing out{true, {}, payload};
    out.header[0] = static_cast<char>(kMessageDataOpcode);
    for (int i = 0; i < 4; ++i) out.header[1 + i] = static_cast<char>(subscription_id >> (8 * i));
    for (int i = 0; i < 8; ++i) out.header[5 + i] = static_cast<char>(receive_time_ns >> (8 * i));
    queue_.push_back(std::move(out));
    Write();
    return true;
  }

  // Ends the connection; its pending operations finish with an error.
  void Close() {
    if (closed_) return;
    closed_ = true;
    beast::error_code ignored;
    beast::get_lowest_layer(ws_).socket().shutdown(tcp::socket::shutdown_both, ignored);
    beast::get_lowest_layer(ws_).socket().close(ignored);
    viewer_->OnLeft(this);
  }

 private:
  struct Outgoing {
    bool binary = false;
    std::array<char, kMessageDataHeaderBytes> header{};
    std::shared_ptr<const std::string> payload;
  };

  void Read() {
    ws_.async_read(read_buffer_, [self = shared_from_this()](beast::error_code ec, size_t) {
      if (ec) return self->Close();
      if (self->ws_.got_text()) {
        self->viewer_->OnClientText(*self, beast::buffers_to_string(self->read_buffer_.data()));
      } else {
        self->SendText(StatusMessage(
            kStatusError, "binary client messages are not supported: this server is read-only"));
      }
      self->read_buffer_.consume(self->read_buffer_.size());
      if (!self->closed_) self->Read();
    });
  }

  void Write() {
    if (writing_ || queue_.empty() || closed_) return;
    writing_ = true;
    const Outgoing& out = queue_.front();
    auto done = [self = shared_from_this()](beast::error_code ec, size_t) {
      self->writing_ = false;
      if (ec) return self->Close();
      if (self->queue_.front().binary) {
        self->queued_bytes_ -= static_cast<int64_t>(self->queue_.front().payload->size());
      }
      self->queue_.pop_front();
      self->Write();
    };
    ws_.binary(out.binary);
    if (out.binary) {
      const std::array<asio::const_buffer, 2> buffers = {asio::buffer(out.header),
                                                         asio::buffer(*out.payload)};
      ws_.async_write(buffers, std::move(done));
    } else {
      ws_.async_write(asio::buffer(*out.payload), std::move(done));
    }
  }

  websocket::stream<beast::tcp_stream> ws_;
  const std::string tenant_;
  const bool sees_all_;
  FoxgloveViewer::Impl* const viewer_;
  Request upgrade_;
  beast::flat_buffer read_buffer_;
  std::deque<Outgoing> queue_;  // front: being written while writing_
  int64_t queued_bytes_ = 0;     // payload bytes of the message data frames in queue_
  bool writing_ = false;
  bool joined_ = false;
  bool closed_ = false;
  std::map<uint32_t, uint32_t> subscriptions_;
};

// One HTTP request: the page, or a WebSocket upgrade handed to a ViewerSession. Io thread only.
// Counted in `open_requests` while it lives (it may outlive the viewer's state, inside the
// io_context's destruction: the count is shared).
class HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(tcp::socket socket, FoxgloveViewer::Impl* viewer,
              std::shared_ptr<std::atomic<int>> open_requests)
      : stream_(std::move(socket)), viewer_(viewer), open_requests_(std::move(open_requests)) {
    open_requests_->fetch_add(1);
  }
  ~HttpSession() { open_requests_->fetch_sub(1); }

  void Start() {
    parser_.emplace();
    parser_->header_limit(kMaxRequestHeaderBytes);
    parser_->body_limit(0);
    stream_.expires_after(kRequestTimeout);
    http::async_read(stream_, buffer_, *parser_,
                     [self = shared_from_this()](beast::error_code ec, size_t) {
                       if (ec) return;
                       self->viewer_->OnRequest(self, self->parser_->release());
                     });
  }

  // Answers and closes the connection.
  void Respond(http::status status, std::string body, const char* content_type,
               const std::map<std::string, std::string>& headers = {}) {
    auto response = std::make_shared<http::response<http::string_body>>(status, 11);
    response->set(http::field::server, viewer_->server_name());
    response->set(http::field::content_type, content_type);
    response->set(http::field::cache_control, "no-store");
    for (const auto& [field, value] : headers) response->set(field, value);
    response->keep_alive(false);
    response->body() = std::move(body);
    response->prepare_payload();
    http::async_write(stream_, *response,
                      [self = shared_from_this(), response](beast::error_code, size_t) {
                        beast::error_code ignored;
                        self->stream_.socket().shutdown(tcp::socket::shutdown_send, ignored);
                      });
  }

  tcp::socket TakeSocket() {
    stream_.expires_never();
    return stream_.release_socket();
  }

 private:
  beast::tcp_stream stream_;
  FoxgloveViewer::Impl* const viewer_;
  const std::shared_ptr<std::atomic<int>> open_requests_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
};

}  // namespace

FoxgloveViewer::Impl::Impl(const ViewerOptions& options, TenantAuthenticator auth,
                           prometheus::Registry* registry)
    : options_(options),
      auth_(std::move(auth)),
      viewers_gauge_(prometheus::BuildGauge()
                         .Name("mambabev_viewers")
                         .Help("Connected live viewers (Foxglove WebSocket connections)")
                         .Register(*registry)
                         .Add({})),
      refused_(prometheus::BuildCounter()
                   .Name("mambabev_viewer_refused_total")
                   .Help("Viewer upgrade requests refused, by reason")
                   .Register(*registry)),
      refused_unauthenticated_(refused_.Add({{"reason", "unauthenticated"}})),
      refused_limit_(refused_.Add({{"reason", "viewer_limit"}})),
      refused_bad_request_(refused_.Add({{"reason", "bad_request"}})),
      skipped_(prometheus::BuildCounter()
                   .Name("mambabev_viewer_skipped_messages_total")
                   .Help("Messages viewers did not get: a viewer's queue was full "
                         "(viewer_queue), or results or admitted frames waiting for the viewer "
                         "thread were at their limit (pending)")
                   .Register(*registry)),
      skipped_viewer_queue_(skipped_.Add({{"reason", "viewer_queue"}})),
      skipped_pending_(skipped_.Add({{"reason", "pending"}})),
      slow_disconnects_(prometheus::BuildCounter()
                            .Name("mambabev_viewer_slow_disconnects_total")
                            .Help("Viewers disconnected because they did not read")
                            .Register(*registry)
                            .Add({})),
      image_bytes_(prometheus::BuildCounter()
                       .Name("mambabev_viewer_image_bytes_total")
                       .Help("Camera image bytes copied for viewers subscribed to a camera")
                       .Register(*registry)
                       .Add({})) {}

absl::Status FoxgloveViewer::Impl::Listen() {
  const std::string& address = options_.listen_address;
  const size_t colon = address.rfind(':');
  if (colon == std::string::npos) {
    return absl::InvalidArgumentError("viewer address must be HOST:PORT; was " + address);
  }
  beast::error_code ec;
  tcp::resolver resolver(io_);
  const auto endpoints = resolver.resolve(address.substr(0, colon), address.substr(colon + 1),
                                          tcp::resolver::passive, ec);
  if (ec || endpoints.empty()) {
    return absl::InvalidArgumentError("viewer address " + address + ": " + ec.message());
  }
  const tcp::endpoint endpoint = *endpoints.begin();
  acceptor_.open(endpoint.protocol(), ec);
  if (!ec) acceptor_.set_option(asio::socket_base::reuse_address(true), ec);
  if (!ec) acceptor_.bind(endpoint, ec);
  if (!ec) acceptor_.listen(asio::socket_base::max_listen_connections, ec);
  if (ec) return absl::UnavailableError("viewer address " + address + ": " + ec.message());
  port_ = acceptor_.local_endpoint().port();
  return absl::OkStatus();
}

void FoxgloveViewer::Impl::StartThread() {
  Accept();
  thread_ = std::thread([this] { io_.run(); });
}

void FoxgloveViewer::Impl::Accept() {
  acceptor_.async_accept([this](beast::error_code ec, tcp::socket socket) {
    if (ec == asio::error::operation_aborted || !acceptor_.is_open()) return;
    if (!ec && open_requests_->load() < kMaxOpenRequests) {
      std::make_shared<HttpSession>(std::move(socket), this, open_requests_)->Start();
    }  // else the socket closes here
    Accept();
  });
}

void FoxgloveViewer::Impl::Publish(const std::string& tenant, const FrameResult& result) {
  if (viewer_count_.load(std::memory_order_acquire) == 0) return;
  if (pending_results_.fetch_add(1) >= options_.max_pending_results) {
    pending_results_.fetch_sub(1);
    skipped_pending_.Increment();
    return;
  }
  auto copy = std::make_shared<const FrameResult>(result);
  asio::post(io_, [this, tenant, copy] {
    pending_results_.fetch_sub(1);
    OnResult(tenant, copy);
  });
}

void FoxgloveViewer::Impl::PublishAdmitted(const FrameRequest& frame) {
  if (viewer_count_.load(std::memory_order_acquire) == 0) return;
  const SessionKey key(frame.tenant, frame.session_id);
  Interest wanted;
  bool describes = false;
  {
    std::lock_guard<std::mutex> lock(interest_mu_);
    const auto [found, inserted] = interest_.try_emplace(key);
    describes = inserted;
    if (!found->second.any() && !describes) return;
    wanted = found->second;
  }
  auto copied = [&](const CameraInput& camera) {
    return CompressedImageFormat(camera.encoding) != nullptr && wanted.cameras.count(camera.name) > 0;
  };
  int64_t bytes = 0;
  for (const CameraInput& camera : frame.cameras) {
    if (copied(camera)) bytes += static_cast<int64_t>(camera.data.size());
  }
  const bool over_count = pending_frames_.fetch_add(1) >= options_.max_pending_frames;
  const bool over_bytes =
      pending_frame_bytes_.fetch_add(bytes) + bytes > options_.max_pending_frame_bytes;
  if (over_count || over_bytes) {
    pending_frames_.fetch_sub(1);
    pending_frame_bytes_.fetch_sub(bytes);
    skipped_pending_.Increment();
    if (describes) {  // the next frame describes the session
      std::lock_guard<std::mutex> lock(interest_mu_);
      interest_.erase(key);
    }
    return;
  }
  auto admitted = std::make_shared<AdmittedFrame>();
  admitted->key = key;
  admitted->timestamp_us = frame.timestamp_us;
  admitted->ego_pose = frame.ego_pose;
  admitted->describes = describes;
  for (const CameraInput& camera : frame.cameras) {
    AdmittedFrame::Camera& out = admitted->cameras.emplace_back();
    out.name = camera.name;
    out.format = CompressedImageFormat(camera.encoding);
    out.cam_to_ego = camera.cam_to_ego;
    if (copied(camera)) {
      out.data = camera.data;
      image_bytes_.Increment(static_cast<double>(camera.data.size()));
    }
  }
  asio::post(io_, [this, admitted, bytes] {
    pending_frames_.fetch_sub(1);
    pending_frame_bytes_.fetch_sub(bytes);
    OnAdmitted(*admitted);
  });
}

void FoxgloveViewer::Impl::EndSession(const std::string& tenant, const std::string& session_id) {
  if (stopped_.load()) return;
  asio::post(io_, [this, key = SessionKey(tenant, session_id)] { OnSessionEnded(key); });
}

void FoxgloveViewer::Impl::Stop() {
  if (stopped_.exchange(true)) return;
  viewer_count_.store(0);
  asio::post(io_, [this] {
    beast::error_code ignored;
    acceptor_.close(ignored);
    std::vector<std::shared_ptr<ViewerSession>> viewers;
    for (auto& entry : viewers_) viewers.push_back(entry.second);
    for (auto& viewer : viewers) viewer->Close();
    viewers_.clear();
    sessions_.clear();
    io_.stop();  // pending requests are dropped with the io_context
  });
  work_.reset();
  if (thread_.joinable()) thread_.join();
}

int64_t FoxgloveViewer::Impl::refused(const std::string& reason) const {
  if (reason == "unauthenticated") return static_cast<int64_t>(refused_unauthenticated_.Value());
  if (reason == "viewer_limit") return static_cast<int64_t>(refused_limit_.Value());
  if (reason == "bad_request") return static_cast<int64_t>(refused_bad_request_.Value());
  return 0;
}

void FoxgloveViewer::Impl::Refuse(const std::shared_ptr<HttpSession>& http, http::status status,
                                  prometheus::Counter& counter, const std::string& why) {
  counter.Increment();
  http->Respond(status, why + "\n", "text/plain; charset=utf-8");
}

void FoxgloveViewer::Impl::OnRequest(const std::shared_ptr<HttpSession>& http, Request request) {
  const std::string target(request.target());
  const std::string_view path = PathOf(target);
  if (!websocket::is_upgrade(request)) {
    if (path != "/" && path != "/index.html") {
      return http->Respond(http::status::not_found, "not found\n", "text/plain; charset=utf-8");
    }
    if (request.method() != http::verb::get) {
      return http->Respond(http::status::method_not_allowed, "GET only\n",
                           "text/plain; charset=utf-8", {{"Allow", "GET"}});
    }
    return http->Respond(
        http::status::ok, std::string(ViewerPage()), "text/html; charset=utf-8",
        {{"Content-Security-Policy",
          "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; "
          "img-src blob:; connect-src 'self'"}});
  }
  if (path != "/") {
    return Refuse(http, http::status::not_found, refused_bad_request_, "not found");
  }
  if (!OffersSubprotocol(request)) {
    return Refuse(http, http::status::bad_request, refused_bad_request_,
                  std::string("the viewer speaks the ") + kSubprotocol + " subprotocol only");
  }
  std::optional<std::string> authorization;
  if (const std::optional<std::string> token = QueryParameter(target, "token")) {
    authorization = "Bearer " + *token;
  } else if (request.count(http::field::authorization) > 0) {
    authorization = std::string(request[http::field::authorization]);
  }
  const absl::StatusOr<std::string> tenant =
      auth_.Authenticate(authorization ? &*authorization : nullptr, "");
  if (!tenant.ok()) {
    return Refuse(http, http::status::unauthorized, refused_unauthenticated_,
                  "a known token is needed (?token= or Authorization: Bearer)");
  }
  if (static_cast<int>(viewers_.size()) >= options_.max_viewers) {
    return Refuse(http, http::status::service_unavailable, refused_limit_,
                  "the server has its most viewers");
  }
  auto viewer = std::make_shared<ViewerSession>(http->TakeSocket(), *tenant, auth_.open(), this);
  viewers_[viewer.get()] = viewer;
  UpdateViewerCount();
  viewer->Accept(std::move(request));
}

void FoxgloveViewer::Impl::UpdateViewerCount() {
  viewer_count_.store(static_cast<int>(viewers_.size()), std::memory_order_release);
  viewers_gauge_.Set(static_cast<double>(viewers_.size()));
  if (viewers_.empty()) sessions_.clear();  // nothing is kept while nobody watches
  UpdateInterest();
}

void FoxgloveViewer::Impl::UpdateInterest() {
  std::map<SessionKey, Interest> interest;
  for (const auto& [key, session] : sessions_) {
    if (!session.transforms) continue;
    Interest& wanted = interest[key];
    for (const auto& [raw, viewer] : viewers_) {
      for (const auto& [subscription, channel_id] : viewer->subscriptions()) {
        if (channel_id == session.transforms->id) wanted.transforms = true;
        for (const auto& [camera, channel] : session.cameras) {
          if (channel_id == channel.id) wanted.cameras.insert(camera);
        }
      }
    }
  }
  std::lock_guard<std::mutex> lock(interest_mu_);
  if (viewers_.empty()) {
    interest_.clear();
    return;
  }
  // Sessions being described by a frame handed over keep their (empty) entry.
  for (auto& [key, wanted] : interest_) {
    auto updated = interest.find(key);
    wanted = updated == interest.end() ? Interest() : std::move(updated->second);
  }
  for (auto& [key, wanted] : interest) interest_.emplace(key, std::move(wanted));
}

json FoxgloveViewer::Impl::Advertisement(const Channel& channel) const {
  return {{"id", channel.id},
          {"topic", channel.topic},
          {"encoding", "json"},
          {"schemaName", channel.schema_name},
          {"schema", schemas_.at(channel.schema_name)},
          {"schemaEncoding", "jsonschema"}};
}

void FoxgloveViewer::Impl::OnJoined(const std::shared_ptr<ViewerSession>& viewer) {
  viewer->SendText({{"op", "serverInfo"},
                    {"name", options_.server_name},
                    {"capabilities", json::array()},
                    {"supportedEncodings", json::array()},
                    {"metadata", json::object()}});
  json channels = json::array();
  for (const auto& [key, session] : sessions_) {
    if (!viewer->Sees(session.tenant)) continue;
    channels.push_back(Advertisement(session.scene));
    if (session.transforms) channels.push_back(Advertisement(*session.transforms));
    for (const auto& [camera, channel] : session.cameras) channels.push_back(Advertisement(channel));
  }
  if (!channels.empty()) viewer->SendText({{"op", "advertise"}, {"channels", channels}});
}

void FoxgloveViewer::Impl::OnLeft(ViewerSession* viewer) {
  if (stopped_.load() || viewers_.erase(viewer) == 0) return;
  UpdateViewerCount();  // and what its subscriptions asked of PublishAdmitted
}

FoxgloveViewer::Impl::LiveSession& FoxgloveViewer::Impl::Session(const SessionKey& key) {
  auto found = sessions_.find(key);
  if (found != sessions_.end()) return found->second;
  LiveSession& session = sessions_[key];
  session.tenant = key.first;
  session.scene = {next_channel_id_++, SessionTopic(key.first, key.second) + "/scene",
                   foxglove::kSceneUpdateSchema};
  Advertise(session, {&session.scene});
  return session;
}

void FoxgloveViewer::Impl::Describe(LiveSession& session, const AdmittedFrame& frame) {
  const std::string topic = SessionTopic(frame.key.first, frame.key.second);
  session.transforms = Channel{next_channel_id_++, topic + "/tf", foxglove::kFrameTransformSchema};
  std::vector<const Channel*> added = {&*session.transforms};
  for (const AdmittedFrame::Camera& camera : frame.cameras) {
    if (camera.format == nullptr) continue;
    const Channel& channel = session.cameras[camera.name] = {
        next_channel_id_++, topic + "/" + camera.name + "/image", foxglove::kCompressedImageSchema};
    added.push_back(&channel);
  }
  Advertise(session, added);
}

void FoxgloveViewer::Impl::Advertise(const LiveSession& session,
                                     const std::vector<const Channel*>& channels) {
  json advertised = json::array();
  for (const Channel* channel : channels) advertised.push_back(Advertisement(*channel));
  const json advertise = {{"op", "advertise"}, {"channels", advertised}};
  std::vector<std::shared_ptr<ViewerSession>> viewers;
  for (auto& entry : viewers_) viewers.push_back(entry.second);
  for (const auto& viewer : viewers) {
    if (viewer->joined() && viewer->Sees(session.tenant)) viewer->SendText(advertise);
  }
}

void FoxgloveViewer::Impl::SendToSubscribers(const LiveSession& session, uint32_t channel_id,
                                             uint64_t receive_time_ns,
                                             const std::shared_ptr<const std::string>& payload) {
  // Copied: a send may disconnect a viewer, which erases it from viewers_.
  std::vector<std::shared_ptr<ViewerSession>> viewers;
  for (auto& entry : viewers_) viewers.push_back(entry.second);
  for (const auto& viewer : viewers) {
    if (!viewer->joined() || !viewer->Sees(session.tenant)) continue;
    for (const auto& [subscription, subscribed] : viewer->subscriptions()) {
      if (subscribed != channel_id) continue;
      if (!viewer->SendData(subscription, receive_time_ns, payload)) CountSkipped();
    }
  }
}

void FoxgloveViewer::Impl::OnResult(const std::string& tenant,
                                    const std::shared_ptr<const FrameResult>& result) {
  if (viewers_.empty()) return;
  LiveSession& session = Session(SessionKey(tenant, result->session_id));
  session.latest = result;
  session.latest_message = nullptr;
  SendToSubscribers(session, session.scene.id, ReceiveTimeNs(result->timestamp_us),
                    LatestMessage(session));
}

void FoxgloveViewer::Impl::OnAdmitted(const AdmittedFrame& frame) {
  if (viewers_.empty()) {
    // UpdateViewerCount cleared what PublishAdmitted asked: forget the session.
    std::lock_guard<std::mutex> lock(interest_mu_);
    interest_.erase(frame.key);
    return;
  }
  auto found = sessions_.find(frame.key);
  if (!frame.describes && (found == sessions_.end() || !found->second.transforms)) {
    return;  // the session ended since; a later frame describes it anew
  }
  LiveSession& session = found != sessions_.end() ? found->second : Session(frame.key);
  if (!session.transforms) {
    Describe(session, frame);
    UpdateInterest();
  }
  const uint64_t receive_time_ns = ReceiveTimeNs(frame.timestamp_us);
  const uint32_t transforms = session.transforms->id;
  SendToSubscribers(session, transforms, receive_time_ns,
                    std::make_shared<const std::string>(
                        foxglove::FrameTransform(frame.timestamp_us, "world", "ego",
                                                 WirePose(frame.ego_pose))
                            .dump()));
  for (const AdmittedFrame::Camera& camera : frame.cameras) {
    SendToSubscribers(session, transforms, receive_time_ns,
                      std::make_shared<const std::string>(
                          foxglove::FrameTransform(frame.timestamp_us, "ego", camera.name,
                                                   WirePose(camera.cam_to_ego))
                              .dump()));
  }
  for (const AdmittedFrame::Camera& camera : frame.cameras) {
    const auto channel = session.cameras.find(camera.name);
    if (!camera.data || channel == session.cameras.end()) continue;
    SendToSubscribers(session, channel->second.id, receive_time_ns,
                      std::make_shared<const std::string>(
                          foxglove::CompressedImage(frame.timestamp_us, camera.name, camera.format,
                                                    *camera.data)
                              .dump()));
  }
}

const std::shared_ptr<const std::string>& FoxgloveViewer::Impl::LatestMessage(
    LiveSession& session) {
  if (session.latest_message == nullptr) {
    v1::FrameResult wire;
    ResultToProto(*session.latest, &wire);
    json update = foxglove::SceneUpdate(wire);
    // The live view's frame counter and latency: in the ego entity's metadata.
    update["entities"].back()["metadata"] = {
        {{"key", "frame_index"}, {"value", std::to_string(wire.frame_index())}},
        {{"key", "latency_us"}, {"value", std::to_string(wire.timings().total_us())}}};
    session.latest_message = std::make_shared<const std::string>(update.dump());
  }
  return session.latest_message;
}

void FoxgloveViewer::Impl::OnSessionEnded(const SessionKey& key) {
  {
    std::lock_guard<std::mutex> lock(interest_mu_);
    interest_.erase(key);
  }
  auto found = sessions_.find(key);
  if (found == sessions_.end()) return;
  const LiveSession session = std::move(found->second);
  sessions_.erase(found);
  std::set<uint32_t> ids = {session.scene.id};
  if (session.transforms) ids.insert(session.transforms->id);
  for (const auto& [camera, channel] : session.cameras) ids.insert(channel.id);
  const json unadvertise = {{"op", "unadvertise"}, {"channelIds", ids}};
  std::vector<std::shared_ptr<ViewerSession>> viewers;
  for (auto& entry : viewers_) viewers.push_back(entry.second);
  for (const auto& viewer : viewers) {
    if (!viewer->joined() || !viewer->Sees(session.tenant)) continue;
    std::map<uint32_t, uint32_t>& subscriptions = viewer->subscriptions();
    for (auto it = subscriptions.begin(); it != subscriptions.end();) {
      it = ids.count(it->second) > 0 ? subscriptions.erase(it) : std::next(it);
    }
    viewer->SendText(unadvertise);
  }
}

std::pair<FoxgloveViewer::Impl::LiveSession*, const FoxgloveViewer::Impl::Channel*>
FoxgloveViewer::Impl::VisibleChannel(const ViewerSession& viewer, uint32_t channel_id) {
  for (auto& [key, session] : sessions_) {
    const Channel* channel = nullptr;
    if (session.scene.id == channel_id) channel = &session.scene;
    if (session.transforms && session.transforms->id == channel_id) channel = &*session.transforms;
    for (const auto& [camera, camera_channel] : session.cameras) {
      if (camera_channel.id == channel_id) channel = &camera_channel;
    }
    if (channel == nullptr) continue;
    if (!viewer.Sees(session.tenant)) break;
    return {&session, channel};
  }
  return {nullptr, nullptr};
}

void FoxgloveViewer::Impl::Subscribe(ViewerSession& viewer, const json& subscriptions) {
  if (!subscriptions.is_array()) {
    return viewer.SendText(StatusMessage(kStatusError, "subscribe: subscriptions must be a list"));
  }
  for (const json& s : subscriptions) {
    if (!s.is_object() || !s.contains("id") || !s["id"].is_number_unsigned() ||
        !s.contains("channelId") || !s["channelId"].is_number_unsigned()) {
      viewer.SendText(StatusMessage(kStatusError, "subscribe: each needs an id and a channelId"));
      continue;
    }
    const uint32_t id = s["id"].get<uint32_t>();
    const uint32_t channel_id = s["channelId"].get<uint32_t>();
    const auto [session, channel] = VisibleChannel(viewer, channel_id);
    if (channel == nullptr) {
      viewer.SendText(StatusMessage(
          kStatusError, "subscribe: no channel " + std::to_string(channel_id)));
    } else if (!viewer.subscriptions().emplace(id, channel_id).second) {
      viewer.SendText(StatusMessage(
          kStatusError, "subscribe: subscription id " + std::to_string(id) + " is in use"));
    } else if (channel == &session->scene && session->latest != nullptr) {
      if (!viewer.SendData(id, ReceiveTimeNs(session->latest->timestamp_us),
                           LatestMessage(*session))) {
        CountSkipped();
      }
    }
  }
  UpdateInterest();
}

void FoxgloveViewer::Impl::Unsubscribe(ViewerSession& viewer, const json& subscription_ids) {
  if (!subscription_ids.is_array()) {
    return viewer.SendText(
        StatusMessage(kStatusError, "unsubscribe: subscriptionIds must be a list"));
  }
  for (const json& id : subscription_ids) {
    if (id.is_number_unsigned()) viewer.subscriptions().erase(id.get<uint32_t>());
  }
  UpdateInterest();
}

void FoxgloveViewer::Impl::OnClientText(ViewerSession& viewer, const std::string& text) {
  const json message = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (!message.is_object() || !message.contains("op") || !message["op"].is_string()) {
    return viewer.SendText(StatusMessage(kStatusError, "a client message is a JSON object with an op"));
  }
  const std::string op = message["op"].get<std::string>();
  if (op == "subscribe") return Subscribe(viewer, message.value("subscriptions", json()));
  if (op == "unsubscribe") return Unsubscribe(viewer, message.value("subscriptionIds", json()));
  viewer.SendText(StatusMessage(kStatusError, op + " is not supported: this server is read-only"));
}

FoxgloveViewer::FoxgloveViewer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

FoxgloveViewer::~FoxgloveViewer() { Stop(); }

absl::StatusOr<std::unique_ptr<FoxgloveViewer>> FoxgloveViewer::Start(
    const ViewerOptions& options, prometheus::Registry* registry) {
  if (options.max_viewers <= 0 || options.max_queued_messages <= 0 ||
      options.max_pending_results <= 0 || options.max_pending_frames <= 0 ||
      options.max_queued_bytes <= 0 || options.max_pending_frame_bytes <= 0) {
    return absl::InvalidArgumentError(
        "viewer limits (max_viewers, max_queued_messages, max_queued_bytes, "
        "max_pending_results, max_pending_frames, max_pending_frame_bytes) must be positive");
  }
  TenantAuthenticator auth;
  if (!options.auth_tokens_file.empty()) {
    absl::StatusOr<TenantAuthenticator> loaded =
        TenantAuthenticator::FromTokensFile(options.auth_tokens_file);
    if (!loaded.ok()) return loaded.status();
    auth = *std::move(loaded);
  }
  auto impl = std::make_unique<Impl>(options, std::move(auth), registry);
  if (absl::Status listening = impl->Listen(); !listening.ok()) return listening;
  impl->StartThread();
  return std::unique_ptr<FoxgloveViewer>(new FoxgloveViewer(std::move(impl)));
}

void FoxgloveViewer::Publish(const std::string& tenant, const FrameResult& result) {
  impl_->Publish(tenant, result);
}
void FoxgloveViewer::PublishAdmitted(const FrameRequest& frame) { impl_->PublishAdmitted(frame); }
void FoxgloveViewer::EndSession(const std::string& tenant, const std::string& session_id) {
  impl_->EndSession(tenant, session_id);
}
void FoxgloveViewer::Stop() { impl_->Stop(); }
int FoxgloveViewer::port() const { return impl_->port(); }
int64_t ViewerMessageBytesBound(const ViewerOptions& options) {
  return int64_t{options.max_viewers} * options.max_queued_bytes + options.max_pending_frame_bytes;
}

int64_t ViewerMemoryBound(const ViewerOptions& options, int64_t result_bytes) {
  return int64_t{options.max_viewers} * options.max_queued_bytes + options.max_pending_frame_bytes +
         int64_t{options.max_pending_results} * result_bytes;
}

int64_t FoxgloveViewer::skipped_messages() const { return impl_->skipped_messages(); }
int64_t FoxgloveViewer::image_bytes_copied() const { return impl_->image_bytes_copied(); }
int64_t FoxgloveViewer::refused_upgrades(const std::string& reason) const {
  return impl_->refused(reason);
}

}  // namespace mambabev::server
