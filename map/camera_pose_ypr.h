// A camera pose as people give it: a position in a z-up map frame and yaw, pitch, roll in degrees.
#pragma once

#include <Eigen/Geometry>

namespace camreloc {

// Convention (the CLI's --prior-xyz-ypr and result.json "yaw_deg", "pitch_deg", "roll_deg"):
// the camera (OpenCV: x right, y down, z = optical axis forward) is first placed level at the
// position, looking along map +x (its right axis along map -y, image rows horizontal). Then it
// turns, in this order, about axes of the map frame through the camera centre:
//   roll  about map +x (the optical axis), positive turning the camera clockwise as seen from
//         behind it (the image content turns counter-clockwise);
//   pitch about map -y (the camera's right axis), positive tilting the optical axis up;
//   yaw   about map +z, positive counter-clockwise seen from above: yaw 0 looks along map +x,
//         yaw 90 along map +y (in a LocalCartesian / UTM map: yaw 0 east, 90 north).
// As a rotation: map_from_cam = Rz(yaw) * Ry(-pitch) * Rx(roll) * flu_from_cam, with flu the
// camera's forward-left-up frame (x = optical axis, y = -camera x, z = -camera y).
// Pitch is in [-90, 90]; at +-90 (looking straight up or down) yaw and roll share one axis and
// the decomposition keeps roll 0.
struct CameraPoseYpr {
  Eigen::Vector3d position_in_map = Eigen::Vector3d::Zero();  // camera centre (m)
  double yaw_deg = 0.0, pitch_deg = 0.0, roll_deg = 0.0;
};

// cam_from_map of `pose` (throws std::invalid_argument naming the field when a value is not
// finite or |pitch_deg| > 90).
Eigen::Isometry3d CamFromMap(const CameraPoseYpr& pose);
// The decomposition of cam_from_map: yaw in (-180, 180], pitch in [-90, 90], roll in (-180, 180].
CameraPoseYpr CameraPoseYprFromCamFromMap(const Eigen::Isometry3d& cam_from_map);

}  // namespace camreloc
