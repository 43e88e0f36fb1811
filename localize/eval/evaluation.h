// The benchmark harness behind `camreloc eval`: perturbed priors by protocol, localization, the
// paper's metrics (e_r, e_t, Acc) plus tighter tiers and an honesty check of the success flag.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "localize/eval/pose_perturbation.h"
#include "localize/localizer.h"
#include "localize/trajectory_prior.h"
#include "map/io/frames_io.h"

namespace camreloc {

struct EvalOptions {
  PerturbationOptions perturbation;
  int trials = 10;         // priors per frame
  std::uint64_t seed = 0;  // priors of frame k, trial j come from seed, k, j only
  // Map mode: localize in this tiled map, ground truth from the frames' map_from_lidar. Empty:
  // single-frame mode (the paper's): each frame's own scan is the map, in its lidar frame.
  std::string map_dir;
  std::vector<std::string> frame_ids;  // only these frames (empty: all)
  std::string priors_file;             // rerun the samples of an earlier summary.json
  // Single-frame mode on an emulated sparser LiDAR: each frame's scan keeps every
  // (source_beams / beams)-th ring (KeepBeams), as a 32- or 16-beam sensor would see the scene.
  // 0: the scan as read. Map mode refuses it (the map's scans are merged and voxelized).
  int beams = 0;
  int source_beams = 64;  // the dataset's LiDAR
  // Sharding (scale beyond one machine): sample g = k * trials + j (frame k of the selection,
  // trial j) belongs to shard g % shard_count; this run computes shard shard_index only. The
  // shards are disjoint, deterministic and together the whole run (MergeEvalReports).
  int shard_index = 0, shard_count = 1;
  LocalizerOptions localizer;
  // The localizer is told how well the priors know tilt and height (PriorSigmasOfProtocol), unless
  // localizer.prior_tilt_sigma_deg / prior_height_sigma_m are set (either non-zero) or this is off;
  // and, when localizer.tilt_offsets_deg is empty, given the protocol's tilt hypotheses
  // (TiltOffsetsOfProtocol) unless this is off.
  bool prior_sigmas_from_protocol = true;
  // Map mode, when the localizer is told nothing of the priors' tilt and height (both sigmas 0
  // after the protocol's) and the map carries the poses of its scans (TiledMap::scan_poses): each
  // query's prior takes its tilt and height from the mapping trajectory (PriorOnTrajectory, with
  // the query's cam_from_lidar on the mapping rig), known to trajectory's sigmas; heading and
  // ground position stay the protocol's; with prior_sigmas_from_protocol and lateral_from_protocol
  // these queries also get the protocol's sideways hypotheses (LateralOffsetsOfProtocol) instead of
  // localizer.lateral_offsets_m. Off: the priors as drawn.
  bool trajectory_prior = true;
  bool lateral_from_protocol = true;  // false: localizer.lateral_offsets_m as given
  TrajectoryPriorOptions trajectory;
  void Check() const;
};

struct EvalSample {
  std::string frame_id;
  int trial = 0;
  int index = 0;  // k * trials + j: the sample's place in the unsharded run
  Eigen::Isometry3d cam_from_map_gt = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d prior = Eigen::Isometry3d::Identity();
  LocalizationResult result;
  PoseError error;        // of result.cam_from_map (the last estimate when !success)
  PoseError prior_error;  // of the prior: the do-nothing baseline
  // The prior the localizer was given when the trajectory prior applied (EvalOptions::
  // trajectory_prior), else none: `prior` was given as drawn.
  std::optional<Eigen::Isometry3d> trajectory_prior;
  // Of the final round's matches, those the ground-truth pose explains within the round's inlier
  // threshold (-1: no final round): whether the correct matches were there to be found.
  int inliers_at_gt = -1;
};

// Matches of `result`'s final round whose map point projects, at cam_from_map_gt through `camera`
// at the round's scale, within the round's inlier threshold of the match's query pixel; -1 when
// the result has no final round.
int InliersAtPose(const LocalizationResult& result, const Camera& camera,
                  const Eigen::Isometry3d& cam_from_map_gt);

struct EvalSummary {
  int n = 0, failures = 0;
  double success_rate = 0.0;
  // Of the successes, the fraction within 2 deg / 0.5 m; NaN when nothing succeeded.
  double success_precision_2deg_0p5m = 0.0;
  // Over successful samples (the paper's "means over non-failed samples"); NaN when there are none
  // (summary.json writes null, summary.md "-").
  double e_t_mean_m = 0.0, e_t_std_m = 0.0, e_t_median_m = 0.0;
  double e_t_paper_mean_m = 0.0;  // ||t_est - t_gt||
  double e_r_mean_deg = 0.0, e_r_std_deg = 0.0, e_r_median_deg = 0.0;
  // Over all samples; failures count as failures.
  double acc_5deg_2m = 0.0, acc_2deg_0p5m = 0.0, acc_1deg_0p25m = 0.0;
  double prior_acc_5deg_2m = 0.0, prior_acc_2deg_0p5m = 0.0;  // doing nothing
  // Of all final estimates, accepted or not, the fraction within 2 deg / 0.5 m: what a perfect
  // verdict could accept (the gap to acc_2deg_0p5m is what the verdict rejects).
  double estimate_acc_2deg_0p5m = 0.0;
  double time_ms_median = 0.0, render_ms_median = 0.0, match_ms_median = 0.0, pnp_ms_median = 0.0;
  double finish_ms_median = 0.0;  // of StageTimings::finish_ms (a cascade's finishing stage)
  // Over samples with a final round (NaN when none): final inliers and matches the ground truth
  // explains, against the estimate's RANSAC inliers.
  double inliers_at_gt_median = 0.0, inliers_median = 0.0;
};

struct EvalReport {
  std::string dataset, matcher, protocol, mode;
  // The prior sigmas the localizer was given (0: none; summary.json "prior_sigmas").
  double prior_tilt_sigma_deg = 0.0, prior_height_sigma_m = 0.0;
  // The localizer's tilt hypotheses where the tilt was unknown, those of the trajectory prior's
  // queries where it was on (summary.json "tilt_hypotheses_deg").
  std::vector<double> tilt_offsets_deg;
  // The localizer's sideways hypotheses, those of the trajectory prior's queries where it was on
  // (summary.json "lateral_hypotheses_m"; {0}: none).
  std::vector<double> lateral_offsets_m = {0.0};
  // The localizer's retry along the view (summary.json "retry_forward_m"; empty: none).
  std::vector<double> retry_forward_offsets_m;
  // The sigmas of the trajectory prior where it was on (summary.json "trajectory_prior"; null:
  // off), 0 / 0 when it was not.
  bool trajectory_prior = false;
  double trajectory_tilt_sigma_deg = 0.0, trajectory_height_sigma_m = 0.0;
  int beams = 0;  // EvalOptions::beams (summary.json "beams"; 0: the scans as read)
  // LocalizerOptions::map_scans and max_scan_offset_m (summary.json "map_scans": "auto" or the
  // count, "max_scan_offset_m"; older summaries: 0, the whole map).
  int map_scans = 0;
  double max_scan_offset_m = 0.0;
  int retry_map_scans = 0;  // LocalizerOptions::retry_map_scans (older summaries: 0, none)
  int shard_index = 0, shard_count = 1;  // of the run that made it (merged: 0 of 1)
  // Written as summary.json "camreloc": {key: value, ...} (the CLI's version and build).
  std::vector<std::pair<std::string, std::string>> software;
  std::vector<std::string> warnings;  // summary.json "warnings": damaged input that was accepted
  std::vector<EvalSample> samples;
  EvalSummary summary;
};

using EvalProgress = std::function<void(std::size_t done, std::size_t total)>;

// Runs the evaluation over `frames`. Throws on malformed input (a frame without ground truth in
// map mode, a priors file that does not match the frames).
EvalReport RunEvaluation(const EvalOptions& options, const std::vector<Frame>& frames,
                         const EvalProgress& progress = {});
EvalSummary Summarize(const std::vector<EvalSample>& samples);

// Priors keyed by (frame id, trial) from an earlier summary.json (its "samples" rows). Throws
// std::runtime_error naming the file and the row on malformed input.
std::map<std::pair<std::string, int>, Eigen::Isometry3d> ReadEvalPriors(const std::string& path);

// The report of one summary.json written by WriteEvalReport (its sample rows; the summary is
// recomputed from them). Throws std::runtime_error naming the file and the row on malformed input.
EvalReport ReadEvalReport(const std::string& path);
// The shards of one run (ReadEvalReport of each) as that run's report: the samples in their
// unsharded order, the summary recomputed. Throws std::invalid_argument when the shards do not
// belong together (another dataset, matcher, protocol, mode or shard count, a shard missing or
// given twice, a sample in two shards).
EvalReport MergeEvalReports(const std::vector<EvalReport>& shards);
// The "kind" field of a JSON result file ("survey_eval", "localize_list"), "" when it has none
// (an eval summary.json) or cannot be read: `camreloc merge` tells shard files apart by it.
std::string ResultFileKind(const std::string& path);
// Parses "i/N" (0 <= i < N); throws std::invalid_argument otherwise.
void ParseShard(const std::string& text, int* index, int* count);

// DIR/summary.json (summary + per-sample rows with priors), DIR/summary.md (markdown table).
// Returns the one-line summary.
std::string WriteEvalReport(const EvalReport& report, const std::string& dir);

}  // namespace camreloc
