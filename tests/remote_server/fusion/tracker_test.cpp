// Frame-to-model ICP: a known rigid motion of a synthetic frame pair, loss detection, and the
// absolute trajectory error on the real redkitchen frames.
#include "fovea/server/fusion/tracker.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "fovea/server/capture/source_config.hpp"
#include "fovea/server/capture/synthetic.hpp"
#include "fovea/server/fusion/fusion_map_source.hpp"
#include "fovea_test_data.hpp"
#include "scene_distance.hpp"

namespace fovea::server::fusion {
namespace {

using test::distance_to_scene;

double angle_deg(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return Eigen::AngleAxisd((a.inverse() * b).linear()).angle() * 180.0 / 3.14159265358979;
}

/// Frames 0 and 3 (0.1 s later along the camera path) of the living room with exact depth, and a
/// map of frame 0 fused at its pose. Exact depth: the motion is the only difference between the
/// frames. (With the Kinect noise model the pose is still found, but the disparity steps far away
/// make frame normals, and so the normal gate's inlier fraction, poor; the real-data check is the
/// redkitchen ATE below.)
void exact_pair(capture::Frame& f0, capture::Frame& f1, SurfelMap& map) {
  capture::synth::SyntheticOptions o;
  o.scene = "living_room";
  o.noise.enabled = false;
  capture::synth::SyntheticSource source(o);
  source.render(0, f0);
  source.render(3, f1);
  map.fuse(f0, *f0.T_world_camera);
}

TEST(Tracker, RecoversAKnownRigidMotionOfASyntheticFramePair) {
  capture::Frame f0, f1;
  SurfelMap map;
  exact_pair(f0, f1, map);
  const Eigen::Isometry3d truth = *f1.T_world_camera;
  const double moved = (truth.translation() - f0.T_world_camera->translation()).norm();
  ASSERT_GT(moved, 0.01) << "the pair should differ by a real motion";
  const TrackResult r = Tracker().track(f1, map, *f0.T_world_camera);
  EXPECT_FALSE(r.lost) << r.reason;
  EXPECT_LT((r.T_world_camera.translation() - truth.translation()).norm(), 0.01);
  EXPECT_LT(angle_deg(r.T_world_camera, truth), 0.5);
  EXPECT_GT(r.inlier_fraction, 0.5);
}

TEST(Tracker, StartsAtTheStartPoseAgainstTheViewOfTheGuess) {
  // The model is the view the last fuse left at f0's pose; the iterations start elsewhere. From the
  // true pose the same exact-depth pair needs fewer steps than from the guess, and both land on it.
  capture::Frame f0, f1;
  SurfelMap map;
  exact_pair(f0, f1, map);
  const Eigen::Isometry3d truth = *f1.T_world_camera;
  const Tracker tracker;
  const MeasurementMaps m = map.measure(f1);
  const TrackResult from_guess = tracker.track(m, map, *f0.T_world_camera);
  const TrackResult from_truth = tracker.track(m, map, *f0.T_world_camera, truth);
  for (const TrackResult* r : {&from_guess, &from_truth}) {
    EXPECT_FALSE(r->lost) << r->reason;
    EXPECT_LT((r->T_world_camera.translation() - truth.translation()).norm(), 0.005);
    EXPECT_LT(angle_deg(r->T_world_camera, truth), 0.25);
  }
  EXPECT_LT(from_truth.iterations, from_guess.iterations);
  // The sums in float blocks (folded into double) on one thread and on two agree to well under a
  // micrometre on this pair.
  TrackerConfig one;
  one.threads = 1;
  const TrackResult single = Tracker(one).track(m, map, *f0.T_world_camera);
  EXPECT_LT((single.T_world_camera.translation() - from_guess.T_world_camera.translation()).norm(), 1e-6);
  EXPECT_EQ(single.inliers, from_guess.inliers);
}

/// A flat wall `depth_m` in front of a 320×240 camera (textureless, so only its geometry constrains).
capture::Frame wall(float depth_m, std::int64_t t_ns) {
  capture::Frame f;
  f.intrinsics.width = 320, f.intrinsics.height = 240;
  f.intrinsics.fx = f.intrinsics.fy = 262.5;
  f.intrinsics.cx = 159.5, f.intrinsics.cy = 119.5;
  f.resize_buffers();
  std::fill(f.depth_m.begin(), f.depth_m.end(), depth_m);
  std::fill(f.rgb.begin(), f.rgb.end(), std::uint8_t{128});
  f.timestamp_ns = t_ns;
  return f;
}

TEST(Tracker, WeakDirectionsOfAFlatWallStayAtTheGuessAndTheConstrainedOnesMove) {
  // A wall constrains only the motion along its normal and the two tilts; sliding along it and
  // turning about its normal leave the residuals unchanged (eigenvalues ~0). The weak-direction
  // prior holds those at the guess, and the motion the wall does show is recovered in full.
  SurfelMap map;
  map.fuse(wall(1.5f, 0), Eigen::Isometry3d::Identity());
  const capture::Frame moved = wall(1.48f, 33'000'000);  // the camera 2 cm closer
  TrackerConfig with;
  with.weak_ratio = 5e-3;
  const TrackResult r = Tracker(with).track(moved, map, Eigen::Isometry3d::Identity());
  EXPECT_FALSE(r.lost) << r.reason;
  EXPECT_LT(r.conditioning, 1e-3);
  EXPECT_GE(r.weak_directions, 3 * r.iterations);  // slide x, slide y, turn about z: every step
  const Eigen::Vector3d t = r.T_world_camera.translation();
  EXPECT_NEAR(t.z(), 0.02, 1e-3);
  EXPECT_LT(std::hypot(t.x(), t.y()), 1e-4);
  EXPECT_LT(angle_deg(r.T_world_camera, Eigen::Isometry3d::Identity()), 0.05);
  TrackerConfig bad;
  bad.weak_ratio = 1.5;
  EXPECT_THROW(Tracker{bad}, std::invalid_argument);
  bad.weak_ratio = 0.01, bad.weak_prior = "sideways";
  EXPECT_THROW(Tracker{bad}, std::invalid_argument);
}

TEST(Tracker, FrameOfAnotherPlaceIsReportedLost) {
  capture::synth::SyntheticOptions o;
  o.scene = "living_room";
  capture::synth::SyntheticSource source(o);
  capture::Frame f0;
  source.render(0, f0);
  SurfelMap map;
  map.fuse(f0, *f0.T_world_camera);
  // The same frame, but the model is predicted from a pose two metres and 90° away.
  Eigen::Isometry3d far = *f0.T_world_camera;
  far.translation() += Eigen::Vector3d(2, 0, 0);
  far.linear() = far.linear() * Eigen::AngleAxisd(1.57, Eigen::Vector3d::UnitY()).toRotationMatrix();
  const TrackResult r = Tracker().track(f0, map, far);
  EXPECT_TRUE(r.lost);
  EXPECT_FALSE(r.reason.empty());
}

TEST(Tracker, AteOfAKnownRigidOffsetIsZeroAndOfNoiseIsItsSize) {
  std::vector<Eigen::Isometry3d> truth, moved, noisy;
  Eigen::Isometry3d offset = Eigen::Isometry3d::Identity();
  offset.linear() = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  offset.translation() = Eigen::Vector3d(1, -2, 0.5);
  for (int i = 0; i < 20; ++i) {
    Eigen::Isometry3d p = Eigen::Isometry3d::Identity();
    p.translation() = Eigen::Vector3d(std::cos(i * 0.3), std::sin(i * 0.3), 0.1 * i);
    truth.push_back(p);
    moved.push_back(offset * p);
    Eigen::Isometry3d q = p;
    q.translation().z() += (i % 2 ? 0.01 : -0.01);
    noisy.push_back(q);
  }
  EXPECT_NEAR(ate_rmse(moved, truth), 0.0, 1e-9);
  EXPECT_NEAR(ate_rmse(noisy, truth), 0.01, 1e-3);
  EXPECT_THROW(ate_rmse({truth[0]}, {truth[0]}), std::invalid_argument);
}

/// Every `every`-th frame of another source (a camera whose frames the fusion thread skips).
class EveryNth final : public capture::FrameSource {
 public:
  EveryNth(capture::FrameSource& inner, int every) : inner_(inner), every_(every) {}
  bool read(capture::Frame& out) override {
    for (int i = 0; i < every_ - 1; ++i)
      if (!inner_.read(out)) return false;
    return inner_.read(out);
  }
  void rewind() override { inner_.rewind(); }
  capture::SourceInfo info() const override { return inner_.info(); }

 private:
  capture::FrameSource& inner_;
  int every_;
};

/// Fuses `source` once with ICP tracking (fuse_source) and returns the ATE RMSE of the estimated
/// trajectory against the source's ground truth, in metres; `lost_frames` counts the frames that
/// were not tracked.
double icp_ate(capture::FrameSource& source, SurfelMap& map, std::size_t* frames = nullptr) {
  FusionConfig fc = map.config();
  fc.track = "icp";
  const auto poses = fuse_source(source, map, fc);
  source.rewind();
  std::vector<Eigen::Isometry3d> est, truth;
  capture::Frame f;
  for (const auto& p : poses) {
    EXPECT_TRUE(source.read(f));
    est.push_back(p.T_world_camera);
    truth.push_back(*f.T_world_camera);
  }
  if (frames) *frames = est.size();
  return ate_rmse(est, truth);
}

TEST(Tracker, RedkitchenEveryThirdFrameWithinThreeCentimetresAte) {
  // A fusion thread that falls behind takes every 3rd frame of a 30 Hz camera: three times the
  // motion between the frames it tracks.
  FOVEA_REQUIRE_DATA_FILE(dir, "redkitchen/frame-000000.pose.txt");
  capture::SourceConfig sc;
  sc.type = "frames";
  sc.path = fovea::test::data_dir() + "/redkitchen";
  sc.realtime = false;
  auto source = capture::make_source(sc);
  EveryNth third(*source, 3);
  SurfelMap map;
  std::size_t n = 0;
  const double ate = icp_ate(third, map, &n);
  std::printf("redkitchen, every 3rd frame: ATE RMSE %.2f mm over %zu frames\n", ate * 1000, n);
  RecordProperty("ate_rmse_mm", std::to_string(ate * 1000));
  EXPECT_EQ(n, 33u);
  EXPECT_LE(ate, 0.03);
}

TEST(Tracker, SyntheticLivingRoomWithKinectNoiseTracksWithinOneCentimetreAte) {
  // ICP, not ground truth, on the Kinect noise model: the trajectory and the map it builds.
  capture::synth::SyntheticOptions o;
  o.scene = "living_room";
  o.frames = 60;  // 2 s of the camera path
  capture::synth::SyntheticSource source(o);
  SurfelMap map;
  std::size_t n = 0;
  const double ate = icp_ate(source, map, &n);
  ASSERT_EQ(n, 60u);
  const Cloud stable = map.to_cloud(true);
  ASSERT_GT(stable.size(), 20'000u);
  double sum = 0;
  for (const Point& p : stable) sum += distance_to_scene(source.scene(), Eigen::Vector3d(p.x, p.y, p.z));
  const double mean = sum / static_cast<double>(stable.size());
  std::printf("living room, ICP: ATE RMSE %.2f mm over %zu frames; %zu stable surfels, %.2f mm mean from the true surfaces\n",
              ate * 1000, n, stable.size(), mean * 1000);
  RecordProperty("ate_rmse_mm", std::to_string(ate * 1000));
  RecordProperty("mean_distance_mm", std::to_string(mean * 1000));
  EXPECT_LE(ate, 0.01);
  EXPECT_LE(mean, 0.005);
}

TEST(Tracker, RedkitchenTrajectoryWithinThreeCentimetresAte) {
  FOVEA_REQUIRE_DATA_FILE(dir, "redkitchen/frame-000000.pose.txt");
  capture::SourceConfig sc;
  sc.type = "frames";
  sc.path = fovea::test::data_dir() + "/redkitchen";
  sc.realtime = false;
  auto source = capture::make_source(sc);
  FusionConfig fc;
  fc.track = "icp";
  SurfelMap map(fc);
  const auto poses = fuse_source(*source, map, fc);
  ASSERT_EQ(poses.size(), 100u);
  source->rewind();
  std::vector<Eigen::Isometry3d> est, truth;
  capture::Frame f;
  for (const auto& p : poses) {
    ASSERT_TRUE(source->read(f));
    est.push_back(p.T_world_camera);
    truth.push_back(*f.T_world_camera);
  }
  const double ate = ate_rmse(est, truth);
  std::printf("redkitchen: ATE RMSE %.2f mm over %zu frames\n", ate * 1000, est.size());
  RecordProperty("ate_rmse_mm", std::to_string(ate * 1000));
  EXPECT_LE(ate, 0.03);
}

}  // namespace
}  // namespace fovea::server::fusion
