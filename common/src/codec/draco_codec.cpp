// `draco`: Google's Draco point-cloud compression (Debian's libdraco), a second well-known peer.
// Settings:
//   quantization_bits=N  position quantization over the cloud's bounding box (Draco's own rule,
//                        step = largest extent / (2^N - 1)); default 11, 1..30
//   step_m=S             instead, an explicit grid of step S metres from the bounding-box minimum
//                        (Draco's explicit quantization with as many bits as the extent needs)
//   color_bits=B         colour channels cut to B bits before coding (reconstructed at the bin
//                        centre); default 8 (lossless)
//   speed=S              Draco encoding and decoding speed 0 (best compression) .. 10 (fastest);
//                        default 3, what draco_encoder's default compression level 7 means
//   method=kd_tree|sequential   Draco's point-cloud method; default kd_tree
// Points are not deduplicated, so the count is preserved; Draco's kd-tree reorders them.
#include <draco/compression/decode.h>
#include <draco/compression/encode.h>
#include <draco/point_cloud/point_cloud_builder.h>

#include <algorithm>
#include <cmath>
#include <sstream>

#include "codec_internal.hpp"
#include "fovea/common/error.hpp"

namespace fovea::codec::detail {

namespace {

struct Settings {
  int quantization_bits = 11;
  double step_m = 0;  ///< 0: use quantization_bits
  int color_bits = 8;
  int speed = 3;
  bool kd_tree = true;
};

class DracoCodec final : public Codec {
 public:
  explicit DracoCodec(Settings s) : s_(s) {}
  CodecId id() const override { return CodecId::draco; }
  std::uint8_t payload_version() const override { return 1; }
  std::string settings() const override {
    std::ostringstream o;
    if (s_.step_m > 0)
      o << "step_m=" << s_.step_m;
    else
      o << "quantization_bits=" << s_.quantization_bits;
    o << ",color_bits=" << s_.color_bits << ",speed=" << s_.speed << ",method=" << (s_.kd_tree ? "kd_tree" : "sequential");
    return o.str();
  }

  std::vector<std::uint8_t> encode_payload(std::span<const Point> cloud, const EncodeContext&) const override {
    const std::size_t n = cloud.size();
    std::vector<float> xyz(3 * n);
    std::vector<std::uint8_t> rgb(3 * n);
    const int shift = 8 - s_.color_bits;
    float lo[3] = {cloud[0].x, cloud[0].y, cloud[0].z}, hi[3] = {lo[0], lo[1], lo[2]};
    for (std::size_t i = 0; i < n; ++i) {
      const float p[3] = {cloud[i].x, cloud[i].y, cloud[i].z};
      for (int a = 0; a < 3; ++a) {
        if (!std::isfinite(p[a])) throw std::invalid_argument("draco codec: point " + std::to_string(i) + " is not finite");
        xyz[3 * i + a] = p[a];
        lo[a] = std::min(lo[a], p[a]);
        hi[a] = std::max(hi[a], p[a]);
      }
      rgb[3 * i] = static_cast<std::uint8_t>(cloud[i].r >> shift);
      rgb[3 * i + 1] = static_cast<std::uint8_t>(cloud[i].g >> shift);
      rgb[3 * i + 2] = static_cast<std::uint8_t>(cloud[i].b >> shift);
    }
    draco::PointCloudBuilder builder;
    builder.Start(static_cast<draco::PointIndex::ValueType>(n));
    const int pos = builder.AddAttribute(draco::GeometryAttribute::POSITION, 3, draco::DT_FLOAT32);
    const int col = builder.AddAttribute(draco::GeometryAttribute::COLOR, 3, draco::DT_UINT8);
    builder.SetAttributeValuesForAllPoints(pos, xyz.data(), 3 * sizeof(float));
    builder.SetAttributeValuesForAllPoints(col, rgb.data(), 3);
    std::unique_ptr<draco::PointCloud> pc = builder.Finalize(false);
    if (!pc) throw std::runtime_error("draco codec: building the point cloud failed");

    draco::Encoder enc;
    enc.SetSpeedOptions(s_.speed, s_.speed);
    enc.SetEncodingMethod(s_.kd_tree ? draco::POINT_CLOUD_KD_TREE_ENCODING : draco::POINT_CLOUD_SEQUENTIAL_ENCODING);
    if (s_.step_m > 0) {
      const double extent = std::max({double(hi[0]) - lo[0], double(hi[1]) - lo[1], double(hi[2]) - lo[2]});
      int bits = 1;
      while (bits < 30 && s_.step_m * ((1u << bits) - 1) < extent) ++bits;
      const float range = static_cast<float>(s_.step_m * ((1u << bits) - 1));
      enc.SetAttributeExplicitQuantization(draco::GeometryAttribute::POSITION, bits, 3, lo, range);
    } else {
      enc.SetAttributeQuantization(draco::GeometryAttribute::POSITION, s_.quantization_bits);
    }
    draco::EncoderBuffer buf;
    const draco::Status st = enc.EncodePointCloudToBuffer(*pc, &buf);
    if (!st.ok()) throw std::runtime_error(std::string("draco codec: encoding failed: ") + st.error_msg());
    std::vector<std::uint8_t> out(buf.size() + 1);
    out[0] = static_cast<std::uint8_t>(s_.color_bits);  // the decoder reconstructs bin centres
    std::copy(buf.data(), buf.data() + buf.size(), out.begin() + 1);
    return out;
  }

 private:
  Settings s_;
};

int parse_int(const std::string& v, const std::string& key, int lo, int hi, const std::string& where) {
  try {
    std::size_t used = 0;
    const int d = std::stoi(v, &used);
    if (used == v.size() && d >= lo && d <= hi) return d;
  } catch (const std::exception&) {
  }
  throw_input_error(where, "codec 'draco' setting '" + key + "' must be an integer in " + std::to_string(lo) + ".." +
                               std::to_string(hi) + ", got '" + v + "'");
}

}  // namespace

std::unique_ptr<Codec> make_draco(const Params& params, const std::string& where) {
  Settings s;
  for (const auto& [k, v] : params) {
    if (k == "quantization_bits") {
      s.quantization_bits = parse_int(v, k, 1, 30, where);
    } else if (k == "step_m") {
      double d = 0;
      try {
        std::size_t used = 0;
        d = std::stod(v, &used);
        if (used != v.size()) d = 0;
      } catch (const std::exception&) {
      }
      if (!(d >= 1e-6 && d <= 1e3))
        throw_input_error(where, "codec 'draco' setting 'step_m' must be a step in metres in [1e-6, 1000], got '" + v + "'");
      s.step_m = d;
    } else if (k == "color_bits") {
      s.color_bits = parse_int(v, k, 1, 8, where);
    } else if (k == "speed") {
      s.speed = parse_int(v, k, 0, 10, where);
    } else if (k == "method") {
      if (v == "kd_tree")
        s.kd_tree = true;
      else if (v == "sequential")
        s.kd_tree = false;
      else
        throw_input_error(where, "codec 'draco' setting 'method' must be kd_tree or sequential, got '" + v + "'");
    } else {
      throw_input_error(where, "codec 'draco': unknown setting '" + k +
                                   "' (known: quantization_bits, step_m, color_bits, speed, method)");
    }
  }
  return std::make_unique<DracoCodec>(s);
}

std::string decode_draco(std::span<const std::uint8_t> payload, std::uint8_t version, std::uint32_t count,
                         const DecodeLimits&, Cloud& out) {
  if (version != 1) return "unsupported version " + std::to_string(version);
  if (payload.size() < 2) return "truncated";
  const int bits = payload[0];
  if (bits < 1 || bits > 8) return "colour bits " + std::to_string(bits) + " out of 1..8";
  draco::DecoderBuffer buf;
  buf.Init(reinterpret_cast<const char*>(payload.data() + 1), payload.size() - 1);
  draco::Decoder dec;
  auto res = dec.DecodePointCloudFromBuffer(&buf);
  if (!res.ok()) return std::string("Draco decoder failed: ") + res.status().error_msg();
  const std::unique_ptr<draco::PointCloud> pc = std::move(res).value();
  if (pc->num_points() != count)
    return "decoded " + std::to_string(pc->num_points()) + " points, expected " + std::to_string(count);
  const draco::PointAttribute* pos = pc->GetNamedAttribute(draco::GeometryAttribute::POSITION);
  const draco::PointAttribute* col = pc->GetNamedAttribute(draco::GeometryAttribute::COLOR);
  if (!pos || pos->num_components() != 3) return "no 3-component position attribute";
  if (!col || col->num_components() != 3) return "no 3-component colour attribute";
  const int shift = 8 - bits;
  const int half = shift ? 1 << (shift - 1) : 0;
  out.resize(count);
  for (std::uint32_t i = 0; i < count; ++i) {
    const draco::PointIndex pi(i);
    float xyz[3];
    std::uint8_t rgb[3];
    if (pos->mapped_index(pi).value() >= pos->size() || col->mapped_index(pi).value() >= col->size())
      return "attribute index out of range";
    if (!pos->ConvertValue<float, 3>(pos->mapped_index(pi), xyz) ||
        !col->ConvertValue<std::uint8_t, 3>(col->mapped_index(pi), rgb))
      return "attribute value out of range";
    if (!std::isfinite(xyz[0]) || !std::isfinite(xyz[1]) || !std::isfinite(xyz[2])) return "non-finite position";
    auto c = [&](std::uint8_t v) { return static_cast<std::uint8_t>(std::min(255, (v << shift) | half)); };
    out[i] = {xyz[0], xyz[1], xyz[2], c(rgb[0]), c(rgb[1]), c(rgb[2]), 255};
  }
  return "";
}

}  // namespace fovea::codec::detail
