#include "fovea/client/bridge/foxglove_bridge.hpp"

#include <spdlog/spdlog.h>

#include <array>
#include <atomic>
#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <deque>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <thread>

#include "fovea/client/bridge/foxglove_messages.hpp"
#include "fovea/client/net/client.hpp"
#include "fovea/common/error.hpp"
#include "fovea/common/install_paths.hpp"

#ifndef FOVEA_WEB_INSTALL_DIR  // set by operator_client/CMakeLists.txt from the install prefix
#define FOVEA_WEB_INSTALL_DIR "/usr/local/share/fovea/web"
#define FOVEA_WEB_INSTALL_REL "share/fovea/web"
#endif

namespace fovea::client::bridge {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;

namespace {

std::int64_t now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// The web view's files, the only ones the HTTP side serves.
struct WebFile {
  const char* name;
  const char* type;
};
constexpr WebFile kWebFiles[] = {{"index.html", "text/html; charset=utf-8"},
                                 {"app.js", "text/javascript"},
                                 {"three.module.js", "text/javascript"},
                                 {"three.core.js", "text/javascript"}};
/// "index.html, app.js, ..." for the error messages.
std::string web_view_files() {
  std::string list;
  for (const auto& f : kWebFiles) list += (list.empty() ? "" : ", ") + std::string(f.name);
  return list;
}

constexpr std::size_t kMaxClientMessageBytes = 64 * 1024;  // subscribe ops are tiny
constexpr std::size_t kMaxQueuedTextOps = 32;              // serverInfo, advertise, status replies
constexpr unsigned kLoudProblems = 5;                      // per client, then one line per 100

/// One message waiting in a subscriber's slot of a channel.
struct Slot {
  std::shared_ptr<const std::string> body;
  std::uint64_t stamp_ns = 0;
};

bool requests_subprotocol(const http::request<http::string_body>& req) {
  const auto h = req[http::field::sec_websocket_protocol];
  std::string_view s(h.data(), h.size());
  while (!s.empty()) {
    const auto comma = s.find(',');
    std::string_view tok = s.substr(0, comma);
    while (!tok.empty() && tok.front() == ' ') tok.remove_prefix(1);
    while (!tok.empty() && tok.back() == ' ') tok.remove_suffix(1);
    if (tok == kSubprotocol) return true;
    if (comma == std::string_view::npos) break;
    s.remove_prefix(comma + 1);
  }
  return false;
}

}  // namespace

struct WsSession;

struct FoxgloveBridge::Impl {
  asio::io_context ioc;  // first: destroyed last, after every socket that uses it
  BridgeConfig cfg;
  std::string web_root;
  tcp::acceptor ws_acceptor{ioc}, web_acceptor{ioc};
  std::set<std::shared_ptr<WsSession>> sessions;
  unsigned connections = 0;  // live WebSocket + HTTP connections
  std::vector<std::uint8_t> scratch;
  std::optional<std::uint64_t> last_robot_sequence;

  // The hand-over slot from the client's thread.
  std::mutex in_mutex;
  std::optional<BridgeFrame> in_frame;
  std::optional<std::string> in_stats;
  bool drain_posted = false;

  mutable std::mutex counters_mutex;
  BridgeCounters counters;
  double encode_ms_sum = 0, cloud_bytes_sum = 0;

  std::thread thread;

  void count(const std::function<void(BridgeCounters&)>& f) {
    std::lock_guard lk(counters_mutex);
    f(counters);
  }

  void listen(tcp::acceptor& a, unsigned port, const char* key) {
    boost::system::error_code ec;
    const auto addr = asio::ip::make_address(cfg.address, ec);
    if (ec) throw_input_error("foxglove.address", "'" + cfg.address + "' is not an IP address");
    const tcp::endpoint ep(addr, static_cast<unsigned short>(port));
    a.open(ep.protocol(), ec);
    if (!ec) a.set_option(asio::socket_base::reuse_address(true), ec);
    if (!ec) a.bind(ep, ec);
    if (!ec) a.listen(asio::socket_base::max_listen_connections, ec);
    if (ec) throw_input_error(key, "cannot listen on " + cfg.address + ":" + std::to_string(port) + ": " + ec.message());
  }

  void accept(tcp::acceptor& a, bool websocket_port);
  void on_http(tcp::socket s, bool websocket_port);
  void serve_file(std::shared_ptr<beast::tcp_stream> stream, const http::request<http::string_body>& req);
  void reply(std::shared_ptr<beast::tcp_stream> stream, http::status st, const std::string& type, std::string body,
             unsigned version);
  void drain();
  void distribute(ChannelId ch, std::shared_ptr<const std::string> body, std::uint64_t stamp_ns);
  bool subscribed(ChannelId ch) const;
  void remove(const std::shared_ptr<WsSession>& s);
};

/// One Foxglove client: its subscriptions, one latest-wins slot per channel, one write in flight.
/// Lives on the bridge thread only.
struct WsSession : std::enable_shared_from_this<WsSession> {
  WsSession(FoxgloveBridge::Impl& b, beast::tcp_stream&& s, std::string p)
      : bridge(b), ws(std::move(s)), peer(std::move(p)) {}

  FoxgloveBridge::Impl& bridge;
  websocket::stream<beast::tcp_stream> ws;
  std::string peer;
  beast::flat_buffer in;
  std::array<std::optional<std::uint32_t>, kChannelCount> subscription{};  // per channel
  std::array<Slot, kChannelCount> slots{};
  std::deque<std::string> text_ops;
  bool writing = false, open = true;
  std::size_t next_channel = 0;
  // What the write in flight points into.
  std::array<std::uint8_t, kMessageHeaderBytes> header{};
  Slot inflight;
  std::string inflight_text;
  unsigned problems = 0;

  void start(const http::request<http::string_body>& req) {
    beast::get_lowest_layer(ws).expires_never();
    websocket::stream_base::timeout t{};
    t.handshake_timeout = std::chrono::seconds(5);
    // A client that reads nothing (not even our pings) for this long is dropped.
    t.idle_timeout = std::chrono::milliseconds(static_cast<std::int64_t>(bridge.cfg.write_timeout_s * 1000));
    t.keep_alive_pings = true;
    ws.set_option(t);
    ws.set_option(websocket::stream_base::decorator(
        [](websocket::response_type& res) { res.set(http::field::sec_websocket_protocol, kSubprotocol); }));
    ws.read_message_max(kMaxClientMessageBytes);
    ws.async_accept(req, [self = shared_from_this()](beast::error_code ec) {
      if (ec) {
        spdlog::warn("foxglove: WebSocket handshake with {} failed: {}", self->peer, ec.message());
        return self->bridge.remove(self);
      }
      spdlog::info("foxglove: client {} connected", self->peer);
      self->bridge.count([](BridgeCounters& c) { ++c.clients; });
      self->send_text(server_info_json("fovea operator_client"));
      self->send_text(advertise_json());
      self->read();
    });
  }

  void problem(const std::string& what, std::uint64_t n = 1) {
    bridge.count([n](BridgeCounters& c) { c.bad_input += n; });
    ++problems;
    if (problems <= kLoudProblems || problems % 100 == 0)
      spdlog::warn("foxglove: client {}: {} (dropped{})", peer, what,
                   problems == kLoudProblems ? "; further problems of this client logged once per 100" : "");
    send_text(status_json(1, what));
  }

  void send_text(std::string s) {
    if (text_ops.size() >= kMaxQueuedTextOps) text_ops.pop_front();  // a client that never reads
    text_ops.push_back(std::move(s));
    kick();
  }

  void offer(ChannelId ch, const std::shared_ptr<const std::string>& body, std::uint64_t stamp_ns) {
    const std::size_t k = static_cast<std::size_t>(ch) - 1;
    if (!subscription[k]) return;
    if (slots[k].body) bridge.count([](BridgeCounters& c) { ++c.messages_replaced; });
    slots[k] = {body, stamp_ns};
    kick();
  }

  void kick() {
    if (writing || !open || !ws.is_open()) return;
    auto self = shared_from_this();
    if (!text_ops.empty()) {
      inflight_text = std::move(text_ops.front());
      text_ops.pop_front();
      writing = true;
      ws.text(true);
      ws.async_write(asio::buffer(inflight_text), [self](beast::error_code ec, std::size_t) { self->written(ec, 0); });
      return;
    }
    for (std::size_t i = 0; i < kChannelCount; ++i) {
      const std::size_t k = (next_channel + i) % kChannelCount;
      if (!slots[k].body || !subscription[k]) continue;
      next_channel = k + 1;
      inflight = std::move(slots[k]);
      slots[k] = {};
      header = message_header(*subscription[k], inflight.stamp_ns);
      writing = true;
      ws.binary(true);
      const std::array<asio::const_buffer, 2> bufs{asio::buffer(header), asio::buffer(*inflight.body)};
      const std::size_t bytes = header.size() + inflight.body->size();
      ws.async_write(bufs, [self, bytes](beast::error_code ec, std::size_t) { self->written(ec, bytes); });
      return;
    }
  }

  void written(beast::error_code ec, std::size_t bytes) {
    writing = false;
    inflight = {};
    if (ec) {
      if (open) spdlog::info("foxglove: client {} dropped: {}", peer, ec.message());
      return close();
    }
    if (bytes) bridge.count([bytes](BridgeCounters& c) {
      ++c.messages_sent;
      c.bytes_sent += bytes;
    });
    kick();
  }

  void read() {
    ws.async_read(in, [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) {
        if (ec != websocket::error::closed && ec != asio::error::operation_aborted && ec != asio::error::eof &&
            ec != asio::error::connection_reset)
          spdlog::warn("foxglove: client {} dropped: {}", self->peer, ec.message());
        else
          spdlog::info("foxglove: client {} left", self->peer);
        return self->close();
      }
      if (self->ws.got_text()) {
        self->on_text(beast::buffers_to_string(self->in.data()));
      } else {
        self->problem("binary client messages are not supported (no clientPublish capability)");
      }
      self->in.consume(self->in.size());
      self->read();
    });
  }

  void on_text(const std::string& text) {
    auto op = parse_client_op(text);
    if (auto* err = std::get_if<std::string>(&op)) return problem(*err);
    if (auto* sub = std::get_if<Subscribe>(&op)) {
      std::uint64_t refused = 0;
      std::string first;
      for (const auto& [id, ch] : sub->subscriptions) {
        std::string why;
        if (ch < 1 || ch > kChannelCount) {
          why = "unknown channel " + std::to_string(ch);
        } else if (subscription[ch - 1]) {
          why = "channel " + std::to_string(ch) + " already subscribed as " + std::to_string(*subscription[ch - 1]);
        } else if (std::any_of(subscription.begin(), subscription.end(), [id = id](const auto& s) { return s == id; })) {
          why = "subscription id " + std::to_string(id) + " already in use";
        }
        if (why.empty()) {
          subscription[ch - 1] = id;
          spdlog::info("foxglove: client {} subscribed to {}", peer, channels()[ch - 1].topic);
        } else if (!refused++) {
          first = why;
        }
      }
      if (refused) problem("subscribe: " + std::to_string(refused) + " of " + std::to_string(sub->subscriptions.size()) +
                               " subscriptions refused, e.g. " + first, refused);
      return;
    }
    for (const std::uint32_t id : std::get<Unsubscribe>(op).subscription_ids) {
      bool found = false;
      for (std::size_t k = 0; k < kChannelCount; ++k)
        if (subscription[k] == id) {
          subscription[k].reset();
          slots[k] = {};
          found = true;
        }
      if (!found) problem("unsubscribe: no subscription " + std::to_string(id));
    }
  }

  void close() {
    if (!open) return;
    open = false;
    beast::error_code ec;
    beast::get_lowest_layer(ws).socket().shutdown(tcp::socket::shutdown_both, ec);
    beast::get_lowest_layer(ws).close();
    bridge.remove(shared_from_this());
  }
};

void FoxgloveBridge::Impl::remove(const std::shared_ptr<WsSession>& s) {
  if (sessions.erase(s)) --connections;
}

bool FoxgloveBridge::Impl::subscribed(ChannelId ch) const {
  const std::size_t k = static_cast<std::size_t>(ch) - 1;
  return std::any_of(sessions.begin(), sessions.end(), [k](const auto& s) { return s->open && s->subscription[k]; });
}

void FoxgloveBridge::Impl::distribute(ChannelId ch, std::shared_ptr<const std::string> body, std::uint64_t stamp_ns) {
  for (const auto& s : std::vector<std::shared_ptr<WsSession>>(sessions.begin(), sessions.end()))
    if (s->open) s->offer(ch, body, stamp_ns);
}

void FoxgloveBridge::Impl::drain() {
  std::optional<BridgeFrame> f;
  std::optional<std::string> stats;
  {
    std::lock_guard lk(in_mutex);
    f.swap(in_frame);
    stats.swap(in_stats);
    drain_posted = false;
  }
  if (f) {
    const auto ts = static_cast<std::uint64_t>(f->stamp_ns);
    auto share = [](std::string s) { return std::make_shared<const std::string>(std::move(s)); };
    if (subscribed(ChannelId::cloud)) {
      const auto t0 = std::chrono::steady_clock::now();
      auto body = share(point_cloud_json(f->frame, f->stamp_ns, scratch));
      const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      {
        std::lock_guard lk(counters_mutex);
        ++counters.frames_encoded;
        encode_ms_sum += ms;
        cloud_bytes_sum += body->size();
        counters.encode_ms_mean = encode_ms_sum / counters.frames_encoded;
        counters.cloud_bytes_mean = cloud_bytes_sum / counters.frames_encoded;
      }
      distribute(ChannelId::cloud, std::move(body), ts);
    }
    if (f->gaze && subscribed(ChannelId::scene)) distribute(ChannelId::scene, share(scene_update_json(*f)), ts);
    if (subscribed(ChannelId::transforms)) distribute(ChannelId::transforms, share(frame_transforms_json(*f)), ts);
    if (f->robot && f->robot->sequence != last_robot_sequence && subscribed(ChannelId::joint_state)) {
      last_robot_sequence = f->robot->sequence;
      distribute(ChannelId::joint_state, share(joint_state_json(*f->robot, f->stamp_ns)), ts);
    }
  }
  if (stats && subscribed(ChannelId::statistics))
    distribute(ChannelId::statistics, std::make_shared<const std::string>(std::move(*stats)), static_cast<std::uint64_t>(now_ns()));
}

void FoxgloveBridge::Impl::accept(tcp::acceptor& a, bool websocket_port) {
  a.async_accept([this, &a, websocket_port](boost::system::error_code ec, tcp::socket s) {
    if (ec == asio::error::operation_aborted) return;
    if (!ec) {
      if (connections >= cfg.max_clients) {
        boost::system::error_code ep_ec;
        const auto ep = s.remote_endpoint(ep_ec);
        spdlog::warn("foxglove: refusing {}: {} connections already (foxglove.max_clients)",
                     ep_ec ? "?" : ep.address().to_string() + ":" + std::to_string(ep.port()), connections);
        count([](BridgeCounters& c) { ++c.bad_input; });
        s.close(ep_ec);
      } else {
        on_http(std::move(s), websocket_port);
      }
    } else {
      spdlog::warn("foxglove: accept failed: {}", ec.message());
    }
    accept(a, websocket_port);
  });
}

void FoxgloveBridge::Impl::on_http(tcp::socket s, bool websocket_port) {
  ++connections;
  boost::system::error_code ec;
  const auto ep = s.remote_endpoint(ec);
  const std::string peer = ec ? "?" : ep.address().to_string() + ":" + std::to_string(ep.port());
  auto stream = std::make_shared<beast::tcp_stream>(std::move(s));
  auto buf = std::make_shared<beast::flat_buffer>();
  auto req = std::make_shared<http::request_parser<http::string_body>>();
  req->header_limit(16 * 1024);
  req->body_limit(kMaxClientMessageBytes);
  stream->expires_after(std::chrono::seconds(10));
  http::async_read(*stream, *buf, *req, [this, stream, buf, req, peer, websocket_port](beast::error_code ec, std::size_t) {
    if (ec) {
      // Garbage instead of HTTP, a client that sends nothing, or one that left.
      if (ec != http::error::end_of_stream) {
        spdlog::warn("foxglove: {} sent no valid HTTP request: {} (dropped)", peer, ec.message());
        count([](BridgeCounters& c) { ++c.bad_input; });
      }
      --connections;
      return;
    }
    auto& r = req->get();
    if (websocket_port && websocket::is_upgrade(r)) {
      if (!requests_subprotocol(r)) {
        spdlog::warn("foxglove: {} asked for no {} subprotocol (refused)", peer, kSubprotocol);
        count([](BridgeCounters& c) { ++c.bad_input; });
        return reply(stream, http::status::bad_request, "text/plain",
                     std::string("WebSocket subprotocol ") + kSubprotocol + " required\n", r.version());
      }
      auto session = std::make_shared<WsSession>(*this, std::move(*stream), peer);
      sessions.insert(session);
      session->start(r);
      return;
    }
    if (websocket_port)
      return reply(stream, http::status::upgrade_required, "text/plain",
                   std::string("Foxglove WebSocket (") + kSubprotocol + "): connect with a Foxglove client\n", r.version());
    serve_file(stream, r);
  });
}

void FoxgloveBridge::Impl::serve_file(std::shared_ptr<beast::tcp_stream> stream, const http::request<http::string_body>& req) {
  if (req.method() != http::verb::get && req.method() != http::verb::head)
    return reply(stream, http::status::method_not_allowed, "text/plain", "GET only\n", req.version());
  std::string target(req.target());
  target = target.substr(0, target.find('?'));
  if (target == "/fovea.json") {
    const nlohmann::json j = {{"foxglove_port", ws_acceptor.local_endpoint().port()},
                              {"subprotocol", kSubprotocol},
                              {"eye_m", cfg.view_eye_m},
                              {"target_m", cfg.view_target_m},
                              {"up", cfg.view_up}};
    return reply(stream, http::status::ok, "application/json", j.dump(), req.version());
  }
  // A fixed list: nothing else under web_root is served, no path is built from the request.
  if (target == "/") target = "/index.html";
  for (const auto& f : kWebFiles) {
    if (target.size() < 2 || target.substr(1) != f.name) continue;
    const std::string path = web_file(web_root, f.name);
    std::ifstream in(path, std::ios::binary);
    if (!in) {
      spdlog::warn("foxglove: web file {} is missing", path);
      return reply(stream, http::status::not_found, "text/plain", "missing on the server\n", req.version());
    }
    std::ostringstream body;
    body << in.rdbuf();
    return reply(stream, http::status::ok, f.type, body.str(), req.version());
  }
  reply(stream, http::status::not_found, "text/plain", "not found\n", req.version());
}

void FoxgloveBridge::Impl::reply(std::shared_ptr<beast::tcp_stream> stream, http::status st, const std::string& type,
                                 std::string body, unsigned version) {
  auto res = std::make_shared<http::response<http::string_body>>(st, version);
  res->set(http::field::server, "fovea operator_client");
  res->set(http::field::content_type, type);
  res->set(http::field::cache_control, "no-store");
  res->keep_alive(false);
  res->body() = std::move(body);
  res->prepare_payload();
  stream->expires_after(std::chrono::seconds(10));
  http::async_write(*stream, *res, [this, stream, res](beast::error_code, std::size_t) {
    beast::error_code ec;
    stream->socket().shutdown(tcp::socket::shutdown_send, ec);
    stream->close();
    --connections;
  });
}

FoxgloveBridge::FoxgloveBridge(BridgeConfig cfg) : impl_(std::make_shared<Impl>()) {
  auto& b = *impl_;
  b.cfg = std::move(cfg);
  if (b.cfg.port < 1 || b.cfg.port > 65535) throw_input_error("foxglove.port", "must be in 1..65535");
  b.listen(b.ws_acceptor, b.cfg.port, "foxglove.port");
  b.accept(b.ws_acceptor, true);
  if (b.cfg.web_port) {
    if (b.cfg.web_root.empty()) {
      b.web_root = find_web_root();
    } else if (holds_web_view(b.cfg.web_root)) {
      b.web_root = b.cfg.web_root;
    } else {
      throw_input_error("foxglove.web_root", "no web view in '" + b.cfg.web_root + "' (" + web_view_files() +
                                                 "; scripts/setup.sh installs three.js, the build copies the page)");
    }
    spdlog::info("foxglove: web view from {}", b.web_root);
    b.listen(b.web_acceptor, b.cfg.web_port, "foxglove.web_port");
    b.accept(b.web_acceptor, false);
  }
  b.thread = std::thread([&b] {
    try {
      b.ioc.run();
    } catch (const std::exception& e) {  // the bridge is an extra: it never takes the client down
      spdlog::error("foxglove: bridge stopped: {}", e.what());
    }
  });
}

FoxgloveBridge::~FoxgloveBridge() {
  auto& b = *impl_;
  asio::post(b.ioc, [&b] {
    boost::system::error_code ec;
    b.ws_acceptor.close(ec);
    b.web_acceptor.close(ec);
    for (const auto& s : std::vector<std::shared_ptr<WsSession>>(b.sessions.begin(), b.sessions.end())) s->close();
    b.ioc.stop();
  });
  b.thread.join();
  b.sessions.clear();
}

std::uint16_t FoxgloveBridge::port() const { return impl_->ws_acceptor.local_endpoint().port(); }

std::uint16_t FoxgloveBridge::web_port() const {
  boost::system::error_code ec;
  return impl_->web_acceptor.is_open() ? impl_->web_acceptor.local_endpoint(ec).port() : 0;
}

void FoxgloveBridge::publish(const FrameOut& out) {
  BridgeFrame f;
  f.frame = *out.frame;  // shared pointers to the regions
  f.profile = out.profile;
  f.points = out.points;
  f.gaze = out.gaze;
  f.robot = out.robot;
  f.stamp_ns = now_ns();
  auto& b = *impl_;
  bool post = false;
  {
    std::lock_guard lk(b.in_mutex);
    b.in_frame = std::move(f);
    post = !b.drain_posted;
    b.drain_posted = true;
  }
  b.count([](BridgeCounters& c) { ++c.frames_in; });
  if (post) asio::post(b.ioc, [&b] { b.drain(); });
}

void FoxgloveBridge::publish_stats(const std::string& json_line) {
  auto& b = *impl_;
  bool post = false;
  {
    std::lock_guard lk(b.in_mutex);
    b.in_stats = json_line;
    post = !b.drain_posted;
    b.drain_posted = true;
  }
  if (post) asio::post(b.ioc, [&b] { b.drain(); });
}

BridgeCounters FoxgloveBridge::counters() const {
  std::lock_guard lk(impl_->counters_mutex);
  return impl_->counters;
}

std::string web_file(const std::string& root, const std::string& name) {
  const std::filesystem::path beside = std::filesystem::path(root) / name;
  if (name.rfind("three.", 0) != 0) return beside.string();
  std::error_code ec;
  if (std::filesystem::is_regular_file(beside, ec)) return beside.string();
  return (std::filesystem::path(root) / "node_modules/three/build" / name).string();
}

bool holds_web_view(const std::string& root) {
  for (const auto& f : kWebFiles) {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(web_file(root, f.name), ec)) return false;
  }
  return true;
}

std::string find_web_root() {
  // The binary's own tree first, so that a build never serves an older installed page.
  std::vector<std::filesystem::path> places;
  const std::filesystem::path bin = executable_dir();
  if (!bin.empty()) {
    places.push_back(bin.parent_path() / FOVEA_WEB_INSTALL_REL);                // installed: P/bin -> P/share/fovea/web
    places.push_back(bin.parent_path() / "web");                                // the build tree: <build>/bin -> <build>/web
    places.push_back(bin.parent_path().parent_path() / "operator_client/web");  // the source tree above <source>/build/bin
  }
  places.push_back(FOVEA_WEB_INSTALL_DIR);  // the configured install location
  return first_place_holding(
      places, [](const std::filesystem::path& p) { return holds_web_view(p.string()); }, "foxglove.web_root", "web view",
      web_view_files() + "; install Fovea, or run scripts/setup.sh in the source tree, or set foxglove.web_root");
}

}  // namespace fovea::client::bridge
