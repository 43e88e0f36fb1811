// Ground truth of the learned matcher's coarse stage, from geometry (paper Sec. "Supervision"):
// LiDAR coarse cells of a render at a perturbed (prior) pose, mapped into the camera image of the
// true pose through the exact 3D point behind each cell, with validity and a depth-consistency
// (occlusion) check against a render of the same clouds at the true pose. Torch-free.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

namespace camreloc {

struct RenderedView;

struct CoarseGroundTruthOptions {
  int cell_px = 8;  // coarse cell size in pixels of the views (the model's 1/8)
  // A cell's anchor pixel is its top-left pixel (cell_px * x, cell_px * y). Its 3D point is the
  // point measured at the anchor or, failing that, the nearest measured point, accepted when that
  // point's pixel in the prior view lies within max_anchor_fill_px of the anchor.
  double max_anchor_fill_px = 4.0;
  // Visible (repeatable) when the point's depth in the true camera is at most
  // depth of the true-pose render there + max(depth_tolerance_m, depth_tolerance_rel * depth).
  double depth_tolerance_m = 0.3;
  double depth_tolerance_rel = 0.03;
  void Check() const;  // throws std::invalid_argument naming the field
};

// One entry per LiDAR cell, row-major over a grid_h x grid_w grid (grid = floor(size / cell_px)).
struct CoarseGroundTruth {
  int grid_w = 0, grid_h = 0, cell_px = 8;
  // Pixel of the cell's 3D point in the true camera image; NaN when the cell has no 3D point.
  std::vector<Eigen::Vector2f> query_px;
  std::vector<float> anchor_depth_m;     // depth of the 3D point in the prior camera, 0 if none
  std::vector<std::uint8_t> repeatable;  // 1: has a point, projects into the image, not occluded
  int num_with_point = 0;
  int num_repeatable = 0;
};

// prior_view: rendered at the prior pose; true_view: the same clouds rendered at the true camera
// pose with the same camera (its cam_from_map is the true pose, its depth the occlusion reference;
// render it with fill_holes so that sparse renders give a reference everywhere).
// Throws std::invalid_argument when the two cameras differ in size.
CoarseGroundTruth ComputeCoarseGroundTruth(const CoarseGroundTruthOptions& options,
                                           const RenderedView& prior_view,
                                           const RenderedView& true_view);

}  // namespace camreloc
