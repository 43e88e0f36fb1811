#include "localize/survey/survey_eval.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <stdexcept>

#include "localize/eval/row_value.h"
#include "localize/pose_metrics.h"
#include "localize/statistics.h"
#include "map/io/atomic_file.h"

namespace camreloc {
namespace {

using eval_internal::RowValue;
using nlohmann::json;

json Finite(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

double NumberOrNan(const json& row, const char* key, const std::string& where) {
  if (!row.contains(key)) throw std::runtime_error(where + "." + key + ": missing");
  if (row[key].is_null()) return std::nan("");
  if (!row[key].is_number()) throw std::runtime_error(where + "." + key + ": not a number");
  return row[key].get<double>();
}

const char* const kTimingKeys[] = {"fuse", "panorama", "rank", "rerank", "refine", "total"};

double* TimingField(SurveyTimings* t, int k) {
  double* fields[] = {&t->fuse_ms,   &t->panorama_ms, &t->rank_ms,
                      &t->rerank_ms, &t->refine_ms,   &t->total_ms};
  return fields[k];
}

}  // namespace

void SurveyEvalOptions::Check() const {
  survey.Check();
  if (trials < 1) throw std::invalid_argument("SurveyEvalOptions.trials must be >= 1");
  if (!(max_offset_m >= 0.0))
    throw std::invalid_argument("SurveyEvalOptions.max_offset_m must be >= 0");
  if (!(max_rotation_deg > 0.0 && max_center_m > 0.0))
    throw std::invalid_argument("SurveyEvalOptions.max_rotation_deg/max_center_m must be > 0");
  if (shard_count < 1 || shard_index < 0 || shard_index >= shard_count)
    throw std::invalid_argument(
        "SurveyEvalOptions.shard_index/shard_count: need 0 <= index < count");
}

SurveyPrior SurveyTrialPrior(const SurveyEvalOptions& options, const SurveyPrior& base,
                             const Eigen::Vector3d& up_in_map, int trial, double* offset_m) {
  // One generator per trial, seeded by (seed, trial): the same prior in any shard.
  std::seed_seq seq{static_cast<std::uint32_t>(options.seed),
                    static_cast<std::uint32_t>(options.seed >> 32),
                    static_cast<std::uint32_t>(trial)};
  std::mt19937_64 rng(seq);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const Eigen::Matrix3d level_from_map = LevelFromMap(up_in_map);
  const Eigen::Vector3d e1 = level_from_map.row(0).transpose();
  const Eigen::Vector3d e2 = level_from_map.row(1).transpose();
  const double rho = options.max_offset_m * std::sqrt(u(rng)), phi = 2.0 * M_PI * u(rng);
  SurveyPrior prior = base;
  prior.position_in_map += rho * (std::cos(phi) * e1 + std::sin(phi) * e2);
  if (offset_m) *offset_m = rho;
  return prior;
}

std::vector<SurveyTrial> RunSurveyTrials(const SurveyEvalOptions& options, const MapSource& map,
                                         const Camera& camera, const std::vector<cv::Mat>& images,
                                         const SurveyPrior& base,
                                         const Eigen::Isometry3d& truth_cam_from_map,
                                         const std::function<void(int, int)>& progress) {
  options.Check();
  std::vector<SurveyTrial> rows;
  for (int t = options.shard_index; t < options.trials; t += options.shard_count) {
    SurveyTrial row;
    row.trial = t;
    const SurveyPrior prior =
        SurveyTrialPrior(options, base, options.survey.up_in_map, t, &row.prior_offset_m);
    const SurveyResult s = Survey(options.survey, map, camera, images, prior);
    const PoseError e = ComputePoseError(s.localization.cam_from_map, truth_cam_from_map);
    row.success = s.localization.success;
    row.failure_reason = s.localization.failure_reason;
    row.e_r_deg = e.rotation_deg;
    row.e_t_m = e.center_m;
    row.within = row.success && e.rotation_deg < options.max_rotation_deg &&
                 e.center_m < options.max_center_m;
    row.hypotheses = s.num_hypotheses;
    row.winner = s.winner;
    row.timings = s.timings;
    rows.push_back(row);
    if (progress) progress(static_cast<int>(rows.size()), options.trials);
  }
  return rows;
}

SurveyEvalSummary SummarizeSurveyTrials(const SurveyEvalOptions& /*options*/,
                                        const std::vector<SurveyTrial>& rows) {
  SurveyEvalSummary s;
  std::vector<double> er, et, ms;
  for (const SurveyTrial& r : rows) {
    ++s.trials;
    s.successes += r.success;
    s.within += r.within;
    if (r.success) {
      er.push_back(r.e_r_deg);
      et.push_back(r.e_t_m);
    }
    ms.push_back(r.timings.total_ms);
  }
  s.accuracy = s.trials > 0 ? static_cast<double>(s.within) / s.trials : std::nan("");
  s.precision = s.successes > 0 ? static_cast<double>(s.within) / s.successes : std::nan("");
  s.median_e_r_deg = Median(er);
  s.median_e_t_m = Median(et);
  s.median_time_ms = Median(ms);
  return s;
}

std::string SurveyEvalLine(const SurveyEval& eval) {
  const SurveyEvalSummary& s = eval.summary;
  char line[400];
  std::snprintf(line, sizeof(line),
                "survey: %d trials, %d successes, %d within %.3g deg / %.3g m (accuracy %.3f, "
                "precision %.3f), median %.2f deg / %.3f m, %.1f s per survey",
                s.trials, s.successes, s.within, eval.options.max_rotation_deg,
                eval.options.max_center_m, s.accuracy, s.precision, s.median_e_r_deg,
                s.median_e_t_m, s.median_time_ms / 1000.0);
  return line;
}

void WriteSurveyEval(const SurveyEval& eval, const std::string& path) {
  const SurveyEvalOptions& o = eval.options;
  json rows = json::array();
  for (const SurveyTrial& r : eval.rows) {
    json timings = json::object();
    SurveyTimings t = r.timings;
    for (int k = 0; k < 6; ++k) timings[kTimingKeys[k]] = *TimingField(&t, k);
    rows.push_back({{"trial", r.trial},
                    {"prior_offset_m", r.prior_offset_m},
                    {"success", r.success},
                    {"failure_reason", r.failure_reason},
                    {"within", r.within},
                    {"e_r_deg", Finite(r.e_r_deg)},
                    {"e_t_m", Finite(r.e_t_m)},
                    {"hypotheses", r.hypotheses},
                    {"winner", r.winner},
                    {"timings_ms", timings}});
  }
  const SurveyEvalSummary& s = eval.summary;
  json software = json::object();
  for (const auto& [k, v] : eval.software) software[k] = v;
  const json j = {{"kind", "survey_eval"},
                  {"camreloc", software},
                  {"dataset", eval.dataset},
                  {"frame", eval.frame},
                  {"map", eval.map},
                  {"matcher", eval.matcher},
                  {"trials", o.trials},
                  {"seed", o.seed},
                  {"max_offset_m", o.max_offset_m},
                  {"within_deg", o.max_rotation_deg},
                  {"within_m", o.max_center_m},
                  {"shard", {{"index", o.shard_index}, {"count", o.shard_count}}},
                  {"summary",
                   {{"trials", s.trials},
                    {"successes", s.successes},
                    {"within", s.within},
                    {"accuracy", Finite(s.accuracy)},
                    {"precision", Finite(s.precision)},
                    {"median_e_r_deg_successes", Finite(s.median_e_r_deg)},
                    {"median_e_t_m_successes", Finite(s.median_e_t_m)},
                    {"median_time_ms", Finite(s.median_time_ms)}}},
                  {"rows", rows},
                  {"warnings", eval.warnings}};
  WriteFileAtomic(path, j.dump(2) + "\n");
}

bool IsSurveyEvalFile(const std::string& path) {
  return eval_internal::ResultFileKind(path) == "survey_eval";
}

SurveyEval ReadSurveyEval(const std::string& path) {
  const json j = eval_internal::ReadJsonFile(path);
  if (RowValue<std::string>(j, "kind", path) != "survey_eval")
    throw std::runtime_error(path + ".kind: not survey_eval");
  SurveyEval e;
  SurveyEvalOptions& o = e.options;
  e.dataset = RowValue<std::string>(j, "dataset", path);
  e.frame = RowValue<std::string>(j, "frame", path);
  e.map = RowValue<std::string>(j, "map", path);
  e.matcher = RowValue<std::string>(j, "matcher", path);
  o.trials = RowValue<int>(j, "trials", path);
  o.seed = RowValue<std::uint64_t>(j, "seed", path);
  o.max_offset_m = RowValue<double>(j, "max_offset_m", path);
  o.max_rotation_deg = RowValue<double>(j, "within_deg", path);
  o.max_center_m = RowValue<double>(j, "within_m", path);
  const json none = json::object();
  const json& shard = j.contains("shard") ? j["shard"] : none;
  o.shard_index = RowValue<int>(shard, "index", path + ".shard");
  o.shard_count = RowValue<int>(shard, "count", path + ".shard");
  e.software = eval_internal::SoftwarePairs(j);
  e.warnings = eval_internal::Warnings(j);
  if (!j.contains("rows") || !j["rows"].is_array())
    throw std::runtime_error(path + ".rows: missing");
  for (std::size_t i = 0; i < j["rows"].size(); ++i) {
    const json& row = j["rows"][i];
    const std::string w = path + ".rows[" + std::to_string(i) + "]";
    SurveyTrial r;
    r.trial = RowValue<int>(row, "trial", w);
    r.prior_offset_m = RowValue<double>(row, "prior_offset_m", w);
    r.success = RowValue<bool>(row, "success", w);
    r.failure_reason = RowValue<std::string>(row, "failure_reason", w);
    r.within = RowValue<bool>(row, "within", w);
    r.e_r_deg = NumberOrNan(row, "e_r_deg", w);
    r.e_t_m = NumberOrNan(row, "e_t_m", w);
    r.hypotheses = RowValue<int>(row, "hypotheses", w);
    r.winner = RowValue<int>(row, "winner", w);
    const json& t = row.contains("timings_ms") ? row["timings_ms"] : none;
    for (int k = 0; k < 6; ++k)
      *TimingField(&r.timings, k) = RowValue<double>(t, kTimingKeys[k], w + ".timings_ms");
    e.rows.push_back(r);
  }
  e.summary = SummarizeSurveyTrials(o, e.rows);
  return e;
}

SurveyEval MergeSurveyEvals(const std::vector<SurveyEval>& shards) {
  if (shards.empty()) throw std::invalid_argument("merge: no survey_eval shards");
  const SurveyEval& first = shards.front();
  const SurveyEvalOptions& f = first.options;
  SurveyEval merged = first;
  merged.rows = eval_internal::JoinShardRows(
      shards, "survey_eval", f.shard_count, f.trials,
      [](const SurveyEval& s) { return s.options.shard_index; },
      [&](const SurveyEval& s) {
        const SurveyEvalOptions& o = s.options;
        return s.dataset == first.dataset && s.frame == first.frame && s.map == first.map &&
               s.matcher == first.matcher && o.trials == f.trials && o.seed == f.seed &&
               o.max_offset_m == f.max_offset_m && o.shard_count == f.shard_count;
      },
      "dataset, frame, map, matcher, trials, seed, offset or shard count", &SurveyEval::rows,
      [](const SurveyTrial& r) { return r.trial; }, "trial", &merged.warnings);
  merged.options.shard_index = 0;
  merged.options.shard_count = 1;
  merged.summary = SummarizeSurveyTrials(merged.options, merged.rows);
  return merged;
}

}  // namespace camreloc
