#include "localize/track/tracker.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "localize/eval/pose_perturbation.h"
#include "localize/statistics.h"

namespace camreloc {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

// `delta` scaled to `s` times its motion (rotation angle and translation), for the velocity model.
Eigen::Isometry3d Scaled(const Eigen::Isometry3d& delta, double s) {
  const Eigen::AngleAxisd aa(delta.linear());
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  out.linear() = Eigen::AngleAxisd(aa.angle() * s, aa.axis()).toRotationMatrix();
  out.translation() = delta.translation() * s;
  return out;
}

}  // namespace

LocalizerOptions TrackerOptions::TrackingDefaults() {
  LocalizerOptions o;
  o.yaw_offsets_deg = {0.0};
  o.lateral_offsets_m = {0.0};
  o.fallback_hypotheses = 0;
  o.first_search_radius_px = 32.0;
  o.max_iterations = 2;
  return o;
}

void TrackerOptions::Check() const {
  tracking.Check();
  relocalization.Check();
  if (!(max_velocity_gap_s > 0.0))
    throw std::invalid_argument("TrackerOptions.max_velocity_gap_s: must be > 0");
  for (double offset : relocalization_forward_offsets_m)
    if (!std::isfinite(offset))
      throw std::invalid_argument(
          "TrackerOptions.relocalization_forward_offsets_m: must be finite");
  for (double yaw : relocalization_yaw_turns_deg)
    if (!(std::abs(yaw) <= 180.0))
      throw std::invalid_argument(
          "TrackerOptions.relocalization_yaw_turns_deg: must be in [-180, 180]");
}

std::string ToString(TrackState state) {
  switch (state) {
    case TrackState::kInitialized:
      return "initialized";
    case TrackState::kTracked:
      return "tracked";
    case TrackState::kLost:
      return "lost";
    case TrackState::kRelocalized:
      return "relocalized";
  }
  return "lost";
}

Tracker::Tracker(const TrackerOptions& options, MapSource map)
    : options_((options.Check(), options)),
      map_(std::move(map)),
      tracking_(options.tracking),
      relocalization_(options.relocalization) {}

bool Tracker::KnowsVelocity() const {
  if (good_.size() < 2) return false;
  const double dt = good_.back().time_s - good_[good_.size() - 2].time_s;
  return dt > 0.0 && dt <= options_.max_velocity_gap_s;
}

Eigen::Isometry3d Tracker::Predict(double time_s) const {
  const Good& last = good_.back();
  if (!KnowsVelocity()) return last.map_from_cam.inverse();
  const Good& prev = good_[good_.size() - 2];
  const double dt = last.time_s - prev.time_s;
  // Constant velocity in the camera frame: the last step, scaled to the time since the last pose.
  const Eigen::Isometry3d step = prev.map_from_cam.inverse() * last.map_from_cam;
  const Eigen::Isometry3d predicted = last.map_from_cam * Scaled(step, (time_s - last.time_s) / dt);
  return predicted.inverse();
}

TrackFrame Tracker::Step(const TrackInput& input, const Eigen::Isometry3d& first_prior) {
  if (started_ && !(input.time_s > last_time_s_))
    throw std::invalid_argument("Tracker: frame '" + input.id + "': time " +
                                std::to_string(input.time_s) + " s does not increase");
  TrackFrame f;
  f.id = input.id;
  f.time_s = input.time_s;
  f.cam_from_map_gt = input.cam_from_map_gt;
  const bool first = !started_;
  f.relocalization = first || lost_ || good_.empty();
  f.prior = good_.empty() ? first_prior : Predict(input.time_s);
  const Localizer& localizer = f.relocalization ? relocalization_ : tracking_;
  f.result = localizer.Localize(map_, input.camera, input.image, f.prior);
  if (!f.result.success && !f.relocalization) {
    // The narrow search failed (an abrupt turn, a bump): the wide search on the same frame
    // before the frame counts as lost.
    f.relocalization = true;
    f.result = relocalization_.Localize(map_, input.camera, input.image, f.prior);
  }
  const Eigen::Vector3d up = options_.relocalization.up_in_map.norm() > 0.5
                                 ? options_.relocalization.up_in_map.normalized()
                                 : Eigen::Vector3d(-f.prior.linear().row(1).transpose());
  // Still nothing and no velocity to predict with: the wide search again from the prediction
  // moved along the view (the camera has moved on since the last good pose).
  if (!first && !good_.empty() && !KnowsVelocity()) {
    for (std::size_t k = 0;
         !f.result.success && k < options_.relocalization_forward_offsets_m.size(); ++k) {
      const Eigen::Isometry3d moved = MovedOnGround(f.prior.inverse(), up, GroundAxis::kAlongView,
                                                    options_.relocalization_forward_offsets_m[k])
                                          .inverse();
      LocalizationResult r = relocalization_.Localize(map_, input.camera, input.image, moved);
      if (r.success) f.result = std::move(r);
    }
  }
  // Still nothing: the wide search again from the prediction turned about the up axis (the
  // motion model misses turns that began after the last good pose).
  for (std::size_t k = 0; !f.result.success && k < options_.relocalization_yaw_turns_deg.size();
       ++k) {
    const Eigen::Isometry3d turned =
        OffsetPrior(f.prior, options_.relocalization_yaw_turns_deg[k], 0.0, up);
    LocalizationResult r = relocalization_.Localize(map_, input.camera, input.image, turned);
    if (r.success) f.result = std::move(r);
  }
  started_ = true;
  last_time_s_ = input.time_s;
  if (!f.result.success) {
    f.state = TrackState::kLost;
    lost_ = true;
    return f;
  }
  f.state = first ? TrackState::kInitialized
                  : (f.relocalization ? TrackState::kRelocalized : TrackState::kTracked);
  lost_ = false;
  good_.push_back({input.time_s, f.result.cam_from_map.inverse()});
  if (good_.size() > 2) good_.erase(good_.begin());
  if (f.cam_from_map_gt) f.error = ComputePoseError(f.result.cam_from_map, *f.cam_from_map_gt);
  return f;
}

std::vector<TrackFrame> RunTracking(const TrackerOptions& options, const MapSource& map,
                                    const std::vector<TrackInput>& inputs,
                                    const Eigen::Isometry3d& first_prior,
                                    const TrackProgress& progress) {
  if (inputs.empty()) throw std::invalid_argument("RunTracking: no frames");
  Tracker tracker(options, map);
  std::vector<TrackFrame> out;
  for (std::size_t k = 0; k < inputs.size(); ++k) {
    out.push_back(tracker.Step(inputs[k], first_prior));
    if (progress) progress(k + 1, inputs.size());
  }
  return out;
}

TrackSummary SummarizeTrack(const std::vector<TrackFrame>& frames) {
  TrackSummary s;
  s.frames = static_cast<int>(frames.size());
  std::vector<double> ate, rot, rpe_t, rpe_r, tracking_ms, reloc_ms;
  const TrackFrame* previous = nullptr;  // the last non-lost frame with ground truth
  for (const TrackFrame& f : frames) {
    s.lost += f.state == TrackState::kLost;
    s.relocalized += f.state == TrackState::kRelocalized;
    (f.relocalization ? reloc_ms : tracking_ms).push_back(f.result.timings.total_ms);
    if (f.state == TrackState::kLost) {
      previous = nullptr;  // RPE only between consecutive tracked frames
      continue;
    }
    if (!f.error) continue;
    ate.push_back(f.error->center_m);
    rot.push_back(f.error->rotation_deg);
    if (previous) {
      const Eigen::Isometry3d gt = *previous->cam_from_map_gt * f.cam_from_map_gt->inverse();
      const Eigen::Isometry3d est = previous->result.cam_from_map * f.result.cam_from_map.inverse();
      const Eigen::Isometry3d e = gt.inverse() * est;
      rpe_t.push_back(e.translation().norm());
      rpe_r.push_back(Eigen::AngleAxisd(e.linear()).angle() * kRadToDeg);
    }
    previous = &f;
  }
  s.fraction_tracked = s.frames > 0 ? static_cast<double>(s.frames - s.lost) / s.frames : 0.0;
  s.ate_rmse_m = Rms(ate);
  s.ate_max_m = ate.empty() ? NAN : *std::max_element(ate.begin(), ate.end());
  s.rotation_rmse_deg = Rms(rot);
  s.rpe_translation_rmse_m = Rms(rpe_t);
  s.rpe_rotation_rmse_deg = Rms(rpe_r);
  s.tracking_ms_median = tracking_ms.empty() ? 0.0 : Median(tracking_ms);
  s.relocalization_ms_median = reloc_ms.empty() ? 0.0 : Median(reloc_ms);
  return s;
}

std::string TumTrajectory(const std::vector<TrackFrame>& frames) {
  std::string text = "# timestamp tx ty tz qx qy qz qw (map_from_cam; lost frames omitted)\n";
  char line[256];
  for (const TrackFrame& f : frames) {
    if (f.state == TrackState::kLost) continue;
    const Eigen::Isometry3d map_from_cam = f.result.cam_from_map.inverse();
    const Eigen::Quaterniond q(map_from_cam.linear());
    const Eigen::Vector3d t = map_from_cam.translation();
    std::snprintf(line, sizeof(line), "%.6f %.9f %.9f %.9f %.9f %.9f %.9f %.9f\n", f.time_s, t.x(),
                  t.y(), t.z(), q.x(), q.y(), q.z(), q.w());
    text += line;
  }
  return text;
}

cv::Mat DrawTrajectory(const std::vector<TrackFrame>& frames, const Eigen::Vector3d& up_in_map,
                       int size_px) {
  // Plane axes normal to up.
  const Eigen::Vector3d up =
      up_in_map.norm() > 0 ? up_in_map.normalized() : Eigen::Vector3d::UnitZ();
  Eigen::Vector3d a = up.unitOrthogonal(), b = up.cross(a);
  if (std::abs(up.z()) > 0.9) {  // z up: keep map x to the right, y up in the picture
    a = (Eigen::Vector3d::UnitX() - up.x() * up).normalized();
    b = up.cross(a);
  }
  auto plane = [&](const Eigen::Isometry3d& cam_from_map) {
    const Eigen::Vector3d c = cam_from_map.inverse().translation();
    return Eigen::Vector2d(c.dot(a), c.dot(b));
  };
  std::vector<Eigen::Vector2d> all;
  for (const TrackFrame& f : frames) {
    all.push_back(plane(f.result.cam_from_map));
    all.push_back(plane(f.prior));
    if (f.cam_from_map_gt) all.push_back(plane(*f.cam_from_map_gt));
  }
  Eigen::Vector2d lo = all.front(), hi = all.front();
  for (const auto& p : all) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const double span = std::max({hi.x() - lo.x(), hi.y() - lo.y(), 1.0});
  const Eigen::Vector2d mid = 0.5 * (lo + hi);
  const int margin = 40;
  const double scale = (size_px - 2 * margin) / span;
  auto px = [&](const Eigen::Vector2d& p) {
    return cv::Point(static_cast<int>(std::lround(size_px / 2 + (p.x() - mid.x()) * scale)),
                     static_cast<int>(std::lround(size_px / 2 - (p.y() - mid.y()) * scale)));
  };
  cv::Mat img(size_px, size_px, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Scalar green(0, 160, 0), blue(200, 80, 0), red(0, 0, 220), gray(120, 120, 120);
  const TrackFrame* prev = nullptr;
  for (const TrackFrame& f : frames) {
    if (prev && prev->cam_from_map_gt && f.cam_from_map_gt)
      cv::line(img, px(plane(*prev->cam_from_map_gt)), px(plane(*f.cam_from_map_gt)), green, 2,
               cv::LINE_AA);
    prev = &f;
  }
  const TrackFrame* prev_good = nullptr;
  for (const TrackFrame& f : frames) {
    if (f.state == TrackState::kLost) {
      const cv::Point p = px(f.cam_from_map_gt ? plane(*f.cam_from_map_gt) : plane(f.prior));
      cv::drawMarker(img, p, red, cv::MARKER_CROSS, 16, 2);
      prev_good = nullptr;
      continue;
    }
    const cv::Point p = px(plane(f.result.cam_from_map));
    if (prev_good)
      cv::line(img, px(plane(prev_good->result.cam_from_map)), p, blue, 2, cv::LINE_AA);
    cv::circle(img, p, 3, blue, cv::FILLED, cv::LINE_AA);
    if (f.state == TrackState::kRelocalized) cv::circle(img, p, 9, red, 2, cv::LINE_AA);
    prev_good = &f;
  }
  char scale_text[64];
  std::snprintf(scale_text, sizeof(scale_text), "%.1f m", span);
  cv::line(img, {margin, size_px - 15}, {size_px - margin, size_px - 15}, gray, 1);
  cv::putText(img, scale_text, {size_px / 2 - 20, size_px - 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5,
              gray, 1, cv::LINE_AA);
  cv::putText(img, "truth", {10, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, green, 1, cv::LINE_AA);
  cv::putText(img, "estimate", {10, 40}, cv::FONT_HERSHEY_SIMPLEX, 0.5, blue, 1, cv::LINE_AA);
  cv::putText(img, "lost (x) / relocalized (o)", {10, 60}, cv::FONT_HERSHEY_SIMPLEX, 0.5, red, 1,
              cv::LINE_AA);
  return img;
}

}  // namespace camreloc
