#include "localize/eval/pose_perturbation.h"

#include <gtest/gtest.h>

#include <cmath>

#include "localize/pnp.h"

namespace camreloc {
namespace {

Eigen::Isometry3d SomePose() {
  Eigen::Isometry3d cam_from_map = Eigen::Isometry3d::Identity();
  // A forward-looking camera (z forward = map +x, y down = map -z) at (10, 5, 1.7).
  cam_from_map.linear() << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  cam_from_map.translation() = -cam_from_map.linear() * Eigen::Vector3d(10, 5, 1.7);
  return cam_from_map;
}

TEST(PoseError, LiteralValues) {
  const Eigen::Isometry3d gt = SomePose();
  Eigen::Isometry3d map_from_cam = gt.inverse();
  map_from_cam.translation() += Eigen::Vector3d(3, 4, 0);
  map_from_cam.linear() = Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitZ()) * map_from_cam.linear();
  const PoseError e = ComputePoseError(map_from_cam.inverse(), gt);
  EXPECT_NEAR(e.center_m, 5.0, 1e-9);
  EXPECT_NEAR(e.rotation_deg, 0.1 * 180.0 / M_PI, 1e-9);
  EXPECT_NEAR(ComputePoseError(gt, gt).rotation_deg, 0.0, 1e-6);
}

TEST(OffsetPrior, TurnsAboutUpAndShiftsToTheRight) {
  const Eigen::Isometry3d gt = SomePose();  // looking along map +x: its right is map -y
  const Eigen::Isometry3d prior = OffsetPrior(gt, 5.0, 2.0, Eigen::Vector3d::UnitZ());
  const Eigen::Isometry3d map_from_prior = prior.inverse();
  EXPECT_LT((map_from_prior.translation() - Eigen::Vector3d(10, 3, 1.7)).norm(), 1e-12);
  const Eigen::Vector3d forward = map_from_prior.linear().col(2);
  EXPECT_LT(
      (forward - Eigen::Vector3d(std::cos(5 * M_PI / 180), std::sin(5 * M_PI / 180), 0)).norm(),
      1e-12);
  EXPECT_NEAR(ComputePoseError(prior, gt).rotation_deg, 5.0, 1e-9);
  EXPECT_NEAR(ComputePoseError(prior, gt).center_m, 2.0, 1e-12);
  EXPECT_TRUE(OffsetPrior(gt, 0.0, 0.0, Eigen::Vector3d::UnitZ()).isApprox(gt, 1e-12));
  EXPECT_THROW(OffsetPrior(gt, NAN, 0.0, Eigen::Vector3d::UnitZ()), std::invalid_argument);
}

TEST(SamplePrior, PaperProtocolIsYawAboutUpAndOneMetreOnTheGround) {
  const Eigen::Isometry3d gt = SomePose();
  std::mt19937_64 rng(42);
  PerturbationOptions options;
  double max_yaw = 0.0;
  for (int i = 0; i < 500; ++i) {
    const Eigen::Isometry3d prior = SamplePrior(options, gt, &rng);
    const Eigen::Vector3d shift = prior.inverse().translation() - gt.inverse().translation();
    EXPECT_NEAR(shift.head<2>().norm(), 1.0, 1e-9);
    EXPECT_NEAR(shift.z(), 0.0, 1e-9);
    // The rotation difference is about the map up axis only.
    const Eigen::Matrix3d delta =
        prior.inverse().linear() * gt.linear();  // map_from_cam' * cam_from_map
    const Eigen::AngleAxisd aa(delta);
    const double angle_deg = aa.angle() * 180.0 / M_PI;
    EXPECT_LE(angle_deg, 10.0 + 1e-9);
    if (angle_deg > 1e-3) {
      EXPECT_NEAR(std::abs(aa.axis().z()), 1.0, 1e-6);
    }
    max_yaw = std::max(max_yaw, angle_deg);
    EXPECT_NEAR(ComputePoseError(prior, gt).rotation_deg, angle_deg, 1e-6);
  }
  EXPECT_GT(max_yaw, 9.0);  // the range is used
}

TEST(PriorSigmasOfProtocol, PaperPriorsKeepTiltAndHeightCmrNetsDoNot) {
  // What the localizer is told (PriorSigmasOfProtocol) must hold for the priors drawn: the paper's
  // keep the camera's tilt and height exactly; cmrnet's move both (so it is told nothing).
  const Eigen::Isometry3d gt = SomePose();
  PerturbationOptions paper, cmrnet;
  cmrnet.protocol = PerturbationProtocol::kCmrNet;
  double tilt = 0, height = 0;
  PriorSigmasOfProtocol(paper, &tilt, &height);
  EXPECT_DOUBLE_EQ(tilt, kVehicleTiltSigmaDeg);
  EXPECT_DOUBLE_EQ(height, kVehicleHeightSigmaM);
  PriorSigmasOfProtocol(cmrnet, &tilt, &height);
  EXPECT_EQ(tilt, 0.0);
  EXPECT_EQ(height, 0.0);
  // Tilt hypotheses only where the tilt is unknown, inside the +-10 deg the priors span.
  EXPECT_TRUE(TiltOffsetsOfProtocol(paper).empty());
  EXPECT_EQ(TiltOffsetsOfProtocol(cmrnet), (std::vector<double>{-6.0, 6.0}));
  // Sideways hypotheses only where the ground position is off by more than 1 m on an axis.
  EXPECT_EQ(LateralOffsetsOfProtocol(paper), (std::vector<double>{0.0}));
  EXPECT_EQ(LateralOffsetsOfProtocol(cmrnet), (std::vector<double>{-1.0, 0.0, 1.0}));
  PerturbationOptions near = cmrnet;
  near.max_xy_m = 1.0;
  EXPECT_EQ(LateralOffsetsOfProtocol(near), (std::vector<double>{0.0}));
  const PnpPosePrior at_truth = PnpPosePrior::Of(gt, Eigen::Vector3d::UnitZ(), 1.0, 1.0);
  std::mt19937_64 rng(5);
  double cmr_tilt_sq = 0, cmr_height_sq = 0;
  for (int i = 0; i < 400; ++i) {
    const Eigen::Isometry3d p = SamplePrior(paper, gt, &rng);
    EXPECT_LT(at_truth.TiltDeg(p), 1e-6);
    EXPECT_LT(std::abs(at_truth.HeightOffsetM(p)), 1e-9);
    const Eigen::Isometry3d c = SamplePrior(cmrnet, gt, &rng);
    cmr_tilt_sq += std::pow(at_truth.TiltDeg(c), 2) / 400;
    cmr_height_sq += std::pow(at_truth.HeightOffsetM(c), 2) / 400;
  }
  // Two tilt axes of sigma 10 / sqrt(3) each: RMS tilt about 8.2 deg; height RMS 0.58 m.
  EXPECT_NEAR(std::sqrt(cmr_tilt_sq), std::sqrt(2.0) * 10.0 / std::sqrt(3.0), 1.5);
  EXPECT_NEAR(std::sqrt(cmr_height_sq), 1.0 / std::sqrt(3.0), 0.1);
}

TEST(SamplePrior, CmrNetBoundsAndDeterminism) {
  const Eigen::Isometry3d gt = SomePose();
  PerturbationOptions options;
  options.protocol = PerturbationProtocolFromString("cmrnet");
  std::mt19937_64 a(9), b(9);
  for (int i = 0; i < 200; ++i) {
    const Eigen::Isometry3d pa = SamplePrior(options, gt, &a);
    const Eigen::Isometry3d pb = SamplePrior(options, gt, &b);
    EXPECT_TRUE(pa.isApprox(pb));
    const Eigen::Vector3d shift = pa.inverse().translation() - gt.inverse().translation();
    EXPECT_LE(std::abs(shift.x()), 2.0);
    EXPECT_LE(std::abs(shift.y()), 2.0);
    EXPECT_LE(std::abs(shift.z()), 1.0);
    EXPECT_LE(ComputePoseError(pa, gt).rotation_deg, 30.0 + 1e-9);  // three axes, 10 deg each
  }
  EXPECT_THROW(PerturbationProtocolFromString("kitti"), std::invalid_argument);
  options.max_yaw_deg = -1.0;
  EXPECT_THROW(SamplePrior(options, gt, &a), std::invalid_argument);
}

}  // namespace
}  // namespace camreloc
