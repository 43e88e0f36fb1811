#include "localize/calib/calibration.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <numeric>
#include <stdexcept>

#include "localize/pose_metrics.h"
#include "localize/statistics.h"

namespace camreloc {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

void Require(bool ok, const std::string& field, const std::string& problem) {
  if (!ok) throw std::invalid_argument("CalibrationOptions." + field + ": " + problem);
}

std::string Num(double v, int precision = 3) {
  char buf[48];
  std::snprintf(buf, sizeof(buf), "%.*f", precision, v);
  return buf;
}

double LargestEigenvalue(const Eigen::Matrix3d& m) {
  return Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(m).eigenvalues().maxCoeff();
}

// Size of a transform: rotation angle (deg) and translation length (m).
void Size(const Eigen::Isometry3d& t, double* deg, double* m) {
  *deg = Eigen::AngleAxisd(t.linear()).angle() * kRadToDeg;
  *m = t.translation().norm();
}

// The left twist [translation, rotation] of a small transform (first order).
Eigen::Matrix<double, 6, 1> Twist(const Eigen::Isometry3d& t) {
  const Eigen::AngleAxisd aa(t.linear());
  Eigen::Matrix<double, 6, 1> x;
  x << t.translation(), aa.axis() * aa.angle();
  return x;
}

// The pooled correspondences: each frame's points mapped by its initial guess (so one pose, the
// correction, explains all), its pixels undistorted and re-imaged by one virtual pinhole camera.
struct Pool {
  Camera camera;  // virtual pinhole
  std::vector<Eigen::Vector2d> uv;
  std::vector<Eigen::Vector3d> p;
  std::vector<int> frame;  // index into the frames
  double threshold_px = 0.0;
};

Pool MakePool(const std::vector<FrameCalibration>& frames) {
  Pool pool;
  const Camera* first = nullptr;
  for (std::size_t k = 0; k < frames.size(); ++k) {
    if (!frames[k].used) continue;
    const Camera& c = frames[k].camera;
    if (!first) {
      first = &c;
      const double f = 0.5 * (c.fx + c.fy);
      pool.camera = Camera::Pinhole(c.width, c.height, f, f, c.cx, c.cy);
    }
    const Camera& v = pool.camera;
    pool.threshold_px =
        std::max(pool.threshold_px, frames[k].inlier_threshold_px * v.fx / (0.5 * (c.fx + c.fy)));
    for (std::size_t i = 0; i < frames[k].uv.size(); ++i) {
      const Eigen::Vector2d xy = c.Undistort(frames[k].uv[i]);
      pool.uv.emplace_back(v.fx * xy.x() + v.cx, v.fy * xy.y() + v.cy);
      pool.p.push_back(frames[k].cam_from_lidar_init * frames[k].p_in_lidar[i]);
      pool.frame.push_back(static_cast<int>(k));
    }
  }
  return pool;
}

std::vector<double> Residuals(const Pool& pool, const std::vector<char>& mask,
                              const Eigen::Isometry3d& pose) {
  std::vector<double> r;
  for (std::size_t i = 0; i < pool.uv.size(); ++i) {
    if (!mask[i]) continue;
    Eigen::Vector2d uv;
    if (pool.camera.Project(pose * pool.p[i], &uv)) r.push_back((uv - pool.uv[i]).norm());
  }
  return r;
}

// The correction refitted with its rotation held at the initial guess: [I | t] (only the camera
// centre moves). Gauss-Newton on the inliers' reprojection residuals, numeric Jacobian, from
// `start`'s translation.
Eigen::Isometry3d RefitTranslation(const Pool& pool, const std::vector<char>& mask,
                                   const Eigen::Isometry3d& start) {
  auto pose_of = [](const Eigen::Vector3d& t) {
    Eigen::Isometry3d c = Eigen::Isometry3d::Identity();
    c.translation() = t;
    return c;
  };
  auto residuals = [&](const Eigen::Vector3d& t) {
    const Eigen::Isometry3d c = pose_of(t);
    Eigen::VectorXd r(2 * static_cast<Eigen::Index>(pool.uv.size()));
    Eigen::Index n = 0;
    for (std::size_t i = 0; i < pool.uv.size(); ++i) {
      if (!mask[i]) continue;
      Eigen::Vector2d uv;
      if (!pool.camera.Project(c * pool.p[i], &uv)) uv = pool.uv[i] + Eigen::Vector2d(1e3, 1e3);
      r.segment<2>(n) = uv - pool.uv[i];
      n += 2;
    }
    return Eigen::VectorXd(r.head(n));
  };
  Eigen::Vector3d t = start.translation();
  for (int it = 0; it < 15; ++it) {
    const Eigen::VectorXd r0 = residuals(t);
    if (r0.size() < 6) break;
    Eigen::MatrixXd J(r0.size(), 3);
    constexpr double h = 1e-4;
    for (int k = 0; k < 3; ++k) {
      Eigen::Vector3d d = Eigen::Vector3d::Zero();
      d[k] = h;
      J.col(k) = (residuals(t + d) - residuals(t - d)) / (2.0 * h);
    }
    const Eigen::Vector3d step = (J.transpose() * J).ldlt().solve(-J.transpose() * r0);
    if (!step.allFinite()) break;
    t += step;
    if (step.norm() < 1e-6) break;
  }
  return pose_of(t);
}

// The floored 1-sigma bound of a joint estimate over `frames` frames. One frame's error (floor f)
// is a part every frame of the rig shares (rig floor b, kept) and an independent part, which
// averages out: sqrt(b^2 + (f^2 - b^2) / frames).
double FloorSigma(double per_frame_floor, double rig_floor, int frames) {
  const double b2 = std::min(rig_floor * rig_floor, per_frame_floor * per_frame_floor);
  return std::sqrt(b2 + (per_frame_floor * per_frame_floor - b2) / std::max(1, frames));
}

// The floors of the verdict's 1-sigma bounds for a joint estimate over `frames` frames.
struct SigmaFloors {
  double deg = 0.0, m = 0.0;
};
SigmaFloors FloorsFor(const CalibrationOptions& options, int frames) {
  return {FloorSigma(options.sigma_floor_deg, options.sigma_rig_floor_deg, frames),
          FloorSigma(options.sigma_floor_m, options.sigma_rig_floor_m, frames)};
}

// Robust outlier limit: max(floor, factor * 1.4826 * MAD) over the values.
double OutlierLimit(const std::vector<double>& values, double floor, double factor) {
  const double med = Median(values);
  std::vector<double> dev;
  for (double v : values) dev.push_back(std::abs(v - med));
  const double mad = Median(dev);
  return std::max(floor, med + factor * 1.4826 * mad);
}

// The used frames' mean edge score (the middle blur scale) at the correction and at the guesses
// (identity correction); left NaN when no used frame has usable edges.
void ScoreEdges(const EdgeAlignmentOptions& options, const std::vector<FrameCalibration>& frames,
                const Eigen::Isometry3d& correction, CalibrationResult* out) {
  const int scale = CompareScale(options);
  double at_estimate = 0.0, at_guess = 0.0;
  int scored = 0;
  for (const FrameCalibration& f : frames) {
    if (!f.used || !f.edges || !f.edges->usable) continue;
    at_estimate += EdgeScore(*f.edges, scale, correction * f.cam_from_lidar_init);
    at_guess += EdgeScore(*f.edges, scale, f.cam_from_lidar_init);
    ++scored;
  }
  if (scored == 0) return;
  out->edge_score_estimate = at_estimate / scored;
  out->edge_score_guess = at_guess / scored;
}

std::string FailureSummary(const std::vector<FrameCalibration>& frames) {
  std::string text;
  int listed = 0;
  for (const FrameCalibration& f : frames) {
    if (f.result.success) continue;
    if (listed++ == 3) {
      text += "; ...";
      break;
    }
    text += (text.empty() ? "" : "; ") + f.id + ": " + f.result.failure_reason;
  }
  return text;
}

}  // namespace

std::string ToString(CalibrationVerdict verdict) {
  switch (verdict) {
    case CalibrationVerdict::kImproved:
      return "improved";
    case CalibrationVerdict::kUnchanged:
      return "unchanged";
    case CalibrationVerdict::kUnreliable:
      return "unreliable";
  }
  return "unreliable";
}

LocalizerOptions DefaultLocalizerOptions() {
  LocalizerOptions o;
  o.refine_scale = 1.0;
  o.max_iterations = 5;
  return o;
}

void CalibrationOptions::Check() const {
  localizer.Check();
  joint_pnp.Check();
  edges.Check();
  Require(min_joint_inliers >= 6, "min_joint_inliers", "must be >= 6");
  for (const auto& [v, name] : {std::pair{outlier_rotation_deg, "outlier_rotation_deg"},
                                {outlier_translation_m, "outlier_translation_m"},
                                {outlier_mad_factor, "outlier_mad_factor"},
                                {sigma_floor_deg, "sigma_floor_deg"},
                                {sigma_floor_m, "sigma_floor_m"},
                                {sigma_rig_floor_deg, "sigma_rig_floor_deg"},
                                {sigma_rig_floor_m, "sigma_rig_floor_m"},
                                {max_sigma_rotation_deg, "max_sigma_rotation_deg"},
                                {max_sigma_translation_m, "max_sigma_translation_m"},
                                {unchanged_sigmas, "unchanged_sigmas"},
                                {hold_rotation_sigmas, "hold_rotation_sigmas"},
                                {check_rotation_deg, "check_rotation_deg"},
                                {check_translation_m, "check_translation_m"}})
    Require(std::isfinite(v) && v >= 0.0, name, "must be finite and >= 0");
  Require(max_outlier_rounds >= 0, "max_outlier_rounds", "must be >= 0");
}

FrameCalibration CalibrateFrame(const CalibrationOptions& options, const CalibrationFrame& frame) {
  if (!frame.scan || frame.scan->empty())
    throw std::invalid_argument("frame '" + frame.id + "': the scan has no points");
  if (!frame.cam_from_lidar_init.matrix().allFinite())
    throw std::invalid_argument("frame '" + frame.id + "': the initial extrinsic is not finite");
  LocalizerOptions lo = options.localizer;
  if (lo.up_in_map.isZero()) lo.up_in_map = Eigen::Vector3d::UnitZ();
  const Localizer localizer(lo);
  FrameCalibration f;
  f.id = frame.id;
  f.camera = frame.camera;
  f.cam_from_lidar_init = frame.cam_from_lidar_init;
  try {
    f.result = localizer.Localize(MapSourceFromClouds({frame.scan}), frame.camera, frame.image,
                                  frame.cam_from_lidar_init);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument("frame '" + frame.id + "': " + e.what());
  }
  const LocalizationResult& r = f.result;
  if (r.success && r.match_points_in_map.size() == r.matches.size()) {
    for (std::size_t i = 0; i < r.matches.size(); ++i) {
      if (!r.inlier_mask[i]) continue;
      f.uv.push_back(r.matches[i].query_px / r.match_scale);
      f.p_in_lidar.push_back(r.match_points_in_map[i]);
    }
    f.inlier_threshold_px = r.inlier_threshold_px / r.match_scale;
  }
  if ((options.edges.enabled || options.edges.compare) && r.success) {
    // Without the alignment only the comparison's map is read: build that one alone.
    const std::vector<int> scales =
        options.edges.enabled ? std::vector<int>{} : std::vector<int>{CompareScale(options.edges)};
    f.edges = std::make_shared<const EdgeTarget>(MakeEdgeTarget(
        options.edges, frame.camera, frame.image, *frame.scan, r.cam_from_map, frame.id, scales));
    if (options.edges.enabled && options.edges.min_frames <= 1) {
      f.edge_alignment = AlignEdges(options.edges, {f.edges}, {frame.cam_from_lidar_init},
                                    r.cam_from_map * frame.cam_from_lidar_init.inverse());
      if (f.edge_alignment.applied)
        f.result.cam_from_map = f.edge_alignment.correction * frame.cam_from_lidar_init;
    }
    f.result.timings.total_ms += f.edge_alignment.time_ms;
  }
  return f;
}

CalibrationResult CombineFrames(const CalibrationOptions& options,
                                std::vector<FrameCalibration> frames) {
  options.Check();
  if (frames.empty()) throw std::invalid_argument("Calibrate: no frames");
  const auto t0 = std::chrono::steady_clock::now();
  CalibrationResult out;
  for (const FrameCalibration& f : frames) out.total_ms += f.result.timings.total_ms;
  for (FrameCalibration& f : frames) {
    f.used = f.result.success && !f.uv.empty();
    f.outlier = false;
  }
  auto finish = [&](CalibrationVerdict verdict, const std::string& reason) {
    out.verdict = verdict;
    out.reason = reason;
    out.frames_used = 0;
    out.frames_rejected = 0;
    for (const FrameCalibration& f : frames) {
      out.frames_used += f.used;
      out.frames_rejected += f.outlier;
    }
    out.frames = std::move(frames);
    out.total_ms +=
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    return out;
  };
  int verified = 0;
  for (const FrameCalibration& f : frames) verified += f.used;
  if (verified == 0)
    return finish(CalibrationVerdict::kUnreliable,
                  "no frame verified a pose (" + FailureSummary(frames) + ")");
  PnpResult joint;
  Pool pool;
  for (int round = 0;; ++round) {
    pool = MakePool(frames);
    PnpOptions po = options.joint_pnp;
    po.ransac_reproj_error_px = std::max(pool.threshold_px, 1.0);
    po.min_inliers = options.min_joint_inliers;
    out.num_correspondences = static_cast<int>(pool.uv.size());
    if (verified > 1 && static_cast<int>(pool.uv.size()) < options.min_joint_inliers)
      return finish(CalibrationVerdict::kUnreliable,
                    "too few verified correspondences (" + std::to_string(pool.uv.size()) + " < " +
                        std::to_string(options.min_joint_inliers) + ")");
    if (verified == 1 && round == 0) {
      // One verified frame: its own (already verified) estimate, re-expressed as the correction.
      const FrameCalibration& f = *std::find_if(frames.begin(), frames.end(),
                                                [](const FrameCalibration& x) { return x.used; });
      joint.success = true;
      joint.cam_from_map = f.result.cam_from_map * f.cam_from_lidar_init.inverse();
      joint.covariance = f.result.covariance;
      joint.num_inliers = static_cast<int>(pool.uv.size());
      joint.inlier_mask.assign(pool.uv.size(), 1);
    } else {
      joint = EstimatePose(po, pool.camera, pool.uv, pool.p);
    }
    if (!joint.success)
      return finish(CalibrationVerdict::kUnreliable,
                    "the joint estimate failed: " + joint.failure_reason);
    // Consistency of each used frame with the joint estimate.
    std::vector<double> deg, m;
    for (FrameCalibration& f : frames) {
      if (!f.used) continue;
      const PoseError e =
          ComputePoseError(f.result.cam_from_map, joint.cam_from_map * f.cam_from_lidar_init);
      f.to_joint_deg = e.rotation_deg;
      f.to_joint_m = e.center_m;
      deg.push_back(e.rotation_deg);
      m.push_back(e.center_m);
    }
    if (deg.size() < 3 || round == options.max_outlier_rounds) break;
    const double limit_deg =
        OutlierLimit(deg, options.outlier_rotation_deg, options.outlier_mad_factor);
    const double limit_m =
        OutlierLimit(m, options.outlier_translation_m, options.outlier_mad_factor);
    bool rejected = false;
    for (FrameCalibration& f : frames) {
      if (f.used && (f.to_joint_deg > limit_deg || f.to_joint_m > limit_m)) {
        f.used = false;
        f.outlier = true;
        rejected = true;
      }
    }
    if (!rejected) break;
  }
  int used = 0;  // the frames the joint estimate rests on (fixed from here on)
  for (const FrameCalibration& f : frames) used += f.used;
  if (verified == 1) {
    const FrameCalibration& f = *std::find_if(frames.begin(), frames.end(),
                                              [](const FrameCalibration& x) { return x.used; });
    out.edge_alignment = f.edge_alignment;  // its own (min_frames 1), else not tried
  } else if (options.edges.enabled && used < options.edges.min_frames) {
    out.edge_alignment.reason = std::to_string(used) + " frames used, edge alignment asks " +
                                std::to_string(options.edges.min_frames);
  } else if (options.edges.enabled) {
    std::vector<EdgeTargetPtr> targets;
    std::vector<Eigen::Isometry3d> inits;
    for (const FrameCalibration& f : frames) {
      if (!f.used) continue;
      targets.push_back(f.edges);
      inits.push_back(f.cam_from_lidar_init);
    }
    out.edge_alignment = AlignEdges(options.edges, targets, inits, joint.cam_from_map);
    joint.cam_from_map = out.edge_alignment.correction;
  }
  ScoreEdges(options.edges, frames, joint.cam_from_map, &out);
  out.has_estimate = true;
  out.correction = joint.cam_from_map;
  const FrameCalibration& first = frames.front();
  out.cam_from_lidar = out.correction * first.cam_from_lidar_init;
  Size(out.correction, &out.correction_deg, &out.correction_m);
  out.covariance = joint.covariance;
  for (int a = 0; a < 3; ++a) {
    out.sigma_translation_m[a] = std::sqrt(std::max(0.0, joint.covariance(a, a)));
    out.sigma_rotation_deg[a] =
        std::sqrt(std::max(0.0, joint.covariance(3 + a, 3 + a))) * kRadToDeg;
  }
  out.sigma_translation_max_m =
      std::sqrt(std::max(0.0, LargestEigenvalue(joint.covariance.topLeftCorner<3, 3>())));
  out.sigma_rotation_max_deg =
      std::sqrt(std::max(0.0, LargestEigenvalue(joint.covariance.bottomRightCorner<3, 3>()))) *
      kRadToDeg;
  out.num_inliers = joint.num_inliers;
  const std::vector<double> at_estimate = Residuals(pool, joint.inlier_mask, joint.cam_from_map);
  const std::vector<double> at_init =
      Residuals(pool, joint.inlier_mask, Eigen::Isometry3d::Identity());
  out.rms_px = Rms(at_estimate);
  out.median_px = Median(at_estimate);
  out.rms_init_px = Rms(at_init);
  out.median_init_px = Median(at_init);
  if (verified > 1 && out.num_inliers < options.min_joint_inliers)
    return finish(CalibrationVerdict::kUnreliable,
                  "too few joint inliers (" + std::to_string(out.num_inliers) + ")");
  if (out.sigma_rotation_max_deg > options.max_sigma_rotation_deg ||
      out.sigma_translation_max_m > options.max_sigma_translation_m)
    return finish(CalibrationVerdict::kUnreliable, "the estimate is too uncertain (1 sigma " +
                                                       Num(out.sigma_rotation_max_deg) + " deg, " +
                                                       Num(out.sigma_translation_max_m) + " m)");
  const SigmaFloors floors = FloorsFor(options, used);
  const double sr = std::max(out.sigma_rotation_max_deg, floors.deg);
  const double st = std::max(out.sigma_translation_max_m, floors.m);
  const std::string bounds = Num(options.unchanged_sigmas, 1) + " sigma (" +
                             Num(options.unchanged_sigmas * sr) + " deg, " +
                             Num(options.unchanged_sigmas * st) + " m)";
  const bool rotation_significant = out.correction_deg > options.unchanged_sigmas * sr;
  const bool translation_significant = out.correction_m > options.unchanged_sigmas * st;
  if ((rotation_significant || translation_significant) && options.edges.compare &&
      !out.edge_alignment.applied && std::isfinite(out.edge_score_guess) &&
      out.edge_score_guess >= out.edge_score_estimate)
    return finish(CalibrationVerdict::kUnreliable,
                  "the matches move the guess by " + Num(out.correction_deg) + " deg, " +
                      Num(out.correction_m) + " m, but the image edges agree with the guess at " +
                      "least as well (edge score " + Num(out.edge_score_guess, 4) +
                      " at the guess, " + Num(out.edge_score_estimate, 4) +
                      " at the estimate): the two disagree");
  if (!rotation_significant && !translation_significant)
    return finish(CalibrationVerdict::kUnchanged,
                  "the initial guess lies within " + bounds + " of the estimate (correction " +
                      Num(out.correction_deg) + " deg, " + Num(out.correction_m) + " m)");
  std::string held;
  if (translation_significant && out.correction_deg <= options.hold_rotation_sigmas * sr &&
      options.hold_insignificant_rotation && !out.edge_alignment.applied) {
    // Only the translation is beyond its bound and the rotation part is within the noise: applying
    // it made estimates worse than a good guess there (measured on real KITTI frames: a guess
    // 0.55 deg / 1 m off became 0.6-1.1 deg / 0.16 m). Hold the rotation at the guess, refit the
    // translation.
    held = "; its rotation (" + Num(out.correction_deg) + " deg) lies within " +
           Num(options.hold_rotation_sigmas, 1) + " sigma (" +
           Num(options.hold_rotation_sigmas * sr) + " deg) and is kept from the guess";
    out.correction = RefitTranslation(pool, joint.inlier_mask, joint.cam_from_map);
    out.cam_from_lidar = out.correction * first.cam_from_lidar_init;
    Size(out.correction, &out.correction_deg, &out.correction_m);
    const std::vector<double> at_refit = Residuals(pool, joint.inlier_mask, out.correction);
    out.rms_px = Rms(at_refit);
    out.median_px = Median(at_refit);
  }
  return finish(CalibrationVerdict::kImproved,
                "the estimate differs from the initial guess by " + Num(out.correction_deg) +
                    " deg, " + Num(out.correction_m) + " m, beyond " + bounds + held);
}

namespace {

bool SameCamera(const CalibrationFrame& a, const CalibrationFrame& b) {
  const auto close = [](double x, double y) {
    return std::abs(x - y) <= 0.05 * std::max(std::abs(x), std::abs(y));
  };
  if (!close(a.camera.width, b.camera.width) || !close(a.camera.height, b.camera.height) ||
      !close(a.camera.fx, b.camera.fx) || !close(a.camera.fy, b.camera.fy))
    return false;
  const PoseError e = ComputePoseError(a.cam_from_lidar_init, b.cam_from_lidar_init);
  return e.rotation_deg <= 5.0 && e.center_m <= 0.25;
}

std::vector<std::string> IdComponents(const std::string& id) {
  std::vector<std::string> parts;
  std::size_t start = 0;
  for (std::size_t k = 0; k <= id.size(); ++k) {
    if (k == id.size() || id[k] == '/') {
      parts.push_back(id.substr(start, k - start));
      start = k + 1;
    }
  }
  parts.pop_back();  // the frame's own name
  return parts;
}

std::string GroupName(const std::vector<CalibrationFrame>& frames,
                      const std::vector<std::size_t>& members) {
  std::vector<std::string> shared = IdComponents(frames[members.front()].id);
  std::vector<char> keep(shared.size(), 1);
  for (std::size_t m : members) {
    const std::vector<std::string> parts = IdComponents(frames[m].id);
    for (std::size_t k = 0; k < shared.size(); ++k)
      if (k >= parts.size() || parts[k] != shared[k]) keep[k] = 0;
  }
  std::string name;
  for (std::size_t k = 0; k < shared.size(); ++k) {
    if (!keep[k] || shared[k].empty()) continue;
    name += (name.empty() ? "" : "/") + shared[k];
  }
  return name;
}

}  // namespace

std::vector<CameraGroup> GroupFramesByCamera(const std::vector<CalibrationFrame>& frames) {
  std::vector<CameraGroup> groups;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    auto it = std::find_if(groups.begin(), groups.end(), [&](const CameraGroup& g) {
      return SameCamera(frames[g.frames.front()], frames[i]);
    });
    if (it == groups.end()) {
      groups.push_back({});
      it = groups.end() - 1;
    }
    it->frames.push_back(i);
  }
  for (std::size_t k = 0; k < groups.size(); ++k) {
    std::string name = GroupName(frames, groups[k].frames);
    if (name.empty()) name = "camera_" + std::to_string(k + 1);
    const auto taken = [&](const std::string& n) {
      return std::any_of(groups.begin(), groups.begin() + k,
                         [&](const CameraGroup& g) { return g.name == n; });
    };
    if (taken(name)) {
      int suffix = 2;
      while (taken(name + "_" + std::to_string(suffix))) ++suffix;
      name += "_" + std::to_string(suffix);
    }
    groups[k].name = name;
  }
  return groups;
}

std::vector<FrameCalibration> CalibrateFrames(const CalibrationOptions& options,
                                              const std::vector<CalibrationFrame>& frames,
                                              const CalibrationProgress& progress) {
  options.Check();
  if (frames.empty()) throw std::invalid_argument("Calibrate: no frames");
  std::vector<FrameCalibration> per_frame;
  for (std::size_t k = 0; k < frames.size(); ++k) {
    per_frame.push_back(CalibrateFrame(options, frames[k]));
    if (progress) progress(k + 1, frames.size());
  }
  return per_frame;
}

CalibrationResult Calibrate(const CalibrationOptions& options,
                            const std::vector<CalibrationFrame>& frames,
                            const CalibrationProgress& progress) {
  return CombineFrames(options, CalibrateFrames(options, frames, progress));
}

DecalibrationCheck CheckDecalibration(const CalibrationOptions& options,
                                      const CalibrationResult& result) {
  DecalibrationCheck c;
  if (result.verdict == CalibrationVerdict::kUnreliable) {
    c.reason = "cannot tell: " + result.reason;
    return c;
  }
  c.decided = true;
  c.correction = result.correction;
  c.correction_deg = result.correction_deg;
  c.correction_m = result.correction_m;
  // Mahalanobis distance under the covariance with the floors added.
  Eigen::Matrix<double, 6, 6> cov = result.covariance;
  const SigmaFloors floors = FloorsFor(options, result.frames_used);
  const double floor_r = floors.deg / kRadToDeg;
  for (int a = 0; a < 3; ++a) {
    cov(a, a) += floors.m * floors.m;
    cov(3 + a, 3 + a) += floor_r * floor_r;
  }
  const Eigen::Matrix<double, 6, 1> x = Twist(result.correction);
  const double d2 = x.dot(cov.ldlt().solve(x));
  c.mahalanobis = std::sqrt(std::max(0.0, d2));
  // Chi-square CDF, 6 degrees of freedom: 1 - e^(-d2/2) (1 + d2/2 + d2^2/8).
  const double h = 0.5 * d2;
  c.confidence = std::clamp(1.0 - std::exp(-h) * (1.0 + h + 0.5 * h * h), 0.0, 1.0);
  const bool beyond_threshold =
      c.correction_deg > options.check_rotation_deg || c.correction_m > options.check_translation_m;
  const std::string size = Num(c.correction_deg) + " deg, " + Num(c.correction_m) + " m";
  const std::string limit =
      Num(options.check_rotation_deg) + " deg / " + Num(options.check_translation_m) + " m";
  // What the estimate resolves: the verdict's bounds (unchanged_sigmas of the floored sigmas).
  c.resolution_deg = options.unchanged_sigmas * std::max(result.sigma_rotation_max_deg, floors.deg);
  c.resolution_m = options.unchanged_sigmas * std::max(result.sigma_translation_max_m, floors.m);
  const std::string resolution = Num(c.resolution_deg) + " deg / " + Num(c.resolution_m) + " m";
  if (result.verdict == CalibrationVerdict::kImproved && beyond_threshold) {
    c.decalibrated = true;
    c.reason = "decalibrated: the correction (" + size + ") exceeds " + limit +
               " and the estimate's uncertainty (" + resolution + ")";
  } else if (c.resolution_deg > options.check_rotation_deg ||
             c.resolution_m > options.check_translation_m) {
    // No decalibration the estimate can see, but it cannot see one as small as the threshold.
    c.decided = false;
    c.reason = "cannot tell at the threshold " + limit + ": the estimate resolves " + resolution +
               " (" + Num(options.unchanged_sigmas, 1) + " sigma, " +
               std::to_string(result.frames_used) + " frames); the correction (" + size +
               ") is within that";
  } else if (result.verdict == CalibrationVerdict::kUnchanged) {
    c.reason = "calibrated: the correction (" + size + ") is within the estimate's uncertainty (" +
               resolution + ")";
  } else {
    c.reason = "calibrated: the correction (" + size + ") is below the threshold " + limit;
  }
  return c;
}

}  // namespace camreloc
