// Camera pose from 2D-3D correspondences: EPnP inside RANSAC (OpenCV), then Levenberg-Marquardt
// refinement on the inliers with a covariance from the final Jacobian.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <optional>
#include <string>
#include <vector>

#include "map/camera.h"

namespace camreloc {

// A prior on the camera's tilt (roll and pitch: where the map's up axis points in the camera frame)
// and height (the camera centre along that axis), e.g. from a vehicle's IMU and the map's ground.
// (estimate - prior) / sigma joins the refinement's cost, scaled to the reprojection noise
// (PnpOptions::huber_px): a term of the same weight as one match off by huber_px at one sigma.
// A sigma of 0 puts no prior on that part.
struct PnpPosePrior {
  Eigen::Vector3d up_in_map = Eigen::Vector3d::UnitZ();     // unit
  Eigen::Vector3d up_in_camera = Eigen::Vector3d::UnitZ();  // the prior's R * up_in_map (unit)
  double height_m = 0.0;  // up_in_map . (the prior's camera centre in the map)
  double tilt_sigma_deg = 0.0;
  double height_sigma_m = 0.0;
  bool active() const { return tilt_sigma_deg > 0.0 || height_sigma_m > 0.0; }
  // Tilt known within kUprightMaxTiltSigmaDeg: RANSAC hypotheses keep the prior's tilt (a looser
  // prior only joins the refinement).
  static constexpr double kUprightMaxTiltSigmaDeg = 1.0;
  static bool KnowsTilt(double tilt_sigma_deg) {
    return tilt_sigma_deg > 0.0 && tilt_sigma_deg <= kUprightMaxTiltSigmaDeg;
  }
  bool KnowsTilt() const { return KnowsTilt(tilt_sigma_deg); }
  // The prior of camera pose `prior_cam_from_map` about `up_in_map` (normalized here).
  static PnpPosePrior Of(const Eigen::Isometry3d& prior_cam_from_map,
                         const Eigen::Vector3d& up_in_map, double tilt_sigma_deg,
                         double height_sigma_m);
  // Angle (deg) between the up axis seen by `cam_from_map` and by the prior; the camera centre's
  // height over the prior's (m).
  double TiltDeg(const Eigen::Isometry3d& cam_from_map) const;
  double HeightOffsetM(const Eigen::Isometry3d& cam_from_map) const;
};

struct PnpOptions {
  double ransac_reproj_error_px = 4.0;  // inlier threshold of RANSAC and of the final inlier set
  int ransac_iterations = 2000;
  double ransac_confidence = 0.9999;
  int min_inliers = 15;            // fewer: failure "too few inliers"
  double min_inlier_ratio = 0.15;  // lower: failure "inlier ratio too low"
  int refine_iterations = 30;      // Levenberg-Marquardt steps on the inliers
  double huber_px = 2.0;           // robust loss scale of the refinement
  PnpPosePrior prior;              // tilt / height prior of the refinement (default: none)
  void Check() const;              // throws std::invalid_argument naming the bad field
};

struct PnpResult {
  bool success = false;
  std::string failure_reason;  // set when !success
  Eigen::Isometry3d cam_from_map = Eigen::Isometry3d::Identity();
  std::vector<char> inlier_mask;  // per input correspondence
  int num_inliers = 0;
  double rms_reproj_error_px = 0.0;  // over the inliers, after refinement
  // Covariance of the left perturbation [translation (m), rotation (rad)] of cam_from_map:
  // cam_from_map_true = Exp(delta) * cam_from_map, delta ~ N(0, covariance). Scaled by the
  // residual variance of the inliers.
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();
};

// uv: observed pixels of `camera` (distorted, as in the image); p_in_map: the 3D points. Same size.
// Throws std::invalid_argument on size mismatch or non-finite input; an estimation that does not
// succeed returns success == false with a reason.
PnpResult EstimatePose(const PnpOptions& options, const Camera& camera,
                       const std::vector<Eigen::Vector2d>& uv,
                       const std::vector<Eigen::Vector3d>& p_in_map);

// Levenberg-Marquardt on given correspondences (all treated as inliers) from `initial`; fills
// cam_from_map, rms_reproj_error_px and covariance. Exposed for tests and the iterative localizer.
void RefinePose(const PnpOptions& options, const Camera& camera,
                const std::vector<Eigen::Vector2d>& uv,
                const std::vector<Eigen::Vector3d>& p_in_map, const Eigen::Isometry3d& initial,
                PnpResult* result);

// SE(3) exponential of a left perturbation [translation, rotation].
Eigen::Isometry3d ExpSE3(const Eigen::Matrix<double, 6, 1>& delta);

}  // namespace camreloc
