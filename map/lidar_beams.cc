#include "map/lidar_beams.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <stdexcept>
#include <utility>

namespace camreloc {

namespace {

// Ring index of each point from the scan order (a ring break at every large azimuth step against
// the direction of rotation), and the ring count.
std::vector<int> ScanOrderRings(const PointCloud& scan, int* rings_out) {
  const std::size_t n = scan.size();
  std::vector<int> ring(n, 0);
  *rings_out = n > 0 ? 1 : 0;
  if (n < 2) return ring;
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
  *rings_out = rings;
  return ring;
}

double Median(std::vector<double> v) {
  auto m = v.begin() + v.size() / 2;
  std::nth_element(v.begin(), m, v.end());
  return *m;
}

double ElevationDeg(const Eigen::Vector3f& p) {
  return std::atan2(p.z(), std::hypot(p.x(), p.y())) * 180.0 / M_PI;
}

// Median step between adjacent values of `levels` (sorted here); NaN for fewer than 4.
double MedianStep(std::vector<double> levels) {
  if (levels.size() < 4) return std::numeric_limits<double>::quiet_NaN();
  std::sort(levels.begin(), levels.end());
  std::vector<double> steps;
  for (std::size_t k = 1; k < levels.size(); ++k) steps.push_back(levels[k] - levels[k - 1]);
  return Median(steps);
}

}  // namespace

std::vector<int> EstimateRings(const PointCloud& scan, int source_beams) {
  if (source_beams < 1) throw std::invalid_argument("EstimateRings: source_beams must be >= 1");
  const std::size_t n = scan.size();
  int rings = 0;
  std::vector<int> ring = ScanOrderRings(scan, &rings);
  if (n < 2) return ring;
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

double EstimateRingSpacingDeg(const PointCloud& scan) {
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  // Points nearer than these are left out: 3 m per ring (its median), 8 m for the clusters.
  constexpr double kRingMinRangeM = 3.0, kClusterMinRangeM = 8.0, kMaxRangeM = 120.0;
  const auto in_range = [&](const Eigen::Vector3f& p, double min_range_m) {
    const double r = std::hypot(p.x(), p.y());
    return r > min_range_m && r < kMaxRangeM;
  };
  const std::size_t n = scan.size();
  if (n < 100) return kNaN;
  // Stored ring by ring (KITTI): each ring's median elevation. A ring's elevation wanders with
  // azimuth and range by more than the rings' spacing: only the scan order separates them.
  constexpr int kMaxRings = 512;
  int rings = 0;
  const std::vector<int> ring = ScanOrderRings(scan, &rings);
  if (rings >= 4 && rings <= kMaxRings && static_cast<int>(n / rings) >= 50) {
    std::vector<std::vector<double>> elevation(rings);
    for (std::size_t i = 0; i < n; ++i)
      if (in_range(scan.points[i], kRingMinRangeM))
        elevation[ring[i]].push_back(ElevationDeg(scan.points[i]));
    std::vector<double> levels;
    for (auto& e : elevation)
      if (e.size() >= 20) levels.push_back(Median(std::move(e)));
    // Rings that are not stored one after the other (the breaks were not ring starts) share
    // their elevations.
    const double step = MedianStep(levels);
    if (step > 0.05 && *std::max_element(levels.begin(), levels.end()) -
                               *std::min_element(levels.begin(), levels.end()) >
                           5.0)
      return step;
  }
  // Otherwise (stored by firing, or unordered): clusters of the elevations of points 8 m away
  // and more, where the beams' own offsets blur each ring little.
  constexpr double kBinDeg = 0.04;
  std::vector<double> elevation;
  elevation.reserve(n);
  for (const Eigen::Vector3f& p : scan.points)
    if (in_range(p, kClusterMinRangeM)) elevation.push_back(ElevationDeg(p));
  if (elevation.size() < 100) return kNaN;
  const auto [lo, hi] = std::minmax_element(elevation.begin(), elevation.end());
  const double first = *lo;
  const int bins = static_cast<int>((*hi - first) / kBinDeg) + 1;
  std::vector<double> count(bins, 0.0);
  for (const double e : elevation)
    count[std::min(bins - 1, static_cast<int>((e - first) / kBinDeg))] += 1.0;
  // A bin belongs to a ring when it holds more than a few points (stray returns between rings:
  // beams hitting edges, the blur of near points).
  std::vector<double> occupied;
  for (const double c : count)
    if (c > 0) occupied.push_back(c);
  const double min_count = std::max(3.0, 0.05 * Median(occupied));
  std::vector<double> centres, widths;  // runs of occupied bins: each at its mean elevation
  for (int i = 0; i < bins;) {
    if (count[i] < min_count) {
      ++i;
      continue;
    }
    int j = i;
    double sum = 0.0, weighted = 0.0;
    for (; j < bins && count[j] >= min_count; ++j) {
      sum += count[j];
      weighted += count[j] * (j + 0.5);
    }
    centres.push_back(first + weighted / sum * kBinDeg);
    widths.push_back((j - i) * kBinDeg);
    i = j;
  }
  const double step = MedianStep(centres);
  // Rings as wide as their spacing: one smear, not rings.
  if (!(Median(widths) < step)) return kNaN;
  return step;
}

}  // namespace camreloc
