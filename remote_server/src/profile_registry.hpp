#pragma once
// The foveation profiles a server offers: loaded from pipeline.profiles_dir, validated against the
// server's limits, swapped whole on SIGHUP.
//
// Owns: the current ProfileSet (immutable once published: a pipeline thread keeps the set it took
// for the frame it computes), the codec override (pipeline.codec), the reload rule (a bad reload
// keeps the old set, logged).
// Threads: current(), contains() and reload() may be called from any thread.
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "fovea/common/profile_io.hpp"
#include "fovea/server/frame_pipeline.hpp"

namespace fovea::server {

using ProfileSet = std::map<std::string, std::shared_ptr<const LoadedProfile>>;

class ProfileRegistry {
 public:
  /// Loads every *.yaml of `dir` (throws InputError naming the file or key for a bad one, and when
  /// `default_profile` is not among them). `codec` ("NAME[:k=v,...]", may be empty) replaces every
  /// profile's codec; a profile with more than `max_regions` regions is refused.
  ProfileRegistry(std::string dir, std::string codec, unsigned max_regions, const std::string& default_profile);

  std::shared_ptr<const ProfileSet> current() const;
  bool contains(const std::string& name) const { return current()->count(name) > 0; }
  const std::string& dir() const { return dir_; }
  /// Loads the directory again; on failure keeps the current set and logs why. True if swapped.
  bool reload();

 private:
  std::shared_ptr<const ProfileSet> load() const;

  std::string dir_;
  std::optional<CodecSpec> override_;
  unsigned max_regions_;
  mutable std::mutex mutex_;
  std::shared_ptr<const ProfileSet> profiles_;
};

}  // namespace fovea::server
