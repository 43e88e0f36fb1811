#include "map/store/free_space_carver.h"

#include <octomap/OcTree.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <unordered_map>

namespace camreloc {

struct FreeSpaceCarver::Impl {
  struct Counts {
    std::uint32_t hits = 0;
    std::uint32_t free_passes = 0;
  };
  explicit Impl(double resolution_m) : tree(resolution_m) {}
  // Only the tree's key arithmetic and ray traversal (computeRayKeys) are used: OctoMap's clamped
  // log-odds cannot express "free passes versus hits", so the counts live here.
  octomap::OcTree tree;
  std::unordered_map<octomap::OcTreeKey, Counts, octomap::OcTreeKey::KeyHash> counts;
  octomap::KeyRay ray;  // scratch
};

namespace {

octomap::point3d ToOctomap(const Eigen::Vector3d& p) {
  return octomap::point3d(static_cast<float>(p.x()), static_cast<float>(p.y()),
                          static_cast<float>(p.z()));
}

}  // namespace

void FreeSpaceCarverOptions::Check() const {
  if (!(resolution_m > 0.0)) throw std::invalid_argument("carve_resolution_m must be positive");
  if (!(max_range_m > 0.0)) throw std::invalid_argument("max_range_m must be positive");
  if (min_free_hits < 1) throw std::invalid_argument("carve_min_free_hits must be >= 1");
  if (!(grazing_fraction >= 0.0 && grazing_fraction < 1.0)) {
    throw std::invalid_argument("grazing_fraction must be in [0, 1)");
  }
}

FreeSpaceCarver::FreeSpaceCarver(const FreeSpaceCarverOptions& options)
    : options_(options), impl_((options.Check(), std::make_unique<Impl>(options.resolution_m))) {}

FreeSpaceCarver::~FreeSpaceCarver() = default;

void FreeSpaceCarver::InsertScan(const Eigen::Vector3d& sensor_in_map,
                                 const std::vector<Eigen::Vector3d>& points_in_map) {
  const double min_margin_m = 2.0 * options_.resolution_m;
  const octomap::point3d origin = ToOctomap(sensor_in_map);
  for (const Eigen::Vector3d& p : points_in_map) {
    const Eigen::Vector3d ray_in_map = p - sensor_in_map;
    const double range_m = ray_in_map.norm();
    if (!(range_m > 0.0)) continue;
    const bool is_hit = range_m <= options_.max_range_m;
    octomap::OcTreeKey hit_key;
    if (is_hit && impl_->tree.coordToKeyChecked(ToOctomap(p), hit_key))
      ++impl_->counts[hit_key].hits;
    const double free_length_m =
        is_hit ? range_m - std::max(min_margin_m, options_.grazing_fraction * range_m)
               : options_.max_range_m;
    if (free_length_m <= 0.0) continue;
    const Eigen::Vector3d free_end = sensor_in_map + ray_in_map * (free_length_m / range_m);
    if (!impl_->tree.computeRayKeys(origin, ToOctomap(free_end), impl_->ray)) continue;
    for (const octomap::OcTreeKey& key : impl_->ray) {
      if (is_hit && key == hit_key) continue;
      ++impl_->counts[key].free_passes;
    }
  }
}

bool FreeSpaceCarver::IsFree(const Eigen::Vector3d& p_in_map) const {
  octomap::OcTreeKey key;
  if (!impl_->tree.coordToKeyChecked(ToOctomap(p_in_map), key)) return false;
  const auto it = impl_->counts.find(key);
  if (it == impl_->counts.end()) return false;
  const Impl::Counts& c = it->second;
  return c.free_passes >= static_cast<std::uint32_t>(options_.min_free_hits) &&
         c.free_passes > c.hits;
}

std::size_t FreeSpaceCarver::num_voxels() const { return impl_->counts.size(); }

}  // namespace camreloc
