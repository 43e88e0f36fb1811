#include "localize/learned/learned_ground_truth.h"

#include <cmath>
#include <limits>
#include <stdexcept>

#include "map/render/renderer.h"

namespace camreloc {
namespace {

// The 3D point (map frame) behind the anchor (u, v), or false.
bool AnchorPoint(const CoarseGroundTruthOptions& options, const RenderedView& view, int u, int v,
                 Eigen::Vector3f* p_in_map) {
  bool filled = false;
  if (!view.PointAt(u, v, /*allow_filled=*/true, p_in_map, &filled)) return false;
  if (!filled) return true;
  Eigen::Vector2d uv;
  if (!view.camera.Project(view.cam_from_map * p_in_map->cast<double>(), &uv)) return false;
  return (uv - Eigen::Vector2d(u, v)).norm() <= options.max_anchor_fill_px;
}

// Depth of the true-pose render at pixel uv (measured, else filled), 0 when none.
float ReferenceDepth(const RenderedView& view, const Eigen::Vector2d& uv) {
  const int u = static_cast<int>(std::lround(uv.x())), v = static_cast<int>(std::lround(uv.y()));
  if (u < 0 || v < 0 || u >= view.depth.cols || v >= view.depth.rows) return 0.0f;
  float d = view.depth.at<float>(v, u);
  if (d <= 0.0f && !view.filled_depth.empty()) d = view.filled_depth.at<float>(v, u);
  return d;
}

}  // namespace

void CoarseGroundTruthOptions::Check() const {
  if (cell_px < 1) throw std::invalid_argument("CoarseGroundTruthOptions.cell_px must be >= 1");
  if (!(max_anchor_fill_px >= 0.0))
    throw std::invalid_argument("CoarseGroundTruthOptions.max_anchor_fill_px must be >= 0");
  if (!(depth_tolerance_m >= 0.0))
    throw std::invalid_argument("CoarseGroundTruthOptions.depth_tolerance_m must be >= 0");
  if (!(depth_tolerance_rel >= 0.0))
    throw std::invalid_argument("CoarseGroundTruthOptions.depth_tolerance_rel must be >= 0");
}

CoarseGroundTruth ComputeCoarseGroundTruth(const CoarseGroundTruthOptions& options,
                                           const RenderedView& prior_view,
                                           const RenderedView& true_view) {
  options.Check();
  if (prior_view.camera.width != true_view.camera.width ||
      prior_view.camera.height != true_view.camera.height) {
    throw std::invalid_argument("ComputeCoarseGroundTruth: prior and true views differ in size");
  }
  CoarseGroundTruth gt;
  gt.cell_px = options.cell_px;
  gt.grid_w = prior_view.camera.width / options.cell_px;
  gt.grid_h = prior_view.camera.height / options.cell_px;
  const std::size_t n = static_cast<std::size_t>(gt.grid_w) * gt.grid_h;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  gt.query_px.assign(n, Eigen::Vector2f(nan, nan));
  gt.anchor_depth_m.assign(n, 0.0f);
  gt.repeatable.assign(n, 0);
  for (int cy = 0; cy < gt.grid_h; ++cy) {
    for (int cx = 0; cx < gt.grid_w; ++cx) {
      const std::size_t k = static_cast<std::size_t>(cy) * gt.grid_w + cx;
      Eigen::Vector3f p_in_map;
      if (!AnchorPoint(options, prior_view, cx * options.cell_px, cy * options.cell_px, &p_in_map))
        continue;
      const Eigen::Vector3d p_in_prior = prior_view.cam_from_map * p_in_map.cast<double>();
      const Eigen::Vector3d p_in_cam = true_view.cam_from_map * p_in_map.cast<double>();
      Eigen::Vector2d uv;
      if (!true_view.camera.Project(p_in_cam, &uv)) continue;
      ++gt.num_with_point;
      gt.anchor_depth_m[k] = static_cast<float>(p_in_prior.z());
      gt.query_px[k] = uv.cast<float>();
      if (!true_view.camera.InImage(uv)) continue;
      const float reference = ReferenceDepth(true_view, uv);
      const double tolerance =
          std::max(options.depth_tolerance_m, options.depth_tolerance_rel * p_in_cam.z());
      if (reference > 0.0f && p_in_cam.z() > reference + tolerance) continue;  // occluded
      gt.repeatable[k] = 1;
      ++gt.num_repeatable;
    }
  }
  return gt;
}

}  // namespace camreloc
