// Parsing and printing of the `fovea` codec's settings; see fovea_settings.hpp.
#include "fovea_settings.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "fovea/common/error.hpp"
#include "fovea_format.hpp"

namespace fovea::codec::detail {

using namespace fovea_format;

namespace {

bool parse_double(const std::string& v, double& out) {
  try {
    std::size_t used = 0;
    out = std::stod(v, &used);
    return used == v.size() && std::isfinite(out);
  } catch (const std::exception&) {
    return false;
  }
}

}  // namespace

FoveaSettings parse_fovea_settings(const Params& params, const std::string& where) {
  FoveaSettings s;
  auto bad = [&](const std::string& key, const std::string& v, const std::string& want) {
    throw_input_error(where, "codec 'fovea' setting '" + key + "' must be " + want + ", got '" + v + "'");
  };
  for (const auto& [k, v] : params) {
    double d = 0;
    if (k == "step_m") {
      if (!parse_double(v, d) || d < kMinStep || d > kMaxStep) bad(k, v, "a step in metres in [1e-6, 1000]");
      s.step_m = d;
    } else if (k == "voxel_divisor") {
      if (!parse_double(v, d) || d < 1 || d > 1e6) bad(k, v, "a number in [1, 1e6]");
      s.voxel_divisor = d;
    } else if (k == "color_bits") {
      if (!parse_double(v, d) || d != std::floor(d) || d < 1 || d > 8) bad(k, v, "an integer in 1..8");
      s.color_bits = static_cast<int>(d);
    } else if (k == "sampled_color_bits") {
      if (!parse_double(v, d) || d != std::floor(d) || d < 1 || d > 8) bad(k, v, "an integer in 1..8");
      s.sampled_color_bits = static_cast<int>(d);
    } else if (k == "merge") {
      if (v == "true" || v == "1")
        s.merge = true;
      else if (v == "false" || v == "0")
        s.merge = false;
      else
        bad(k, v, "true or false");
    } else if (k == "merge_refine_bits") {
      if (!parse_double(v, d) || d != std::floor(d) || d < 0 || d > 4) bad(k, v, "an integer in 0..4");
      s.merge_refine_bits = static_cast<int>(d);
    } else if (k == "entropy") {
      if (v == "rans")
        s.entropy.mode = EntropyMode::rans;
      else if (v == "zstd")
        s.entropy.mode = EntropyMode::zstd;
      else if (v == "stored")
        s.entropy.mode = EntropyMode::stored;
      else
        bad(k, v, "rans, zstd or stored");
    } else if (k == "zstd_level") {
      if (!parse_double(v, d) || d != std::floor(d) || d < 1 || d > 19) bad(k, v, "an integer in 1..19");
      s.entropy.zstd_level = static_cast<int>(d);
    } else if (k == "threads") {
      if (!parse_double(v, d) || d != std::floor(d) || d < 0 || d > 256) bad(k, v, "an integer in 0..256 (0 = all cores)");
      s.threads = static_cast<unsigned>(d);
    } else if (k == "chunk_points") {
      if (!parse_double(v, d) || d != std::floor(d) || d < 1024 || d > 1e9) bad(k, v, "an integer in [1024, 1e9]");
      s.chunk_points = static_cast<std::uint32_t>(d);
    } else {
      throw_input_error(where, "codec 'fovea': unknown setting '" + k +
                                   "' (known: step_m, voxel_divisor, color_bits, sampled_color_bits, merge, merge_refine_bits, entropy, zstd_level, "
                                   "threads, chunk_points)");
    }
  }
  return s;
}

namespace {

void merge_and_entropy(std::ostringstream& o, const FoveaSettings& s) {
  o << ",merge=" << (s.merge ? "true" : "false");
  if (s.merge && s.merge_refine_bits) o << ",merge_refine_bits=" << s.merge_refine_bits;
  o << ",entropy="
    << (s.entropy.mode == EntropyMode::rans ? "rans" : s.entropy.mode == EntropyMode::zstd ? "zstd" : "stored");
  if (s.entropy.mode == EntropyMode::zstd) o << ",zstd_level=" << s.entropy.zstd_level;
}

}  // namespace

std::string describe(const FoveaSettings& s) {
  std::ostringstream o;
  o << "step_m=" << s.step_m << ",voxel_divisor=" << s.voxel_divisor << ",color_bits=" << s.color_bits;
  if (s.sampled_color_bits) o << ",sampled_color_bits=" << s.sampled_color_bits;
  merge_and_entropy(o, s);
  o << ",threads=" << s.threads << ",chunk_points=" << s.chunk_points;
  return o.str();
}

std::string describe_unsampled(const FoveaSettings& s) {
  // Neither voxel_divisor nor sampled_color_bits applies to an unsampled region, and the bytes do
  // not depend on the thread count.
  std::ostringstream o;
  o << "step_m=" << s.step_m << ",color_bits=" << s.color_bits;
  merge_and_entropy(o, s);
  o << ",chunk_points=" << s.chunk_points;
  return o.str();
}

unsigned resolve_threads(unsigned requested) {
  return requested ? requested : std::max(1u, std::thread::hardware_concurrency());
}

}  // namespace fovea::codec::detail
