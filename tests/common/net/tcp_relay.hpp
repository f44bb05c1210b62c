#pragma once
// A TCP relay on loopback that records every byte between its clients and a target (an on-path
// observer), and can flip one byte in transit (an on-path attacker). Each route listens on one
// endpoint and forwards to another; several routes cover a server's control and region ports.
// Runs its own io thread; thread-safe accessors.
#include <utility>  // Boost 1.74's awaitable.hpp uses std::exchange without including it
#include <boost/asio/co_spawn.hpp>
#include <boost/asio/detached.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/redirect_error.hpp>
#include <boost/asio/use_awaitable.hpp>
#include <boost/asio/write.hpp>
#include <atomic>
#include <cstdint>
#include <future>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace fovea::test {

class TcpRelay {
 public:
  struct Route {
    boost::asio::ip::tcp::endpoint listen, target;
  };
  /// One byte to flip: in the `connection`-th connection (0-based, in accept order) of route
  /// `route`, in the direction target→client (`to_client`) or client→target, the `offset`-th byte
  /// relayed in that direction after the flip is armed.
  struct Flip {
    std::size_t route = 0, connection = 0;
    bool to_client = true;
    std::uint64_t offset = 0;
  };

  explicit TcpRelay(std::vector<Route> routes) {
    for (std::size_t r = 0; r < routes.size(); ++r) {
      auto a = std::make_unique<boost::asio::ip::tcp::acceptor>(ioc_, routes[r].listen);
      boost::asio::co_spawn(ioc_, accept_loop(*a, r, routes[r].target), boost::asio::detached);
      acceptors_.push_back(std::move(a));
    }
    thread_ = std::thread([this] { ioc_.run(); });
  }
  ~TcpRelay() {
    ioc_.stop();
    thread_.join();
  }

  /// Arms a flip (before the connection it names is made, or while it runs).
  void flip(Flip f) {
    std::lock_guard lk(mutex_);
    f.offset += relayed_[key(f.route, f.connection, f.to_client)];
    flip_ = f;
    flip_armed_ = true;
  }
  bool flipped() const { return flipped_; }

  /// Every byte relayed so far, both directions of every connection, concatenated per chunk read.
  std::string recording() const {
    std::lock_guard lk(mutex_);
    return recording_;
  }
  /// The bytes relayed in one direction of one connection, from `from` on.
  std::string recorded(std::size_t route, std::size_t connection, bool to_client, std::size_t from = 0) const {
    std::lock_guard lk(mutex_);
    const auto it = per_direction_.find(key(route, connection, to_client));
    if (it == per_direction_.end() || from >= it->second.size()) return "";
    return it->second.substr(from);
  }
  /// Writes `bytes` into one direction of one connection, as if its sender had sent them (an
  /// on-path attacker injecting or replaying). False when there is no such open connection.
  bool inject(std::size_t route, std::size_t connection, bool to_client, std::string bytes) {
    std::shared_ptr<boost::asio::ip::tcp::socket> to;
    {
      std::lock_guard lk(mutex_);
      const auto it = sinks_.find(key(route, connection, to_client));
      if (it == sinks_.end()) return false;
      to = it->second.lock();
    }
    if (!to) return false;
    std::promise<bool> done;
    boost::asio::post(ioc_, [&] {
      boost::system::error_code ec;
      boost::asio::write(*to, boost::asio::buffer(bytes), ec);
      done.set_value(!ec);
    });
    return done.get_future().get();
  }

 private:
  boost::asio::awaitable<void> accept_loop(boost::asio::ip::tcp::acceptor& a, std::size_t route,
                                           boost::asio::ip::tcp::endpoint target) {
    for (std::size_t n = 0;; ++n) {
      boost::system::error_code ec;
      auto client = std::make_shared<boost::asio::ip::tcp::socket>(
          co_await a.async_accept(boost::asio::redirect_error(boost::asio::use_awaitable, ec)));
      if (ec) co_return;
      auto server = std::make_shared<boost::asio::ip::tcp::socket>(ioc_);
      co_await server->async_connect(target, boost::asio::redirect_error(boost::asio::use_awaitable, ec));
      if (ec) continue;  // the client sees its connection closed
      {
        std::lock_guard lk(mutex_);
        sinks_[key(route, n, false)] = server;
        sinks_[key(route, n, true)] = client;
      }
      boost::asio::co_spawn(ioc_, pump(client, server, route, n, false), boost::asio::detached);
      boost::asio::co_spawn(ioc_, pump(server, client, route, n, true), boost::asio::detached);
    }
  }

  boost::asio::awaitable<void> pump(std::shared_ptr<boost::asio::ip::tcp::socket> from,
                                    std::shared_ptr<boost::asio::ip::tcp::socket> to, std::size_t route,
                                    std::size_t connection, bool to_client) {
    std::vector<char> buf(64 * 1024);
    boost::system::error_code ec;
    for (;;) {
      const std::size_t n =
          co_await from->async_read_some(boost::asio::buffer(buf), boost::asio::redirect_error(boost::asio::use_awaitable, ec));
      if (ec) break;
      {
        std::lock_guard lk(mutex_);
        std::uint64_t& offset = relayed_[key(route, connection, to_client)];
        if (flip_armed_ && flip_.route == route && flip_.connection == connection && flip_.to_client == to_client &&
            flip_.offset >= offset && flip_.offset < offset + n) {
          buf[flip_.offset - offset] ^= 0x01;
          flip_armed_ = false;
          flipped_ = true;
        }
        recording_.append(buf.data(), n);
        per_direction_[key(route, connection, to_client)].append(buf.data(), n);
        offset += n;
      }
      co_await boost::asio::async_write(*to, boost::asio::buffer(buf.data(), n),
                                        boost::asio::redirect_error(boost::asio::use_awaitable, ec));
      if (ec) break;
    }
    boost::system::error_code ignored;
    to->shutdown(boost::asio::ip::tcp::socket::shutdown_send, ignored);
    if (ec != boost::asio::error::eof) {
      from->close(ignored);
      to->close(ignored);
    }
  }

  static std::uint64_t key(std::size_t route, std::size_t connection, bool to_client) {
    return (std::uint64_t(route) << 40) | (std::uint64_t(connection) << 1) | (to_client ? 1u : 0u);
  }

  boost::asio::io_context ioc_;
  std::vector<std::unique_ptr<boost::asio::ip::tcp::acceptor>> acceptors_;
  std::thread thread_;
  mutable std::mutex mutex_;
  std::string recording_;
  std::map<std::uint64_t, std::uint64_t> relayed_;  // bytes relayed per (route, connection, direction)
  std::map<std::uint64_t, std::string> per_direction_;
  std::map<std::uint64_t, std::weak_ptr<boost::asio::ip::tcp::socket>> sinks_;  // where each direction writes
  Flip flip_;
  bool flip_armed_ = false;
  std::atomic<bool> flipped_{false};
};

}  // namespace fovea::test
