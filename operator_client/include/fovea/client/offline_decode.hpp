#pragma once
// Offline decode: the operator side of the one-shot contract. Decodes DIR/region_<k>.bin (as
// listed in DIR/stats.json), merges them and reports metrics against an optional reference.
#include <optional>
#include <string>

#include "fovea/common/point.hpp"

namespace fovea::client {

struct DecodeOptions {
  std::string dir;
  std::optional<std::string> reference_path;  ///< original map, for the PSNRs
  std::optional<double> psnr_radius_m;        ///< default: from stats.json's d0 and acuity
  std::string metrics_out;                    ///< JSON written here
  std::optional<std::string> merged_pcd_out;  ///< optional merged cloud as PCD
};

struct DecodeSummary {
  std::size_t points = 0;
  double decode_ms = 0;
  std::optional<double> psnr_vd_db, psnr_d1_db;
  Cloud merged;
};

/// Throws InputError "<file>: <problem>" for a missing directory, a missing or corrupt region file
/// or stats.json; nothing is written then.
DecodeSummary run_decode(const DecodeOptions& options);

}  // namespace fovea::client
