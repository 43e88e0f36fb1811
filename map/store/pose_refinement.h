// Scan poses of a sequence made consistent with the scans themselves: each scan is registered to
// the scans before it (PCL's generalized ICP), starting from the given relative motion, and the
// registered motions are chained from the first scan's given pose. For maps whose poses come from
// GNSS/INS: on KITTI raw drive 0009 the OXTS poses put the direction of travel 1.4-2.3 deg away
// from the scans' own motion (about 7 cm sideways per 2.2 m), so a map of 25 scans blurs and a
// held-out frame's pose disagrees with the map by up to a metre.
#pragma once

#include <Eigen/Geometry>
#include <functional>
#include <string>
#include <vector>

#include "map/io/frames_io.h"
#include "map/store/tiled_map.h"

namespace camreloc {

struct PoseRefinementOptions {
  double voxel_size_m = 0.15;  // each scan is thinned to one point per voxel before registration
  double min_range_m = 3.0;    // points nearer the sensor (ego vehicle) or farther are left out
  double max_range_m = 60.0;
  // Each scan is registered to the previous `local_map_scans` scans merged at their refined poses
  // (1: the previous scan alone; more reduce the chain's drift).
  int local_map_scans = 3;
  double max_correspondence_m = 1.0;
  int max_iterations = 50;
  // A registration that moves the relative motion farther than this from the given one, fails to
  // converge, or ends with a mean squared correspondence distance above max_fitness_m2 is not
  // used: that step keeps the given relative motion (and says why).
  double max_change_deg = 2.0;
  double max_change_m = 0.5;
  double max_fitness_m2 = 1.0;
  void Check() const;  // throws std::invalid_argument naming the bad field
};

// What happened to one scan's pose.
struct ScanPoseStep {
  bool registered = false;  // false: the first scan (kept), or the registration was not used
  std::string reason;       // why it was not used (empty when registered or first)
  // The registered relative motion (to the previous scan) against the given one.
  double change_deg = 0.0, change_m = 0.0;
  double fitness_m2 = 0.0;  // mean squared correspondence distance after registration
};

struct PoseRefinementResult {
  std::vector<Eigen::Isometry3d> map_from_lidar;  // refined, one per scan
  std::vector<ScanPoseStep> steps;                // one per scan
  int registered = 0;                             // scans whose registration was used
  std::vector<std::string> frame_ids;             // RefineFramePoses: the first frame of each scan
};

using PoseRefinementProgress = std::function<void(std::size_t done, std::size_t total)>;

// Scans in sequence order (consecutive scans must overlap). Throws std::invalid_argument on an
// empty source or a non-finite pose, and passes on the source's read errors.
PoseRefinementResult RefineScanPoses(const PoseRefinementOptions& options, const ScanSource& scans,
                                     const PoseRefinementProgress& progress = {});

// The frames with their map_from_lidar replaced by the refined poses of their scans (frames that
// share a scan file share its pose; scans in order of first appearance). Every frame needs a
// map_from_lidar (std::runtime_error naming the frame otherwise). *result receives the steps.
std::vector<Frame> RefineFramePoses(const PoseRefinementOptions& options,
                                    const std::vector<Frame>& frames,
                                    PoseRefinementResult* result = nullptr,
                                    const PoseRefinementProgress& progress = {});

}  // namespace camreloc
