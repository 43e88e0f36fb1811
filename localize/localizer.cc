#include "localize/localizer.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>
#include <functional>
#include <mutex>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <stdexcept>

#include "localize/pose_metrics.h"
#include "map/io/scan_io.h"
#include "map/lidar_beams.h"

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

// The camera turned about `up` through its centre by yaw, then shifted sideways and along the
// view on the ground.
Eigen::Isometry3d Hypothesis(const Eigen::Isometry3d& cam_from_map, const Eigen::Vector3d& up,
                             double yaw_deg, double lateral_m, double forward_m = 0.0) {
  Eigen::Isometry3d map_from_cam = cam_from_map.inverse();
  map_from_cam.linear() = Eigen::AngleAxisd(yaw_deg * kDegToRad, up) * map_from_cam.linear();
  map_from_cam = MovedOnGround(map_from_cam, up, GroundAxis::kSideways, lateral_m);
  return MovedOnGround(map_from_cam, up, GroundAxis::kAlongView, forward_m).inverse();
}

// What one resolution of the query needs: the camera at that scale and the prepared query.
// `scale` is the options' scale (of the camera resized to the reference focal length: pixel sizes
// of the options times scale are pixels of this level), `image_scale` that of the camera's image.
struct QueryLevel {
  Camera camera;
  double scale = 1.0;
  double image_scale = 1.0;
  double focal_factor = 1.0;
  std::shared_ptr<const PreparedQuery> prepared;
};

// The level of options scale `scale` for a camera `focal_factor` times the reference focal length
// (FocalNormalization): image scale scale / focal_factor, never above 1 (the options' scale is
// then lowered to match).
QueryLevel PrepareLevel(const Matcher& matcher, const Camera& camera, const cv::Mat& gray,
                        double scale, double focal_factor) {
  QueryLevel level;
  level.focal_factor = focal_factor;
  level.image_scale = NormalizedImageScale(scale, focal_factor);
  level.scale = level.image_scale * focal_factor;
  if (level.image_scale == 1.0) {
    level.camera = camera;
    level.prepared = matcher.Prepare(gray);
    return level;
  }
  level.camera = camera.Scaled(level.image_scale);
  cv::Mat small;
  cv::resize(gray, small, cv::Size(level.camera.width, level.camera.height), 0, 0, cv::INTER_AREA);
  level.prepared = matcher.Prepare(small);
  return level;
}

// One round: render at `pose`, match, lift each match to its exact map point, EPnP + RANSAC.
struct Round {
  PnpResult pnp;
  std::vector<Match> matches;
  std::vector<Eigen::Vector3d> points;  // of `matches`, map frame
  int num_raw_matches = 0;              // before lifting
  double scale = 1.0;
  double inlier_threshold_px = 0.0;
  int num_matches = 0;
  double spread = 0.0;  // inlier coverage of the image, in [0, 1]
  int hypothesis = -1;
};

double InlierSpread(const std::vector<Match>& matches, const std::vector<char>& inliers,
                    const Camera& camera) {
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

// The measured point nearest to (u, v) within radius_px (exact pixel first); false if none.
bool NearestPoint(const RenderedView& view, int u, int v, double radius_px, Eigen::Vector3f* p) {
  if (view.PointAt(u, v, false, p, nullptr)) return true;
  const int r = static_cast<int>(std::floor(radius_px));
  int best_u = -1, best_v = -1, best_d2 = r * r + 1;
  for (int y = std::max(0, v - r); y <= std::min(view.index.rows - 1, v + r); ++y) {
    const int* row = view.index.ptr<int>(y);
    for (int x = std::max(0, u - r); x <= std::min(view.index.cols - 1, u + r); ++x) {
      const int d2 = (x - u) * (x - u) + (y - v) * (y - v);
      if (row[x] >= 0 && d2 < best_d2) {
        best_d2 = d2;
        best_u = x;
        best_v = y;
      }
    }
  }
  return best_u >= 0 && view.PointAt(best_u, best_v, false, p, nullptr);
}

Round RunRound(const LocalizerOptions& options, const PnpOptions& pnp, const Matcher& matcher,
               const MapSource& map, const QueryLevel& level, const Eigen::Isometry3d& pose,
               double search_radius_px, StageTimings* timings) {
  Round round;
  const Camera& camera = level.camera;
  auto t0 = Clock::now();
  RenderOptions render = options.render;
  render.fill_holes = false;  // matches lift exact points only
  const RenderedView view =
      Render(render, camera, pose, map.clouds(camera, pose, render.max_depth_m));
  timings->render_ms += MsSince(t0);
  t0 = Clock::now();
  MatchRequest request;
  request.search_radius_px = search_radius_px * level.scale;
  request.scale = level.scale;
  request.keypoint_spacing = options.keypoint_spacing;
  request.focal_factor = level.focal_factor;
  const std::vector<Match> raw = matcher.FindMatchesPrepared(view, *level.prepared, request);
  timings->match_ms += MsSince(t0);
  t0 = Clock::now();
  std::vector<Eigen::Vector2d> uv;
  std::vector<Eigen::Vector3d> points;
  const double lift_radius_px = matcher.LiftRadiusPx(view, request);
  for (const Match& m : raw) {
    Eigen::Vector3f p;
    const int u = static_cast<int>(std::lround(m.render_px.x())),
              v = static_cast<int>(std::lround(m.render_px.y()));
    if (!NearestPoint(view, u, v, lift_radius_px, &p)) continue;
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
  round.num_raw_matches = static_cast<int>(raw.size());
  round.scale = level.image_scale;
  // Matchers on a coarse grid localize a correct match less precisely than RANSAC's threshold.
  PnpOptions round_pnp = pnp;
  const double noise_px = matcher.MatchNoisePx(view, request);
  round_pnp.ransac_reproj_error_px = std::max(round_pnp.ransac_reproj_error_px, 2.5 * noise_px);
  round_pnp.huber_px = std::max(round_pnp.huber_px, noise_px);
  round.inlier_threshold_px = round_pnp.ransac_reproj_error_px;
  round.pnp = EstimatePose(round_pnp, camera, uv, points);
  round.points = std::move(points);
  if (round.pnp.success) round.spread = InlierSpread(round.matches, round.pnp.inlier_mask, camera);
  timings->pnp_ms += MsSince(t0);
  return round;
}

// run(k, &timings) for k in [0, n) side by side on the worker threads (nested parallel regions
// then run serially: each job on one thread); each job's render, match and PnP times are added to
// *total, and the first job's exception (by index) is rethrown here: none may leave the region.
template <typename Run>
void SideBySide(int n, StageTimings* total, const Run& run) {
  std::vector<StageTimings> timings(n);
  std::vector<std::exception_ptr> errors(n);
#pragma omp parallel for schedule(dynamic, 1)
  for (int k = 0; k < n; ++k) {
    try {
      run(k, &timings[k]);
    } catch (...) {
      errors[k] = std::current_exception();
    }
  }
  for (int k = 0; k < n; ++k) {
    if (errors[k]) std::rethrow_exception(errors[k]);
    total->render_ms += timings[k].render_ms;
    total->match_ms += timings[k].match_ms;
    total->pnp_ms += timings[k].pnp_ms;
  }
}

// Ranking of verified hypotheses: inliers, weighted by how much of the image they cover.
double Score(const Round& r) { return r.pnp.success ? r.pnp.num_inliers * (0.5 + r.spread) : -1.0; }

// Re-render + re-match rounds at `level` from `pose` until the update is small.
struct Refinement {
  Round last;           // the last verified round (pnp.success false if none)
  PoseError last_step;  // its update over the pose it was rendered at
  bool converged = false;
  int iterations = 0;
};

// `worth_going_on` (when set) is asked after a verified first round that more rounds would follow:
// false abandons the refinement (an empty Refinement is returned).
Refinement Refine(const LocalizerOptions& options, const Matcher& matcher, const MapSource& map,
                  const QueryLevel& level, Eigen::Isometry3d pose, StageTimings* timings,
                  const std::function<bool(const Round&)>& worth_going_on = {}) {
  Refinement out;
  out.last_step.rotation_deg = out.last_step.center_m = INFINITY;
  // Pixel thresholds of the PnP options refer to the full-resolution camera.
  PnpOptions pnp = options.pnp;
  pnp.ransac_reproj_error_px *= level.scale;
  pnp.huber_px *= level.scale;
  pnp.ransac_iterations = options.refine_ransac_iterations;
  for (int it = 0; it < options.max_iterations; ++it) {
    // The first round starts from a coarse estimate: wider window, looser inlier threshold.
    const double radius =
        it == 0 ? options.refine_first_search_radius_px : options.refine_search_radius_px;
    PnpOptions round_pnp = pnp;
    if (it == 0) round_pnp.ransac_reproj_error_px *= 2.0;
    Round r = RunRound(options, round_pnp, matcher, map, level, pose, radius, timings);
    out.iterations = it + 1;
    if (!r.pnp.success) {
      if (!out.last.pnp.success) out.last = std::move(r);  // keep the reason
      break;
    }
    out.last_step = ComputePoseError(r.pnp.cam_from_map, pose);
    pose = r.pnp.cam_from_map;
    out.last = std::move(r);
    if (it == 0 && worth_going_on && options.max_iterations > 1 && !worth_going_on(out.last))
      return Refinement{};
    if (out.last_step.rotation_deg < options.converged_rotation_deg &&
        out.last_step.center_m < options.converged_translation_m) {
      out.converged = true;
      break;
    }
  }
  return out;
}

// The finishing rounds started again from `estimate` moved along its viewing direction on the
// ground by each of options.finish_forward_offsets_m (`options`: the finishing stage's): one round
// each at `screen_level`, then the full rounds at `level` for the finish_forward_full_starts with
// the most support; returns the best of those
// (last.pnp.success false when none verified a pose).
Refinement RefineAlongView(const LocalizerOptions& options, const Matcher& matcher,
                           const MapSource& map, const QueryLevel& level,
                           const QueryLevel& screen_level, const Eigen::Isometry3d& estimate,
                           const Eigen::Vector3d& up, StageTimings* timings) {
  const std::size_t full_starts = static_cast<std::size_t>(options.finish_forward_full_starts);
  LocalizerOptions screen = options;
  screen.max_iterations = 1;
  const Eigen::Isometry3d map_from_estimate = estimate.inverse();
  std::vector<Refinement> starts;
  for (const double offset : options.finish_forward_offsets_m) {
    const Eigen::Isometry3d start =
        MovedOnGround(map_from_estimate, up, GroundAxis::kAlongView, offset).inverse();
    Refinement r = Refine(screen, matcher, map, screen_level, start, timings);
    if (r.last.pnp.success) starts.push_back(std::move(r));
  }
  std::stable_sort(starts.begin(), starts.end(), [](const Refinement& a, const Refinement& b) {
    return Score(a.last) > Score(b.last);
  });
  Refinement best;
  for (std::size_t k = 0; k < starts.size() && k < full_starts; ++k) {
    Refinement r = Refine(options, matcher, map, level, starts[k].last.pnp.cam_from_map, timings);
    if (r.last.pnp.success && Score(r.last) > Score(best.last)) {
      r.iterations += starts[k].iterations;
      best = std::move(r);
    }
  }
  return best;
}

// The tilts (rotations in the camera frame, about its centre) each hypothesis is tried with: none,
// then each pitch and each roll offset of TiltHypothesesDeg.
std::vector<Eigen::Matrix3d> TiltOffsets(const LocalizerOptions& options) {
  std::vector<Eigen::Matrix3d> tilts = {Eigen::Matrix3d::Identity()};
  const std::vector<double> offsets = TiltHypothesesDeg(options);
  const Eigen::Vector3d pitch_axis = Eigen::Vector3d::UnitX(), roll_axis = Eigen::Vector3d::UnitZ();
  for (const Eigen::Vector3d* axis : {&pitch_axis, &roll_axis}) {
    for (const double deg : offsets)
      tilts.push_back(Eigen::AngleAxisd(deg * kDegToRad, *axis).toRotationMatrix());
  }
  return tilts;
}

// Hypotheses around the prior, one cheap round each; returns the verified ones, best first.
std::vector<Round> RankHypotheses(const LocalizerOptions& options, const Matcher& matcher,
                                  const MapSource& map, const QueryLevel& level,
                                  const Eigen::Isometry3d& prior, const Eigen::Vector3d& up,
                                  StageTimings* timings, std::string* failure) {
  PnpOptions pnp = options.pnp;
  pnp.ransac_iterations = options.hypothesis_ransac_iterations;
  std::vector<Eigen::Isometry3d> hypotheses;
  const std::vector<Eigen::Matrix3d> tilts = TiltOffsets(options);
  for (double yaw : options.yaw_offsets_deg) {
    for (double lateral : options.lateral_offsets_m) {
      for (double forward : options.forward_offsets_m) {
        for (const Eigen::Matrix3d& tilt : tilts)
          hypotheses.push_back(Eigen::Isometry3d(tilt) *
                               Hypothesis(prior, up, yaw, lateral, forward));
      }
    }
  }
  // The hypotheses' rounds are independent: they run side by side on the worker threads, each
  // round's render, matching and PnP on one thread (nested parallel regions run serially). On 2
  // cores that beats one round at a time on both, whose network pass spends much of its time
  // handing each operation to the other, passively waiting thread (MapSource and Matcher allow
  // the concurrent calls). The stage timings are then sums over the threads.
  const int n = static_cast<int>(hypotheses.size());
  std::vector<Round> rounds(n);
  SideBySide(n, timings, [&](int k, StageTimings* t) {
    rounds[k] = RunRound(options, pnp, matcher, map, level, hypotheses[k],
                         options.first_search_radius_px, t);
  });
  std::vector<Round> verified;
  for (int k = 0; k < n; ++k) {
    Round& r = rounds[k];
    r.hypothesis = k;
    if (r.pnp.success) {
      verified.push_back(std::move(r));
    } else if (failure->empty()) {
      *failure = r.pnp.failure_reason;
    }
  }
  std::stable_sort(verified.begin(), verified.end(),
                   [](const Round& a, const Round& b) { return Score(a) > Score(b); });
  return verified;
}

std::string Num(double x) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.3g", x);
  return buf;
}

// Empty when the estimate has not moved implausibly far from the prior, else the failure reason.
std::string CorrectionFailure(const LocalizerOptions& o, const Eigen::Isometry3d& estimate,
                              const Eigen::Isometry3d& prior) {
  const PoseError correction = ComputePoseError(estimate, prior);
  if (correction.rotation_deg > o.max_correction_deg || correction.center_m > o.max_correction_m) {
    return "diverged (moved " + Num(correction.rotation_deg) + " deg / " +
           Num(correction.center_m) + " m from the prior)";
  }
  return "";
}

VerdictFeatures Features(const LocalizationResult& r) {
  VerdictFeatures f;
  f.inliers = r.num_inliers;
  f.matches = r.num_matches;
  f.spread = r.spread;
  f.sigma_rotation_deg = r.sigma_rotation_deg;
  f.sigma_translation_m = r.sigma_translation_m;
  f.step_deg = r.final_update_deg;
  f.step_m = r.final_update_m;
  f.reproduction_deg = r.reproduction_deg;
  f.reproduction_m = r.reproduction_m;
  return f;
}

// The weak direction of a camera pose against mostly distant structure is yaw combined with a
// sideways shift: refine again from the estimate turned and shifted sideways both ways, and
// measure how far from the estimate the two refinements land (a flat valley or a competing
// optimum lands far). Sets result->reproduction_deg / _m (infinite when a start verified no pose).
// Then (v.verify_forward_m, v.verify_lateral_m) the starts along the view and sideways: the
// best-supported one that landed elsewhere goes to *competitor.
void Reproduce(const LocalizerOptions& o, const VerdictOptions& v, const Matcher& matcher,
               const MapSource& map, const QueryLevel& level, const Eigen::Vector3d& up,
               LocalizationResult* result, std::optional<Refinement>* competitor) {
  // Refinements again from the estimate turned and moved on the ground by each (yaw, lateral,
  // forward) offset, side by side on the worker threads as RankHypotheses' rounds.
  const auto again_from = [&](const std::vector<std::array<double, 3>>& offsets,
                              const std::function<bool(const Round&)>& worth_going_on) {
    std::vector<Refinement> again(offsets.size());
    SideBySide(static_cast<int>(offsets.size()), &result->timings, [&](int k, StageTimings* t) {
      const auto& [yaw_deg, lateral_m, forward_m] = offsets[k];
      again[k] = Refine(o, matcher, map, level,
                        Hypothesis(result->cam_from_map, up, yaw_deg, lateral_m, forward_m), t,
                        worth_going_on);
    });
    return again;
  };
  const auto apart_of = [&](const Refinement& r) {
    return ComputePoseError(r.last.pnp.cam_from_map, result->cam_from_map);
  };
  result->reproduction_deg = result->reproduction_m = 0.0;
  // Both starts at once; the verdict reads them in order (the first may already decide it).
  const std::vector<Refinement> starts = again_from(
      {{v.verify_yaw_deg, v.verify_shift_m, 0.0}, {-v.verify_yaw_deg, -v.verify_shift_m, 0.0}}, {});
  for (const Refinement& again : starts) {
    if (!again.last.pnp.success) {
      result->reproduction_deg = result->reproduction_m = INFINITY;
      return;
    }
    const PoseError apart = apart_of(again);
    result->reproduction_deg = std::max(result->reproduction_deg, apart.rotation_deg);
    result->reproduction_m = std::max(result->reproduction_m, apart.center_m);
    // Already out of tolerance: the second start cannot change the verdict (open tolerances,
    // as in calibration runs, measure both).
    if (result->reproduction_deg > v.verify_tolerance_deg ||
        result->reproduction_m > v.verify_tolerance_m)
      return;
  }
  if (!(v.verify_forward_m > 0) && !(v.verify_lateral_m > 0)) return;
  result->along_competitor_m = 0.0;
  const double f = v.verify_forward_m, l = v.verify_lateral_m;
  // (lateral, forward) offsets: ahead, behind, right, left; a kind turned off (0) is skipped.
  std::vector<std::array<double, 3>> offsets;
  for (const auto& [lateral_m, forward_m] :
       {std::pair{0.0, f}, std::pair{0.0, -f}, std::pair{l, 0.0}, std::pair{-l, 0.0}}) {
    if (lateral_m != 0.0 || forward_m != 0.0) offsets.push_back({0.0, lateral_m, forward_m});
  }
  // These starts change the result only through a switch (a landing with
  // verify_forward_switch_ratio times the estimate's inliers): one whose first round has less than
  // verify_screen_ratio times the estimate's inliers is abandoned there (no competitor).
  std::function<bool(const Round&)> worth_going_on;
  if (v.verify_screen_ratio > 0.0) {
    worth_going_on = [&](const Round& first) {
      return first.pnp.num_inliers >= v.verify_screen_ratio * result->num_inliers;
    };
  }
  for (Refinement& again : again_from(offsets, worth_going_on)) {
    if (!again.last.pnp.success) continue;
    const PoseError apart = apart_of(again);
    if (apart.rotation_deg <= v.verify_tolerance_deg && apart.center_m <= v.verify_tolerance_m)
      continue;
    if (again.last.pnp.num_inliers > result->along_competitor_inliers) {
      result->along_competitor_inliers = again.last.pnp.num_inliers;
      result->along_competitor_m = apart.center_m;
      *competitor = std::move(again);
    }
  }
}

// The result of a refinement: its final round's pose, covariance and support, the verdict and
// (when the verdict passes and verdict.verify) the reproduction check; a better-supported pose
// along the view or sideways (VerdictOptions::verify_forward_m, verify_lateral_m) replaces the
// estimate and is concluded by the same verdict without those starts (once). Sets
// result->success.
void Conclude(const LocalizerOptions& options, const VerdictOptions& verdict,
              const Matcher& matcher, const MapSource& map, const QueryLevel& level,
              const Eigen::Vector3d& up, const Eigen::Isometry3d& prior,
              const Refinement& refinement, LocalizationResult* result) {
  result->iterations = refinement.iterations;
  result->success = false;
  result->verdict_source = verdict.source;
  if (!refinement.last.pnp.success) {
    result->failure_reason = "refinement failed: " + refinement.last.pnp.failure_reason;
    return;
  }
  const Round& last = refinement.last;
  result->cam_from_map = last.pnp.cam_from_map;
  result->covariance = last.pnp.covariance;
  result->matches = last.matches;
  result->inlier_mask = last.pnp.inlier_mask;
  result->num_matches = last.num_matches;
  result->num_raw_matches = last.num_raw_matches;
  result->match_points_in_map = last.points;
  result->match_scale = last.scale;
  result->inlier_threshold_px = last.inlier_threshold_px;
  result->num_inliers = last.pnp.num_inliers;
  result->rms_reproj_error_px = last.pnp.rms_reproj_error_px;
  result->spread = last.spread;
  result->final_update_deg = refinement.last_step.rotation_deg;
  result->final_update_m = refinement.last_step.center_m;
  result->sigma_rotation_deg =
      std::sqrt(LargestEigenvalue(result->covariance.bottomRightCorner<3, 3>())) / kDegToRad;
  // Camera-centre uncertainty: with the left perturbation, centre' = centre - R^T v to first order,
  // so the centre covariance is the translation block rotated: same eigenvalues.
  result->sigma_translation_m =
      std::sqrt(LargestEigenvalue(result->covariance.topLeftCorner<3, 3>()));
  result->reproduction_deg = result->reproduction_m = NAN;
  result->along_competitor_inliers = 0;
  result->along_competitor_m = result->along_switch_m = NAN;
  result->failure_reason = CorrectionFailure(options, result->cam_from_map, prior);
  if (result->failure_reason.empty())
    result->failure_reason = SupportFailure(verdict, Features(*result));
  std::optional<Refinement> competitor;
  if (result->failure_reason.empty() && verdict.verify) {
    Reproduce(options, verdict, matcher, map, level, up, result, &competitor);
    result->failure_reason = ReproductionFailure(verdict, Features(*result));
  }
  result->success = result->failure_reason.empty();
  if (result->success && competitor &&
      result->along_competitor_inliers >=
          verdict.verify_forward_switch_ratio * result->num_inliers) {
    const double moved_m = result->along_competitor_m;
    const std::string was = "the estimate " + Num(moved_m) +
                            " m away, from a start along the view or sideways (" +
                            std::to_string(result->along_competitor_inliers) + " inliers against " +
                            std::to_string(result->num_inliers) + ")";
    VerdictOptions once = verdict;
    once.verify_forward_m = 0.0;  // its competitors' starts could not change the result
    once.verify_lateral_m = 0.0;
    Conclude(options, once, matcher, map, level, up, prior, *competitor, result);
    result->along_switch_m = moved_m;
    if (!result->success) result->failure_reason = was + ": " + result->failure_reason;
  }
}

}  // namespace

Eigen::Isometry3d MovedOnGround(Eigen::Isometry3d map_from_cam, const Eigen::Vector3d& up,
                                GroundAxis axis, double offset_m) {
  Eigen::Vector3d direction = map_from_cam.linear().col(static_cast<int>(axis));
  direction -= direction.dot(up) * up;
  if (direction.norm() > 1e-6) map_from_cam.translation() += offset_m * direction.normalized();
  return map_from_cam;
}

MapSource MapSourceFromTiledMap(TiledMap* map) {
  MapSource source;
  // TiledMap is not thread-safe (its tile cache); the localizer's parallel rounds call these.
  const auto mutex = std::make_shared<std::mutex>();
  source.clouds = [map, mutex](const Camera& camera, const Eigen::Isometry3d& cam_from_map,
                               double range_m) {
    const std::lock_guard<std::mutex> lock(*mutex);
    return map->Tiles(map->TilesInFrustum(camera, cam_from_map, range_m));
  };
  source.contains = [map, mutex](const Eigen::Vector3d& c) {
    const std::lock_guard<std::mutex> lock(*mutex);
    return map->Contains(c);
  };
  source.from_other_scans = true;
  if (map->has_scan_clouds()) {
    // The scans k of `map` (locked by the caller) as a source of their own.
    const auto scans_source = [map,
                               contains = source.contains](const std::vector<std::size_t>& picked) {
      std::vector<TilePtr> scans;
      for (const std::size_t k : picked) scans.push_back(map->ScanCloud(k));
      MapSource local;
      local.clouds = [scans](const Camera&, const Eigen::Isometry3d&, double) { return scans; };
      local.contains = contains;
      local.from_other_scans = true;
      local.num_scans = static_cast<int>(scans.size());
      local.drawn_scans = picked;
      return local;
    };
    source.only_scans = [mutex, scans_source](const std::vector<std::size_t>& picked) {
      const std::lock_guard<std::mutex> lock(*mutex);
      return scans_source(picked);
    };
    source.nearest_scans = [map, mutex, scans_source](const Eigen::Isometry3d& cam_from_map,
                                                      int count) {
      const Eigen::Vector3d c = cam_from_map.inverse().translation();
      const std::lock_guard<std::mutex> lock(*mutex);
      return scans_source(map->NearestScans(c, static_cast<std::size_t>(count)));
    };
    if (!map->scan_agreement().empty()) {
      source.agreeing_scans = [map, mutex, scans_source, whole = source](
                                  const Eigen::Isometry3d& cam_from_map, double max_offset_m) {
        const Eigen::Vector3d c = cam_from_map.inverse().translation();
        const std::lock_guard<std::mutex> lock(*mutex);
        bool all_agree = false;
        const std::vector<std::size_t> picked = map->AgreeingScans(c, max_offset_m, &all_agree);
        return all_agree ? whole : scans_source(picked);
      };
    }
  }
  return source;
}

MapSource DrawnPart(const MapSource& map, const Eigen::Isometry3d& prior_cam_from_map,
                    int map_scans, double max_scan_offset_m) {
  if (map_scans == kAgreeingScans && map.agreeing_scans)
    return map.agreeing_scans(prior_cam_from_map, max_scan_offset_m);
  if (map_scans <= 0 || !map.nearest_scans) return map;
  return map.nearest_scans(prior_cam_from_map, map_scans);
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
  if (clouds.size() == 1 && clouds.front())
    source.ring_spacing_deg = EstimateRingSpacingDeg(*clouds.front());
  return source;
}

MapSource MapSourceForFrame(const Frame& frame, TiledMap* map) {
  if (map) return MapSourceFromTiledMap(map);
  return MapSourceFromClouds(
      {std::make_shared<PointCloud>(ReadScan(frame.scan_path, frame.scan_options))});
}

void LocalizerOptions::Check() const {
  render.Check();
  matcher.Check();
  pnp.Check();
  if (yaw_offsets_deg.empty())
    throw std::invalid_argument("LocalizerOptions.yaw_offsets_deg must not be empty");
  if (lateral_offsets_m.empty())
    throw std::invalid_argument("LocalizerOptions.lateral_offsets_m must not be empty");
  if (forward_offsets_m.empty())
    throw std::invalid_argument("LocalizerOptions.forward_offsets_m must not be empty");
  for (const std::vector<double>* offsets : {&lateral_offsets_m, &forward_offsets_m}) {
    for (const double m : *offsets) {
      if (!std::isfinite(m))
        throw std::invalid_argument(
            "LocalizerOptions.lateral_offsets_m / forward_offsets_m must be finite");
    }
  }
  for (const double deg : tilt_offsets_deg) {
    if (!std::isfinite(deg) || std::abs(deg) > 45.0)
      throw std::invalid_argument(
          "LocalizerOptions.tilt_offsets_deg must be finite, within 45 deg");
  }
  if (!up_in_map.allFinite())
    throw std::invalid_argument("LocalizerOptions.up_in_map must be finite");
  if (!(first_search_radius_px > 0) || !(refine_search_radius_px > 0)) {
    throw std::invalid_argument("LocalizerOptions.*_search_radius_px must be > 0");
  }
  if (max_iterations < 1)
    throw std::invalid_argument("LocalizerOptions.max_iterations must be >= 1");
  if (!(prior_tilt_sigma_deg >= 0.0) || !std::isfinite(prior_tilt_sigma_deg) ||
      !(prior_height_sigma_m >= 0.0) || !std::isfinite(prior_height_sigma_m)) {
    throw std::invalid_argument(
        "LocalizerOptions.prior_tilt_sigma_deg / prior_height_sigma_m must be finite and >= 0");
  }
  if (!(reference_focal_px >= 0.0) || !std::isfinite(reference_focal_px))
    throw std::invalid_argument("LocalizerOptions.reference_focal_px must be >= 0 (0: off)");
  if (!(reference_focal_tolerance >= 0.0) || !std::isfinite(reference_focal_tolerance))
    throw std::invalid_argument("LocalizerOptions.reference_focal_tolerance must be >= 0");
  if (!finish_matcher.empty() && finish_matcher != "auto" && finish_matcher != "none") {
    MatcherOptions finish = matcher;
    finish.type = finish_matcher;
    try {
      finish.Check();
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument(std::string("LocalizerOptions.finish_matcher: ") + e.what());
    }
  }
  if (!(finish_scale > 0.1 && finish_scale <= 1.0))
    throw std::invalid_argument("LocalizerOptions.finish_scale must be in (0.1, 1]");
  if (!(finish_surface_spacing_m >= 0.0 && std::isfinite(finish_surface_spacing_m)))
    throw std::invalid_argument(
        "LocalizerOptions.finish_surface_spacing_m must be >= 0 and finite");
  if (!(keypoint_spacing > 0.0 && std::isfinite(keypoint_spacing)))
    throw std::invalid_argument("LocalizerOptions.keypoint_spacing must be > 0 and finite");
  if (!(finish_keypoint_spacing > 0.0 && std::isfinite(finish_keypoint_spacing)))
    throw std::invalid_argument("LocalizerOptions.finish_keypoint_spacing must be > 0 and finite");
  if (finish_iterations < 1)
    throw std::invalid_argument("LocalizerOptions.finish_iterations must be >= 1");
  if (!(finish_first_search_radius_px > 0))
    throw std::invalid_argument("LocalizerOptions.finish_first_search_radius_px must be > 0");
  if (!(finish_forward_screen_scale > 0.1 && finish_forward_screen_scale <= 1.0))
    throw std::invalid_argument("LocalizerOptions.finish_forward_screen_scale must be in (0.1, 1]");
  if (finish_forward_full_starts < 1)
    throw std::invalid_argument("LocalizerOptions.finish_forward_full_starts must be >= 1");
  for (const double x : finish_forward_offsets_m) {
    if (!std::isfinite(x) || x == 0.0)
      throw std::invalid_argument(
          "LocalizerOptions.finish_forward_offsets_m must be finite and non-zero");
  }
  if (!(hypothesis_scale > 0.1 && hypothesis_scale <= 1.0))
    throw std::invalid_argument("LocalizerOptions.hypothesis_scale must be in (0.1, 1]");
  if (!(refine_scale > 0.1 && refine_scale <= 1.0))
    throw std::invalid_argument("LocalizerOptions.refine_scale must be in (0.1, 1]");
  if (refine_ransac_iterations < 1)
    throw std::invalid_argument("LocalizerOptions.refine_ransac_iterations must be >= 1");
  if (hypothesis_ransac_iterations < 1)
    throw std::invalid_argument("LocalizerOptions.hypothesis_ransac_iterations must be >= 1");
  if (max_refined_hypotheses < 1)
    throw std::invalid_argument("LocalizerOptions.max_refined_hypotheses must be >= 1");
  if (fallback_hypotheses < 0)
    throw std::invalid_argument("LocalizerOptions.fallback_hypotheses must be >= 0");
  if (retry_hypotheses < 0)
    throw std::invalid_argument("LocalizerOptions.retry_hypotheses must be >= 0");
  for (const double m : retry_forward_offsets_m) {
    if (!std::isfinite(m))
      throw std::invalid_argument("LocalizerOptions.retry_forward_offsets_m must be finite");
  }
  for (const double x : fallback_lateral_offsets_m) {
    if (!std::isfinite(x))
      throw std::invalid_argument("LocalizerOptions.fallback_lateral_offsets_m must be finite");
  }
  if (!(sparse_ring_spacing_deg >= 0.0))
    throw std::invalid_argument("LocalizerOptions.sparse_ring_spacing_deg must be >= 0");
  if (map_scans < kAgreeingScans)
    throw std::invalid_argument("LocalizerOptions.map_scans must be >= 0 or kAgreeingScans");
  if (!(max_scan_offset_m > 0.0) || !std::isfinite(max_scan_offset_m))
    throw std::invalid_argument("LocalizerOptions.max_scan_offset_m must be > 0");
  if (retry_map_scans < 0)
    throw std::invalid_argument("LocalizerOptions.retry_map_scans must be >= 0");
  if (!(refine_score_ratio >= 0 && refine_score_ratio <= 1))
    throw std::invalid_argument("LocalizerOptions.refine_score_ratio must be in [0, 1]");
  if (verdict) verdict->Check();
  if (finish_verdict) finish_verdict->Check();
}

Localizer::Localizer(const LocalizerOptions& options) : options_(options) {
  options_.Check();
  matcher_ = CreateMatcher(options_.matcher);
  finish_type_ = options_.finish_matcher == "auto"   ? matcher_->RecommendedFinish()
                 : options_.finish_matcher == "none" ? std::string()
                                                     : options_.finish_matcher;
  if (!finish_type_.empty()) {
    MatcherOptions finish = options_.matcher;
    finish.type = finish_type_;
    finisher_ = CreateMatcher(finish);
  }
  verdict_ = options_.verdict.value_or(matcher_->CalibratedVerdict().value_or(VerdictOptions{}));
  if (finisher_) {
    // The first matcher's calibration for estimates the finisher ends, with `suffix`: the one for
    // a known tilt ("+prior") first.
    const bool knows_tilt = PnpPosePrior::KnowsTilt(options_.prior_tilt_sigma_deg);
    const auto calibrated = [&](const std::string& suffix) {
      std::optional<VerdictOptions> v = options_.finish_verdict;
      if (!v && knows_tilt)
        v = matcher_->CalibratedVerdict(finish_type_ + kWithPriorVerdictSuffix + suffix);
      if (!v) v = matcher_->CalibratedVerdict(finish_type_ + suffix);
      return v;
    };
    finish_verdict_ =
        calibrated("").value_or(finisher_->CalibratedVerdict().value_or(VerdictOptions{}));
    map_finish_verdict_ = calibrated(kFromOtherScansVerdictSuffix).value_or(finish_verdict_);
    sparse_finish_verdict_ = calibrated(kSparseScanVerdictSuffix).value_or(finish_verdict_);
  }
}

bool Localizer::IsSparse(const MapSource& map) const {
  return !map.from_other_scans && options_.sparse_ring_spacing_deg > 0.0 &&
         map.ring_spacing_deg >= options_.sparse_ring_spacing_deg;
}

double FocalNormalization(const Camera& camera, double reference_focal_px, double tolerance) {
  if (!(reference_focal_px > 0.0)) return 1.0;
  const double factor = 0.5 * (camera.fx + camera.fy) / reference_focal_px;
  if (!(factor > 0.0) || !std::isfinite(factor)) return 1.0;
  return std::abs(factor - 1.0) > tolerance ? factor : 1.0;
}

double NormalizedImageScale(double scale, double focal_factor) {
  return focal_factor == 1.0 ? scale : std::min(1.0, scale / focal_factor);
}

std::vector<double> TiltHypothesesDeg(const LocalizerOptions& options) {
  if (PnpPosePrior::KnowsTilt(options.prior_tilt_sigma_deg)) return {};
  return options.tilt_offsets_deg;
}

double FocalNormalization(const LocalizerOptions& options, const Camera& camera) {
  return FocalNormalization(camera, options.reference_focal_px, options.reference_focal_tolerance);
}

LocalizationResult Localizer::Localize(const MapSource& whole_map, const Camera& camera,
                                       const cv::Mat& query,
                                       const Eigen::Isometry3d& prior_cam_from_map) const {
  const auto t_start = Clock::now();
  camera.Check();
  if (query.empty() || query.cols != camera.width || query.rows != camera.height) {
    throw std::invalid_argument("Localize: query image is " + std::to_string(query.cols) + "x" +
                                std::to_string(query.rows) + ", camera is " +
                                std::to_string(camera.width) + "x" + std::to_string(camera.height));
  }
  if (!prior_cam_from_map.matrix().allFinite())
    throw std::invalid_argument("Localize: prior has non-finite entries");
  const Eigen::Vector3d prior_center = prior_cam_from_map.inverse().translation();
  if (!whole_map.contains(prior_center)) {
    LocalizationResult outside;
    outside.cam_from_map = prior_cam_from_map;
    outside.failure_reason = "prior outside the map";
    outside.timings.total_ms = MsSince(t_start);
    return outside;
  }
  const cv::Mat gray = ToGray(query);
  const Eigen::Vector3d up =
      options_.up_in_map.norm() > 0.5
          ? options_.up_in_map.normalized()
          : Eigen::Vector3d(-(prior_cam_from_map.linear().transpose().col(1)));
  // The refinements keep the prior's tilt and height as far as the caller knows them.
  LocalizerOptions options = options_;
  options.pnp.prior = PnpPosePrior::Of(prior_cam_from_map, up, options_.prior_tilt_sigma_deg,
                                       options_.prior_height_sigma_m);
  const double focal_factor = FocalNormalization(options, camera);
  const QueryLevel coarse =
      PrepareLevel(*matcher_, camera, gray, options.hypothesis_scale, focal_factor);
  const QueryLevel fine =
      options.refine_scale == options.hypothesis_scale
          ? coarse
          : PrepareLevel(*matcher_, camera, gray, options.refine_scale, focal_factor);
  // The finishing stage's rounds: its own matcher, scale, round count and first window.
  LocalizerOptions finish_options = options;
  finish_options.max_iterations = options.finish_iterations;
  finish_options.refine_first_search_radius_px = options.finish_first_search_radius_px;
  if (options.finish_surface_spacing_m > 0.0)
    finish_options.render.surface_spacing_m = options.finish_surface_spacing_m;
  finish_options.keypoint_spacing = options.finish_keypoint_spacing;
  const QueryLevel finish =
      finisher_ ? PrepareLevel(*finisher_, camera, gray, options.finish_scale, focal_factor)
                : QueryLevel{};
  // The screening level of the starts along the view: prepared when they first run (most
  // queries never need it; a learned finisher's preparation is a network pass).
  std::optional<QueryLevel> finish_screen;
  const auto screen_level = [&]() -> const QueryLevel& {
    if (options.finish_forward_screen_scale == options.finish_scale) return finish;
    if (!finish_screen)
      finish_screen =
          PrepareLevel(*finisher_, camera, gray, options.finish_forward_screen_scale, focal_factor);
    return *finish_screen;
  };
  // Localizes the query in `map` (every round draws it), from the prior.
  const auto localize_in = [&](const MapSource& map) {
    LocalizationResult result;
    result.cam_from_map = prior_cam_from_map;
    // Judges a refinement of the first matcher: the finishing matcher's estimate from its pose when
    // there is a finishing stage and it verifies a pose, else (or when that estimate is rejected)
    // the first matcher's own.
    const auto judge = [&](const Refinement& refined, LocalizationResult* out) {
      std::string finish_failure;
      if (finisher_ && refined.last.pnp.success) {
        const auto t_finish = Clock::now();
        Refinement finished = Refine(finish_options, *finisher_, map, finish,
                                     refined.last.pnp.cam_from_map, &out->timings);
        finish_failure = finished.last.pnp.failure_reason;
        // Further starts along the estimate's weakly constrained viewing direction.
        const auto along_view = [&] {
          return RefineAlongView(finish_options, *finisher_, map, finish, screen_level(),
                                 refined.last.pnp.cam_from_map, up, &out->timings);
        };
        const bool finish_verified = finished.last.pnp.success;
        if (!finish_verified) {
          Refinement along = along_view();
          if (along.last.pnp.success) finished = std::move(along);
        }
        if (finished.last.pnp.success) {
          const VerdictOptions& verdict = finish_verdict(map.from_other_scans, IsSparse(map));
          Conclude(finish_options, verdict, *finisher_, map, finish, up, prior_cam_from_map,
                   finished, out);
          out->finish_start = finish_verified ? kFinishFromEstimate : kFinishAlongView;
          if (!out->success && finish_verified && options.finish_forward_when_rejected) {
            // A verified but rejected finish: often a competing optimum metres along the view.
            // The starts along the view, when their best has more support than the rejected
            // estimate, judged by the same verdict; the first estimate's failure stays otherwise.
            const Refinement along = along_view();
            if (along.last.pnp.success && Score(along.last) > Score(finished.last) &&
                ComputePoseError(along.last.pnp.cam_from_map, finished.last.pnp.cam_from_map)
                        .center_m > options.converged_translation_m) {
              LocalizationResult other;
              other.timings = out->timings;
              other.hypothesis = out->hypothesis;
              Conclude(finish_options, verdict, *finisher_, map, finish, up, prior_cam_from_map,
                       along, &other);
              other.finish_start = kFinishAlongViewAfterRejection;
              out->timings = other.timings;
              if (other.success) *out = std::move(other);
            }
          }
          out->timings.finish_ms += MsSince(t_finish);
          out->iterations += refined.iterations;
          out->final_matcher = finish_type_;
          if (out->success || !options.judge_first_when_finish_fails) return;
          LocalizationResult own;
          own.timings = out->timings;
          own.hypothesis = out->hypothesis;
          Conclude(options, verdict_, *matcher_, map, fine, up, prior_cam_from_map, refined, &own);
          out->timings = own.timings;
          if (own.success) {
            own.final_matcher = options.matcher.type;
            *out = std::move(own);
          } else {
            out->failure_reason +=
                " (" + options.matcher.type + "'s own estimate: " + own.failure_reason + ")";
          }
          return;
        }
        out->timings.finish_ms += MsSince(t_finish);
      }
      // The finish verified no pose: the first matcher's estimate is reported as the last estimate,
      // and judged only when the options say so.
      const bool judged =
          !finisher_ || !refined.last.pnp.success || options.judge_first_when_finish_fails;
      VerdictOptions verdict = verdict_;
      if (!judged) verdict.verify = false;  // no reproduction rounds for a verdict not given
      Conclude(options, verdict, *matcher_, map, fine, up, prior_cam_from_map, refined, out);
      out->final_matcher = options.matcher.type;
      if (!judged) {
        out->success = false;
        out->failure_reason =
            "the finishing matcher (" + finish_type_ + ") verified no pose: " + finish_failure;
      }
    };

    // 1. Hypotheses: one cheap round each, ranked by geometric verification.
    std::string hypothesis_failure;
    const std::vector<Round> ranked =
        RankHypotheses(options, *matcher_, map, coarse, prior_cam_from_map, up, &result.timings,
                       &hypothesis_failure);
    const bool retry = !options.retry_forward_offsets_m.empty() && options.retry_hypotheses > 0;
    if (ranked.empty()) {
      result.failure_reason =
          "no hypothesis verified: " +
          (hypothesis_failure.empty() ? std::string("no matches") : hypothesis_failure);
      if (!retry) {
        result.map_scans = map.num_scans;
        result.drawn_scans = map.drawn_scans;
        result.timings.total_ms = MsSince(t_start);
        return result;
      }
    }
    // Refines the best `count` of the candidates (best first) until one passes the verdict, which
    // is then the result.
    const auto refine_candidates = [&](std::vector<Round> candidates, int count) {
      std::stable_sort(candidates.begin(), candidates.end(),
                       [](const Round& a, const Round& b) { return Score(a) > Score(b); });
      for (std::size_t k = 0;
           !result.success && k < candidates.size() && static_cast<int>(k) < count; ++k) {
        Refinement r =
            Refine(options, *matcher_, map, fine, candidates[k].pnp.cam_from_map, &result.timings);
        if (!r.last.pnp.success) continue;
        LocalizationResult candidate;
        candidate.timings = result.timings;
        candidate.hypothesis = candidates[k].hypothesis;
        judge(r, &candidate);
        result.timings = candidate.timings;
        if (candidate.success) result = std::move(candidate);
      }
    };
    const int primary_count =
        static_cast<int>(options.yaw_offsets_deg.size() * options.lateral_offsets_m.size() *
                         options.forward_offsets_m.size() * TiltOffsets(options).size());
    const int retry_first_index =
        primary_count + static_cast<int>(options.yaw_offsets_deg.size() *
                                         options.fallback_lateral_offsets_m.size());
    if (!ranked.empty()) {
      // 2. Refine the best (and close runners-up) at full resolution; keep the best final round.
      Refinement best;
      double best_score = -1.0;
      std::size_t next = 0;  // the first hypothesis not refined yet
      for (std::size_t k = 0;
           k < ranked.size() && static_cast<int>(k) < options.max_refined_hypotheses; ++k) {
        if (k > 0 && Score(ranked[k]) < options.refine_score_ratio * Score(ranked[0])) break;
        next = k + 1;
        Refinement r =
            Refine(options, *matcher_, map, fine, ranked[k].pnp.cam_from_map, &result.timings);
        const double score = Score(r.last);
        if (score > best_score || k == 0) {
          best_score = score;
          best = std::move(r);
          result.hypothesis = ranked[k].hypothesis;
        }
      }
      judge(best, &result);
      // 3. Fallback, when the winner's pose has support (enough inliers) but is rejected: the
      //    signature of a competing optimum near the right one (a poor inlier ratio, no
      //    reproduction). Candidates are the primary hypotheses not refined yet plus, ranked the
      //    same way, the prior shifted sideways by each fallback offset with each yaw offset; the
      //    best fallback_hypotheses of them are refined and the first pose that passes the same
      //    verdict and reproduction check is reported. Poses without support skip this (more
      //    hypotheses rarely help a matcher that finds no structure, and it would only cost time).
      if (!result.success && result.num_inliers >= verdict_.min_inliers &&
          options.fallback_hypotheses > 0) {
        std::vector<Round> candidates(ranked.begin() + next, ranked.end());
        LocalizerOptions lateral = options;
        lateral.lateral_offsets_m = options.fallback_lateral_offsets_m;
        lateral.forward_offsets_m = {0.0};
        lateral.tilt_offsets_deg.clear();  // the tilts, where unknown, were tried around the prior
        std::string ignored;
        for (Round& r : RankHypotheses(lateral, *matcher_, map, coarse, prior_cam_from_map, up,
                                       &result.timings, &ignored)) {
          r.hypothesis += primary_count;
          candidates.push_back(std::move(r));
        }
        refine_candidates(std::move(candidates), options.fallback_hypotheses);
      }
    }
    // 4. Starts along the view, when no pose passed yet: the prior shifted along its viewing
    //    direction by each retry offset (with each yaw and lateral offset and tilt), ranked, the
    //    best retry_hypotheses refined and judged by the same verdict. A render metres from the
    //    camera along the view shows the near structure at another scale, and its matches then
    //    pull the estimate along the view; successes of the first hypotheses pay nothing for it.
    if (!result.success && retry) {
      LocalizerOptions along = options;
      along.forward_offsets_m = options.retry_forward_offsets_m;
      along.tilt_offsets_deg.clear();  // the tilts, where unknown, were tried around the prior
      std::string ignored;
      std::vector<Round> candidates = RankHypotheses(
          along, *matcher_, map, coarse, prior_cam_from_map, up, &result.timings, &ignored);
      for (Round& r : candidates) r.hypothesis += retry_first_index;
      refine_candidates(std::move(candidates), options.retry_hypotheses);
    }
    result.map_scans = map.num_scans;
    result.drawn_scans = map.drawn_scans;
    result.timings.total_ms = MsSince(t_start);
    return result;
  };
  // Every round draws the same part of the map: the scans that agree with the nearest one, or
  // the nearest ones, where the map keeps them (DrawnPart).
  const MapSource drawn =
      DrawnPart(whole_map, prior_cam_from_map, options_.map_scans, options_.max_scan_offset_m);
  LocalizationResult result = localize_in(drawn);
  const int retry_scans = options_.retry_map_scans;
  if (result.success || retry_scans <= 0 || !whole_map.nearest_scans ||
      (drawn.num_scans > 0 && drawn.num_scans <= retry_scans))
    return result;
  // Nothing accepted from that part: once more from the retry_scans scans nearest the prior.
  const MapSource nearest = whole_map.nearest_scans(prior_cam_from_map, retry_scans);
  LocalizationResult again = localize_in(nearest);  // its total_ms counts from t_start
  again.retried_map_scans = true;
  const StageTimings& first = result.timings;
  again.timings.render_ms += first.render_ms;
  again.timings.match_ms += first.match_ms;
  again.timings.pnp_ms += first.pnp_ms;
  again.timings.finish_ms += first.finish_ms;
  if (again.success) return again;
  // Both failed: the first part's result, with the retry's reason.
  result.retried_map_scans = true;
  result.timings = again.timings;
  result.failure_reason +=
      "; from the " + std::to_string(nearest.num_scans) + " nearest scans: " + again.failure_reason;
  return result;
}

}  // namespace camreloc
