// Camera intrinsics and projection models shared by the renderer, the IO readers and localize/.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

namespace camreloc {

enum class CameraModel {
  kPinhole,  // no distortion
  kRadTan,   // OpenCV radial-tangential: k1 k2 p1 p2 [k3]
  kFisheye,  // OpenCV fisheye (equidistant): k1 k2 k3 k4
};

// Parses "pinhole" / "radtan" (alias "opencv", "plumb_bob") / "fisheye" (alias "equidistant").
CameraModel CameraModelFromString(const std::string& name);
std::string ToString(CameraModel model);

// Camera frame: x right, y down, z forward (OpenCV). Pixel (0,0) is the centre of the top-left
// pixel.
struct Camera {
  CameraModel model = CameraModel::kPinhole;
  int width = 0;                                  // px
  int height = 0;                                 // px
  double fx = 0.0, fy = 0.0, cx = 0.0, cy = 0.0;  // px
  std::vector<double> dist;                       // model-specific coefficients, see CameraModel

  // A pinhole camera (no distortion) of the given size and intrinsics (pixels).
  static Camera Pinhole(int width, int height, double fx, double fy, double cx, double cy);

  // Throws std::invalid_argument naming the bad field (size, focal length, coefficient count).
  void Check() const;

  // Pixel of a point in the camera frame. Returns false for points with z <= min_depth_m.
  // The result may lie outside the image; see InImage().
  bool Project(const Eigen::Vector3d& p_in_cam, Eigen::Vector2d* uv,
               double min_depth_m = 1e-3) const;
  // Normalized, undistorted image coordinates (x/z, y/z) of a pixel (iterative inverse).
  Eigen::Vector2d Undistort(const Eigen::Vector2d& uv) const;
  // Ray through a pixel with z = 1.
  Eigen::Vector3d Unproject(const Eigen::Vector2d& uv) const;

  bool InImage(const Eigen::Vector2d& uv) const {
    return uv.x() >= -0.5 && uv.y() >= -0.5 && uv.x() < width - 0.5 && uv.y() < height - 0.5;
  }
  Eigen::Matrix3d K() const;
  // Same camera with the image resized by `scale` (focal lengths and centre scaled accordingly).
  Camera Scaled(double scale) const;

  // Distorts normalized coordinates (x/z, y/z) into distorted normalized coordinates.
  Eigen::Vector2d Distort(const Eigen::Vector2d& xy) const;
};

}  // namespace camreloc
