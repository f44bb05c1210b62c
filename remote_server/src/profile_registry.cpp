// The server's foveation profiles (profile_registry.hpp).
#include "profile_registry.hpp"

#include <spdlog/spdlog.h>

#include <filesystem>

#include "fovea/common/error.hpp"

namespace fovea::server {

ProfileRegistry::ProfileRegistry(std::string dir, std::string codec, unsigned max_regions,
                                 const std::string& default_profile)
    : dir_(std::move(dir)), max_regions_(max_regions) {
  if (!codec.empty()) override_ = parse_codec_spec(codec, "pipeline.codec");
  profiles_ = load();
  if (!profiles_->count(default_profile))
    throw_input_error("pipeline.profile", "profile '" + default_profile + "' not found in " + dir_);
}

std::shared_ptr<const ProfileSet> ProfileRegistry::load() const {
  namespace fs = std::filesystem;
  auto set = std::make_shared<ProfileSet>();
  if (!fs::is_directory(dir_)) throw_input_error(dir_, "profiles directory not found");
  for (const auto& e : fs::directory_iterator(dir_)) {
    if (e.path().extension() != ".yaml") continue;
    auto lp = std::make_shared<LoadedProfile>();
    lp->profile = load_profile(e.path().string());
    if (lp->profile.regions.size() > max_regions_)
      throw_input_error(e.path().string(), "has " + std::to_string(lp->profile.regions.size()) +
                                               " regions, more than server.max_regions = " + std::to_string(max_regions_));
    if (override_) lp->profile.codec = *override_;
    lp->codec = codec::make_codec(lp->profile.codec, override_ ? "pipeline.codec" : e.path().string());
    (*set)[lp->profile.name] = lp;
  }
  if (set->empty()) throw_input_error(dir_, "no profiles (*.yaml) found");
  return set;
}

std::shared_ptr<const ProfileSet> ProfileRegistry::current() const {
  std::lock_guard lk(mutex_);
  return profiles_;
}

bool ProfileRegistry::reload() {
  try {
    auto fresh = load();
    std::lock_guard lk(mutex_);
    profiles_ = std::move(fresh);
    spdlog::info("profiles reloaded from {} ({} profiles)", dir_, profiles_->size());
    return true;
  } catch (const std::exception& e) {
    spdlog::error("profile reload failed, keeping the old ones: {}", e.what());
    return false;
  }
}

}  // namespace fovea::server
