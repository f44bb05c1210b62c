#include "fovea/common/install_paths.hpp"

#include "fovea/common/error.hpp"

namespace fovea {

namespace fs = std::filesystem;

fs::path executable_dir() {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  return ec ? fs::path() : exe.parent_path();
}

std::string first_place_holding(const std::vector<fs::path>& places, const std::function<bool(const fs::path&)>& holds,
                                const std::string& key, const std::string& what, const std::string& hint) {
  std::string list;
  for (const auto& p : places) {
    const fs::path n = p.lexically_normal();
    if (holds(n)) return n.string();
    list += (list.empty() ? "" : ", ") + n.string();
  }
  throw_input_error(key, "no " + what + " found; looked in " + list + " (" + hint + ")");
}

}  // namespace fovea
