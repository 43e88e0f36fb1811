// Edge alignment of a LiDAR scan with its camera image (issue 13's last step): a direct refinement
// of cam_from_lidar that needs no matches. The scan's edges (depth discontinuities and intensity
// steps between neighbouring returns of one ring) are projected into the image and scored against
// the image's edges (contrast-normalized gradient magnitude, blurred); the extrinsic that puts the
// most scan-edge weight on image edges wins (after Levinson & Thrun, "Automatic online calibration
// of cameras and lasers", RSS 2013). Coarse to fine over the blur scales, pattern search over the
// six degrees of freedom of a camera-frame correction, jointly over the frames of one rig.
//
// It starts where the matcher's estimate ends: its capture range is a few pixels times the
// coarsest blur (about 1 deg / 0.2 m on KITTI), not a prior's 10 deg. The alignment is off by
// default (README "Calibration", `--edges`): on two held-out KITTI drives it tightened the joint
// estimates whose rotation the matches left 0.15-0.4 deg off, and loosened those already at 0.12
// deg. The comparison of estimate and guess (`compare`, a veto in calibration's verdict) is on.
#pragma once

#include <Eigen/Geometry>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "map/camera.h"
#include "map/point_cloud.h"

namespace camreloc {

struct EdgeAlignmentOptions {
  bool enabled = false;  // calibration: align the joint estimate (min_frames)
  // Calibration: score the estimate and the initial guess by their edges (CalibrationResult's
  // edge_score_*). An estimate the matches call a change whose edges agree no better than the
  // guess's is "unreliable" (the two disagree: neither the change nor the guess is confirmed),
  // unless the edge alignment itself moved it. From a true KITTI extrinsic, the frames whose
  // matches wander 0.2-0.7 m / 1-1.8 deg away score below the truth; from guesses 1 m / 0.5-9 deg
  // off, 45 of 46 accepted estimates scored above their guess (the other 3.3 deg off; README
  // "Calibration").
  bool compare = true;
  // Blur of the image's edge map (full-resolution px), coarse to fine; one search per scale.
  std::vector<double> blur_px = {4.0, 2.0, 1.0};
  // Scan edges. Two returns are neighbours when they are consecutive in the scan's order and their
  // directions from the sensor lie within neighbour_deg (one ring of a ring-ordered scan: KITTI's
  // HDL-64E steps 0.08-0.17 deg along a ring; one column of a scan stored by firing; an unordered
  // cloud yields too few edges and is left alone). Neighbours whose ranges differ by more than
  // depth_jump_m (and depth_jump_ratio of the nearer range) make a depth edge, weight
  // sqrt(min(jump / 2 m, 1)); else an intensity step above intensity_step (normalized intensity)
  // an intensity edge, weight intensity_weight * min(step / (3 * intensity_step), 1).
  double neighbour_deg = 0.6;
  // A depth edge half-way between the two returns' directions (true) or at the nearer return.
  bool between_returns = true;
  // Neighbours across the order too: in the image at the guess, the first return below each one
  // within across_deg (the next ring: horizontal edges; an unordered cloud gets edges this way).
  // 0 (default): along the scan's order only. Measured with 2 deg on the two held-out KITTI drives
  // (README "Calibration"): joint translation better (median 4.8 against 5.8 cm), rotation worse
  // (0.21 against 0.12 deg).
  double across_deg = 0.0;
  double depth_jump_m = 0.3;
  double depth_jump_ratio = 0.03;
  double intensity_step = 0.08;
  double intensity_weight = 1.0;
  double min_range_m = 1.0;     // nearer returns (the car, noise) are not used
  int max_edge_points = 40000;  // more: every k-th edge (deterministic)
  int min_edge_points = 300;    // fewer in a frame: it takes no part
  // The refinement is discarded (the start kept) when it moves farther than this from the start.
  // The joint estimates it refined moved 0.1-0.26 deg / 4-7 cm (KITTI drives, README).
  double max_move_deg = 1.0;
  double max_move_m = 0.2;
  int max_evaluations = 4000;  // per scale
  // Calibration aligns the joint estimate of at least this many frames used (calibration.h). One
  // frame's edges constrain the extrinsic poorly: on the held-out KITTI drive 0009 (13 frames x 3
  // perturbations) single-frame rotation errors grew from 0.39 to 0.43 deg median (some to
  // 0.8-1.2 deg), while the joint estimates over 9-13 frames improved in every trial (README
  // "Calibration"); on the synthetic street a frame alone drifts 0.3-0.6 deg.
  int min_frames = 5;
  void Check() const;  // throws std::invalid_argument "EdgeAlignmentOptions.<field>: ..."
};

// One frame's edges: the scan's edge points (LiDAR frame, with weights) and the image's blurred
// edge maps, one per blur scale. Built once per frame; scored at any extrinsic.
struct EdgeTarget {
  std::string id;
  Camera camera;
  std::vector<Eigen::Vector3d> points_in_lidar;
  std::vector<double> weights;
  double total_weight = 0.0;
  // CV_32F, the camera's size, one per EdgeAlignmentOptions::blur_px (empty: not built).
  std::vector<cv::Mat> maps;
  bool usable = false;  // enough edge points (min_edge_points) in view
  std::string reason;   // why not usable
};
using EdgeTargetPtr = std::shared_ptr<const EdgeTarget>;

// The frame's edge target. The scan's points are kept when they project into the image at
// `cam_from_lidar_guess` (a margin of 2 coarsest blurs around it allowed) and are not hidden there
// behind nearer returns. `scales`: the maps to build (indices into blur_px; empty: all of them),
// the others left empty (the comparison alone reads one: CompareScale). Throws
// std::invalid_argument for an image of the wrong size, bad options or a scale out of range.
EdgeTarget MakeEdgeTarget(const EdgeAlignmentOptions& options, const Camera& camera,
                          const cv::Mat& image, const PointCloud& scan,
                          const Eigen::Isometry3d& cam_from_lidar_guess, const std::string& id = "",
                          const std::vector<int>& scales = {});
// The blur scale (index into blur_px) the comparison of estimate and guess scores at: the middle.
inline int CompareScale(const EdgeAlignmentOptions& options) {
  return static_cast<int>(options.blur_px.size()) / 2;
}

// Weighted mean of the scan edges' image-edge values at cam_from_lidar, on the maps of `scale`
// (index into blur_px; throws std::invalid_argument when that map was not built); points outside
// the image count 0.
double EdgeScore(const EdgeTarget& target, int scale, const Eigen::Isometry3d& cam_from_lidar);

struct EdgeAlignmentResult {
  bool applied = false;                                          // the refined correction was kept
  std::string reason;                                            // why not (or what was done)
  Eigen::Isometry3d correction = Eigen::Isometry3d::Identity();  // left, camera frame
  double score_start = 0.0, score_end = 0.0;                     // finest scale, all frames
  double moved_deg = 0.0, moved_m = 0.0;                         // from the start
  int frames = 0, edge_points = 0, evaluations = 0;
  double time_ms = 0.0;
};

// Refines a camera-frame correction C (cam_from_lidar_k = C * cam_from_lidar_init_k for every
// frame k) from `start` to the one whose edges agree best over all usable targets (equal weight
// per frame). `inits` holds each target's cam_from_lidar_init. Not applied (correction = start)
// when no target is usable, the score does not rise, or the move exceeds max_move_*.
EdgeAlignmentResult AlignEdges(const EdgeAlignmentOptions& options,
                               const std::vector<EdgeTargetPtr>& targets,
                               const std::vector<Eigen::Isometry3d>& inits,
                               const Eigen::Isometry3d& start);

}  // namespace camreloc
