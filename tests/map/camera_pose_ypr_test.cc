#include "map/camera_pose_ypr.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "map/rigid_transform.h"
#include "test_support.h"

namespace camreloc {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

// Camera axes in the map frame: columns x (right), y (down), z (optical axis).
Eigen::Matrix3d AxesInMap(const CameraPoseYpr& pose) { return CamFromMap(pose).inverse().linear(); }

TEST(CameraPoseYpr, YawZeroLooksAlongMapXLevel) {
  const Eigen::Isometry3d cam_from_map = CamFromMap({{1.0, 2.0, 3.0}, 0.0, 0.0, 0.0});
  const Eigen::Matrix3d axes = cam_from_map.inverse().linear();
  EXPECT_LT((axes.col(2) - Eigen::Vector3d::UnitX()).norm(), 1e-12);  // forward = map +x
  EXPECT_LT((axes.col(0) + Eigen::Vector3d::UnitY()).norm(), 1e-12);  // right = map -y
  EXPECT_LT((axes.col(1) + Eigen::Vector3d::UnitZ()).norm(), 1e-12);  // down = map -z
  EXPECT_LT((cam_from_map.inverse().translation() - Eigen::Vector3d(1, 2, 3)).norm(), 1e-12);
  // A point 4 m along map +x from the camera lies 4 m straight ahead.
  EXPECT_LT((cam_from_map * Eigen::Vector3d(5, 2, 3) - Eigen::Vector3d(0, 0, 4)).norm(), 1e-12);
}

TEST(CameraPoseYpr, SignsOfEachAngle) {
  // yaw 90: looking along map +y (counter-clockwise seen from above).
  EXPECT_LT((AxesInMap({Eigen::Vector3d::Zero(), 90.0, 0.0, 0.0}).col(2) - Eigen::Vector3d::UnitY())
                .norm(),
            1e-12);
  // pitch +10: the optical axis rises by sin(10 deg), still heading along +x.
  const Eigen::Vector3d up10 = AxesInMap({Eigen::Vector3d::Zero(), 0.0, 10.0, 0.0}).col(2);
  EXPECT_NEAR(up10.z(), std::sin(10 * kDegToRad), 1e-12);
  EXPECT_NEAR(up10.y(), 0.0, 1e-12);
  // roll +10: clockwise seen from behind, the camera's right side goes down.
  const Eigen::Matrix3d rolled = AxesInMap({Eigen::Vector3d::Zero(), 0.0, 0.0, 10.0});
  EXPECT_NEAR(rolled.col(0).z(), -std::sin(10 * kDegToRad), 1e-12);
  EXPECT_LT((rolled.col(2) - Eigen::Vector3d::UnitX()).norm(), 1e-12);
  // Yaw turns last, about map z: yaw 90 + pitch 10 looks up along +y.
  const Eigen::Vector3d both = AxesInMap({Eigen::Vector3d::Zero(), 90.0, 10.0, 0.0}).col(2);
  EXPECT_LT((both - Eigen::Vector3d(0, std::cos(10 * kDegToRad), std::sin(10 * kDegToRad))).norm(),
            1e-12);
}

// xyz-ypr -> cam_from_map -> 16 numbers -> cam_from_map -> xyz-ypr gives the same numbers back.
TEST(CameraPoseYpr, RoundTripThroughSixteenNumbers) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> angle(-179.0, 179.0), pitch(-89.0, 89.0), xyz(-50, 50);
  for (int i = 0; i < 500; ++i) {
    const CameraPoseYpr pose{{xyz(rng), xyz(rng), xyz(rng)}, angle(rng), pitch(rng), angle(rng)};
    const Eigen::Isometry3d cam_from_map =
        RigidFromRowMajor(RowMajor(CamFromMap(pose)), "round trip");
    const CameraPoseYpr back = CameraPoseYprFromCamFromMap(cam_from_map);
    ASSERT_LT((back.position_in_map - pose.position_in_map).norm(), 1e-9);
    EXPECT_NEAR(back.yaw_deg, pose.yaw_deg, 1e-7);
    EXPECT_NEAR(back.pitch_deg, pose.pitch_deg, 1e-7);
    EXPECT_NEAR(back.roll_deg, pose.roll_deg, 1e-7);
  }
}

TEST(CameraPoseYpr, LookingStraightDownKeepsTheImageOrientation) {
  const CameraPoseYpr down{{0, 0, 10}, 30.0, -90.0, 0.0};
  const Eigen::Isometry3d cam_from_map = CamFromMap(down);
  const CameraPoseYpr back = CameraPoseYprFromCamFromMap(cam_from_map);
  EXPECT_NEAR(back.pitch_deg, -90.0, 1e-6);
  EXPECT_LT((CamFromMap(back).linear() - cam_from_map.linear()).norm(), 1e-6);
}

TEST(CameraPoseYpr, BadValuesNameTheField) {
  test::ExpectError([] { CamFromMap({Eigen::Vector3d::Zero(), 0.0, 91.0, 0.0}); }, {"pitch_deg"});
  test::ExpectError([] { CamFromMap({Eigen::Vector3d::Zero(), NAN, 0.0, 0.0}); }, {"yaw_deg"});
  test::ExpectError([] { CamFromMap({{0, INFINITY, 0}, 0.0, 0.0, 0.0}); }, {"position"});
}

}  // namespace
}  // namespace camreloc
