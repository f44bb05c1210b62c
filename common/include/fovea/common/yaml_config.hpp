#pragma once
// Small helpers for the daemons' YAML config files: typed reads that name the file and key on
// error, unknown-key detection, and `--set key.path=value` overrides.
#include <yaml-cpp/yaml.h>

#include <initializer_list>
#include <set>
#include <sstream>
#include <string>

#include "fovea/common/error.hpp"

namespace fovea {

/// Loads a YAML file; throws InputError "<path>: ..." when missing or malformed.
YAML::Node load_yaml_file(const std::string& path);

/// Parses YAML text; throws InputError "<where>: invalid YAML: ..." when malformed.
YAML::Node parse_yaml_text(const std::string& text, const std::string& where);

/// Applies "a.b.c=value" to the tree (value parsed as YAML scalar/flow). Throws InputError naming
/// `where` (e.g. "--set") for a malformed override.
void apply_override(YAML::Node& root, const std::string& assignment, const std::string& where);

/// "key: value", for the start-up log of every effective setting.
template <typename T>
std::string config_line(const std::string& key, const T& value) {
  std::ostringstream o;
  o << std::boolalpha << key << ": " << value;
  return o.str();
}

/// A mapping being read. Every key read is remembered; finish() rejects any other key.
class YamlSection {
 public:
  YamlSection(YAML::Node node, std::string where, std::string prefix = "");

  /// Reads `key` into `value` if present (leaves the default otherwise).
  template <typename T>
  void get(const std::string& key, T& value) {
    seen_.insert(key);
    if (!node_ || !node_[key]) return;
    try {
      value = node_[key].template as<T>();
    } catch (const YAML::Exception&) {
      throw_input_error(where_, "key '" + prefix_ + key + "' has the wrong type");
    }
  }
  /// A nested mapping (empty if absent); throws if present but not a mapping.
  YamlSection section(const std::string& key);
  /// Marks a key as handled by someone else (e.g. a sub-parser that takes the raw node).
  YAML::Node raw(const std::string& key);
  /// Throws InputError for the first key that was never read.
  void finish() const;
  /// Declares every key this mapping may hold and rejects any other at once (before reading).
  void only(std::initializer_list<const char*> keys);

  /// InputError naming this file and `key`.
  [[noreturn]] void fail(const std::string& key, const std::string& what) const;
  const std::string& where() const { return where_; }

 private:
  YAML::Node node_;
  std::string where_, prefix_;
  std::set<std::string> seen_;
};

}  // namespace fovea
