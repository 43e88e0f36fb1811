// Evaluation of the fixed-camera survey: N surveys of one camera with a known pose, each from a
// prior centre moved at random inside a disk around the truth and an unknown heading; their
// errors, the fraction within 1 deg / 0.3 m, times. Shardable: trial t belongs to shard t % N and
// its prior depends on the seed and t only, so MergeSurveyEvals of the shards equals the single
// run (the times aside).
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "localize/survey/survey.h"

namespace camreloc {

struct SurveyEvalOptions {
  SurveyOptions survey;
  int trials = 20;
  std::uint64_t seed = 1;
  double max_offset_m = 5.0;  // prior centres lie uniformly in this disk around the truth
  double max_rotation_deg = 1.0, max_center_m = 0.3;  // "within" thresholds
  int shard_index = 0, shard_count = 1;
  void Check() const;  // throws std::invalid_argument naming the bad field
};

struct SurveyTrial {
  int trial = 0;
  double prior_offset_m = 0.0;
  bool success = false;
  std::string failure_reason;
  bool within = false;  // success and the errors within the thresholds
  double e_r_deg = 0.0, e_t_m = 0.0;
  int hypotheses = 0, winner = -1;
  SurveyTimings timings;
};

struct SurveyEvalSummary {
  int trials = 0, successes = 0, within = 0;
  double accuracy = 0.0;                            // within / trials
  double precision = 0.0;                           // within / successes (NaN without successes)
  double median_e_r_deg = 0.0, median_e_t_m = 0.0;  // over the successes (NaN without)
  double median_time_ms = 0.0;
};

struct SurveyEval {
  SurveyEvalOptions options;  // trials, seed, offsets, thresholds, shard (the survey grid aside)
  std::string dataset, frame, map, matcher;
  // Written as "camreloc": {key: value, ...} (the CLI's version and build).
  std::vector<std::pair<std::string, std::string>> software;
  std::vector<std::string> warnings;
  std::vector<SurveyTrial> rows;  // this shard's trials, in trial order
  SurveyEvalSummary summary;
};

// The prior of trial t: the true centre moved rho (uniform in the disk of max_offset_m) on the
// ground plane (up_in_map), the height left to `base` (height_above_ground_m or the centre's).
SurveyPrior SurveyTrialPrior(const SurveyEvalOptions& options, const SurveyPrior& base,
                             const Eigen::Vector3d& up_in_map, int trial, double* offset_m);

// Runs this shard's trials. `base.position_in_map` is the true camera centre.
std::vector<SurveyTrial> RunSurveyTrials(const SurveyEvalOptions& options, const MapSource& map,
                                         const Camera& camera, const std::vector<cv::Mat>& images,
                                         const SurveyPrior& base,
                                         const Eigen::Isometry3d& truth_cam_from_map,
                                         const std::function<void(int, int)>& progress = {});

SurveyEvalSummary SummarizeSurveyTrials(const SurveyEvalOptions& options,
                                        const std::vector<SurveyTrial>& rows);

// "survey: 20 trials, 20 successes, 20 within 1 deg / 0.3 m (accuracy 1.000, precision 1.000),
// median 0.08 deg / 0.039 m, 12.0 s per survey".
std::string SurveyEvalLine(const SurveyEval& eval);

// survey_eval.json ("kind": "survey_eval"), atomically; ReadSurveyEval throws std::runtime_error
// naming the file and the field.
void WriteSurveyEval(const SurveyEval& eval, const std::string& path);
SurveyEval ReadSurveyEval(const std::string& path);
// True when the JSON file at `path` is a survey_eval.json (merge tells the two kinds apart).
bool IsSurveyEvalFile(const std::string& path);
// The shards' rows joined (in trial order) and the summary recomputed; throws
// std::invalid_argument when a shard is missing, repeated or from another run.
SurveyEval MergeSurveyEvals(const std::vector<SurveyEval>& shards);

}  // namespace camreloc
