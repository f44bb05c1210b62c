// Kept apart from the Asio code: <linux/tcp.h> (which has the 64-bit byte counters) and glibc's
// <netinet/tcp.h> (which Asio includes) both define struct tcp_info.
#include "fovea/common/protocol/socket_counters.hpp"

#include <linux/tcp.h>
#include <netinet/in.h>
#include <sys/socket.h>

#include <cstddef>

namespace fovea::protocol {

TcpCounters tcp_counters(int fd) {
  tcp_info info{};
  socklen_t len = sizeof info;
  if (getsockopt(fd, IPPROTO_TCP, TCP_INFO, &info, &len) != 0) return {};
  if (len < offsetof(tcp_info, tcpi_bytes_received) + sizeof info.tcpi_bytes_received) return {};
  return {true, info.tcpi_bytes_received, info.tcpi_bytes_acked, info.tcpi_total_retrans};
}

}  // namespace fovea::protocol
