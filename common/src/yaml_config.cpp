#include "fovea/common/yaml_config.hpp"

#include <filesystem>
#include <sstream>

namespace fovea {

YAML::Node load_yaml_file(const std::string& path) {
  if (!std::filesystem::is_regular_file(path)) throw_input_error(path, "config file not found");
  try {
    YAML::Node n = YAML::LoadFile(path);
    if (n.IsNull()) return YAML::Node(YAML::NodeType::Map);
    if (!n.IsMap()) throw_input_error(path, "a config file must be a YAML mapping");
    return n;
  } catch (const YAML::Exception& e) {
    throw_input_error(path, std::string("invalid YAML: ") + e.what());
  }
}

YAML::Node parse_yaml_text(const std::string& text, const std::string& where) {
  try {
    return YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw_input_error(where, std::string("invalid YAML: ") + e.what());
  }
}

void apply_override(YAML::Node& root, const std::string& assignment, const std::string& where) {
  const auto eq = assignment.find('=');
  if (eq == std::string::npos || eq == 0) throw_input_error(where, "'" + assignment + "' is not key.path=value");
  const std::string path = assignment.substr(0, eq), value = assignment.substr(eq + 1);
  std::vector<std::string> keys;
  std::stringstream ss(path);
  for (std::string k; std::getline(ss, k, '.');) {
    if (k.empty()) throw_input_error(where, "empty key in '" + path + "'");
    keys.push_back(k);
  }
  YAML::Node parsed;
  try {
    parsed = YAML::Load(value);
  } catch (const YAML::Exception& e) {
    throw_input_error(where, "value of '" + path + "' is not valid YAML: " + e.what());
  }
  // Walk with fresh handles (yaml-cpp's operator= on a handle would rebind, not assign).
  std::vector<YAML::Node> chain{root};
  for (std::size_t i = 0; i + 1 < keys.size(); ++i) {
    YAML::Node child = chain.back()[keys[i]];
    if (!child.IsDefined() || child.IsNull()) chain.back()[keys[i]] = YAML::Node(YAML::NodeType::Map);
    else if (!child.IsMap()) throw_input_error(where, "'" + keys[i] + "' in '" + path + "' is not a section");
    chain.push_back(chain.back()[keys[i]]);
  }
  chain.back()[keys.back()] = parsed;
}

YamlSection::YamlSection(YAML::Node node, std::string where, std::string prefix)
    : node_(std::move(node)), where_(std::move(where)), prefix_(std::move(prefix)) {
  if (node_ && !node_.IsNull() && !node_.IsMap())
    throw_input_error(where_, "key '" + prefix_.substr(0, prefix_.empty() ? 0 : prefix_.size() - 1) + "' must be a mapping");
}

YamlSection YamlSection::section(const std::string& key) {
  seen_.insert(key);
  YAML::Node child = node_ ? node_[key] : YAML::Node();
  return YamlSection(child, where_, prefix_ + key + ".");
}

YAML::Node YamlSection::raw(const std::string& key) {
  seen_.insert(key);
  return node_ ? node_[key] : YAML::Node();
}

void YamlSection::finish() const {
  if (!node_ || !node_.IsMap()) return;
  for (const auto& kv : node_) {
    const std::string k = kv.first.as<std::string>();
    if (!seen_.count(k)) throw_input_error(where_, "unknown key '" + prefix_ + k + "'");
  }
}

void YamlSection::only(std::initializer_list<const char*> keys) {
  for (const char* k : keys) seen_.insert(k);
  finish();
}

void YamlSection::fail(const std::string& key, const std::string& what) const {
  throw_input_error(where_, "key '" + prefix_ + key + "' " + what);
}

}  // namespace fovea
