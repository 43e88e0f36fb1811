#include "localize/trajectory_prior.h"

#include <cmath>
#include <limits>
#include <stdexcept>

namespace camreloc {
namespace {

// `v` less its component along the unit vector `up`.
Eigen::Vector3d OnGround(const Eigen::Vector3d& v, const Eigen::Vector3d& up) {
  return v - up * v.dot(up);
}

}  // namespace

void TrajectoryPriorOptions::Check() const {
  if (!(max_distance_m > 0.0))
    throw std::invalid_argument("TrajectoryPriorOptions.max_distance_m must be positive");
  if (!(max_segment_m >= 0.0))
    throw std::invalid_argument("TrajectoryPriorOptions.max_segment_m must be >= 0");
  if (!(tilt_sigma_deg > 0.0) || !(height_sigma_m > 0.0))
    throw std::invalid_argument(
        "TrajectoryPriorOptions.tilt_sigma_deg / height_sigma_m must be positive");
}

TrajectoryPrior PriorOnTrajectory(const std::vector<Eigen::Isometry3d>& map_from_lidar,
                                  const Eigen::Isometry3d& cam_from_lidar,
                                  const Eigen::Isometry3d& prior_cam_from_map,
                                  const TrajectoryPriorOptions& options) {
  options.Check();
  if (!prior_cam_from_map.matrix().allFinite())
    throw std::invalid_argument("PriorOnTrajectory: the prior is not finite");
  TrajectoryPrior out;
  if (map_from_lidar.empty()) {
    out.reason = "the map has no scan poses";
    return out;
  }
  const Eigen::Isometry3d lidar_from_cam = cam_from_lidar.inverse();
  const auto rig = [&](std::size_t i) -> Eigen::Isometry3d {  // the query camera on the rig
    return map_from_lidar[i] * lidar_from_cam;
  };
  const Eigen::Isometry3d map_from_prior = prior_cam_from_map.inverse();
  const Eigen::Vector3d center = map_from_prior.translation();

  const auto up_of = [](const Eigen::Isometry3d& map_from_cam) -> Eigen::Vector3d {
    return -map_from_cam.linear().col(1);
  };
  std::size_t nearest = 0;
  double best = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < map_from_lidar.size(); ++i) {
    const Eigen::Isometry3d map_from_rig = rig(i);
    const double d = OnGround(map_from_rig.translation() - center, up_of(map_from_rig)).norm();
    if (d < best) best = d, nearest = i;
  }
  out.distance_m = best;
  if (!(best <= options.max_distance_m)) {
    out.reason = "the prior is " + std::to_string(best) +
                 " m from the map's trajectory (more than " +
                 std::to_string(options.max_distance_m) + " m)";
    return out;
  }

  // Along the segment to the neighbour on the prior's side, when the poses are consecutive.
  const Eigen::Isometry3d map_from_nearest = rig(nearest);
  Eigen::Vector3d rig_center = map_from_nearest.translation();
  Eigen::Quaterniond rig_rotation(map_from_nearest.linear());
  const Eigen::Vector3d up_nearest = up_of(map_from_nearest);
  for (const long j : {static_cast<long>(nearest) - 1, static_cast<long>(nearest) + 1}) {
    if (j < 0 || j >= static_cast<long>(map_from_lidar.size())) continue;
    const Eigen::Isometry3d map_from_neighbour = rig(j);
    const Eigen::Vector3d step = map_from_neighbour.translation() - rig_center;
    const Eigen::Vector3d step_ground = OnGround(step, up_nearest);
    if (step.norm() > options.max_segment_m || step_ground.squaredNorm() < 1e-6) continue;
    const double t =
        OnGround(center - rig_center, up_nearest).dot(step_ground) / step_ground.squaredNorm();
    if (t <= 0.0) continue;
    const double s = std::min(t, 1.0);
    rig_center += s * step;
    rig_rotation = rig_rotation.slerp(s, Eigen::Quaterniond(map_from_neighbour.linear()));
    break;
  }
  const Eigen::Matrix3d rig_r = rig_rotation.normalized().toRotationMatrix();
  const Eigen::Vector3d up = -rig_r.col(1);
  const Eigen::Vector3d forward_rig = OnGround(rig_r.col(2), up);
  const Eigen::Vector3d forward_prior = OnGround(map_from_prior.linear().col(2), up);
  if (forward_rig.norm() < 1e-3 || forward_prior.norm() < 1e-3) {
    out.reason = "the camera looks along the up axis (no heading)";
    return out;
  }
  const double turn =
      std::atan2(forward_rig.cross(forward_prior).dot(up), forward_rig.dot(forward_prior));
  Eigen::Isometry3d map_from_cam = Eigen::Isometry3d::Identity();
  map_from_cam.linear() = Eigen::AngleAxisd(turn, up).toRotationMatrix() * rig_r;
  map_from_cam.translation() = center + up * (rig_center - center).dot(up);
  out.applied = true;
  out.cam_from_map = map_from_cam.inverse();
  out.up_in_map = up;
  return out;
}

}  // namespace camreloc
