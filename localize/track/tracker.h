// Video tracking in a map (issue 14): each frame is localized from a constant-velocity prediction
// of the previous poses with a narrow search; when that fails, the frame is searched widely at
// once (and from the prediction turned by a few yaw angles); a frame no search localizes is
// "lost" (its estimate is not reported), and the next frame is re-localized with the wide search
// from the prediction of the last good pose. Metrics against ground truth (ATE, RPE), the TUM
// trajectory and a top-view plot.
#pragma once

#include <Eigen/Geometry>
#include <functional>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "localize/localizer.h"
#include "localize/pose_metrics.h"
#include "map/camera.h"

namespace camreloc {

struct TrackerOptions {
  // Frames after a tracked one: one hypothesis at the prediction, a small first window, no
  // fallback (TrackingDefaults()).
  LocalizerOptions tracking = TrackingDefaults();
  // The first frame and frames after a loss: the localizer's full search.
  LocalizerOptions relocalization;
  // The constant-velocity model uses the last two good poses when they are at most this far apart
  // in time; else (or with one pose) the prediction is the last good pose.
  double max_velocity_gap_s = 1.0;
  // A frame whose narrow search fails is searched widely at once (it is "relocalized", not lost,
  // when that succeeds); when the wide search fails too, it is repeated from the prediction
  // turned about the up axis by each of these angles (deg) until one succeeds.
  std::vector<double> relocalization_yaw_turns_deg = {-14.0, 14.0};
  // When the prediction knows no velocity (one good pose so far, or the last two too far apart in
  // time) and the wide search fails, it is repeated first from the prediction moved along the
  // camera's viewing direction on the ground by each of these offsets (m): a car at 14 m/s moves
  // 5.6 m between frames 0.4 s apart, beyond the wide search's reach from the last pose.
  std::vector<double> relocalization_forward_offsets_m = {4.0, 8.0};
  static LocalizerOptions TrackingDefaults();
  void Check() const;  // throws std::invalid_argument naming the bad field
};

enum class TrackState { kInitialized, kTracked, kLost, kRelocalized };
std::string ToString(TrackState state);  // initialized | tracked | lost | relocalized

struct TrackInput {
  std::string id;
  double time_s = 0.0;  // increasing
  Camera camera;
  cv::Mat image;
  std::optional<Eigen::Isometry3d> cam_from_map_gt;
};

struct TrackFrame {
  std::string id;
  double time_s = 0.0;
  TrackState state = TrackState::kLost;
  Eigen::Isometry3d prior = Eigen::Isometry3d::Identity();  // the prediction it started from
  LocalizationResult result;    // cam_from_map is a result only when state != lost
  bool relocalization = false;  // localized with the wide search
  std::optional<Eigen::Isometry3d> cam_from_map_gt;
  std::optional<PoseError> error;  // of a non-lost estimate, when the truth is known
};

struct TrackSummary {
  int frames = 0, lost = 0, relocalized = 0;
  double fraction_tracked = 0.0;  // frames not lost / frames
  // Over non-lost frames with ground truth (NaN: none): absolute trajectory error (camera centres,
  // no alignment: the map frame is fixed) and relative pose error between consecutive such frames.
  double ate_rmse_m = NAN, ate_max_m = NAN, rotation_rmse_deg = NAN;
  double rpe_translation_rmse_m = NAN, rpe_rotation_rmse_deg = NAN;
  // Median time per frame of the tracking frames and of the wide-search frames (0: none).
  double tracking_ms_median = 0.0, relocalization_ms_median = 0.0;
};

class Tracker {
 public:
  Tracker(const TrackerOptions& options, MapSource map);  // options.Check()
  // Localizes the next frame (time must increase). The first frame starts at `first_prior`.
  TrackFrame Step(const TrackInput& input, const Eigen::Isometry3d& first_prior);

 private:
  Eigen::Isometry3d Predict(double time_s) const;
  bool KnowsVelocity() const;  // Predict extrapolates the last two good poses

  TrackerOptions options_;
  MapSource map_;
  Localizer tracking_, relocalization_;
  struct Good {
    double time_s;
    Eigen::Isometry3d map_from_cam;
  };
  std::vector<Good> good_;  // the last two good poses
  bool started_ = false, lost_ = false;
  double last_time_s_ = 0.0;
};

using TrackProgress = std::function<void(std::size_t done, std::size_t total)>;

// Every frame through one Tracker.
std::vector<TrackFrame> RunTracking(const TrackerOptions& options, const MapSource& map,
                                    const std::vector<TrackInput>& inputs,
                                    const Eigen::Isometry3d& first_prior,
                                    const TrackProgress& progress = {});
TrackSummary SummarizeTrack(const std::vector<TrackFrame>& frames);

// TUM trajectory: "time tx ty tz qx qy qz qw" of map_from_cam per non-lost frame.
std::string TumTrajectory(const std::vector<TrackFrame>& frames);
// Top view (onto the plane normal to up_in_map) of the estimate (blue) against the truth (green),
// lost frames marked with red crosses at the truth (or the prediction), relocalizations circled.
cv::Mat DrawTrajectory(const std::vector<TrackFrame>& frames, const Eigen::Vector3d& up_in_map,
                       int size_px = 800);

}  // namespace camreloc
