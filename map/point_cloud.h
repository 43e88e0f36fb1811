// Intensity-annotated point cloud: the one point type every map/ unit exchanges.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstddef>
#include <vector>

namespace camreloc {

// Points in metres in the frame the owner names (a scan: lidar frame; a tile: map frame).
// intensity[i] is normalized to [0, 1]; raw sensor value = intensity[i] * intensity_scale.
struct PointCloud {
  std::vector<Eigen::Vector3f> points;
  std::vector<float> intensity;
  float intensity_scale = 1.0f;  // sensor units per normalized unit (KITTI 1, OpenCalib 255)

  std::size_t size() const { return points.size(); }
  bool empty() const { return points.empty(); }
  void Reserve(std::size_t n) {
    points.reserve(n);
    intensity.reserve(n);
  }
  void Add(const Eigen::Vector3f& p, float i) {
    points.push_back(p);
    intensity.push_back(i);
  }
  // Appends `other` mapped by `target_from_source` (other's frame -> this cloud's frame).
  void Append(const PointCloud& other, const Eigen::Isometry3d& target_from_source);
  // Throws std::invalid_argument if sizes differ or a value is non-finite / out of [0, 1].
  void Check() const;
};

// Returns `cloud` with every point mapped by `target_from_source`.
PointCloud Transformed(const PointCloud& cloud, const Eigen::Isometry3d& target_from_source);

}  // namespace camreloc
