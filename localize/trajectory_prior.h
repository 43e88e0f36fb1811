// A ground vehicle's camera rides at the height and tilt its rig had where the map was recorded:
// the tilt (roll, pitch) and height of a query's prior taken from the trajectory of the scans the
// map was built from (TiledMap::scan_poses), its heading and ground position kept. For priors
// from GNSS without attitude, or with a poor altitude (the cmrnet protocol: every axis off).
#pragma once

#include <Eigen/Geometry>
#include <string>
#include <vector>

namespace camreloc {

struct TrajectoryPriorOptions {
  // Farther than this from every scan pose, on the ground: no trajectory prior (the query is not
  // on the mapped road).
  double max_distance_m = 10.0;
  // Consecutive scan poses this close are a segment along which the pose is interpolated;
  // farther apart (a gap in the recording), the nearest pose alone is taken.
  double max_segment_m = 20.0;
  // How well the localizer is then told the prior's tilt (deg) and height (m), as 1 sigma
  // (LocalizerOptions::prior_tilt_sigma_deg / prior_height_sigma_m): the trajectory prior's
  // errors on two real KITTI sequences were 0.09-0.14 deg and 0.3-2 cm median (README "Prior
  // tilt and height"; 0.3 deg gave 46 correct + 3 wrong of 104 against 50 + 1).
  double tilt_sigma_deg = 0.1;
  double height_sigma_m = 0.05;
  void Check() const;  // throws std::invalid_argument naming the bad field
};

struct TrajectoryPrior {
  bool applied = false;
  std::string reason;  // why not, when !applied
  // The prior turned about the up axis of the trajectory's camera there and moved along it: the
  // rig camera's tilt and height at the nearest place of the trajectory, the prior's heading and
  // position on the ground.
  Eigen::Isometry3d cam_from_map = Eigen::Isometry3d::Identity();
  double distance_m = 0.0;  // of the prior's centre to the trajectory, on the ground
  Eigen::Vector3d up_in_map = Eigen::Vector3d::UnitZ();  // the rig camera's -y axis there
};

// map_from_lidar: the scan poses in the map frame, in recording order; cam_from_lidar: the query
// camera's extrinsic on the same rig. "Up" is the rig camera's -y axis (cameras mounted roughly
// level, as LocalizerOptions::up_in_map assumes). Throws std::invalid_argument on a non-finite
// prior.
TrajectoryPrior PriorOnTrajectory(const std::vector<Eigen::Isometry3d>& map_from_lidar,
                                  const Eigen::Isometry3d& cam_from_lidar,
                                  const Eigen::Isometry3d& prior_cam_from_map,
                                  const TrajectoryPriorOptions& options = {});

}  // namespace camreloc
