// Pictures of a localization result, for people (not used by the pipeline).
#pragma once

#include <Eigen/Geometry>
#include <opencv2/core.hpp>
#include <optional>

#include "localize/localizer.h"

namespace camreloc {

// The rendered view (8-bit gray) above the query (gray or BGR), each final-round match a line
// between its two pixels: green for inliers, red for outliers. Both images must be at the scale
// of the final round's pixels (LocalizationResult::match_scale).
cv::Mat DrawMatchPairs(const cv::Mat& render8, const cv::Mat& query, const LocalizationResult& r);

// The matches as arrows on the gray query, from the rendered pixel to the matched query pixel
// (the query at the final round's scale).
cv::Mat DrawMatchDisplacements(const cv::Mat& gray, const LocalizationResult& r);

// The pictures of one localization (all BGR, CV_8UC3):
//  - overlay_prior / overlay_estimate / overlay_truth: the map's points at that pose drawn on the
//    query, coloured by depth (up to overlay_max_depth_m); overlay_truth is empty when the truth
//    is not given;
//  - matches: DrawMatchPairs of the view rendered at the estimate above the query, both at the
//    final round's scale (the lines join the final round's pixel pairs; that round was rendered at
//    the pose before its last update, a fraction of a pixel away once converged);
//  - displacements: DrawMatchDisplacements at the same scale;
//  - intensity: the rendered intensity view at the estimate, full resolution.
struct ResultPictures {
  cv::Mat overlay_prior, overlay_estimate, overlay_truth;
  cv::Mat matches, displacements, intensity;
};

// Renders the map of `source` (with `render`, holes not filled) at the prior, the estimate
// (r.cam_from_map: the last estimate when the localization failed) and the truth, and draws the
// pictures. `query`: the camera image (gray or BGR) of camera's size.
ResultPictures DrawResultPictures(const RenderOptions& render, const MapSource& source,
                                  const Camera& camera, const cv::Mat& query,
                                  const Eigen::Isometry3d& prior, const LocalizationResult& r,
                                  const std::optional<Eigen::Isometry3d>& cam_from_map_gt,
                                  double overlay_max_depth_m = 60.0);

}  // namespace camreloc
