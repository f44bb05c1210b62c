#pragma once
// Where a daemon finds what it ships with when its config does not say: the places are tried in
// order (the installed location, the tree around the running binary) and the first that holds the
// files wins; none does: one InputError naming the key and every place looked in.
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

namespace fovea {

/// The directory of the running executable (/proc/self/exe, symlinks resolved); empty when unknown.
std::filesystem::path executable_dir();

/// The first of `places` for which `holds(place)` is true, lexically normalised. Throws InputError
/// "<key>: no <what> found; looked in A, B, ... (<hint>)" when none is.
std::string first_place_holding(const std::vector<std::filesystem::path>& places,
                                const std::function<bool(const std::filesystem::path&)>& holds,
                                const std::string& key, const std::string& what, const std::string& hint);

}  // namespace fovea
