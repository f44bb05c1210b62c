#pragma once
// The kernel's own byte counters of a TCP socket (Linux TCP_INFO), to check what the application
// counted against what crossed the socket.
#include <cstdint>

namespace fovea::protocol {

struct TcpCounters {
  bool ok = false;                    ///< false: not a TCP socket, or the kernel lacks the fields
  std::uint64_t bytes_received = 0;   ///< payload bytes received (tcpi_bytes_received)
  std::uint64_t bytes_acked = 0;      ///< payload bytes sent and acknowledged (tcpi_bytes_acked)
  std::uint32_t total_retrans = 0;    ///< segments retransmitted over the connection's life
};

/// Reads TCP_INFO of the open socket `fd`; {ok = false} if it cannot.
TcpCounters tcp_counters(int fd);

}  // namespace fovea::protocol
