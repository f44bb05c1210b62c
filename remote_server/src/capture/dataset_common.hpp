#pragma once
// Parsing helpers shared by the dataset readers. Internal to fovea_server_core.
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace fovea::server::capture::detail {

/// Whole file as text; throws InputError "<path>: cannot read file" when it cannot.
std::string read_text_file(const std::string& path);

/// Splits on whitespace.
std::vector<std::string_view> split_ws(std::string_view line);

/// Strict number parse (the whole token); false when it is not a finite number.
bool parse_double(std::string_view token, double& out);

/// Decimal seconds ("1305031102.175304", "0.033333", "12", "1.5e3") → nanoseconds, exact for up to
/// nine decimals. False for anything else, negatives included.
bool parse_timestamp_ns(std::string_view token, std::int64_t& ns);

/// "SSSSSSSSSS.uuuuuu" (microseconds, as TUM writes them) of a non-negative time in nanoseconds.
std::string format_timestamp_us(std::int64_t ns);

/// Rounds nanoseconds to the nearest microsecond.
inline std::int64_t round_to_us(std::int64_t ns) { return (ns + 500) / 1000 * 1000; }

}  // namespace fovea::server::capture::detail
