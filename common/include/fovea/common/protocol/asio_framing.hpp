#pragma once
// Reading whole protocol frames from a Boost.Asio stream in a C++20 coroutine. Header-only so that
// only the daemons' network code pulls in Asio.
#include <utility>  // Boost 1.74's awaitable.hpp uses std::exchange without including it
#include <boost/asio/async_result.hpp>
#include <boost/asio/awaitable.hpp>
#include <boost/asio/read.hpp>
#include <boost/asio/redirect_error.hpp>
#include <boost/asio/use_awaitable.hpp>
#include <string>
#include <variant>
#include <vector>

#include "fovea/common/protocol/messages.hpp"

namespace fovea::protocol {

/// A decoded message, or why there is none: `closed` for a clean or broken connection, otherwise
/// the protocol error (bad header, checksum, payload) that should be answered by closing.
struct ReadResult {
  std::variant<Message, std::string> value;
  bool closed = false;
  std::size_t bytes = 0;  ///< bytes consumed from the stream
  bool ok() const { return std::holds_alternative<Message>(value); }
  const std::string& error() const { return std::get<std::string>(value); }
};

template <typename Stream>
boost::asio::awaitable<ReadResult> async_read_message(Stream& stream, std::uint32_t max_payload,
                                                      std::vector<std::uint8_t>& buffer) {
  namespace asio = boost::asio;
  boost::system::error_code ec;
  std::uint8_t head[kHeaderSize];
  co_await asio::async_read(stream, asio::buffer(head), asio::redirect_error(asio::use_awaitable, ec));
  if (ec) co_return ReadResult{std::string(ec == asio::error::eof ? "connection closed" : ec.message()), true, 0};
  auto parsed = parse_header(head, max_payload);
  if (auto* e = std::get_if<std::string>(&parsed)) co_return ReadResult{*e, false, kHeaderSize};
  const Header h = std::get<Header>(parsed);
  buffer.resize(h.payload_size);
  if (h.payload_size > 0) {
    co_await asio::async_read(stream, asio::buffer(buffer), asio::redirect_error(asio::use_awaitable, ec));
    if (ec) co_return ReadResult{std::string("connection closed mid-message: ") + ec.message(), true, kHeaderSize};
  }
  co_return ReadResult{decode_payload(h, head, buffer), false, kHeaderSize + h.payload_size};
}

}  // namespace fovea::protocol
