#include "fovea/client/handoff/frame_export.hpp"

#include <bit>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <vector>

namespace fovea::client::handoff {

static_assert(std::endian::native == std::endian::little, "the PLY writer emits the host's float bytes");

void write_frame_ply(const std::string& path, const AssembledFrame& frame) {
  std::size_t n = 0;
  for (const auto& r : frame.regions)
    if (r) n += r->points.size();
  std::ofstream out(path, std::ios::binary);
  if (!out) throw std::runtime_error(path + ": cannot open for writing");
  out << "ply\nformat binary_little_endian 1.0\ncomment Fovea frame " << frame.frame_id
      << ", map frame O, metres\nelement vertex " << n
      << "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\n"
         "property uchar blue\nproperty uchar region\nend_header\n";
  std::vector<char> buf;
  for (std::size_t k = 0; k < frame.regions.size(); ++k) {
    if (!frame.regions[k]) continue;
    const Cloud& pts = frame.regions[k]->points;
    buf.resize(pts.size() * 16);
    char* o = buf.data();
    for (const Point& p : pts) {
      std::memcpy(o, &p.x, 12);
      o[12] = static_cast<char>(p.r);
      o[13] = static_cast<char>(p.g);
      o[14] = static_cast<char>(p.b);
      o[15] = static_cast<char>(k);
      o += 16;
    }
    out.write(buf.data(), static_cast<std::streamsize>(buf.size()));
  }
  if (!out) throw std::runtime_error(path + ": write failed");
}

}  // namespace fovea::client::handoff
