#include "map/camera.h"

#include <Eigen/LU>
#include <cmath>
#include <stdexcept>

namespace camreloc {

CameraModel CameraModelFromString(const std::string& name) {
  if (name == "pinhole") return CameraModel::kPinhole;
  if (name == "radtan" || name == "opencv" || name == "plumb_bob") return CameraModel::kRadTan;
  if (name == "fisheye" || name == "equidistant") return CameraModel::kFisheye;
  throw std::invalid_argument("unknown camera model '" + name +
                              "' (expected pinhole, radtan or fisheye)");
}

std::string ToString(CameraModel model) {
  switch (model) {
    case CameraModel::kPinhole:
      return "pinhole";
    case CameraModel::kRadTan:
      return "radtan";
    case CameraModel::kFisheye:
      return "fisheye";
  }
  return "unknown";
}

Camera Camera::Pinhole(int width, int height, double fx, double fy, double cx, double cy) {
  Camera c;
  c.model = CameraModel::kPinhole;
  c.width = width;
  c.height = height;
  c.fx = fx;
  c.fy = fy;
  c.cx = cx;
  c.cy = cy;
  return c;
}

void Camera::Check() const {
  if (width <= 0 || height <= 0) {
    throw std::invalid_argument("camera: width/height must be positive (got " +
                                std::to_string(width) + "x" + std::to_string(height) + ")");
  }
  if (!(fx > 0.0) || !(fy > 0.0) || !std::isfinite(fx) || !std::isfinite(fy)) {
    throw std::invalid_argument("camera: fx/fy must be positive and finite");
  }
  if (!std::isfinite(cx) || !std::isfinite(cy)) {
    throw std::invalid_argument("camera: cx/cy must be finite");
  }
  for (double d : dist) {
    if (!std::isfinite(d)) throw std::invalid_argument("camera: non-finite distortion coefficient");
  }
  switch (model) {
    case CameraModel::kPinhole:
      for (double d : dist) {
        if (d != 0.0) throw std::invalid_argument("camera: pinhole model with non-zero distortion");
      }
      break;
    case CameraModel::kRadTan:
      if (dist.size() != 4 && dist.size() != 5) {
        throw std::invalid_argument("camera: radtan needs 4 or 5 distortion coefficients, got " +
                                    std::to_string(dist.size()));
      }
      break;
    case CameraModel::kFisheye:
      if (dist.size() != 4) {
        throw std::invalid_argument("camera: fisheye needs 4 distortion coefficients, got " +
                                    std::to_string(dist.size()));
      }
      break;
  }
}

Eigen::Vector2d Camera::Distort(const Eigen::Vector2d& xy) const {
  const double x = xy.x(), y = xy.y();
  switch (model) {
    case CameraModel::kPinhole:
      return xy;
    case CameraModel::kRadTan: {
      const double r2 = x * x + y * y;
      const double k3 = dist.size() > 4 ? dist[4] : 0.0;
      const double radial = 1.0 + r2 * (dist[0] + r2 * (dist[1] + r2 * k3));
      const double p1 = dist[2], p2 = dist[3];
      return {x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
              y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y};
    }
    case CameraModel::kFisheye: {
      const double r = std::sqrt(x * x + y * y);
      if (r < 1e-12) return xy;
      const double theta = std::atan(r);
      const double t2 = theta * theta;
      const double theta_d =
          theta * (1.0 + t2 * (dist[0] + t2 * (dist[1] + t2 * (dist[2] + t2 * dist[3]))));
      return xy * (theta_d / r);
    }
  }
  return xy;
}

bool Camera::Project(const Eigen::Vector3d& p_in_cam, Eigen::Vector2d* uv,
                     double min_depth_m) const {
  if (!(p_in_cam.z() > min_depth_m)) return false;
  const Eigen::Vector2d d = Distort(p_in_cam.head<2>() / p_in_cam.z());
  *uv = {fx * d.x() + cx, fy * d.y() + cy};
  return true;
}

Eigen::Vector2d Camera::Undistort(const Eigen::Vector2d& uv) const {
  const Eigen::Vector2d target((uv.x() - cx) / fx, (uv.y() - cy) / fy);
  if (model == CameraModel::kPinhole) return target;
  // Gauss-Newton on Distort(xy) = target with a numeric Jacobian; converges in a few steps for
  // the distortion magnitudes of real lenses.
  Eigen::Vector2d xy = target;
  for (int it = 0; it < 20; ++it) {
    const Eigen::Vector2d r = Distort(xy) - target;
    if (r.squaredNorm() < 1e-24) break;
    constexpr double kH = 1e-7;
    Eigen::Matrix2d J;
    J.col(0) = (Distort(xy + Eigen::Vector2d(kH, 0)) - Distort(xy)) / kH;
    J.col(1) = (Distort(xy + Eigen::Vector2d(0, kH)) - Distort(xy)) / kH;
    xy -= J.partialPivLu().solve(r);
  }
  return xy;
}

Eigen::Vector3d Camera::Unproject(const Eigen::Vector2d& uv) const {
  const Eigen::Vector2d xy = Undistort(uv);
  return {xy.x(), xy.y(), 1.0};
}

Eigen::Matrix3d Camera::K() const {
  Eigen::Matrix3d k;
  k << fx, 0, cx, 0, fy, cy, 0, 0, 1;
  return k;
}

Camera Camera::Scaled(double scale) const {
  Camera c = *this;
  c.width = static_cast<int>(std::lround(width * scale));
  c.height = static_cast<int>(std::lround(height * scale));
  c.fx = fx * scale;
  c.fy = fy * scale;
  // Pixel centres: u' + 0.5 = (u + 0.5) * scale.
  c.cx = (cx + 0.5) * scale - 0.5;
  c.cy = (cy + 0.5) * scale - 0.5;
  return c;
}

}  // namespace camreloc
