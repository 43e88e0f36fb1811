#include "localize/trajectory_prior.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "localize/eval/pose_perturbation.h"

namespace camreloc {
namespace {

constexpr double kDeg = M_PI / 180.0;

// KITTI's camera on its LiDAR: x right, y down, z forward; 0.27 m ahead of it and 0.08 m lower,
// pitched down 1 deg.
Eigen::Isometry3d CamFromLidar() {
  Eigen::Matrix3d axes;
  axes << 0, -1, 0, 0, 0, -1, 1, 0, 0;  // rows: camera x, y, z in lidar coordinates
  Eigen::Isometry3d cam_from_lidar = Eigen::Isometry3d::Identity();
  cam_from_lidar.linear() = Eigen::AngleAxisd(1.0 * kDeg, Eigen::Vector3d::UnitX()) * axes;
  cam_from_lidar.translation() = -(cam_from_lidar.linear() * Eigen::Vector3d(0.27, 0.0, -0.08));
  return cam_from_lidar;
}

// A car driving up a 5 % slope on a gentle left bend, banked 2 deg: the LiDAR's pose at
// parameter t (one scan per unit, 5 m apart).
Eigen::Isometry3d MapFromLidar(double t) {
  const double yaw = std::atan2(0.2 * t, 5.0);
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                   Eigen::AngleAxisd(-std::atan(0.05), Eigen::Vector3d::UnitY()) *
                   Eigen::AngleAxisd(2.0 * kDeg, Eigen::Vector3d::UnitX()))
                      .toRotationMatrix();
  pose.translation() = Eigen::Vector3d(5.0 * t, 0.1 * t * t, 0.25 * t + 1.73);
  return pose;
}

std::vector<Eigen::Isometry3d> Trajectory(int scans) {
  std::vector<Eigen::Isometry3d> poses;
  for (int i = 0; i < scans; ++i) poses.push_back(MapFromLidar(i));
  return poses;
}

// Tilt: the angle between where the map's up axis (the true camera's -y) points in both cameras.
double TiltErrorDeg(const Eigen::Isometry3d& cam_from_map, const Eigen::Isometry3d& truth) {
  const Eigen::Vector3d up = -truth.inverse().linear().col(1);
  return std::acos(std::clamp((cam_from_map.linear() * up).dot(truth.linear() * up), -1.0, 1.0)) /
         kDeg;
}

Eigen::Vector3d Center(const Eigen::Isometry3d& cam_from_map) {
  return cam_from_map.inverse().translation();
}

// Heading of the camera's forward axis about `up`.
double Heading(const Eigen::Isometry3d& cam_from_map, const Eigen::Vector3d& up) {
  Eigen::Vector3d f = cam_from_map.inverse().linear().col(2);
  f -= up * f.dot(up);
  return std::atan2(f.y(), f.x());
}

TEST(PriorOnTrajectory, TakesTiltAndHeightFromTheRigKeepsHeadingAndGroundPosition) {
  const std::vector<Eigen::Isometry3d> trajectory = Trajectory(12);
  const Eigen::Isometry3d cam_from_lidar = CamFromLidar();
  PerturbationOptions cmrnet;
  cmrnet.protocol = PerturbationProtocol::kCmrNet;
  std::mt19937_64 rng(5);
  double worst_tilt = 0.0, worst_height = 0.0, worst_prior_tilt = 0.0, worst_prior_height = 0.0;
  for (const double t : {2.5, 4.3, 7.9, 9.1}) {
    // The query camera on the same rig, between two scans.
    const Eigen::Isometry3d truth = cam_from_lidar * MapFromLidar(t).inverse();
    for (int trial = 0; trial < 5; ++trial) {
      const Eigen::Isometry3d prior = SamplePrior(cmrnet, truth, &rng);
      const TrajectoryPrior tp = PriorOnTrajectory(trajectory, cam_from_lidar, prior);
      ASSERT_TRUE(tp.applied) << tp.reason;
      EXPECT_LT(tp.distance_m, 3.0);  // cmrnet: 2 m in x and in y
      worst_prior_tilt = std::max(worst_prior_tilt, TiltErrorDeg(prior, truth));
      worst_prior_height =
          std::max(worst_prior_height, std::abs((Center(prior) - Center(truth)).dot(tp.up_in_map)));
      worst_tilt = std::max(worst_tilt, TiltErrorDeg(tp.cam_from_map, truth));
      const Eigen::Vector3d up = tp.up_in_map;
      // The height is the rig's where the prior is: off by the 5 % slope over the prior's
      // distance on the ground to the truth.
      const Eigen::Vector3d off = Center(prior) - Center(truth);
      const double slope_part = 0.05 * (off - up * off.dot(up)).norm();
      worst_height = std::max(
          worst_height, std::abs((Center(tp.cam_from_map) - Center(truth)).dot(up)) - slope_part);
      // Heading and the position on the ground stay the prior's.
      EXPECT_NEAR(std::remainder(Heading(tp.cam_from_map, up) - Heading(prior, up), 2 * M_PI), 0.0,
                  1e-9);
      const Eigen::Vector3d moved = Center(tp.cam_from_map) - Center(prior);
      EXPECT_NEAR((moved - up * moved.dot(up)).norm(), 0.0, 1e-9);
    }
  }
  EXPECT_GT(worst_prior_tilt, 5.0);  // the priors were tilted
  // Interpolated between scans 5 m apart on a bend: within a few hundredths of a degree and a
  // centimetre (the bend's chord and the slope's change of up axis with heading).
  EXPECT_LT(worst_tilt, 0.1);
  EXPECT_LT(worst_height, 0.02);
  EXPECT_LT(worst_height, 0.2 * worst_prior_height);
}

TEST(PriorOnTrajectory, SaysWhyWhenItCannotApply) {
  const Eigen::Isometry3d cam_from_lidar = CamFromLidar();
  const Eigen::Isometry3d on_road = cam_from_lidar * MapFromLidar(3.0).inverse();
  const TrajectoryPrior none = PriorOnTrajectory({}, cam_from_lidar, on_road);
  EXPECT_FALSE(none.applied);
  EXPECT_NE(none.reason.find("no scan poses"), std::string::npos) << none.reason;

  // 30 m to the side of the road.
  const Eigen::Isometry3d off_road = Eigen::Translation3d(30.0, 0.0, 0.0) * on_road;
  const TrajectoryPrior far = PriorOnTrajectory(Trajectory(12), cam_from_lidar, off_road);
  EXPECT_FALSE(far.applied);
  EXPECT_NEAR(far.distance_m, 30.0, 2.0);
  EXPECT_NE(far.reason.find("from the map's trajectory"), std::string::npos) << far.reason;

  Eigen::Isometry3d broken = on_road;
  broken.translation().x() = NAN;
  EXPECT_THROW(PriorOnTrajectory(Trajectory(12), cam_from_lidar, broken), std::invalid_argument);
  TrajectoryPriorOptions bad;
  bad.max_distance_m = 0.0;
  EXPECT_THROW(PriorOnTrajectory(Trajectory(12), cam_from_lidar, on_road, bad),
               std::invalid_argument);
}

}  // namespace
}  // namespace camreloc
