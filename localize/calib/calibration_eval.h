// The calibration benchmark behind `camreloc calibrate --evaluate`: each trial decalibrates each
// camera of the rig by one sampled perturbation (init_k = perturbation * truth_k, the same for
// every frame of that camera, as a bumped sensor would be), calibrates every frame alone and each
// camera's frames jointly, and scores both against the dataset's extrinsic. Sparse LiDARs are
// emulated by ring dropout. The decalibration check is scored at the perturbed guesses (detection)
// and at the true extrinsic (false alarms).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "localize/calib/calibration.h"
#include "localize/eval/pose_perturbation.h"
#include "localize/pose_metrics.h"

namespace camreloc {

struct CalibrationEvalOptions {
  CalibrationOptions calibration;
  // Of the extrinsic, with the LiDAR's z axis as "up" (paper: +-10 deg yaw and 1 m on the ground
  // plane; cmrnet with max_xy_m = max_z_m = 0.25: +-10 deg / +-0.25 m on all axes).
  PerturbationOptions perturbation;
  int trials = 1;
  std::uint64_t seed = 0;         // the perturbation of trial j comes from seed and j only
  std::vector<int> beams = {64};  // emulated sensors (KeepBeams); >= source_beams: the scan
  int source_beams = 64;
  bool check_at_truth = true;  // also calibrate from the true extrinsic (false-alarm rate)
  void Check() const;          // throws std::invalid_argument naming the bad field
};

struct CalibrationEvalFrame {
  std::string id;
  // Of the guess, and of the frame calibrated alone (as `calibrate` reports it, a held rotation
  // included; the frame's own last estimate when that has none).
  PoseError init_error, error;
  CalibrationVerdict verdict = CalibrationVerdict::kUnreliable;
  std::string reason;
  bool detected = false;     // the check at the perturbed guess says decalibrated
  bool false_alarm = false;  // the check at the truth says decalibrated (check_at_truth)
  bool truth_checked = false;
  double time_ms = 0.0;  // the frame's estimate
  // CalibrationResult::edge_score_* of the frame alone, from the guess and from the truth.
  double edge_score_estimate = NAN, edge_score_guess = NAN;
  double truth_edge_score_estimate = NAN, truth_edge_score_guess = NAN;
  PoseError truth_error;  // the estimate from the truth (truth_checked)
};

// One perturbation of one camera: the frames of each camera of a rig (GroupFramesByCamera) get
// their own draw of the trial's perturbation and their own joint estimate.
struct CalibrationEvalTrial {
  int beams = 0, trial = 0;
  std::string camera;      // the camera group's name; empty when the frames are of one camera
  PoseError perturbation;  // size of the decalibration
  std::vector<CalibrationEvalFrame> frames;
  // The joint estimate over the camera's frames (first frame's extrinsic against its truth).
  PoseError joint_error;
  CalibrationVerdict joint_verdict = CalibrationVerdict::kUnreliable;
  std::string joint_reason;
  bool joint_edges_applied = false;  // the joint estimate was refined by edge alignment
  double joint_edges_moved_deg = 0.0, joint_edges_moved_m = 0.0;
  int frames_used = 0, frames_rejected = 0;
  bool joint_detected = false, joint_false_alarm = false, joint_truth_checked = false;
};

// Per emulated beam count. Errors in cm and deg. "Accepted": verdict improved or unchanged.
struct CalibrationEvalSummary {
  int beams = 0;
  int frames = 0, accepted = 0;  // single-frame samples
  double e_t_median_cm = NAN, e_r_median_deg = NAN, e_t_mean_cm = NAN, e_r_mean_deg = NAN;
  // Over all single-frame samples (unreliable counts as a failure).
  double acc_5deg_2m = 0, acc_2deg_0p5m = 0, acc_1deg_0p25m = 0, acc_0p5deg_0p1m = 0,
         acc_0p1deg_0p02m = 0;
  // Of the "improved" verdicts, those whose estimate is closer to the truth than the guess in
  // rotation and translation (NaN: none given).
  int improved = 0;
  double improved_right = NAN;
  double detection_rate = NAN, false_alarm_rate = NAN;  // single-frame checks
  double time_ms_median = 0.0;
  // Joint estimates (one per trial and camera).
  int joint_trials = 0, joint_accepted = 0;
  double joint_e_t_median_cm = NAN, joint_e_r_median_deg = NAN;
  double joint_detection_rate = NAN, joint_false_alarm_rate = NAN;
};

struct CalibrationEvalReport {
  std::string dataset, matcher, protocol;
  std::vector<std::pair<std::string, std::string>> software;
  std::vector<std::string> warnings;  // "warnings": damaged input that was accepted
  std::vector<CalibrationEvalTrial> trials;
  std::vector<CalibrationEvalSummary> summaries;  // one per beam count, in options order
};

using CalibrationEvalProgress = std::function<void(std::size_t done, std::size_t total)>;

// frames: each with its true extrinsic as cam_from_lidar_init and its full scan.
CalibrationEvalReport RunCalibrationEvaluation(const CalibrationEvalOptions& options,
                                               const std::vector<CalibrationFrame>& frames,
                                               const CalibrationEvalProgress& progress = {});
CalibrationEvalSummary SummarizeCalibrationTrials(int beams,
                                                  const std::vector<CalibrationEvalTrial>& trials);
// DIR/calibration_eval.json (summaries + every frame of every trial) and DIR/calibration_eval.md
// (the table). Returns the table.
std::string WriteCalibrationEvalReport(const CalibrationEvalReport& report, const std::string& dir);

}  // namespace camreloc
