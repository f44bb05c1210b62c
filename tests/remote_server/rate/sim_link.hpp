#pragma once
// A deterministic link for rate-control tests: one bottleneck of a given rate shared by the
// operator's region sockets (equal shares among the busy ones, 0.1 ms steps: about a packet at 100 Mbit/s), each socket holding
// one chunk in flight and at most one waiting (latest-wins: a new chunk replaces the waiting one
// and counts as dropped). It reports what TCP_INFO would: bytes acknowledged, the last
// delivery-rate sample (the socket's share of the link in the last step it was served), unsent bytes.
// The socket that finishes last has the link to itself in its last steps, as on a real path.
// With `app_limited`, every delivery-rate sample is marked app-limited, as on a real path whose
// frames are smaller than its bandwidth-delay product (TCP then shows no capacity), and the
// operator's side is what times the chunks' arrivals (arrivals()).
#include <algorithm>
#include <cstdint>
#include <optional>
#include <utility>
#include <vector>

#include "fovea/server/rate/path_estimate.hpp"

namespace fovea::rate::sim {

class SimLink {
 public:
  SimLink(std::size_t sockets, double rate_Bps, bool app_limited = false)
      : rate_Bps_(rate_Bps), app_limited_(app_limited), s_(sockets) {}
  void set_rate(double rate_Bps) { rate_Bps_ = rate_Bps; }

  /// A chunk that arrived whole at the operator.
  struct Arrival {
    std::uint64_t frame_id, bytes;
    std::int64_t t_ns;
  };
  /// The arrivals since the last call.
  std::vector<Arrival> take_arrivals() { return std::exchange(arrivals_, {}); }

  /// Queues a chunk of frame `frame_id` on a socket; returns the bytes dropped (a waiting chunk it replaced).
  std::uint64_t send(std::size_t socket, std::uint64_t bytes, std::uint64_t frame_id = 0) {
    Sock& k = s_[socket];
    if (k.in_flight == 0) {
      k.in_flight = k.chunk_bytes = static_cast<double>(bytes);
      k.chunk_frame = frame_id;
      return 0;
    }
    const auto dropped = static_cast<std::uint64_t>(k.waiting);
    k.waiting = static_cast<double>(bytes);
    k.waiting_frame = frame_id;
    dropped_ += dropped;
    return dropped;
  }

  /// Advances by `ms` milliseconds.
  void run_ms(int ms) {
    for (int step = 0; step < ms * 10; ++step) {
      now_ns_ += 100'000;
      double budget = rate_Bps_ * 1e-4;
      // Equal shares among busy sockets, redistributing what a finishing socket leaves.
      while (budget > 1e-9) {
        std::size_t busy = 0;
        for (const Sock& k : s_) busy += k.in_flight > 0 ? 1 : 0;
        if (busy == 0) break;
        const double share = budget / static_cast<double>(busy);
        double used = 0;
        for (Sock& k : s_) {
          if (k.in_flight <= 0) continue;
          const double served = std::min(share, k.in_flight);
          k.in_flight -= served;
          k.acked += served;
          k.served_this_step += served;
          k.offered_this_step = std::max(k.offered_this_step, share);
          used += served;
          if (k.in_flight <= 1e-9) {
            arrivals_.push_back({k.chunk_frame, static_cast<std::uint64_t>(k.chunk_bytes), now_ns_});
            k.in_flight = k.chunk_bytes = k.waiting;
            k.chunk_frame = k.waiting_frame;
            k.waiting = 0;
          }
        }
        budget -= used;
        if (used <= 1e-9) break;
      }
      for (Sock& k : s_) {
        // The kernel's sample is the rate over a flight of packets: the share the link gave the
        // socket while it was served, not what was left of it at the end.
        if (k.served_this_step > 0) k.delivery_rate_Bps = k.offered_this_step * 1e4;
        k.served_this_step = k.offered_this_step = 0;
      }
    }
  }

  std::vector<std::optional<TcpSample>> tcp_info() const {
    std::vector<std::optional<TcpSample>> out;
    for (const Sock& k : s_) {
      TcpSample t;
      t.bytes_acked = static_cast<std::uint64_t>(k.acked);
      t.delivery_rate_Bps = static_cast<std::uint64_t>(k.delivery_rate_Bps);
      t.app_limited = app_limited_;
      t.notsent_bytes = static_cast<std::uint32_t>(k.in_flight + k.waiting);
      out.push_back(t);
    }
    return out;
  }

  double acked_total() const {
    double a = 0;
    for (const Sock& k : s_) a += k.acked;
    return a;
  }
  std::int64_t now_ns() const { return now_ns_; }
  /// Whether every socket has delivered all it was given.
  bool idle() const {
    return std::all_of(s_.begin(), s_.end(), [](const Sock& k) { return k.in_flight <= 0 && k.waiting <= 0; });
  }

 private:
  struct Sock {
    double in_flight = 0, waiting = 0, acked = 0, served_this_step = 0, offered_this_step = 0, delivery_rate_Bps = 0;
    double chunk_bytes = 0;  ///< of the chunk in flight
    std::uint64_t chunk_frame = 0, waiting_frame = 0;
  };
  double rate_Bps_;
  bool app_limited_;
  std::vector<Arrival> arrivals_;
  std::vector<Sock> s_;
  std::int64_t now_ns_ = 0;
  std::uint64_t dropped_ = 0;
};

}  // namespace fovea::rate::sim
