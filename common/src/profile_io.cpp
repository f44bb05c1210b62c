#include "fovea/common/profile_io.hpp"

#include <yaml-cpp/yaml.h>

#include <fstream>
#include <set>
#include <sstream>

#include "fovea/common/error.hpp"

namespace fovea {

namespace {

void check_keys(const YAML::Node& node, const std::set<std::string>& allowed, const std::string& where,
                const std::string& ctx) {
  for (const auto& kv : node) {
    const std::string key = kv.first.as<std::string>();
    if (!allowed.count(key)) throw_input_error(where, "unknown key '" + ctx + key + "'");
  }
}

template <typename T>
T get(const YAML::Node& node, const std::string& key, const std::string& where, const std::string& ctx) {
  try {
    return node[key].as<T>();
  } catch (const YAML::Exception&) {
    throw_input_error(where, "key '" + ctx + key + "' has the wrong type");
  }
}

}  // namespace

Profile parse_profile(const std::string& text, const std::string& where) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw_input_error(where, std::string("invalid YAML: ") + e.what());
  }
  if (!root.IsMap()) throw_input_error(where, "a profile must be a YAML mapping");
  check_keys(root, {"name", "description", "acuity", "regions", "codec"}, where, "");

  Profile p;
  if (!root["name"]) throw_input_error(where, "key 'name' is missing");
  p.name = get<std::string>(root, "name", where, "");
  if (const YAML::Node a = root["acuity"]) {
    if (!a.IsMap()) throw_input_error(where, "key 'acuity' must be a mapping");
    check_keys(a, {"slope_deg_per_deg", "mar0_arcmin"}, where, "acuity.");
    if (a["slope_deg_per_deg"]) p.acuity.slope_deg_per_deg = get<double>(a, "slope_deg_per_deg", where, "acuity.");
    if (a["mar0_arcmin"]) p.acuity.mar0_arcmin = get<double>(a, "mar0_arcmin", where, "acuity.");
  }
  const YAML::Node regions = root["regions"];
  if (!regions || !regions.IsSequence()) throw_input_error(where, "key 'regions' must be a list");
  for (std::size_t i = 0; i < regions.size(); ++i) {
    const YAML::Node r = regions[i];
    const std::string ctx = "regions[" + std::to_string(i) + "].";
    if (!r.IsMap()) throw_input_error(where, "key '" + ctx.substr(0, ctx.size() - 1) + "' must be a mapping");
    check_keys(r, {"name", "eccentricity_deg", "sampled", "voxel_eccentricity_deg"}, where, ctx);
    RegionSpec spec;
    if (!r["name"]) throw_input_error(where, "key '" + ctx + "name' is missing");
    spec.name = get<std::string>(r, "name", where, ctx);
    const YAML::Node e = r["eccentricity_deg"];
    if (!e || !e.IsSequence() || e.size() != 2)
      throw_input_error(where, "key '" + ctx + "eccentricity_deg' must be a list [inner, outer]");
    try {
      spec.inner_deg = e[0].as<double>();
      spec.outer_deg = e[1].as<double>();
    } catch (const YAML::Exception&) {
      throw_input_error(where, "key '" + ctx + "eccentricity_deg' must hold two numbers");
    }
    if (r["sampled"]) spec.sampled = get<bool>(r, "sampled", where, ctx);
    if (spec.sampled) {
      if (!r["voxel_eccentricity_deg"])
        throw_input_error(where, "key '" + ctx + "voxel_eccentricity_deg' is required for a sampled region");
      spec.voxel_eccentricity_deg = get<double>(r, "voxel_eccentricity_deg", where, ctx);
    } else if (r["voxel_eccentricity_deg"]) {
      throw_input_error(where, "key '" + ctx + "voxel_eccentricity_deg' is only valid with sampled: true");
    }
    p.regions.push_back(spec);
  }
  const YAML::Node c = root["codec"];
  if (c) {
    if (!c.IsMap()) throw_input_error(where, "key 'codec' must be a mapping with a 'name'");
    if (!c["name"]) throw_input_error(where, "key 'codec.name' is missing");
    for (const auto& kv : c) {
      const std::string key = kv.first.as<std::string>();
      std::string value;
      try {
        value = kv.second.as<std::string>();
      } catch (const YAML::Exception&) {
        throw_input_error(where, "key 'codec." + key + "' must be a scalar");
      }
      if (key == "name")
        p.codec.name = value;
      else
        p.codec.params.emplace_back(key, value);
    }
  }
  validate_profile(p, where);
  return p;
}

Profile load_profile(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw_input_error(path, "cannot open profile file");
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_profile(ss.str(), path);
}

CodecSpec parse_codec_spec(const std::string& text, const std::string& where) {
  CodecSpec spec;
  const auto colon = text.find(':');
  spec.name = text.substr(0, colon);
  if (spec.name.empty()) throw_input_error(where, "codec name is empty in '" + text + "'");
  if (colon == std::string::npos) return spec;
  std::stringstream rest(text.substr(colon + 1));
  std::string item;
  while (std::getline(rest, item, ',')) {
    const auto eq = item.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == item.size())
      throw_input_error(where, "codec setting '" + item + "' is not key=value");
    spec.params.emplace_back(item.substr(0, eq), item.substr(eq + 1));
  }
  return spec;
}

}  // namespace fovea
