// Scan pose refinement on a synthetic street: poses with a GNSS/INS-like bias in every step's
// relative motion are made consistent with the scans again; bad steps keep the given motion; bad
// input is refused.
#include "map/store/pose_refinement.h"

#include <gtest/gtest.h>

#include <cmath>

#include "map/synthetic/synthetic_dataset.h"
#include "test_support.h"

namespace camreloc {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

double AngleDeg(const Eigen::Isometry3d& t) {
  return Eigen::AngleAxisd(t.rotation()).angle() / kDegToRad;
}

// The world's scans with poses whose every step is off by `bias` (in the earlier scan's frame).
ScanSource BiasedSource(const SyntheticWorld& world, const Eigen::Isometry3d& bias,
                        std::vector<Eigen::Isometry3d>* given) {
  given->assign(1, world.map_from_lidar(0));
  for (int k = 1; k < world.num_frames(); ++k) {
    const Eigen::Isometry3d motion =
        world.map_from_lidar(k - 1).inverse() * world.map_from_lidar(k);
    given->push_back(given->back() * motion * bias);
  }
  ScanSource source;
  source.size = static_cast<std::size_t>(world.num_frames());
  source.load = [&world, given](std::size_t i, Eigen::Isometry3d* map_from_lidar) {
    *map_from_lidar = given->at(i);
    return world.Scan(static_cast<int>(i)).cloud;
  };
  return source;
}

Eigen::Isometry3d Bias(double yaw_deg, double lateral_m) {
  Eigen::Isometry3d b = Eigen::Isometry3d::Identity();
  b.linear() = Eigen::AngleAxisd(yaw_deg * kDegToRad, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  b.translation() = Eigen::Vector3d(0.0, lateral_m, 0.0);
  return b;
}

TEST(PoseRefinement, BiasedStepsAreMadeConsistentWithTheScans) {
  const SyntheticWorld world(test::StraightStreet(21, 6));
  std::vector<Eigen::Isometry3d> given;
  // OXTS-like: every 2 m step 0.15 deg and 7 cm off sideways (measured on KITTI raw 0009).
  const ScanSource source = BiasedSource(world, Bias(0.15, 0.07), &given);
  const PoseRefinementResult r = RefineScanPoses(PoseRefinementOptions{}, source);
  ASSERT_EQ(r.map_from_lidar.size(), static_cast<std::size_t>(world.num_frames()));
  ASSERT_EQ(r.steps.size(), r.map_from_lidar.size());
  EXPECT_EQ(r.registered, world.num_frames() - 1);
  EXPECT_FALSE(r.steps[0].registered);
  EXPECT_TRUE(r.map_from_lidar[0].isApprox(given[0]));
  const int last = world.num_frames() - 1;
  // Given: the last pose is off by the accumulated bias.
  const Eigen::Isometry3d given_off = world.map_from_lidar(last).inverse() * given[last];
  EXPECT_GT(given_off.translation().norm(), 0.3);
  EXPECT_GT(AngleDeg(given_off), 0.7);
  for (int k = 1; k <= last; ++k) {
    SCOPED_TRACE("scan " + std::to_string(k));
    EXPECT_TRUE(r.steps[k].registered) << r.steps[k].reason;
    // Each step's registration undid most of the bias (0.15 deg, 7 cm).
    EXPECT_NEAR(r.steps[k].change_deg, 0.15, 0.05);
    EXPECT_NEAR(r.steps[k].change_m, 0.07, 0.03);
    const Eigen::Isometry3d true_motion =
        world.map_from_lidar(k - 1).inverse() * world.map_from_lidar(k);
    const Eigen::Isometry3d motion = r.map_from_lidar[k - 1].inverse() * r.map_from_lidar[k];
    const Eigen::Isometry3d err = true_motion.inverse() * motion;
    EXPECT_LT(AngleDeg(err), 0.05);
    EXPECT_LT(err.translation().norm(), 0.02);
  }
  const Eigen::Isometry3d refined_off =
      world.map_from_lidar(last).inverse() * r.map_from_lidar[last];
  EXPECT_LT(refined_off.translation().norm(), 0.3 * given_off.translation().norm());
  EXPECT_LT(AngleDeg(refined_off), 0.3 * AngleDeg(given_off));
}

TEST(PoseRefinement, AStepThatCannotBeRegisteredKeepsTheGivenMotion) {
  const SyntheticWorld world(test::StraightStreet(21, 3));
  std::vector<Eigen::Isometry3d> given;
  ScanSource source = BiasedSource(world, Eigen::Isometry3d::Identity(), &given);
  const auto load = source.load;
  source.load = [load](std::size_t i, Eigen::Isometry3d* pose) {
    PointCloud cloud = load(i, pose);
    if (i == 1) cloud = PointCloud();  // an empty scan
    return cloud;
  };
  const PoseRefinementResult r = RefineScanPoses(PoseRefinementOptions{}, source);
  ASSERT_EQ(r.steps.size(), 3u);
  EXPECT_FALSE(r.steps[1].registered);
  EXPECT_NE(r.steps[1].reason.find("too few points"), std::string::npos) << r.steps[1].reason;
  // Kept: the given poses (exact truth here) come through unchanged.
  for (int k = 0; k < 2; ++k) EXPECT_TRUE(r.map_from_lidar[k].isApprox(given[k], 1e-9)) << k;
  // The next scan registers to the local map (scan 0; scan 1 is empty).
  EXPECT_TRUE(r.steps[2].registered) << r.steps[2].reason;
  const Eigen::Isometry3d err2 = given[2].inverse() * r.map_from_lidar[2];
  EXPECT_LT(AngleDeg(err2), 0.05);
  EXPECT_LT(err2.translation().norm(), 0.02);
  // With the previous scan alone as the target, it cannot register.
  PoseRefinementOptions alone;
  alone.local_map_scans = 1;
  EXPECT_FALSE(RefineScanPoses(alone, source).steps[2].registered);
  // A limit on the change refuses a registration that moves a step too far.
  std::vector<Eigen::Isometry3d> biased;
  const ScanSource far = BiasedSource(world, Bias(0.0, 0.3), &biased);
  PoseRefinementOptions strict;
  strict.max_change_m = 0.1;
  const PoseRefinementResult s = RefineScanPoses(strict, far);
  EXPECT_EQ(s.registered, 0);
  EXPECT_NE(s.steps[1].reason.find("from the given one"), std::string::npos) << s.steps[1].reason;
  EXPECT_TRUE(s.map_from_lidar[2].isApprox(biased[2], 1e-9));
}

TEST(PoseRefinement, BadInputIsRefused) {
  PoseRefinementOptions bad;
  bad.voxel_size_m = 0.0;
  test::ExpectError([&] { bad.Check(); }, {"PoseRefinementOptions.voxel_size_m"});
  bad = PoseRefinementOptions{};
  bad.min_range_m = 80.0;
  test::ExpectError([&] { bad.Check(); }, {"PoseRefinementOptions.min_range_m"});
  bad = PoseRefinementOptions{};
  bad.local_map_scans = 0;
  test::ExpectError([&] { bad.Check(); }, {"PoseRefinementOptions.local_map_scans"});
  test::ExpectError([] { RefineScanPoses(PoseRefinementOptions{}, ScanSource{}); },
                    {"RefineScanPoses", "no scans"});
  ScanSource nan;
  nan.size = 1;
  nan.load = [](std::size_t, Eigen::Isometry3d* pose) {
    pose->matrix()(0, 3) = NAN;
    return PointCloud();
  };
  test::ExpectError([&] { RefineScanPoses(PoseRefinementOptions{}, nan); },
                    {"scan 0", "non-finite pose"});
  Frame unposed;
  unposed.id = "cam/7";
  unposed.scan_path = "velodyne/7.bin";
  test::ExpectError([&] { RefineFramePoses(PoseRefinementOptions{}, {unposed}); },
                    {"frame 'cam/7'", "no map_from_lidar"});
}

}  // namespace
}  // namespace camreloc
