#include "map/camera_pose_ypr.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace camreloc {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

// Columns: the camera's x (right), y (down), z (forward) axes in its forward-left-up frame.
Eigen::Matrix3d FluFromCam() {
  Eigen::Matrix3d m;
  m << 0, 0, 1,  //
      -1, 0, 0,  //
      0, -1, 0;
  return m;
}

void CheckFinite(double v, const char* field) {
  if (!std::isfinite(v)) throw std::invalid_argument(std::string(field) + " must be finite");
}

}  // namespace

Eigen::Isometry3d CamFromMap(const CameraPoseYpr& pose) {
  CheckFinite(pose.yaw_deg, "yaw_deg");
  CheckFinite(pose.pitch_deg, "pitch_deg");
  CheckFinite(pose.roll_deg, "roll_deg");
  if (!pose.position_in_map.allFinite())
    throw std::invalid_argument("position_in_map must be finite");
  if (std::abs(pose.pitch_deg) > 90.0)
    throw std::invalid_argument("pitch_deg must be within [-90, 90], got " +
                                std::to_string(pose.pitch_deg));
  const Eigen::Matrix3d map_from_flu =
      (Eigen::AngleAxisd(pose.yaw_deg * kDegToRad, Eigen::Vector3d::UnitZ()) *
       Eigen::AngleAxisd(-pose.pitch_deg * kDegToRad, Eigen::Vector3d::UnitY()) *
       Eigen::AngleAxisd(pose.roll_deg * kDegToRad, Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  Eigen::Isometry3d map_from_cam = Eigen::Isometry3d::Identity();
  map_from_cam.linear() = map_from_flu * FluFromCam();
  map_from_cam.translation() = pose.position_in_map;
  return map_from_cam.inverse();
}

CameraPoseYpr CameraPoseYprFromCamFromMap(const Eigen::Isometry3d& cam_from_map) {
  const Eigen::Isometry3d map_from_cam = cam_from_map.inverse();
  const Eigen::Matrix3d r = map_from_cam.linear() * FluFromCam().transpose();  // map_from_flu
  CameraPoseYpr pose;
  pose.position_in_map = map_from_cam.translation();
  // r = Rz(y) Ry(-p) Rx(roll): first column (the optical axis) = (cos y cos p, sin y cos p, sin p).
  pose.pitch_deg = std::asin(std::clamp(r(2, 0), -1.0, 1.0)) / kDegToRad;
  const double cos_pitch = std::hypot(r(0, 0), r(1, 0));
  if (cos_pitch > 1e-9) {
    pose.yaw_deg = std::atan2(r(1, 0), r(0, 0)) / kDegToRad;
    pose.roll_deg = std::atan2(r(2, 1), r(2, 2)) / kDegToRad;
  } else {  // optical axis along map z: yaw alone turns the image, roll is taken as 0
    pose.yaw_deg = std::atan2(-r(0, 1), r(1, 1)) / kDegToRad;
  }
  return pose;
}

}  // namespace camreloc
