// Pose priors for the evaluation protocols (the error metrics: localize/pose_metrics.h).
#pragma once

#include <Eigen/Geometry>
#include <random>
#include <string>
#include <vector>

#include "localize/pose_metrics.h"

namespace camreloc {

enum class PerturbationProtocol {
  kPaper,   // yaw ~ U(-10, 10) deg about the map up axis + 1 m in a random ground-plane direction
  kCmrNet,  // x, y ~ U(-2, 2) m, z ~ U(-1, 1) m, roll, pitch, yaw ~ U(-10, 10) deg
};
PerturbationProtocol PerturbationProtocolFromString(const std::string& name);

struct PerturbationOptions {
  PerturbationProtocol protocol = PerturbationProtocol::kPaper;
  double max_yaw_deg = 10.0;         // paper and cmrnet
  double translation_m = 1.0;        // paper: fixed length on the ground plane
  double max_xy_m = 2.0;             // cmrnet
  double max_z_m = 1.0;              // cmrnet
  double max_roll_pitch_deg = 10.0;  // cmrnet
  Eigen::Vector3d up_in_map = Eigen::Vector3d::UnitZ();
  void Check() const;  // throws std::invalid_argument naming the bad field
};

// A prior for a camera whose true pose is cam_from_map: the camera centre moves and the camera
// turns about axes of the map frame (so "yaw" is about the map's up axis through the camera).
// A prior `yaw_deg` (counter-clockwise seen from above) and `right_m` (along the camera's right
// axis projected on the ground plane, before the turn) off the camera pose cam_from_map; the turn
// is about the up axis through the camera centre, as in SamplePrior. Throws
// std::invalid_argument when a value is not finite or the camera's right axis is vertical.
Eigen::Isometry3d OffsetPrior(const Eigen::Isometry3d& cam_from_map, double yaw_deg, double right_m,
                              const Eigen::Vector3d& up_in_map);

// How well a prior of this protocol knows the camera's tilt and height, as the localizer's prior
// sigmas (LocalizerOptions::prior_tilt_sigma_deg / prior_height_sigma_m): the paper's priors are
// off in yaw and on the ground plane only, so their tilt and height are known as well as a ground
// vehicle's IMU and the road under it give them (kVehicleTiltSigmaDeg, kVehicleHeightSigmaM);
// cmrnet's are off on every axis by as much as in yaw and position: none (0, 0).
constexpr double kVehicleTiltSigmaDeg = 0.1;
constexpr double kVehicleHeightSigmaM = 0.025;
void PriorSigmasOfProtocol(const PerturbationOptions& options, double* tilt_sigma_deg,
                           double* height_sigma_m);

// The tilt hypotheses (LocalizerOptions::tilt_offsets_deg) for priors of this protocol: none for
// the paper's (their tilt is known), -6 and +6 deg for cmrnet's (off by up to 10 deg in roll and
// pitch). Measured single frame on held-out KITTI places, cmrnet protocol (README "Cascade",
// session 29): 8 -> 13 correct of 28.
std::vector<double> TiltOffsetsOfProtocol(const PerturbationOptions& options);

// The sideways hypotheses (LocalizerOptions::lateral_offsets_m) for priors of this protocol: the
// paper's 1 m shift needs none ({0}); cmrnet's, off by up to max_xy_m on both ground axes, -1, 0
// and +1 m when max_xy_m exceeds 1 m. Eval gives them to queries whose tilt the trajectory prior
// knows (EvalOptions::trajectory_prior). Measured in map mode on two real sequences (README
// "Prior tilt and height", session 33): 50 / 1 -> 59 / 2 of 104.
std::vector<double> LateralOffsetsOfProtocol(const PerturbationOptions& options);

Eigen::Isometry3d SamplePrior(const PerturbationOptions& options,
                              const Eigen::Isometry3d& cam_from_map, std::mt19937_64* rng);

}  // namespace camreloc
