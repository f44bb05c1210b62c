#pragma once
// Error types by layer (ARCHITECTURE convention 9). InputError is bad input from outside (a file, a
// config key, network bytes, a command-line value); daemons map it to exit status 2.
#include <stdexcept>
#include <string>

namespace fovea {

class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// "<where>: <what>" — every input error names its source.
[[noreturn]] inline void throw_input_error(const std::string& where, const std::string& what) {
  throw InputError(where + ": " + what);
}

}  // namespace fovea
