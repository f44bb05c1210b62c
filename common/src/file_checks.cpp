#include "fovea/common/file_checks.hpp"

#include <sys/stat.h>

#include <fstream>

#include "fovea/common/error.hpp"

namespace fovea {

namespace {
struct stat stat_regular(const std::string& path, const std::string& what) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) throw_input_error(path, what + " not found");
  if (!S_ISREG(st.st_mode)) throw_input_error(path, what + " is not a regular file");
  return st;
}
}  // namespace

void require_readable_file(const std::string& path, const std::string& what) {
  stat_regular(path, what);
  if (!std::ifstream(path, std::ios::binary)) throw_input_error(path, "cannot read " + what);
}

void require_private_file(const std::string& path, const std::string& what) {
  const struct stat st = stat_regular(path, what);
  if (st.st_mode & (S_IRWXG | S_IRWXO))
    throw_input_error(path, what + " is accessible by group or others (chmod 600 it)");
  if (!std::ifstream(path, std::ios::binary)) throw_input_error(path, "cannot read " + what);
}

}  // namespace fovea
