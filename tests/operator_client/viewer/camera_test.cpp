// The viewer's camera: the pixel ↔ ray mapping that turns the mouse into a gaze, its agreement with
// the OpenGL matrices, the gaze it reports in Unreal's frame, and the robot's stick figure.
#include "fovea/client/viewer/camera.hpp"

#include <gtest/gtest.h>

#include <thread>

#include "fovea/client/teleop/teleoperator.hpp"
#include "fovea/client/viewer/renderer.hpp"
#include "fovea/common/frames.hpp"
#include "fovea/common/robot/panda.hpp"

namespace fovea::client::viewer {
namespace {

ViewCamera test_camera() {
  ViewCamera c;
  c.eye_m = {0.3, -0.2, 0.1};
  c.target_m = {0.5, 0.1, 2.0};
  c.up = {0, -1, 0};
  c.fov_y_deg = 55;
  c.width_px = 800;
  c.height_px = 500;
  return c;
}

TEST(ViewCamera, TheCentrePixelLooksAtTheTargetAndRaysProjectBackToTheirPixel) {
  const ViewCamera c = test_camera();
  EXPECT_LT((c.ray_O(400, 250) - c.forward()).norm(), 1e-12);
  for (const auto& px : {Eigen::Vector2d(0, 0), Eigen::Vector2d(799.5, 10), Eigen::Vector2d(123.25, 471)}) {
    const Eigen::Vector3d p = c.eye_m + 3.7 * c.ray_O(px.x(), px.y());
    const auto back = c.project(p);
    ASSERT_TRUE(back);
    EXPECT_LT((*back - px).norm(), 1e-9) << px.transpose();
  }
  EXPECT_FALSE(c.project(c.eye_m - c.forward()));
  // Pixel y grows downwards: a point along the camera's up is above the centre.
  EXPECT_LT(c.project(c.target_m + 0.1 * c.true_up())->y(), 250);
  EXPECT_GT(c.project(c.target_m + 0.1 * c.right())->x(), 400);
}

TEST(ViewCamera, OpenGlMatricesPutPointsOnTheSamePixelsAsProject) {
  const ViewCamera c = test_camera();
  const Eigen::Matrix4f mvp = c.projection() * c.view();
  for (const auto& p : {Eigen::Vector3d(0.6, 0.2, 2.5), Eigen::Vector3d(-0.4, -0.5, 3.0), Eigen::Vector3d(1, 1, 5)}) {
    const Eigen::Vector4f clip = mvp * Eigen::Vector4f(float(p.x()), float(p.y()), float(p.z()), 1.f);
    ASSERT_GT(clip.w(), 0);
    const double x = (clip.x() / clip.w() * 0.5 + 0.5) * c.width_px,
                 y = (0.5 - clip.y() / clip.w() * 0.5) * c.height_px;
    const auto px = c.project(p);
    ASSERT_TRUE(px);
    EXPECT_NEAR(x, px->x(), 1e-2);
    EXPECT_NEAR(y, px->y(), 1e-2);
    const double depth = clip.z() / clip.w();
    EXPECT_GT(depth, -1);
    EXPECT_LT(depth, 1);
  }
}

TEST(ViewCamera, GazeThroughAPixelIsTheRayInUnrealsFrame) {
  const ViewCamera c = test_camera();
  const Gaze g = c.gaze_through(600, 100);
  EXPECT_LT((g.head_position_cm - frames::point_U_from_O(c.eye_m)).norm(), 1e-9);
  EXPECT_LT((g.direction - frames::dir_U_from_O(c.ray_O(600, 100))).norm(), 1e-12);
  EXPECT_NEAR(g.direction.norm(), 1, 1e-12);
  // The head orientation is a proper rotation whose x axis is the camera's forward in U and whose
  // z axis is its up (Unreal's camera convention): what a headset would report.
  const Eigen::Matrix3d R = g.head_orientation.toRotationMatrix();
  EXPECT_NEAR(R.determinant(), 1, 1e-9);
  EXPECT_LT((R.col(0) - frames::dir_U_from_O(c.forward())).norm(), 1e-9);
  EXPECT_LT((R.col(2) - frames::dir_U_from_O(c.true_up())).norm(), 1e-9);
  // The server turns it back with Eq. 5 and must get the O ray from the O eye.
  EXPECT_LT((frames::point_O_from_U(g.head_position_cm) - c.eye_m).norm(), 1e-9);
  EXPECT_LT((frames::dir_O_from_U(g.direction) - c.ray_O(600, 100)).norm(), 1e-12);
}

TEST(ViewCamera, OrbitKeepsTheDistanceAndStopsShortOfThePoles) {
  ViewCamera c = test_camera();
  const double d = (c.eye_m - c.target_m).norm();
  c.orbit(0.7, 0.2);
  EXPECT_NEAR((c.eye_m - c.target_m).norm(), d, 1e-9);
  for (int i = 0; i < 100; ++i) c.orbit(0, 0.2);
  const double to_up = std::acos((c.eye_m - c.target_m).normalized().dot(c.up.normalized()));
  EXPECT_GT(to_up, 4.9 * EIGEN_PI / 180);
  EXPECT_TRUE(c.right().allFinite());
  c.dolly(0.5);
  EXPECT_NEAR((c.eye_m - c.target_m).norm(), d / 2, 1e-9);
}

TEST(ViewerGaze, TheWindowThreadSetsWhatTheClientThreadReads) {
  ViewerGaze g;
  EXPECT_FALSE(g.at(0));
  const ViewCamera c = test_camera();
  std::thread t([&] {
    for (int i = 0; i < 1000; ++i) g.set(c.gaze_through(i % 800, 250));
  });
  for (int i = 0; i < 1000; ++i)
    if (const auto s = g.at(0)) {
      ASSERT_NEAR(s->direction.norm(), 1, 1e-9);
    }
  t.join();
  EXPECT_LT((g.at(1)->direction - c.gaze_through(999 % 800, 250).direction).norm(), 1e-12);
}

TEST(RobotFigure, RunsFromTheBaseToTheToolInTheMapFrame) {
  robot::RobotState st;
  const robot::JointVector q = robot::panda_ready_pose();
  for (int i = 0; i < 7; ++i) st.q_rad[i] = q[i];
  const auto pts = robot_polyline_O(st);
  ASSERT_EQ(pts.size(), 10u);
  const Eigen::Isometry3d T = teleop::default_base_in_map();
  EXPECT_LT((pts[0].cast<double>() - T.translation()).norm(), 1e-6);
  EXPECT_LT((pts[9].cast<double>() - T * robot::panda_forward_kinematics(q).translation()).norm(), 1e-6);
  EXPECT_NEAR(pts[1].cast<double>().norm(), 0.333, 1e-6) << "joint 1 frame: 0.333 m above the base";
}

}  // namespace
}  // namespace fovea::client::viewer
