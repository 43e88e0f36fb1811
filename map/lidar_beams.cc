#include "map/lidar_beams.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <stdexcept>
#include <utility>

namespace camreloc {

std::vector<int> EstimateRings(const PointCloud& scan, int source_beams) {
  if (source_beams < 1) throw std::invalid_argument("EstimateRings: source_beams must be >= 1");
  const std::size_t n = scan.size();
  std::vector<int> ring(n, 0);
  if (n < 2) return ring;
  // Scan order: the direction of rotation from the small azimuth steps, a ring break at every
  // large step against it.
  std::vector<double> az(n);
  for (std::size_t i = 0; i < n; ++i) az[i] = std::atan2(scan.points[i].y(), scan.points[i].x());
  std::vector<double> steps;
  for (std::size_t i = 1; i < n; ++i) {
    const double d = az[i] - az[i - 1];
    if (std::abs(d) < 0.1) steps.push_back(d);
  }
  // The median step's sign (steps is non-empty unless every step is large: then either sign).
  double median_step = 0.0;
  if (!steps.empty()) {
    auto mid = steps.begin() + steps.size() / 2;
    std::nth_element(steps.begin(), mid, steps.end());
    median_step = *mid;
  }
  const double direction = median_step >= 0.0 ? 1.0 : -1.0;
  int rings = 1;
  for (std::size_t i = 1; i < n; ++i) {
    if ((az[i] - az[i - 1]) * direction < -M_PI / 2) ++rings;
    ring[i] = rings - 1;
  }
  if (rings >= std::max(1, source_beams / 2) && rings <= 2 * source_beams) return ring;
  // Elevation: the source_beams - 1 widest gaps between sorted elevations split the beams.
  std::vector<std::pair<double, std::size_t>> elevation(n);
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3f& p = scan.points[i];
    elevation[i] = {std::atan2(p.z(), std::hypot(p.x(), p.y())), i};
  }
  std::sort(elevation.begin(), elevation.end(), std::greater<>());  // top first
  std::vector<std::pair<double, std::size_t>> gaps;                 // (gap, index after it)
  for (std::size_t i = 1; i < n; ++i)
    gaps.push_back({elevation[i - 1].first - elevation[i].first, i});
  const std::size_t cuts = std::min<std::size_t>(source_beams - 1, gaps.size());
  std::partial_sort(gaps.begin(), gaps.begin() + cuts, gaps.end(), std::greater<>());
  std::vector<std::size_t> starts;
  for (std::size_t k = 0; k < cuts; ++k) starts.push_back(gaps[k].second);
  std::sort(starts.begin(), starts.end());
  int r = 0;
  std::size_t next = 0;
  for (std::size_t i = 0; i < n; ++i) {
    while (next < starts.size() && starts[next] == i) {
      ++r;
      ++next;
    }
    ring[elevation[i].second] = r;
  }
  return ring;
}

PointCloud KeepBeams(const PointCloud& scan, int source_beams, int keep_beams) {
  if (keep_beams < 1) throw std::invalid_argument("KeepBeams: keep_beams must be >= 1");
  if (source_beams < 1) throw std::invalid_argument("KeepBeams: source_beams must be >= 1");
  if (keep_beams >= source_beams) return scan;
  const int every = std::max(1, source_beams / keep_beams);
  const std::vector<int> ring = EstimateRings(scan, source_beams);
  PointCloud out;
  out.intensity_scale = scan.intensity_scale;
  for (std::size_t i = 0; i < scan.size(); ++i)
    if (ring[i] % every == 0) out.Add(scan.points[i], scan.intensity[i]);
  return out;
}

}  // namespace camreloc
