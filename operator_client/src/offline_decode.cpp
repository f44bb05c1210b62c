#include "fovea/client/offline_decode.hpp"

#include <chrono>
#include <filesystem>
#include <fstream>
#include <future>
#include <iterator>
#include <nlohmann/json.hpp>

#include "fovea/common/acuity_error.hpp"
#include "fovea/common/cloud_io.hpp"
#include "fovea/common/codec/codec.hpp"
#include "fovea/common/error.hpp"
#include "fovea/common/foveate.hpp"
#include "fovea/common/metrics.hpp"

namespace fovea::client {

namespace fs = std::filesystem;

namespace {

std::vector<std::uint8_t> read_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw_input_error(path.string(), "cannot open region file");
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

/// JSON numbers; a non-finite PSNR (identical clouds) is written as null.
nlohmann::json number_or_null(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

}  // namespace

DecodeSummary run_decode(const DecodeOptions& o) {
  const fs::path dir(o.dir);
  if (!fs::is_directory(dir)) throw_input_error(o.dir, "no such directory");
  const fs::path stats_path = dir / "stats.json";
  nlohmann::json stats;
  {
    std::ifstream in(stats_path);
    if (!in) throw_input_error(stats_path.string(), "missing (the one-shot output is incomplete)");
    try {
      stats = nlohmann::json::parse(in);
    } catch (const nlohmann::json::exception& e) {
      throw_input_error(stats_path.string(), std::string("invalid JSON: ") + e.what());
    }
  }
  std::size_t n_regions = 0;
  double d0 = 0;
  AcuityModel acuity;
  try {
    n_regions = stats.at("regions").size();
    d0 = stats.at("d0_m").get<double>();
    if (stats.contains("acuity")) {
      acuity.slope_deg_per_deg = stats["acuity"].at("slope_deg_per_deg").get<double>();
      acuity.mar0_arcmin = stats["acuity"].at("mar0_arcmin").get<double>();
    }
  } catch (const nlohmann::json::exception& e) {
    throw_input_error(stats_path.string(), std::string("missing or malformed key: ") + e.what());
  }
  if (n_regions == 0 || n_regions > 16) throw_input_error(stats_path.string(), "'regions' must list 1..16 regions");

  std::vector<std::vector<std::uint8_t>> files;
  for (std::size_t k = 0; k < n_regions; ++k) files.push_back(read_file(dir / ("region_" + std::to_string(k) + ".bin")));

  // Decode every region in parallel, as the streaming client does.
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<std::future<codec::DecodeResult>> jobs;
  for (const auto& f : files) jobs.push_back(std::async(std::launch::async, [&f] { return codec::decode(f); }));
  DecodeSummary sum;
  for (std::size_t k = 0; k < n_regions; ++k) {
    codec::DecodeResult r = jobs[k].get();
    if (!r.ok) throw_input_error((dir / ("region_" + std::to_string(k) + ".bin")).string(), r.error);
    sum.merged.insert(sum.merged.end(), r.points.begin(), r.points.end());
  }
  sum.decode_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  sum.points = sum.merged.size();

  nlohmann::json metrics = {{"points", sum.points}, {"decode_ms", sum.decode_ms}, {"regions", n_regions}};
  if (o.reference_path) {
    const Cloud ref = load_cloud(*o.reference_path);
    if (ref.empty()) throw_input_error(*o.reference_path, "reference has no valid points");
    if (sum.merged.empty()) throw_input_error(o.dir, "decoded cloud is empty, no PSNR against the reference");
    const double radius = o.psnr_radius_m ? *o.psnr_radius_m : default_psnr_radius_m(acuity, d0);
    if (!(radius > 0)) throw_input_error(o.dir, "PSNR radius is not positive (d0 in stats.json is 0?)");
    const PsnrVd vd = psnr_volumetric_density(ref, sum.merged, radius);
    const PsnrD1 d1 = psnr_d1(ref, sum.merged);
    const PsnrY y = psnr_y(ref, sum.merged);  // luma against the nearest reference point, both ways
    sum.psnr_vd_db = vd.psnr_db;
    sum.psnr_d1_db = d1.psnr_db;
    metrics["psnr_vd_db"] = number_or_null(vd.psnr_db);
    metrics["psnr_d1_db"] = number_or_null(d1.psnr_db);
    metrics["psnr_y_db"] = number_or_null(y.psnr_db);
    metrics["psnr_radius_m"] = radius;
    // The perceptual cost: share of reference points whose error the eye can resolve.
    try {
      const auto& e = stats.at("eye_m");
      const auto& g = stats.at("gaze");
      const GazeRay ray{{e.at(0).get<double>(), e.at(1).get<double>(), e.at(2).get<double>()},
                        {g.at(0).get<double>(), g.at(1).get<double>(), g.at(2).get<double>()}};
      const AcuityError ae = acuity_error_share(ref, sum.merged, ray, acuity);
      metrics["acuity_error_share"] = ae.share;
      metrics["acuity_error_share_fovea"] = ae.fovea_share;
    } catch (const nlohmann::json::exception& ex) {
      throw_input_error(stats_path.string(), std::string("missing or malformed eye_m/gaze: ") + ex.what());
    }
    metrics["reference"] = *o.reference_path;
    metrics["reference_points"] = ref.size();
  }
  if (o.merged_pcd_out) save_pcd(*o.merged_pcd_out, sum.merged);
  const fs::path out_path(o.metrics_out);
  const fs::path tmp = out_path.string() + ".tmp";
  {
    std::ofstream out(tmp);
    out << metrics.dump(2) << "\n";
    if (!out) throw_input_error(o.metrics_out, "cannot write metrics");
  }
  fs::rename(tmp, out_path);
  return sum;
}

}  // namespace fovea::client
