// Target-free LiDAR-camera extrinsic calibration (issue 13): the pose to find is cam_from_lidar,
// and each frame's own scan is the map. One frame: the localizer (matcher + EPnP/RANSAC +
// re-render rounds + verdict) started at the initial guess. Many frames of one rig: the verified
// 2D-3D correspondences of every frame pooled into one robust estimate of the correction to the
// initial guess(es), with per-frame consistency and rejection of outlier frames. Then a verdict
// that never passes off the initial guess as a result (improved / unchanged / unreliable) and a
// decalibration check.
//
// The correction is a left (camera-frame) transform: cam_from_lidar_k = correction *
// cam_from_lidar_init_k. Frames of one rig share one initial guess, and the correction then gives
// the one extrinsic; frames whose guesses differ (e.g. several drives) share the correction.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <functional>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "localize/calib/edge_alignment.h"
#include "localize/localizer.h"
#include "map/camera.h"
#include "map/store/tiled_map.h"

namespace camreloc {

struct CalibrationFrame {
  std::string id;
  Camera camera;
  cv::Mat image;  // the camera image (any depth / channels), of the camera's size
  TilePtr scan;   // the frame's own scan, in its LiDAR frame
  Eigen::Isometry3d cam_from_lidar_init = Eigen::Isometry3d::Identity();
};

enum class CalibrationVerdict {
  kImproved,    // the estimate differs from the guess by more than its uncertainty
  kUnchanged,   // the guess already lies within the estimate's uncertainty
  kUnreliable,  // no trustworthy estimate (the reason says why); nothing to load
};
std::string ToString(CalibrationVerdict verdict);  // improved | unchanged | unreliable

// The localizer's defaults with the re-render rounds at full resolution (refine_scale 1) and up
// to 5 of them: on synthetic frames this halves the error of the half-resolution rounds.
LocalizerOptions DefaultLocalizerOptions();

struct CalibrationOptions {
  // Per-frame estimation. up_in_map zero: the LiDAR's z axis (the scan is the map). Defaults:
  // DefaultLocalizerOptions(), refined at full resolution for precision.
  LocalizerOptions localizer = DefaultLocalizerOptions();
  // Joint estimate: RANSAC over the pooled correspondences (inlier threshold: the largest
  // full-resolution threshold of the frames' final rounds), then Levenberg-Marquardt.
  PnpOptions joint_pnp;
  int min_joint_inliers = 30;  // several frames: fewer joint inliers is unreliable
  // A frame whose own estimate lies farther from the joint one than
  //   max(outlier_rotation_deg, outlier_mad_factor * 1.4826 * MAD of the frames' distances)
  // (and the same in metres) is an outlier; the joint estimate is redone without it, up to
  // max_outlier_rounds times.
  double outlier_rotation_deg = 0.5;
  double outlier_translation_m = 0.10;
  double outlier_mad_factor = 3.0;
  int max_outlier_rounds = 2;
  // Verdict. The 1-sigma bounds of the covariance, floored: the covariance of reprojection
  // residuals misses the matcher's correlated errors (started 0.01 deg / 1 cm from the truth on a
  // real KITTI frame, dense ends 0.4 deg / 0.2 m away with a covariance bound of 0.05 deg / 1 cm).
  // sigma = max(covariance bound, floor / sqrt(frames used)): the floors are per frame, and
  // independent frames average. The floors are the root mean square error of the accepted
  // single-frame estimates (learned + dense finish, 64 beams, paper protocol) on 6 frames x 2
  // perturbations of the held-out KITTI drive 0009 (README "Calibration": 0.61 deg / 16.6 cm;
  // 0.2 deg / 6 cm before, which put 3 of 9 real "improved" verdicts on corrections that were
  // noise in rotation).
  double sigma_floor_deg = 0.6;
  double sigma_floor_m = 0.17;
  // The part of one frame's error (the floor) that every frame of one rig shares does not average
  // out: the joint estimate's floor is sqrt(rig^2 + (floor^2 - rig^2) / frames used). Fitted on
  // the joint estimates of the held-out KITTI drive 0009 (9 perturbations, 5-11 frames used each:
  // 6.7-11 cm, RMS 9 cm where independent frames would average to 6 cm; rotation 0.06-0.25 deg,
  // no shared part; README "Calibration"). Started at the truth, the frames it used all end
  // 2.5-13 cm in front of it (seq 04 1.5-10 cm): a bias more frames cannot remove.
  double sigma_rig_floor_deg = 0.0;
  double sigma_rig_floor_m = 0.07;
  double max_sigma_rotation_deg = 0.3;  // larger (unfloored) bounds: unreliable
  double max_sigma_translation_m = 0.15;
  double unchanged_sigmas = 3.0;  // the guess within this many sigmas: unchanged
  // When the translation part of the correction lies beyond its bound and the rotation part within
  // hold_rotation_sigmas of its sigma, the translation alone is estimated and the rotation is held
  // at the initial guess. 2 sigma, not the unchanged_sigmas: a rotation between 2 and 3 sigma
  // (1.2-1.8 deg for one frame) is more often real than noise (held-out KITTI drive 0009, three
  // perturbations of 1.6, 1.6 and 0.4 deg, 13 frames: held within 3 sigma, single-frame median
  // 28.8 cm / 1.43 deg, "improved" right 31 of 32; within 2 sigma 10.1 cm / 0.39 deg, 31 of 32;
  // within 1 sigma the same errors but 29 of 32; README "Calibration"). The
  // other way round is not done: with the translation held at a guess that is off (by less than
  // its floored bound), the rotation absorbs the offset (measured on the synthetic rig: 4 deg /
  // 0.4 m off, the estimate ended 1.9 deg off with the translation held, 0.2 deg with both
  // estimated).
  bool hold_insignificant_rotation = true;
  double hold_rotation_sigmas = 2.0;
  // Decalibration check: a correction beyond these (and beyond the uncertainty) is decalibration.
  double check_rotation_deg = 0.5;
  double check_translation_m = 0.05;
  // The scans' edges against the images' (edge_alignment.h): with edges.enabled the joint estimate
  // of edges.min_frames or more frames used is refined by aligning them; with edges.compare (the
  // default) a correction whose edges agree no better than the guess's is unreliable.
  EdgeAlignmentOptions edges;
  void Check() const;  // throws std::invalid_argument "CalibrationOptions.<field>: ..."
};

struct FrameCalibration {
  std::string id;
  Camera camera;              // the frame's camera
  LocalizationResult result;  // cam_from_map = the frame's own cam_from_lidar estimate
  Eigen::Isometry3d cam_from_lidar_init = Eigen::Isometry3d::Identity();
  // Verified correspondences of the final round (full-resolution pixels, LiDAR-frame points).
  std::vector<Eigen::Vector2d> uv;
  std::vector<Eigen::Vector3d> p_in_lidar;
  double inlier_threshold_px = 0.0;             // at full resolution
  bool used = false;                            // its correspondences are in the joint estimate
  bool outlier = false;                         // rejected: inconsistent with the joint estimate
  double to_joint_deg = NAN, to_joint_m = NAN;  // own estimate vs the joint one
  // options.edges.enabled or compare, and a verified pose: the frame's edges (built at its own
  // estimate), and what the alignment of the frame alone did (edges.min_frames 1).
  EdgeTargetPtr edges;
  EdgeAlignmentResult edge_alignment;
};

struct CalibrationResult {
  CalibrationVerdict verdict = CalibrationVerdict::kUnreliable;
  std::string reason;         // why this verdict (always set)
  bool has_estimate = false;  // false: no joint pose at all (correction is the identity)
  // The estimate (also when unreliable, then only for diagnosis): cam_from_lidar of the first
  // frame and the camera-frame correction to the initial guesses.
  Eigen::Isometry3d cam_from_lidar = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d correction = Eigen::Isometry3d::Identity();
  double correction_deg = 0.0, correction_m = 0.0;  // size of the correction
  // Covariance of the left perturbation [translation (m), rotation (rad)] of cam_from_lidar
  // (camera frame), and its 1-sigma bounds per camera axis (x right, y down, z forward).
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Vector3d sigma_translation_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d sigma_rotation_deg = Eigen::Vector3d::Zero();
  double sigma_rotation_max_deg = 0.0, sigma_translation_max_m = 0.0;  // largest eigenvalue
  // Reprojection of the joint inliers (full-resolution px) at the estimate and at the guess.
  int num_correspondences = 0, num_inliers = 0;
  double rms_px = 0.0, median_px = 0.0, rms_init_px = 0.0, median_init_px = 0.0;
  int frames_used = 0, frames_rejected = 0;
  std::vector<FrameCalibration> frames;
  // The joint refinement by edge alignment (several frames used; one frame: its own).
  EdgeAlignmentResult edge_alignment;
  // options.edges.compare (or enabled): the used frames' mean edge score (the middle blur scale)
  // at the estimate and at the initial guess; NaN when no used frame has usable edges.
  double edge_score_estimate = NAN, edge_score_guess = NAN;
  double total_ms = 0.0;
};

using CalibrationProgress = std::function<void(std::size_t done, std::size_t total)>;

// The frame's own estimate: the localizer on the frame's scan from its initial guess.
FrameCalibration CalibrateFrame(const CalibrationOptions& options, const CalibrationFrame& frame);
// The joint estimate, consistency and verdict from per-frame estimates (one or many).
CalibrationResult CombineFrames(const CalibrationOptions& options,
                                std::vector<FrameCalibration> frames);
// The frames of each camera of a rig, for one CombineFrames each. Frames belong to one camera when
// their image sizes and focal lengths agree within 5 % and their initial extrinsics lie within
// 5 deg / 0.25 m of the group's first frame: the cameras of a multi-camera rig differ by tens of
// degrees or by a baseline, and one camera's correction does not apply to another (pooled, the
// front, left and right cameras of sustechpoints_example, started at their true extrinsics, gave a
// joint "improved" 1.6 deg / 0.31 m away from the truth). One camera recalibrated on other days
// (KITTI drives) stays one group. Groups are in the order of their first frames. Name: the id
// components (split at '/', the last left out) that every frame of the group has at the same
// position, joined by '/' ("front", "scene_02/CAMERA_01"), else "camera_<k>" (k from 1); a name
// taken by an earlier group gets "_<k>" appended.
struct CameraGroup {
  std::string name;
  std::vector<std::size_t> frames;  // indices into the frames given
};
std::vector<CameraGroup> GroupFramesByCamera(const std::vector<CalibrationFrame>& frames);

// CalibrateFrame on every frame (progress after each). Throws as Calibrate.
std::vector<FrameCalibration> CalibrateFrames(const CalibrationOptions& options,
                                              const std::vector<CalibrationFrame>& frames,
                                              const CalibrationProgress& progress = {});
// CalibrateFrames, then CombineFrames: frames of one camera (GroupFramesByCamera).
// Throws std::invalid_argument on bad options or frames (no frames, an empty scan, an image of the
// wrong size, a non-finite guess).
CalibrationResult Calibrate(const CalibrationOptions& options,
                            const std::vector<CalibrationFrame>& frames,
                            const CalibrationProgress& progress = {});

struct DecalibrationCheck {
  bool decided = false;  // false: the estimate is unreliable or too uncertain for the threshold
  bool decalibrated = false;  // the current extrinsic is off by more than the threshold
  std::string reason;
  Eigen::Isometry3d correction = Eigen::Isometry3d::Identity();  // what to apply (left)
  double correction_deg = 0.0, correction_m = 0.0;
  // Mahalanobis distance of the correction under the (floored) covariance, and the probability
  // that a correction this large is not noise (chi-square, 6 dof).
  double mahalanobis = 0.0, confidence = 0.0;
  // The smallest correction the estimate can tell from noise (the verdict's bounds): when it
  // exceeds the threshold and no larger correction was found, the check cannot tell (decided
  // false) rather than call the extrinsic calibrated.
  double resolution_deg = 0.0, resolution_m = 0.0;
};
// Whether the initial extrinsic (the current calibration) is off, from a calibration result.
DecalibrationCheck CheckDecalibration(const CalibrationOptions& options,
                                      const CalibrationResult& result);

}  // namespace camreloc
