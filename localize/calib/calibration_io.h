// Extrinsics in the formats users load, and the initial guess read from any of them.
//   KITTI object calib (.txt): P0..P3 = [K | 0] of the calibrated camera, R0_rect = I,
//     Tr_velo_to_cam = cam_from_lidar, so that P2 * R0_rect * Tr_velo_to_cam projects LiDAR
//     points as the estimate does (what KITTI tools compute);
//   OpenCalib extrinsic JSON: {"<lidar>-to-<camera>-extrinsic": {"param": {"sensor_calib":
//     {"rows": 4, "cols": 4, "data": [[4 x 4]]}}}} (cam_from_lidar);
//   the frames JSON (map/io/frames_io.h) with each frame's cam_from_lidar replaced;
//   extrinsic JSON: {"cam_from_lidar": [[4 x 4]], "quaternion_wxyz": [w, x, y, z],
//     "translation_m": [x, y, z]} (of cam_from_lidar; the calibration.json of `camreloc
//     calibrate` holds the same keys).
#pragma once

#include <Eigen/Geometry>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "map/camera.h"
#include "map/io/frames_io.h"

namespace camreloc {

// An initial guess: one for every frame, or per frame id (a frames JSON), or both.
struct ExtrinsicGuess {
  std::optional<Eigen::Isometry3d> common;
  std::map<std::string, Eigen::Isometry3d> per_frame;
  // The guess of frame `id`: per_frame, else common; throws std::runtime_error naming `source`
  // when there is none.
  Eigen::Isometry3d For(const std::string& id, const std::string& source) const;
};

// Reads cam_from_lidar from any of the formats above (by content: a KITTI calib text with
// Tr_velo_to_cam, an OpenCalib extrinsic, a frames JSON, an extrinsic / calibration JSON).
// Throws std::runtime_error naming the file and the field on malformed input.
ExtrinsicGuess ReadExtrinsicGuess(const std::string& path);

// The JSON forms: {"cam_from_lidar", "quaternion_wxyz", "translation_m"}.
nlohmann::json ExtrinsicJson(const Eigen::Isometry3d& cam_from_lidar);

// Writers (atomic: the old file or the new one, never a part). Throw std::runtime_error naming
// the file on failure.
void WriteKittiCalib(const std::string& path, const Camera& camera,
                     const Eigen::Isometry3d& cam_from_lidar);
void WriteOpenCalibExtrinsic(const std::string& path, const Eigen::Isometry3d& cam_from_lidar,
                             const std::string& lidar_name = "lidar",
                             const std::string& camera_name = "camera");
void WriteExtrinsicJson(const std::string& path, const Eigen::Isometry3d& cam_from_lidar);

}  // namespace camreloc
