// The pose of a fixed (infrastructure) camera: a roadside or pole camera whose position is known
// only to a few metres (GNSS, a survey) and whose heading is unknown (issue 14).
//
// Global search, then the localizer:
//   1. positions on a grid inside the prior's radius, each at the prior's height or at the map's
//      ground height there plus a given height above ground;
//   2. at each position one panorama of the map (intensity + range, equirectangular, one pass over
//      the points), from which every heading x pitch hypothesis is cut as a low-resolution view:
//      a yaw turn is a column shift of the panorama, so a 360 deg search costs one gather per
//      hypothesis;
//   3. each view is ranked against the query by the correlation of edge orientations (doubled-
//      angle gradient fields: the image's against the map's intensity plus depth) over the pixels
//      the map covers; the best ones are rendered again by the renderer at a finer scale and
//      scored the same way;
//   4. the best-ranked hypotheses (distinct in position and heading) are refined by Localizer, and
//      the one its verdict accepts with the most inliers is the result.
// The map source is queried from the calling thread only (TiledMap is not thread-safe).
// Several images of the static camera are fused into their temporal median first: what moves
// differs from frame to frame, the static scene repeats.
#pragma once

#include <Eigen/Geometry>
#include <opencv2/core.hpp>
#include <optional>
#include <vector>

#include "localize/localizer.h"
#include "map/camera.h"

namespace camreloc {

// What is known of the camera before the search.
struct SurveyPrior {
  Eigen::Vector3d position_in_map = Eigen::Vector3d::Zero();  // camera centre guess (m)
  double radius_m = 5.0;  // the true centre lies within this distance on the ground plane
  // Height of the camera above the map's ground below it (m). Unset: the height is the prior
  // position's own (its coordinate along the up axis).
  std::optional<double> height_above_ground_m;
  // Yaw range of the search (deg, map convention of map/camera_pose_ypr.h: counter-clockwise from
  // map +x about the up axis). The default is all 360 deg.
  double yaw_min_deg = -180.0, yaw_max_deg = 180.0;
  void Check() const;  // throws std::invalid_argument naming the bad field
};

struct SurveyOptions {
  LocalizerOptions localizer;  // refinement of the best-ranked hypotheses
  Eigen::Vector3d up_in_map = Eigen::Vector3d::UnitZ();
  double position_step_m = 1.0;  // grid spacing of the positions (square grid, inside the radius)
  double yaw_step_deg = 4.0;     // a multiple of panorama_resolution_deg
  double pitch_min_deg = -40.0, pitch_max_deg = 5.0, pitch_step_deg = 5.0;  // + = looking up
  double rank_scale = 0.125;             // image scale of the ranking views
  double panorama_resolution_deg = 0.5;  // deg per panorama pixel
  double max_range_m = 80.0;             // map points farther from a position are not drawn
  double surface_spacing_m = 0.1;        // splat size of the panorama points (as RenderOptions)
  double ground_search_radius_m = 2.0;   // ground height: points within this ground distance
  double min_covered_fraction = 0.2;     // views covering less of the image are not ranked
  int reranked_hypotheses = 150;         // the best of the ranking, rendered and scored again
  double rerank_scale = 0.25;            // ... at this image scale (0: no second stage)
  int refined_hypotheses = 6;            // ranked hypotheses handed to the localizer
  double distinct_yaw_deg = 12.0;        // refined hypotheses differ by this yaw ...
  double distinct_distance_m = 2.0;      // ... or this distance
  int num_threads = 0;                   // OpenMP threads of the ranking (0: the default)
  void Check() const;                    // throws std::invalid_argument naming the bad field
};

// One heading x pitch x position hypothesis and its rank score (NCC, higher is better).
struct SurveyHypothesis {
  Eigen::Isometry3d cam_from_map = Eigen::Isometry3d::Identity();
  Eigen::Vector3d position_in_map = Eigen::Vector3d::Zero();
  double yaw_deg = 0.0, pitch_deg = 0.0;
  double score = 0.0;
};

struct SurveyTimings {
  double fuse_ms = 0.0;      // temporal median of the images
  double panorama_ms = 0.0;  // the map drawn into one panorama per position
  double rank_ms = 0.0;      // views cut from the panoramas and scored
  double rerank_ms = 0.0;    // the best ones rendered at a finer scale and scored again
  double refine_ms = 0.0;    // the localizer on the best-ranked hypotheses
  double total_ms = 0.0;
};

struct SurveyResult {
  // The refined hypothesis the verdict accepted (the best-scored one by inliers when several
  // were), else the failure of the best-ranked one with the reason. cam_from_map is a result
  // only when localization.success.
  LocalizationResult localization;
  int num_positions = 0;
  int num_hypotheses = 0;                 // ranked views (positions x yaws x pitches)
  std::vector<SurveyHypothesis> refined;  // the ones handed to the localizer, in rank order
  std::vector<LocalizationResult> refined_results;  // their results, same order
  int winner = -1;                                  // index into refined (-1: none accepted)
  cv::Mat query;                                    // the fused image that was localized (gray, 8U)
  SurveyTimings timings;
};

// Rotation level_from_map of the survey's level frame: rows e1 (map +x projected on the ground
// plane; map +y when up is along x), e2 = up x e1, up (normalized).
Eigen::Matrix3d LevelFromMap(const Eigen::Vector3d& up_in_map);

// Pixel-wise median of same-size images (converted to 8-bit gray). One image is returned as its
// gray copy. Throws std::invalid_argument when `images` is empty or the sizes differ.
cv::Mat TemporalMedian(const std::vector<cv::Mat>& images);

// Each of `images` must have the camera's size. Throws std::invalid_argument on bad options,
// an empty image list, wrong sizes, or a prior whose centre lies outside the map, and
// std::runtime_error when the map has no point near the prior (the ground height is unknown).
SurveyResult Survey(const SurveyOptions& options, const MapSource& map, const Camera& camera,
                    const std::vector<cv::Mat>& images, const SurveyPrior& prior);

}  // namespace camreloc
