#include "map/point_cloud.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace camreloc {

void PointCloud::Append(const PointCloud& other, const Eigen::Isometry3d& target_from_source) {
  const Eigen::Isometry3f tf = target_from_source.cast<float>();
  Reserve(size() + other.size());
  for (std::size_t i = 0; i < other.size(); ++i) Add(tf * other.points[i], other.intensity[i]);
}

void PointCloud::Check() const {
  if (points.size() != intensity.size()) {
    throw std::invalid_argument("PointCloud: points (" + std::to_string(points.size()) +
                                ") and intensity (" + std::to_string(intensity.size()) +
                                ") differ in size");
  }
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (!points[i].allFinite() || !std::isfinite(intensity[i])) {
      throw std::invalid_argument("PointCloud: non-finite value at point " + std::to_string(i));
    }
    if (intensity[i] < 0.0f || intensity[i] > 1.0f) {
      throw std::invalid_argument("PointCloud: intensity outside [0,1] at point " +
                                  std::to_string(i));
    }
  }
  if (!(intensity_scale > 0.0f) || !std::isfinite(intensity_scale)) {
    throw std::invalid_argument("PointCloud: intensity_scale must be positive and finite");
  }
}

PointCloud Transformed(const PointCloud& cloud, const Eigen::Isometry3d& target_from_source) {
  PointCloud out;
  out.intensity_scale = cloud.intensity_scale;
  out.Append(cloud, target_from_source);
  return out;
}

}  // namespace camreloc
