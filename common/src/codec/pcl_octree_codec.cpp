// `pcl_octree`: PCL's OctreePointCloudCompression (the paper's FREF baseline, ref. [26]).
// Settings: profile=<PCL profile name> (default MED_RES_ONLINE_COMPRESSION_WITH_COLOR), and any of
// point_resolution_m, octree_resolution_m, voxel_grid (true/false), color_bits, color (true/false),
// which switch PCL to MANUAL_CONFIGURATION with the profile's values as defaults. A fresh encoder
// per call makes every buffer an independently decodable I-frame.
#include <pcl/compression/octree_pointcloud_compression.h>
#include <pcl/point_types.h>

#include <array>
#include <cmath>
#include <sstream>

#include "../pcl_points.hpp"
#include "codec_internal.hpp"
#include "fovea/common/error.hpp"

namespace fovea::codec::detail {

namespace {

using pcl::io::compression_Profiles_e;
using PclCloud = pcl::PointCloud<pcl::PointXYZRGBA>;
using Compression = pcl::io::OctreePointCloudCompression<pcl::PointXYZRGBA>;

struct NamedProfile {
  const char* name;
  compression_Profiles_e id;
};
constexpr std::array<NamedProfile, 12> kProfiles = {{
    {"LOW_RES_ONLINE_COMPRESSION_WITHOUT_COLOR", pcl::io::LOW_RES_ONLINE_COMPRESSION_WITHOUT_COLOR},
    {"LOW_RES_ONLINE_COMPRESSION_WITH_COLOR", pcl::io::LOW_RES_ONLINE_COMPRESSION_WITH_COLOR},
    {"MED_RES_ONLINE_COMPRESSION_WITHOUT_COLOR", pcl::io::MED_RES_ONLINE_COMPRESSION_WITHOUT_COLOR},
    {"MED_RES_ONLINE_COMPRESSION_WITH_COLOR", pcl::io::MED_RES_ONLINE_COMPRESSION_WITH_COLOR},
    {"HIGH_RES_ONLINE_COMPRESSION_WITHOUT_COLOR", pcl::io::HIGH_RES_ONLINE_COMPRESSION_WITHOUT_COLOR},
    {"HIGH_RES_ONLINE_COMPRESSION_WITH_COLOR", pcl::io::HIGH_RES_ONLINE_COMPRESSION_WITH_COLOR},
    {"LOW_RES_OFFLINE_COMPRESSION_WITHOUT_COLOR", pcl::io::LOW_RES_OFFLINE_COMPRESSION_WITHOUT_COLOR},
    {"LOW_RES_OFFLINE_COMPRESSION_WITH_COLOR", pcl::io::LOW_RES_OFFLINE_COMPRESSION_WITH_COLOR},
    {"MED_RES_OFFLINE_COMPRESSION_WITHOUT_COLOR", pcl::io::MED_RES_OFFLINE_COMPRESSION_WITHOUT_COLOR},
    {"MED_RES_OFFLINE_COMPRESSION_WITH_COLOR", pcl::io::MED_RES_OFFLINE_COMPRESSION_WITH_COLOR},
    {"HIGH_RES_OFFLINE_COMPRESSION_WITHOUT_COLOR", pcl::io::HIGH_RES_OFFLINE_COMPRESSION_WITHOUT_COLOR},
    {"HIGH_RES_OFFLINE_COMPRESSION_WITH_COLOR", pcl::io::HIGH_RES_OFFLINE_COMPRESSION_WITH_COLOR},
}};

struct Settings {
  compression_Profiles_e profile = pcl::io::MED_RES_ONLINE_COMPRESSION_WITH_COLOR;
  std::string profile_name = "MED_RES_ONLINE_COMPRESSION_WITH_COLOR";
  bool manual = false;
  double point_resolution_m = 0, octree_resolution_m = 0;
  bool voxel_grid = false, color = true;
  int color_bits = 0;
};

double parse_positive(const std::string& v, const std::string& key, const std::string& where) {
  try {
    std::size_t used = 0;
    const double d = std::stod(v, &used);
    if (used == v.size() && std::isfinite(d) && d > 0) return d;
  } catch (const std::exception&) {
  }
  throw_input_error(where, "codec 'pcl_octree' setting '" + key + "' must be a positive number, got '" + v + "'");
}

bool parse_bool(const std::string& v, const std::string& key, const std::string& where) {
  if (v == "true" || v == "1") return true;
  if (v == "false" || v == "0") return false;
  throw_input_error(where, "codec 'pcl_octree' setting '" + key + "' must be true or false, got '" + v + "'");
}

class PclOctreeCodec final : public Codec {
 public:
  explicit PclOctreeCodec(Settings s) : s_(std::move(s)) {}
  CodecId id() const override { return CodecId::pcl_octree; }
  std::uint8_t payload_version() const override { return 1; }
  bool preserves_count() const override { return !s_.voxel_grid; }
  std::string settings() const override {
    std::ostringstream o;
    o << "profile=" << (s_.manual ? "MANUAL_CONFIGURATION" : s_.profile_name);
    if (s_.manual)
      o << ",point_resolution_m=" << s_.point_resolution_m << ",octree_resolution_m=" << s_.octree_resolution_m
        << ",voxel_grid=" << s_.voxel_grid << ",color=" << s_.color << ",color_bits=" << s_.color_bits;
    return o.str();
  }

  std::vector<std::uint8_t> encode_payload(std::span<const Point> cloud, const EncodeContext&) const override {
    auto pc = std::make_shared<PclCloud>(fovea::detail::to_pcl<pcl::PointXYZRGBA>(cloud));
    Compression enc = s_.manual ? Compression(pcl::io::MANUAL_CONFIGURATION, false, s_.point_resolution_m,
                                              s_.octree_resolution_m, s_.voxel_grid, 1, s_.color,
                                              static_cast<unsigned char>(s_.color_bits))
                                : Compression(s_.profile, false);
    std::stringstream out;
    enc.encodePointCloud(pc, out);
    const std::string bytes = out.str();
    return {bytes.begin(), bytes.end()};
  }

 private:
  Settings s_;
};

}  // namespace

std::unique_ptr<Codec> make_pcl_octree(const Params& params, const std::string& where) {
  Settings s;
  for (const auto& [k, v] : params) {
    if (k != "profile") continue;
    bool found = false;
    for (const auto& p : kProfiles)
      if (v == p.name) {
        s.profile = p.id;
        s.profile_name = p.name;
        found = true;
      }
    if (!found) throw_input_error(where, "codec 'pcl_octree': unknown profile '" + v + "'");
  }
  const auto& base = pcl::io::compressionProfiles_[s.profile];
  s.point_resolution_m = base.pointResolution;
  s.octree_resolution_m = base.octreeResolution;
  s.voxel_grid = base.doVoxelGridDownSampling;
  s.color = base.doColorEncoding;
  s.color_bits = base.colorBitResolution;
  for (const auto& [k, v] : params) {
    if (k == "profile") continue;
    s.manual = true;
    if (k == "point_resolution_m")
      s.point_resolution_m = parse_positive(v, k, where);
    else if (k == "octree_resolution_m")
      s.octree_resolution_m = parse_positive(v, k, where);
    else if (k == "voxel_grid")
      s.voxel_grid = parse_bool(v, k, where);
    else if (k == "color")
      s.color = parse_bool(v, k, where);
    else if (k == "color_bits") {
      const double b = parse_positive(v, k, where);
      if (b != std::floor(b) || b > 8) throw_input_error(where, "codec 'pcl_octree' setting 'color_bits' must be 1..8");
      s.color_bits = static_cast<int>(b);
    } else
      throw_input_error(where, "codec 'pcl_octree': unknown setting '" + k + "'");
  }
  return std::make_unique<PclOctreeCodec>(s);
}

std::string decode_pcl_octree(std::span<const std::uint8_t> payload, std::uint8_t version, std::uint32_t count,
                              const DecodeLimits&, Cloud& out) {
  if (version != 1) return "unsupported version " + std::to_string(version);
  try {
    std::istringstream in(std::string(reinterpret_cast<const char*>(payload.data()), payload.size()));
    Compression dec(pcl::io::MED_RES_ONLINE_COMPRESSION_WITH_COLOR, false);  // settings come from the stream
    auto pc = std::make_shared<PclCloud>();
    dec.decodePointCloud(in, pc);
    if (pc->size() > count)
      return "decoded " + std::to_string(pc->size()) + " points, more than the " + std::to_string(count) + " encoded";
    out.resize(pc->size());
    for (std::size_t i = 0; i < pc->size(); ++i) {
      const auto& q = (*pc)[i];
      out[i] = {q.x, q.y, q.z, q.r, q.g, q.b, 255};
    }
  } catch (const std::exception& e) {
    return std::string("PCL decoder failed: ") + e.what();
  }
  return "";
}

}  // namespace fovea::codec::detail
