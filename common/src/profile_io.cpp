#include "fovea/common/profile_io.hpp"

#include <fstream>
#include <sstream>

#include "fovea/common/error.hpp"
#include "fovea/common/yaml_config.hpp"

namespace fovea {

Profile parse_profile(const std::string& text, const std::string& where) {
  const YAML::Node root = parse_yaml_text(text, where);
  if (!root.IsMap()) throw_input_error(where, "a profile must be a YAML mapping");
  YamlSection top(root, where);
  top.only({"name", "description", "acuity", "regions", "codec"});

  Profile p;
  if (!root["name"]) top.fail("name", "is missing");
  top.get("name", p.name);
  if (const YAML::Node a = root["acuity"]) {
    if (!a.IsMap()) top.fail("acuity", "must be a mapping");
    YamlSection acuity = top.section("acuity");
    acuity.only({"slope_deg_per_deg", "mar0_arcmin"});
    acuity.get("slope_deg_per_deg", p.acuity.slope_deg_per_deg);
    acuity.get("mar0_arcmin", p.acuity.mar0_arcmin);
  }
  const YAML::Node regions = root["regions"];
  if (!regions || !regions.IsSequence()) top.fail("regions", "must be a list");
  for (std::size_t i = 0; i < regions.size(); ++i) {
    const YAML::Node r = regions[i];
    const std::string key = "regions[" + std::to_string(i) + "]";
    if (!r.IsMap()) top.fail(key, "must be a mapping");
    YamlSection region(r, where, key + ".");
    region.only({"name", "eccentricity_deg", "sampled", "voxel_eccentricity_deg"});
    RegionSpec spec;
    if (!r["name"]) region.fail("name", "is missing");
    region.get("name", spec.name);
    const YAML::Node e = r["eccentricity_deg"];
    if (!e || !e.IsSequence() || e.size() != 2) region.fail("eccentricity_deg", "must be a list [inner, outer]");
    try {
      spec.inner_deg = e[0].as<double>();
      spec.outer_deg = e[1].as<double>();
    } catch (const YAML::Exception&) {
      region.fail("eccentricity_deg", "must hold two numbers");
    }
    region.get("sampled", spec.sampled);
    if (spec.sampled) {
      if (!r["voxel_eccentricity_deg"]) region.fail("voxel_eccentricity_deg", "is required for a sampled region");
      region.get("voxel_eccentricity_deg", spec.voxel_eccentricity_deg);
    } else if (r["voxel_eccentricity_deg"]) {
      region.fail("voxel_eccentricity_deg", "is only valid with sampled: true");
    }
    p.regions.push_back(spec);
  }
  const YAML::Node c = root["codec"];
  if (c) {
    if (!c.IsMap()) top.fail("codec", "must be a mapping with a 'name'");
    if (!c["name"]) top.fail("codec.name", "is missing");
    for (const auto& kv : c) {
      const std::string key = kv.first.as<std::string>();
      std::string value;
      try {
        value = kv.second.as<std::string>();
      } catch (const YAML::Exception&) {
        top.fail("codec." + key, "must be a scalar");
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
