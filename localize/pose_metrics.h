// The pose error metrics of the paper.
#pragma once

#include <Eigen/Geometry>

namespace camreloc {

struct PoseError {
  double rotation_deg = 0.0;   // geodesic angle of R_gt^-1 R_est
  double center_m = 0.0;       // distance between the camera centres
  double translation_m = 0.0;  // the paper's ||t_est - t_gt|| of cam_from_map
};
PoseError ComputePoseError(const Eigen::Isometry3d& cam_from_map_est,
                           const Eigen::Isometry3d& cam_from_map_gt);

}  // namespace camreloc
