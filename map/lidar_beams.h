// Sparser LiDARs from denser scans: the ring (beam) of each point, and a scan with only every
// k-th ring, as a 32- or 16-beam sensor would see the same scene (evaluation of calibration and
// localization on sensors the data at hand lacks).
#pragma once

#include <vector>

#include "map/point_cloud.h"

namespace camreloc {

// Ring index of each point, 0 = top: from the scan order when the points are stored ring by ring
// (KITTI: each backward azimuth jump starts a ring) and that yields between source_beams / 2 and
// 2 * source_beams rings; otherwise by elevation, split at the source_beams - 1 widest gaps
// between the points' sorted elevations.
std::vector<int> EstimateRings(const PointCloud& scan, int source_beams);

// The points of every (source_beams / keep_beams)-th ring, as a sensor with keep_beams beams
// would see them. keep_beams >= source_beams: the scan itself. Throws std::invalid_argument for
// keep_beams or source_beams < 1.
PointCloud KeepBeams(const PointCloud& scan, int source_beams, int keep_beams);

// The scan's vertical resolution: the median elevation step (deg, seen from the sensor's origin)
// between adjacent rings. Rings from the scan order where the points are stored ring by ring
// (KITTI: each ring's median elevation, as a ring's elevation wanders by more than the spacing),
// else clusters of the elevations of points 8-120 m away (stored by firing, or unordered). NaN
// when the points show no ring structure (solid-state and non-repetitive scanners, merged or
// resampled clouds: fewer than 4 clusters, or clusters as wide as the gaps between them). KITTI's
// HDL-64E about 0.4 deg, every second ring of it 0.8, a nuScenes HDL-32E 1.3, a VLP-16 2.
double EstimateRingSpacingDeg(const PointCloud& scan);

}  // namespace camreloc
