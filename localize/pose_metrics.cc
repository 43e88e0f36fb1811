#include "localize/pose_metrics.h"

#include <algorithm>
#include <cmath>

namespace camreloc {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

}  // namespace

PoseError ComputePoseError(const Eigen::Isometry3d& cam_from_map_est,
                           const Eigen::Isometry3d& cam_from_map_gt) {
  PoseError e;
  const Eigen::Matrix3d dR = cam_from_map_gt.linear().transpose() * cam_from_map_est.linear();
  const double c = std::clamp((dR.trace() - 1.0) * 0.5, -1.0, 1.0);
  e.rotation_deg = std::acos(c) / kDegToRad;
  e.center_m =
      (cam_from_map_est.inverse().translation() - cam_from_map_gt.inverse().translation()).norm();
  e.translation_m = (cam_from_map_est.translation() - cam_from_map_gt.translation()).norm();
  return e;
}

}  // namespace camreloc
