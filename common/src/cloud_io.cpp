#include "fovea/common/cloud_io.hpp"

#include <pcl/PCLPointCloud2.h>
#include <pcl/conversions.h>
#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>
#include <pcl/console/print.h>
#include <pcl/point_types.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "fovea/common/error.hpp"
#include "pcl_points.hpp"

namespace fovea {

namespace {

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

bool has_field(const pcl::PCLPointCloud2& blob, const char* name) {
  for (const auto& f : blob.fields)
    if (f.name == name) return true;
  return false;
}

pcl::PointCloud<pcl::PointXYZRGB> to_pcl(const Cloud& cloud) { return detail::to_pcl<pcl::PointXYZRGB>(cloud); }

/// PCL's readers trust their input (a header without points or a short data section crashes them),
/// so check what they will rely on before handing them the file.
void check_pcd(const std::string& path) {
  pcl::PCDReader reader;
  pcl::PCLPointCloud2 header;
  Eigen::Vector4f origin;
  Eigen::Quaternionf orientation;
  int version = 0, data_type = 0;
  unsigned int data_idx = 0;
  if (reader.readHeader(path, header, origin, orientation, version, data_type, data_idx) < 0)
    throw_input_error(path, "corrupt PCD header");
  const std::uint64_t points = std::uint64_t{header.width} * header.height;
  if (points == 0) throw_input_error(path, "PCD file declares no points");
  if (header.point_step == 0 || header.fields.empty()) throw_input_error(path, "PCD header declares no fields");
  const std::uint64_t size = std::filesystem::file_size(path);
  if (data_idx > size) throw_input_error(path, "PCD file is truncated (header runs past the end)");
  if (data_type == 1 && size - data_idx < points * header.point_step)  // binary
    throw_input_error(path, "PCD file is truncated: binary data needs " + std::to_string(points * header.point_step) +
                                " bytes, " + std::to_string(size - data_idx) + " present");
  if (data_type == 2) {  // binary_compressed: u32 compressed size, u32 uncompressed size, LZF data
    std::ifstream in(path, std::ios::binary);
    in.seekg(data_idx);
    std::uint32_t sizes[2] = {0, 0};
    in.read(reinterpret_cast<char*>(sizes), sizeof sizes);
    if (!in || size - data_idx - 8 < sizes[0]) throw_input_error(path, "PCD file is truncated (compressed data)");
    if (sizes[1] != points * header.point_step)
      throw_input_error(path, "PCD file is corrupt: uncompressed size does not match the header");
  }
}

/// Bytes one PLY scalar type takes in a binary file (0 for an unknown type).
std::uint64_t ply_type_size(const std::string& t) {
  if (t == "char" || t == "uchar" || t == "int8" || t == "uint8") return 1;
  if (t == "short" || t == "ushort" || t == "int16" || t == "uint16") return 2;
  if (t == "int" || t == "uint" || t == "float" || t == "int32" || t == "uint32" || t == "float32") return 4;
  if (t == "double" || t == "float64") return 8;
  return 0;
}

/// Checks the header and that the file can hold what it declares, before the PLY reader allocates
/// for the declared counts (a 135-byte file declaring 3e8 vertices must fail at once, not after
/// gigabytes). The bound is the least data each element can take: every property's bytes in a
/// binary file (a list's count only), "0 " per property in an ASCII one.
void check_ply(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::string line;
  if (!std::getline(in, line) || line.rfind("ply", 0) != 0) throw_input_error(path, "not a PLY file (no 'ply' magic)");
  bool ascii = false, vertex = false;
  std::uint64_t need = 0, count = 0, per_item = 0;
  std::string element;
  auto close_element = [&] {
    if (count && per_item && count > (std::uint64_t{1} << 62) / per_item)
      throw_input_error(path, "PLY element '" + element + "' declares an impossible count " + std::to_string(count));
    need += count * per_item;
  };
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream ls(line);
    std::string word;
    ls >> word;
    if (word == "format") {
      std::string f;
      ls >> f;
      ascii = f == "ascii";
    } else if (word == "element") {
      close_element();
      std::string n;
      ls >> element >> n;
      if (n.empty() || n.size() > 19 || n.find_first_not_of("0123456789") != std::string::npos)
        throw_input_error(path, "PLY element '" + element + "' has a bad count '" + n + "'");
      count = std::stoull(n);
      per_item = 0;
      if (element == "vertex") vertex = count > 0;
    } else if (word == "property") {
      std::string t;
      ls >> t;
      if (t == "list") ls >> t;  // the count's type; the items may be none
      per_item += ascii ? 2 : std::max<std::uint64_t>(1, ply_type_size(t));
    } else if (word == "end_header") {
      close_element();
      if (!vertex) throw_input_error(path, "PLY file declares no vertices");
      const auto header_end = static_cast<std::uint64_t>(in.tellg());
      const std::uint64_t size = std::filesystem::file_size(path);
      const std::uint64_t have = size > header_end ? size - header_end : 0;
      if (ascii && need) --need;  // the last value needs no separator
      if (have < need)
        throw_input_error(path, "PLY file is truncated: its header declares at least " + std::to_string(need) +
                                    " bytes of data, " + std::to_string(have) + " present");
      return;
    }
  }
  throw_input_error(path, "PLY header has no end_header");
}

}  // namespace

Cloud load_cloud(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw_input_error(path, "no such file");
  pcl::console::setVerbosityLevel(pcl::console::L_ALWAYS);  // our error line is the only one
  pcl::PCLPointCloud2 blob;
  int rc = -1;
  try {
    if (ends_with(path, ".pcd")) {
      check_pcd(path);
      rc = pcl::io::loadPCDFile(path, blob);
    } else if (ends_with(path, ".ply")) {
      check_ply(path);
      rc = pcl::io::loadPLYFile(path, blob);
    } else
      throw_input_error(path, "unknown point-cloud format (expected .pcd or .ply)");
  } catch (const InputError&) {
    throw;
  } catch (const std::exception& e) {
    throw_input_error(path, std::string("corrupt point-cloud file: ") + e.what());
  }
  if (rc < 0) throw_input_error(path, "corrupt or unreadable point-cloud file");
  if (!has_field(blob, "x") || !has_field(blob, "y") || !has_field(blob, "z"))
    throw_input_error(path, "point-cloud file has no x, y, z fields");
  const bool colour = has_field(blob, "rgb") || has_field(blob, "rgba") || has_field(blob, "red");
  if (blob.data.size() < std::size_t{blob.width} * blob.height * blob.point_step)
    throw_input_error(path, "point-cloud file is truncated");

  Cloud out;
  if (colour) {
    pcl::PointCloud<pcl::PointXYZRGB> pc;
    pcl::fromPCLPointCloud2(blob, pc);
    out.reserve(pc.size());
    for (const auto& q : pc)
      if (std::isfinite(q.x) && std::isfinite(q.y) && std::isfinite(q.z)) out.push_back({q.x, q.y, q.z, q.r, q.g, q.b, 255});
  } else {
    pcl::PointCloud<pcl::PointXYZ> pc;
    pcl::fromPCLPointCloud2(blob, pc);
    out.reserve(pc.size());
    for (const auto& q : pc)
      if (std::isfinite(q.x) && std::isfinite(q.y) && std::isfinite(q.z)) out.push_back({q.x, q.y, q.z, 255, 255, 255, 255});
  }
  return out;
}

void save_pcd(const std::string& path, const Cloud& cloud) {
  const auto pc = to_pcl(cloud);
  if (cloud.empty()) {
    // PCL refuses to write an empty cloud; an empty region is legitimate, so write the header alone.
    pcl::PCDWriter w;
    pcl::PCLPointCloud2 blob;
    pcl::toPCLPointCloud2(pc, blob);
    if (w.writeASCII(path, blob) < 0) throw std::runtime_error(path + ": cannot write PCD");
    return;
  }
  if (pcl::io::savePCDFileBinary(path, pc) < 0) throw std::runtime_error(path + ": cannot write PCD");
}

void save_ply(const std::string& path, const Cloud& cloud) {
  if (pcl::io::savePLYFileBinary(path, to_pcl(cloud)) < 0) throw std::runtime_error(path + ": cannot write PLY");
}

}  // namespace fovea
