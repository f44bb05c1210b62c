// Kept apart from any Asio code: <linux/tcp.h> has the fields used here (delivery rate, bytes
// acked, unsent bytes) and clashes with glibc's <netinet/tcp.h>, which Asio includes.
#include <linux/tcp.h>
#include <netinet/in.h>
#include <sys/socket.h>

#include <cerrno>
#include <cstddef>
#include <cstring>

#include "fovea/server/rate/path_estimate.hpp"

namespace fovea::rate {

std::optional<TcpSample> read_tcp_info(int fd, std::string* error) {
  tcp_info info{};
  socklen_t len = sizeof info;
  if (::getsockopt(fd, IPPROTO_TCP, TCP_INFO, &info, &len) != 0) {
    if (error) *error = std::string("getsockopt(TCP_INFO): ") + std::strerror(errno);
    return std::nullopt;
  }
  // tcpi_delivery_rate is the last of the fields used here (Linux 4.9+); an older kernel returns less.
  if (len < offsetof(tcp_info, tcpi_delivery_rate) + sizeof info.tcpi_delivery_rate) {
    if (error) *error = "TCP_INFO of " + std::to_string(len) + " bytes lacks tcpi_delivery_rate";
    return std::nullopt;
  }
  TcpSample s;
  s.bytes_acked = info.tcpi_bytes_acked;
  s.delivery_rate_Bps = info.tcpi_delivery_rate;
  s.app_limited = info.tcpi_delivery_rate_app_limited != 0;
  s.notsent_bytes = info.tcpi_notsent_bytes;
  s.rtt_us = info.tcpi_rtt;
  s.min_rtt_us = info.tcpi_min_rtt;
  s.pacing_rate_Bps = info.tcpi_pacing_rate;
  s.snd_cwnd = info.tcpi_snd_cwnd;
  s.snd_mss = info.tcpi_snd_mss;
  s.unacked = info.tcpi_unacked;
  return s;
}

}  // namespace fovea::rate
