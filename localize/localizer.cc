#include "localize/localizer.h"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "localize/pose_perturbation.h"

namespace camreloc {
namespace {

constexpr double kDegToRad = M_PI / 180.0;
using Clock = std::chrono::steady_clock;

double LargestEigenvalue(const Eigen::Matrix3d& m) {
  if (!m.allFinite()) return INFINITY;
  return std::max(0.0, Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(m).eigenvalues().maxCoeff());
}

double MsSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

cv::Mat ToGray(const cv::Mat& image) {
  cv::Mat gray = image;
  if (image.channels() == 3) cv::cvtColor(image, gray, cv::COLOR_BGR2GRAY);
  if (image.channels() == 4) cv::cvtColor(image, gray, cv::COLOR_BGRA2GRAY);
  if (gray.depth() == CV_16U) gray.convertTo(gray, CV_8U, 1.0 / 256.0);
  if (gray.depth() != CV_8U && gray.depth() != CV_32F) gray.convertTo(gray, CV_32F);
  return gray;
}

// The camera turned about `up` through its centre by yaw, then shifted sideways on the ground.
Eigen::Isometry3d Hypothesis(const Eigen::Isometry3d& cam_from_map, const Eigen::Vector3d& up,
                             double yaw_deg, double lateral_m) {
  Eigen::Isometry3d map_from_cam = cam_from_map.inverse();
  map_from_cam.linear() = Eigen::AngleAxisd(yaw_deg * kDegToRad, up) * map_from_cam.linear();
  Eigen::Vector3d side = map_from_cam.linear().col(0);
  side -= side.dot(up) * up;
  if (side.norm() > 1e-6) map_from_cam.translation() += lateral_m * side.normalized();
  return map_from_cam.inverse();
}

// One round: render at `pose`, match, lift each match to its exact map point, EPnP + RANSAC.
struct Round {
  PnpResult pnp;
  std::vector<Match> matches;
  int num_matches = 0;
  double spread = 0.0;  // inlier coverage of the image, in [0, 1]
};

double InlierSpread(const std::vector<Match>& matches, const std::vector<char>& inliers, const Camera& camera) {
  // Fraction of 4x4 image cells holding an inlier.
  bool cells[16] = {};
  for (std::size_t i = 0; i < matches.size(); ++i) {
    if (!inliers[i]) continue;
    const int cx = std::clamp(static_cast<int>(4 * matches[i].query_px.x() / camera.width), 0, 3);
    const int cy = std::clamp(static_cast<int>(4 * matches[i].query_px.y() / camera.height), 0, 3);
    cells[cy * 4 + cx] = true;
  }
  return std::count(cells, cells + 16, true) / 16.0;
}

Round RunRound(const LocalizerOptions& options, const Matcher& matcher, const MapSource& map,
               const Camera& camera, const cv::Mat& gray, const Eigen::Isometry3d& pose,
               double search_radius_px, StageTimings* timings) {
  Round round;
  auto t0 = Clock::now();
  const RenderedView view =
      Render(options.render, camera, pose, map.clouds(camera, pose, options.render.max_depth_m));
  timings->render_ms += MsSince(t0);
  t0 = Clock::now();
  MatchRequest request;
  request.search_radius_px = search_radius_px;
  const std::vector<Match> raw = matcher.FindMatches(view, gray, request);
  timings->match_ms += MsSince(t0);
  t0 = Clock::now();
  std::vector<Eigen::Vector2d> uv;
  std::vector<Eigen::Vector3d> points;
  for (const Match& m : raw) {
    Eigen::Vector3f p;
    const int u = static_cast<int>(std::lround(m.render_px.x())), v = static_cast<int>(std::lround(m.render_px.y()));
    if (!view.PointAt(u, v, false, &p, nullptr)) continue;
    // The matched patch is centred at the keypoint pixel; the point itself projects nearby
    // (splat). Move the query pixel by the same offset so the pair is exact.
    Eigen::Vector2d proj;
    if (!camera.Project(pose * p.cast<double>(), &proj)) continue;
    Match lifted = m;
    lifted.query_px = m.query_px + (proj - m.render_px);
    lifted.render_px = proj;
    round.matches.push_back(lifted);
    uv.push_back(lifted.query_px);
    points.push_back(p.cast<double>());
  }
  round.num_matches = static_cast<int>(round.matches.size());
  round.pnp = EstimatePose(options.pnp, camera, uv, points);
  if (round.pnp.success) round.spread = InlierSpread(round.matches, round.pnp.inlier_mask, camera);
  timings->pnp_ms += MsSince(t0);
  return round;
}

// Ranking of verified hypotheses: inliers, weighted by how much of the image they cover.
double Score(const Round& r) {
  return r.pnp.success ? r.pnp.num_inliers * (0.5 + r.spread) : -1.0;
}

}  // namespace

MapSource MapSourceFromTiledMap(TiledMap* map) {
  MapSource source;
  source.clouds = [map](const Camera& camera, const Eigen::Isometry3d& cam_from_map, double range_m) {
    return map->Tiles(map->TilesInFrustum(camera, cam_from_map, range_m));
  };
  source.contains = [map](const Eigen::Vector3d& c) { return map->Contains(c); };
  return source;
}

MapSource MapSourceFromClouds(std::vector<TilePtr> clouds, double radius_m) {
  Eigen::AlignedBox3d box;
  for (const auto& c : clouds) {
    for (const auto& p : c->points) box.extend(p.cast<double>());
  }
  MapSource source;
  source.clouds = [clouds](const Camera&, const Eigen::Isometry3d&, double) { return clouds; };
  source.contains = [box, radius_m](const Eigen::Vector3d& c) {
    return !box.isEmpty() && box.exteriorDistance(c) <= radius_m;
  };
  return source;
}

void LocalizerOptions::Check() const {
  render.Check();
  matcher.Check();
  pnp.Check();
  if (yaw_offsets_deg.empty()) throw std::invalid_argument("LocalizerOptions.yaw_offsets_deg must not be empty");
  if (lateral_offsets_m.empty()) throw std::invalid_argument("LocalizerOptions.lateral_offsets_m must not be empty");
  if (!up_in_map.allFinite()) throw std::invalid_argument("LocalizerOptions.up_in_map must be finite");
  if (!(first_search_radius_px > 0) || !(refine_search_radius_px > 0)) {
    throw std::invalid_argument("LocalizerOptions.*_search_radius_px must be > 0");
  }
  if (max_iterations < 1) throw std::invalid_argument("LocalizerOptions.max_iterations must be >= 1");
  if (min_final_inliers < 4) throw std::invalid_argument("LocalizerOptions.min_final_inliers must be >= 4");
  if (!(max_sigma_rotation_deg > 0) || !(max_sigma_translation_m > 0)) {
    throw std::invalid_argument("LocalizerOptions.max_sigma_* must be > 0");
  }
}

Localizer::Localizer(const LocalizerOptions& options) : options_(options) {
  options_.Check();
  matcher_ = CreateMatcher(options_.matcher);
}

LocalizationResult Localizer::Localize(const MapSource& map, const Camera& camera, const cv::Mat& query,
                                       const Eigen::Isometry3d& prior_cam_from_map) const {
  const auto t_start = Clock::now();
  camera.Check();
  if (query.empty() || query.cols != camera.width || query.rows != camera.height) {
    throw std::invalid_argument("Localize: query image is " + std::to_string(query.cols) + "x" +
                                std::to_string(query.rows) + ", camera is " + std::to_string(camera.width) +
                                "x" + std::to_string(camera.height));
  }
  if (!prior_cam_from_map.matrix().allFinite()) throw std::invalid_argument("Localize: prior has non-finite entries");
  LocalizationResult result;
  result.cam_from_map = prior_cam_from_map;
  const Eigen::Vector3d prior_center = prior_cam_from_map.inverse().translation();
  if (!map.contains(prior_center)) {
    result.failure_reason = "prior outside the map";
    result.timings.total_ms = MsSince(t_start);
    return result;
  }
  const cv::Mat gray = ToGray(query);
  const Eigen::Vector3d up = options_.up_in_map.norm() > 0.5
                                 ? options_.up_in_map.normalized()
                                 : Eigen::Vector3d(-(prior_cam_from_map.linear().transpose().col(1)));

  // 1. Hypotheses: one round each, keep the best verified.
  Round best;
  double best_score = -1.0;
  int index = 0;
  for (double yaw : options_.yaw_offsets_deg) {
    for (double lateral : options_.lateral_offsets_m) {
      const Eigen::Isometry3d pose = Hypothesis(prior_cam_from_map, up, yaw, lateral);
      Round r = RunRound(options_, *matcher_, map, camera, gray, pose, options_.first_search_radius_px,
                         &result.timings);
      const double score = Score(r);
      if (score > best_score) {
        best_score = score;
        best = std::move(r);
        result.hypothesis = index;
      }
      ++index;
    }
  }
  if (best_score < 0.0) {
    result.failure_reason = "no hypothesis verified: " +
                            (best.pnp.failure_reason.empty() ? std::string("no matches") : best.pnp.failure_reason);
    result.timings.total_ms = MsSince(t_start);
    return result;
  }
  // 2. Iterate on the winner: re-render at the estimate, re-match in a small window.
  Eigen::Isometry3d pose = best.pnp.cam_from_map;
  bool converged = false;
  Round last = best;
  for (int it = 0; it < options_.max_iterations; ++it) {
    Round r = RunRound(options_, *matcher_, map, camera, gray, pose, options_.refine_search_radius_px, &result.timings);
    result.iterations = it + 1;
    if (!r.pnp.success) break;  // keep the last verified round
    const PoseError step = ComputePoseError(r.pnp.cam_from_map, pose);
    pose = r.pnp.cam_from_map;
    last = std::move(r);
    if (step.rotation_deg < options_.converged_rotation_deg && step.center_m < options_.converged_translation_m) {
      converged = true;
      break;
    }
  }
  // 3. Verdict.
  result.cam_from_map = last.pnp.cam_from_map;
  result.covariance = last.pnp.covariance;
  result.matches = last.matches;
  result.inlier_mask = last.pnp.inlier_mask;
  result.num_matches = last.num_matches;
  result.num_inliers = last.pnp.num_inliers;
  result.rms_reproj_error_px = last.pnp.rms_reproj_error_px;
  const PoseError correction = ComputePoseError(result.cam_from_map, prior_cam_from_map);
  const double sigma_rot_deg = std::sqrt(LargestEigenvalue(result.covariance.bottomRightCorner<3, 3>())) / kDegToRad;
  // Camera-centre uncertainty: with the left perturbation, centre' = centre - R^T v to first order,
  // so the centre covariance is the translation block rotated: same eigenvalues.
  const double sigma_t_m = std::sqrt(LargestEigenvalue(result.covariance.topLeftCorner<3, 3>()));
  if (correction.rotation_deg > options_.max_correction_deg || correction.center_m > options_.max_correction_m) {
    result.failure_reason = "diverged (moved " + std::to_string(correction.rotation_deg) + " deg / " +
                            std::to_string(correction.center_m) + " m from the prior)";
  } else if (result.num_inliers < options_.min_final_inliers) {
    result.failure_reason = "too few inliers (" + std::to_string(result.num_inliers) + ")";
  } else if (sigma_rot_deg > options_.max_sigma_rotation_deg || sigma_t_m > options_.max_sigma_translation_m) {
    result.failure_reason = "pose too uncertain (sigma " + std::to_string(sigma_rot_deg) + " deg / " +
                            std::to_string(sigma_t_m) + " m)";
  } else if (!converged && options_.max_iterations > 1) {
    result.failure_reason = "did not converge in " + std::to_string(options_.max_iterations) + " iterations";
  } else {
    result.success = true;
  }
  result.timings.total_ms = MsSince(t_start);
  return result;
}

}  // namespace camreloc
