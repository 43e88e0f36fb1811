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

}  // namespace camreloc
