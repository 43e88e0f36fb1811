// Free-space carving of dynamic objects: a map voxel that later rays saw through is removed.
// OctoMap (key arithmetic and ray traversal) stays inside free_space_carver.cc.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <memory>
#include <vector>

namespace camreloc {

struct FreeSpaceCarverOptions {
  double resolution_m = 0.2;   // carving voxel edge
  double max_range_m = 120.0;  // rays are cut at this length
  int min_free_hits = 2;       // a voxel needs at least this many free passes to be carved
  // Free passes are not counted within max(2 voxels, grazing_fraction * range) of a ray's
  // endpoint. A ray hitting a surface at perpendicular distance D from the sensor runs within one
  // voxel of that surface for the last resolution_m / D of its length, so every surface farther
  // than resolution_m / grazing_fraction from the sensor (1 m by default: ground and walls, even
  // at grazing angles) never collects free passes from the rays that hit it or its neighbours.
  // Cost: the lowest ~grazing_fraction * sensor height of an object standing on the ground is
  // only seen through by grazing ground rays and is not carved.
  double grazing_fraction = 0.2;
  void Check() const;  // throws std::invalid_argument naming the bad field
};

// Counts, per carving voxel, the rays that ended in it (hits) and the rays that passed through
// it (free passes). Memory grows with the traversed volume, not with the number of scans.
class FreeSpaceCarver {
 public:
  explicit FreeSpaceCarver(const FreeSpaceCarverOptions& options);
  ~FreeSpaceCarver();
  FreeSpaceCarver(const FreeSpaceCarver&) = delete;
  FreeSpaceCarver& operator=(const FreeSpaceCarver&) = delete;

  // Ray-casts one scan: rays from the sensor origin to each point, all in the map frame (m).
  // Points farther than max_range_m count as free rays of that length without a hit.
  void InsertScan(const Eigen::Vector3d& sensor_in_map,
                  const std::vector<Eigen::Vector3d>& points_in_map);
  // Carving rule: free passes >= min_free_hits and free passes > hits of the voxel containing p.
  bool IsFree(const Eigen::Vector3d& p_in_map) const;

  std::size_t num_voxels() const;

 private:
  struct Impl;
  FreeSpaceCarverOptions options_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace camreloc
