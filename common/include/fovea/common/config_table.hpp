#pragma once
// The key table of a daemon's config file: each key written once, as (key, member, unit, range,
// help). The loader (with `--set key.path=value` overrides applied to the same tree), the range
// checks, the start-up log of every effective value and the `--help-config` text all come from it.
//
// Owns: reading and checking every tabled key, unknown-key errors per section, the "key: value"
// lines. Adding a key is one add() call in the daemon's table (its config.cpp), or in the table of
// the component whose section it is (capture/source_config.cpp), which the daemon's includes.
// Errors: InputError "<file or --set>: key '<section.key>' <what>" (YamlSection's format).
// Threads: a table is built once and then only read.
#include <algorithm>
#include <cctype>
#include <functional>
#include <initializer_list>
#include <limits>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "fovea/common/yaml_config.hpp"

namespace fovea {

/// A value check with its text for the help and the error ("must be in 1..64").
template <typename T>
struct KeyRange {
  std::string text;                        ///< empty: any value of the type
  std::function<bool(const T&)> ok = {};   ///< empty: always ok
};

template <typename T>
KeyRange<T> any_value() {
  return {};
}
/// lo <= v <= hi (integers: "lo..hi"; others "[lo, hi]").
template <typename T>
KeyRange<T> in_range(T lo, T hi) {
  std::ostringstream o;
  if constexpr (std::is_integral_v<T>) o << lo << ".." << hi;
  else o << "[" << lo << ", " << hi << "]";
  return {o.str(), [lo, hi](const T& v) { return v >= lo && v <= hi; }};
}
/// lo < v <= hi.
template <typename T>
KeyRange<T> above_to(T lo, T hi) {
  std::ostringstream o;
  o << "(" << lo << ", " << hi << "]";
  return {o.str(), [lo, hi](const T& v) { return v > lo && v <= hi; }};
}
/// v > lo (and finite).
template <typename T>
KeyRange<T> above(T lo) {
  std::ostringstream o;
  o << "> " << lo;
  return {o.str(), [lo](const T& v) { return v > lo && v < std::numeric_limits<T>::infinity(); }};
}
/// v >= lo.
template <typename T>
KeyRange<T> at_least(T lo) {
  std::ostringstream o;
  o << ">= " << lo;
  return {o.str(), [lo](const T& v) { return v >= lo; }};
}
inline KeyRange<std::string> one_of(std::initializer_list<const char*> values) {
  std::vector<std::string> v(values.begin(), values.end());
  std::string text = "one of ";
  for (std::size_t i = 0; i < v.size(); ++i) text += (i ? ", " : "") + v[i];
  return {text, [v](const std::string& s) {
            for (const auto& x : v)
              if (s == x) return true;
            return false;
          }};
}

template <typename Config>
class ConfigTable {
 public:
  struct Row {
    std::string key;  ///< "section.leaf"
    std::string unit, range, help;
    std::function<void(YamlSection&, const std::string& leaf, Config&)> read;
    std::function<std::string(const Config&)> show;
    bool listed = true;  ///< false: an obsolete key, still read (so older files load), never logged or listed
  };

  /// One key. `member(config)` returns the field (T&). `show` formats it for the log (default: the
  /// value itself). The range is checked after reading.
  template <typename T, typename Member>
  ConfigTable& add(std::string key, Member member, std::string unit, KeyRange<T> range, std::string help,
                   std::function<std::string(const T&)> show = {}) {
    Row r{std::move(key), std::move(unit), range.text, std::move(help), {}, {}};
    r.read = [member, range](YamlSection& s, const std::string& leaf, Config& c) {
      T& v = member(c);
      s.get(leaf, v);
      if (range.ok && !range.ok(v)) s.fail(leaf, "must be " + (interval(range.text) ? "in " + range.text : range.text));
    };
    const std::string k = r.key;
    r.show = [member, show, k](const Config& c) -> std::string {
      const T& v = member(const_cast<Config&>(c));
      if (show) return k + ": " + show(v);
      if constexpr (requires(std::ostream& o, const T& x) { o << x; }) return config_line(k, v);
      else return k + ": (set)";
    };
    rows_.push_back(std::move(r));
    return *this;
  }

  /// A key read by its own function (a value parsed into another form, e.g. a target name);
  /// `read(section, leaf, config)` reads and checks it, `show` formats it.
  ConfigTable& custom(std::string key, std::string unit, std::string range, std::string help,
                      std::function<void(YamlSection&, const std::string&, Config&)> read,
                      std::function<std::string(const Config&)> show) {
    const std::string k = key;
    rows_.push_back({std::move(key), std::move(unit), std::move(range), std::move(help), std::move(read),
                     [k, show](const Config& c) { return k + ": " + show(c); }});
    return *this;
  }

  /// A key no longer used, still accepted so that older files load: `read` checks it (and warns);
  /// it is neither in the start-up log nor in the help.
  ConfigTable& obsolete(std::string key, std::function<void(YamlSection&, const std::string&, Config&)> read) {
    rows_.push_back({std::move(key), "", "", "", std::move(read), {}, false});
    return *this;
  }

  /// Rows of another table, for a config held as a member (`member(config)` returns it): a
  /// component's section (e.g. source:) tabled next to the component and listed here as well.
  template <typename Sub, typename Member>
  ConfigTable& include(const ConfigTable<Sub>& sub, Member member) {
    for (const auto& r : sub.rows())
      rows_.push_back({r.key, r.unit, r.range, r.help,
                       [read = r.read, member](YamlSection& s, const std::string& leaf, Config& c) { read(s, leaf, member(c)); },
                       [show = r.show, member](const Config& c) { return show(member(const_cast<Config&>(c))); },
                       r.listed});
    return *this;
  }

  /// Reads every tabled key of `root` (sections, nested ones too, as in the keys) into `c`; other
  /// keys of a tabled section are errors. Sections in `foreign` are left to their own parsers.
  void load(const YAML::Node& root, const std::string& where, Config& c,
            std::initializer_list<const char*> foreign = {}) const {
    YamlSection top(root, where);
    load_section(top, "", c);
    for (const char* f : foreign) top.raw(f);
    top.finish();
  }

  /// "key: value" for every key, in table order (the start-up log).
  /// Keys under a prefix in `except` are left out (described by their owner).
  std::vector<std::string> describe(const Config& c, std::initializer_list<const char*> except = {}) const {
    std::vector<std::string> out;
    for (const Row& r : rows_)
      if (r.listed && !under(r.key, except)) out.push_back(r.show(c));
    return out;
  }
  /// The same for the keys under a prefix in `only` (a mode that uses a few sections).
  std::vector<std::string> describe_only(const Config& c, std::initializer_list<const char*> only) const {
    std::vector<std::string> out;
    for (const Row& r : rows_)
      if (r.listed && under(r.key, only)) out.push_back(r.show(c));
    return out;
  }

  /// One line per key: "key (unit, range): help".
  std::string help() const {
    std::string out;
    for (const Row& r : rows_) {
      if (!r.listed) continue;
      std::string meta = r.unit;
      if (!r.range.empty()) meta += (meta.empty() ? "" : ", ") + r.range;
      out += "  " + r.key + (meta.empty() ? "" : " (" + meta + ")") + ": " + r.help + "\n";
    }
    return out;
  }

  const std::vector<Row>& rows() const { return rows_; }

 private:
  static bool under(const std::string& key, std::initializer_list<const char*> prefixes) {
    for (const char* p : prefixes)
      if (key.rfind(p, 0) == 0) return true;
    return false;
  }
  static bool interval(const std::string& range) {
    return !range.empty() && (range[0] == '(' || range[0] == '[' || std::isdigit(static_cast<unsigned char>(range[0])));
  }

  /// The keys below `prefix` ("" or "a.b."): leaves read here, deeper ones in their own section,
  /// in table order.
  void load_section(YamlSection& s, const std::string& prefix, Config& c) const {
    std::vector<std::string> children;
    for (const Row& r : rows_) {
      if (r.key.compare(0, prefix.size(), prefix) != 0) continue;
      const std::string rest = r.key.substr(prefix.size());
      const auto dot = rest.find('.');
      if (dot == std::string::npos) {
        r.read(s, rest, c);
      } else {
        const std::string child = rest.substr(0, dot);
        if (std::find(children.begin(), children.end(), child) == children.end()) children.push_back(child);
      }
    }
    for (const std::string& child : children) {
      YamlSection sub = s.section(child);
      load_section(sub, prefix + child + ".", c);
      sub.finish();
    }
  }

  std::vector<Row> rows_;
};

}  // namespace fovea
