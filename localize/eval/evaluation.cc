#include "localize/eval/evaluation.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <set>
#include <sstream>
#include <stdexcept>

#include "localize/eval/row_value.h"
#include "localize/statistics.h"
#include "map/io/atomic_file.h"
#include "map/io/scan_io.h"
#include "map/lidar_beams.h"
#include "map/render/frame_view.h"
#include "map/rigid_transform.h"

namespace camreloc {
namespace {

using nlohmann::json;

Eigen::Isometry3d PoseFromJson(const json& j, const std::string& where) {
  if (!j.is_array()) throw std::runtime_error(where + ": expected 16 numbers (4x4 row-major)");
  std::vector<double> m;
  for (std::size_t i = 0; i < j.size(); ++i) {
    if (!j[i].is_number())
      throw std::runtime_error(where + ": entry " + std::to_string(i) + " is not a number");
    m.push_back(j[i].get<double>());
  }
  Eigen::Isometry3d T;
  std::string why;
  if (!ParseRigidRowMajor(m, &T, &why)) throw std::runtime_error(where + ": " + why);
  return T;
}

}  // namespace

std::map<std::pair<std::string, int>, Eigen::Isometry3d> ReadEvalPriors(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open priors file");
  json j;
  try {
    in >> j;
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": not valid JSON (" + e.what() + ")");
  }
  if (!j.contains("samples") || !j["samples"].is_array())
    throw std::runtime_error(path + ": missing array 'samples'");
  std::map<std::pair<std::string, int>, Eigen::Isometry3d> priors;
  for (std::size_t i = 0; i < j["samples"].size(); ++i) {
    const json& s = j["samples"][i];
    const std::string where = path + ": samples[" + std::to_string(i) + "]";
    if (!s.contains("frame") || !s.contains("trial") || !s.contains("prior_cam_from_map")) {
      throw std::runtime_error(where + ": needs frame, trial and prior_cam_from_map");
    }
    priors[{s["frame"].get<std::string>(), s["trial"].get<int>()}] =
        PoseFromJson(s["prior_cam_from_map"], where + ".prior_cam_from_map");
  }
  return priors;
}

namespace {

constexpr double kUndefined = std::numeric_limits<double>::quiet_NaN();

// A number for summary.json: null when undefined (NaN), "inf" / "-inf" when infinite.
json JsonNumber(double x) {
  if (std::isnan(x)) return nullptr;
  if (std::isinf(x)) return x > 0 ? "inf" : "-inf";
  return x;
}

void MeanStd(const std::vector<double>& v, double* mean, double* std_dev) {
  *mean = *std_dev = v.empty() ? kUndefined : 0.0;
  if (v.empty()) return;
  for (double x : v) *mean += x / v.size();
  for (double x : v) *std_dev += (x - *mean) * (x - *mean) / v.size();
  *std_dev = std::sqrt(*std_dev);
}

bool Within(const PoseError& e, double deg, double m) {
  return e.rotation_deg < deg && e.center_m < m;
}

struct Query {
  Eigen::Isometry3d cam_from_map_gt;
  Eigen::Vector3d up_in_map;
};

Query PrepareQuery(const Frame& frame, bool map_mode) {
  Query q;
  if (map_mode) {
    if (!frame.map_from_lidar)
      throw std::runtime_error("frame '" + frame.id +
                               "': map mode needs map_from_lidar ground truth");
    q.cam_from_map_gt = FrameCamFromMap(frame);
    q.up_in_map = frame.map_from_lidar->linear() * Eigen::Vector3d::UnitZ();
  } else {
    q.cam_from_map_gt = frame.cam_from_lidar;
    q.up_in_map = Eigen::Vector3d::UnitZ();  // the lidar's z axis
  }
  return q;
}

}  // namespace

void EvalOptions::Check() const {
  perturbation.Check();
  localizer.Check();
  if (trials < 1) throw std::invalid_argument("EvalOptions.trials must be >= 1");
  if (shard_count < 1 || shard_index < 0 || shard_index >= shard_count)
    throw std::invalid_argument("EvalOptions.shard_index / shard_count: need 0 <= index < count");
  if (beams < 0)
    throw std::invalid_argument("EvalOptions.beams must be >= 0 (0: the scan as read)");
  if (source_beams < 1) throw std::invalid_argument("EvalOptions.source_beams must be >= 1");
  if (beams > 0 && !map_dir.empty())
    throw std::invalid_argument("EvalOptions.beams applies to single-frame mode only, not a map");
  trajectory.Check();
}

EvalSummary Summarize(const std::vector<EvalSample>& samples) {
  EvalSummary s;
  s.n = static_cast<int>(samples.size());
  std::vector<double> et, er, et_paper, total, render, match, pnp, finish, at_gt, inliers;
  int ok_precise = 0, a5 = 0, a2 = 0, a1 = 0, p5 = 0, p2 = 0, e2 = 0;
  for (const EvalSample& x : samples) {
    total.push_back(x.result.timings.total_ms);
    render.push_back(x.result.timings.render_ms);
    match.push_back(x.result.timings.match_ms);
    pnp.push_back(x.result.timings.pnp_ms);
    finish.push_back(x.result.timings.finish_ms);
    if (x.inliers_at_gt >= 0) {
      at_gt.push_back(x.inliers_at_gt);
      inliers.push_back(x.result.num_inliers);
    }
    p5 += Within(x.prior_error, 5.0, 2.0);
    p2 += Within(x.prior_error, 2.0, 0.5);
    e2 += Within(x.error, 2.0, 0.5);
    if (!x.result.success) {
      ++s.failures;
      continue;
    }
    et.push_back(x.error.center_m);
    er.push_back(x.error.rotation_deg);
    et_paper.push_back(x.error.translation_m);
    a5 += Within(x.error, 5.0, 2.0);
    a2 += Within(x.error, 2.0, 0.5);
    a1 += Within(x.error, 1.0, 0.25);
    ok_precise += Within(x.error, 2.0, 0.5);
  }
  const double n = std::max(1, s.n);
  const int successes = s.n - s.failures;
  s.success_rate = successes / n;
  s.success_precision_2deg_0p5m =
      successes > 0 ? static_cast<double>(ok_precise) / successes : kUndefined;
  MeanStd(et, &s.e_t_mean_m, &s.e_t_std_m);
  MeanStd(er, &s.e_r_mean_deg, &s.e_r_std_deg);
  double unused;
  MeanStd(et_paper, &s.e_t_paper_mean_m, &unused);
  s.e_t_median_m = Median(et);
  s.e_r_median_deg = Median(er);
  s.acc_5deg_2m = a5 / n;
  s.acc_2deg_0p5m = a2 / n;
  s.acc_1deg_0p25m = a1 / n;
  s.prior_acc_5deg_2m = p5 / n;
  s.prior_acc_2deg_0p5m = p2 / n;
  s.estimate_acc_2deg_0p5m = e2 / n;
  const auto median_or_zero = [](const std::vector<double>& v) {
    return v.empty() ? 0.0 : Median(v);
  };
  s.time_ms_median = median_or_zero(total);
  s.render_ms_median = median_or_zero(render);
  s.match_ms_median = median_or_zero(match);
  s.pnp_ms_median = median_or_zero(pnp);
  s.finish_ms_median = median_or_zero(finish);
  s.inliers_at_gt_median = Median(at_gt);
  s.inliers_median = Median(inliers);
  return s;
}

int InliersAtPose(const LocalizationResult& result, const Camera& camera,
                  const Eigen::Isometry3d& cam_from_map_gt) {
  if (result.match_points_in_map.empty() ||
      result.match_points_in_map.size() != result.matches.size())
    return -1;
  const Camera at_scale = result.match_scale == 1.0 ? camera : camera.Scaled(result.match_scale);
  int consistent = 0;
  for (std::size_t k = 0; k < result.matches.size(); ++k) {
    Eigen::Vector2d uv;
    if (at_scale.Project(cam_from_map_gt * result.match_points_in_map[k], &uv) &&
        (uv - result.matches[k].query_px).norm() <= result.inlier_threshold_px)
      ++consistent;
  }
  return consistent;
}

EvalReport RunEvaluation(const EvalOptions& options, const std::vector<Frame>& frames,
                         const EvalProgress& progress) {
  options.Check();
  const bool map_mode = !options.map_dir.empty();
  const std::vector<const Frame*> selected = FramesWithIds(frames, options.frame_ids, "");
  const auto priors = options.priors_file.empty() ? decltype(ReadEvalPriors("")){}
                                                  : ReadEvalPriors(options.priors_file);
  std::unique_ptr<TiledMap> map;
  if (map_mode) map = std::make_unique<TiledMap>(options.map_dir);
  EvalReport report;
  report.matcher = options.localizer.matcher.type;
  report.protocol =
      options.perturbation.protocol == PerturbationProtocol::kPaper ? "paper" : "cmrnet";
  report.mode = map_mode ? "map" : "single-frame";
  LocalizerOptions localizer_options = options.localizer;
  if (options.prior_sigmas_from_protocol && localizer_options.prior_tilt_sigma_deg == 0.0 &&
      localizer_options.prior_height_sigma_m == 0.0) {
    PriorSigmasOfProtocol(options.perturbation, &localizer_options.prior_tilt_sigma_deg,
                          &localizer_options.prior_height_sigma_m);
  }
  if (options.prior_sigmas_from_protocol && localizer_options.tilt_offsets_deg.empty())
    localizer_options.tilt_offsets_deg = TiltOffsetsOfProtocol(options.perturbation);
  report.tilt_offsets_deg = TiltHypothesesDeg(localizer_options);
  report.prior_tilt_sigma_deg = localizer_options.prior_tilt_sigma_deg;
  report.prior_height_sigma_m = localizer_options.prior_height_sigma_m;
  const bool use_trajectory =
      map_mode && options.trajectory_prior && localizer_options.prior_tilt_sigma_deg == 0.0 &&
      localizer_options.prior_height_sigma_m == 0.0 && !map->scan_poses().empty();
  // The queries on the trajectory know their tilt: they also get the protocol's sideways
  // hypotheses (with the tilt hypotheses of single-frame cmrnet runs they would cost 3 x 5 times
  // the hypotheses: kuixu3 89 s per query beside a test run, 7 correct + 1 wrong of 12).
  LocalizerOptions trajectory_options = localizer_options;
  trajectory_options.prior_tilt_sigma_deg = options.trajectory.tilt_sigma_deg;
  trajectory_options.prior_height_sigma_m = options.trajectory.height_sigma_m;
  if (options.prior_sigmas_from_protocol && options.lateral_from_protocol)
    trajectory_options.lateral_offsets_m = LateralOffsetsOfProtocol(options.perturbation);
  report.lateral_offsets_m = localizer_options.lateral_offsets_m;
  report.retry_forward_offsets_m = localizer_options.retry_forward_offsets_m;
  report.map_scans = localizer_options.map_scans;
  report.max_scan_offset_m = localizer_options.max_scan_offset_m;
  report.retry_map_scans = localizer_options.retry_map_scans;
  if (use_trajectory) {  // the hypotheses of the queries on the trajectory
    report.tilt_offsets_deg = TiltHypothesesDeg(trajectory_options);
    report.lateral_offsets_m = trajectory_options.lateral_offsets_m;
    report.trajectory_prior = true;
    report.trajectory_tilt_sigma_deg = options.trajectory.tilt_sigma_deg;
    report.trajectory_height_sigma_m = options.trajectory.height_sigma_m;
  }
  report.shard_index = options.shard_index;
  report.shard_count = options.shard_count;
  report.beams = options.beams;
  const auto in_shard = [&](std::size_t k, int trial) {
    return static_cast<int>((k * options.trials + trial) % options.shard_count) ==
           options.shard_index;
  };
  std::size_t total = 0;
  for (std::size_t k = 0; k < selected.size(); ++k)
    for (int trial = 0; trial < options.trials; ++trial) total += in_shard(k, trial);
  for (std::size_t k = 0; k < selected.size(); ++k) {
    const Frame& frame = *selected[k];
    bool any = false;
    for (int trial = 0; trial < options.trials; ++trial) any = any || in_shard(k, trial);
    if (!any) continue;
    const Query q = PrepareQuery(frame, map_mode);
    const cv::Mat image = cv::imread(frame.image_path, cv::IMREAD_GRAYSCALE);
    if (image.empty()) throw std::runtime_error(frame.image_path + ": cannot read image");
    LocalizerOptions lo = localizer_options;
    lo.up_in_map = q.up_in_map;
    const Localizer localizer(lo);
    std::unique_ptr<Localizer> on_trajectory;  // the priors given tilt and height, when needed
    if (k == 0 && !localizer.finish_matcher().empty())
      report.matcher += "+" + localizer.finish_matcher();
    const MapSource source = options.beams > 0
                                 ? MapSourceFromClouds({std::make_shared<PointCloud>(
                                       KeepBeams(ReadScan(frame.scan_path, frame.scan_options),
                                                 options.source_beams, options.beams))})
                                 : MapSourceForFrame(frame, map.get());
    PerturbationOptions po = options.perturbation;
    po.up_in_map = q.up_in_map;
    for (int trial = 0; trial < options.trials; ++trial) {
      if (!in_shard(k, trial)) continue;
      EvalSample s;
      s.frame_id = frame.id;
      s.trial = trial;
      s.index = static_cast<int>(k * options.trials + trial);
      s.cam_from_map_gt = q.cam_from_map_gt;
      if (!options.priors_file.empty()) {
        const auto it = priors.find({frame.id, trial});
        if (it == priors.end()) {
          throw std::runtime_error(options.priors_file + ": no prior for frame '" + frame.id +
                                   "' trial " + std::to_string(trial));
        }
        s.prior = it->second;
      } else {
        std::seed_seq seq{static_cast<std::uint64_t>(options.seed), static_cast<std::uint64_t>(k),
                          static_cast<std::uint64_t>(trial)};
        std::mt19937_64 rng(seq);
        s.prior = SamplePrior(po, q.cam_from_map_gt, &rng);
      }
      TrajectoryPrior tp;
      if (use_trajectory)
        tp =
            PriorOnTrajectory(map->scan_poses(), frame.cam_from_lidar, s.prior, options.trajectory);
      if (tp.applied) {
        if (!on_trajectory) {
          LocalizerOptions lt = trajectory_options;
          lt.up_in_map = q.up_in_map;
          on_trajectory = std::make_unique<Localizer>(lt);
        }
        s.trajectory_prior = tp.cam_from_map;
        s.result = on_trajectory->Localize(source, frame.camera, image, tp.cam_from_map);
      } else {
        s.result = localizer.Localize(source, frame.camera, image, s.prior);
      }
      s.error = ComputePoseError(s.result.cam_from_map, s.cam_from_map_gt);
      s.inliers_at_gt = InliersAtPose(s.result, frame.camera, s.cam_from_map_gt);
      s.prior_error = ComputePoseError(s.prior, s.cam_from_map_gt);
      report.samples.push_back(std::move(s));
      if (progress) progress(report.samples.size(), total);
    }
  }
  report.summary = Summarize(report.samples);
  return report;
}

namespace {

// A row's number: null -> NaN, "inf" / "-inf" -> infinities (JsonNumber's inverse).
double RowNumber(const json& row, const char* key, const std::string& where) {
  if (!row.contains(key)) throw std::runtime_error(where + "." + key + ": missing");
  const json& v = row[key];
  if (v.is_null()) return kUndefined;
  if (v.is_string() && (v == "inf" || v == "-inf"))
    return v == "inf" ? std::numeric_limits<double>::infinity()
                      : -std::numeric_limits<double>::infinity();
  if (!v.is_number()) throw std::runtime_error(where + "." + key + ": not a number");
  return v.get<double>();
}

using eval_internal::RowValue;

}  // namespace

EvalReport ReadEvalReport(const std::string& path) {
  const json j = eval_internal::ReadJsonFile(path);
  EvalReport r;
  r.dataset = RowValue<std::string>(j, "dataset", path);
  r.matcher = RowValue<std::string>(j, "matcher", path);
  r.protocol = RowValue<std::string>(j, "protocol", path);
  r.mode = RowValue<std::string>(j, "mode", path);
  if (j.contains("prior_sigmas")) {  // older summaries: none given
    r.prior_tilt_sigma_deg =
        RowValue<double>(j["prior_sigmas"], "tilt_deg", path + ": prior_sigmas");
    r.prior_height_sigma_m =
        RowValue<double>(j["prior_sigmas"], "height_m", path + ": prior_sigmas");
  }
  if (j.contains("tilt_hypotheses_deg"))  // older summaries: none
    r.tilt_offsets_deg = RowValue<std::vector<double>>(j, "tilt_hypotheses_deg", path);
  if (j.contains("lateral_hypotheses_m"))  // older summaries: {0}
    r.lateral_offsets_m = RowValue<std::vector<double>>(j, "lateral_hypotheses_m", path);
  if (j.contains("retry_forward_m"))  // older summaries: none
    r.retry_forward_offsets_m = RowValue<std::vector<double>>(j, "retry_forward_m", path);
  if (j.contains("beams")) r.beams = RowValue<int>(j, "beams", path);  // older summaries: 0
  if (j.contains("map_scans")) {  // older summaries: the whole map
    if (j["map_scans"].is_string() && j["map_scans"].get<std::string>() == "auto")
      r.map_scans = kAgreeingScans;
    else
      r.map_scans = RowValue<int>(j, "map_scans", path);
    r.max_scan_offset_m = RowValue<double>(j, "max_scan_offset_m", path);
  }
  if (j.contains("retry_map_scans"))  // older summaries: none
    r.retry_map_scans = RowValue<int>(j, "retry_map_scans", path);
  if (j.contains("trajectory_prior") && !j["trajectory_prior"].is_null()) {  // older: none
    r.trajectory_prior = true;
    r.trajectory_tilt_sigma_deg =
        RowValue<double>(j["trajectory_prior"], "tilt_deg", path + ": trajectory_prior");
    r.trajectory_height_sigma_m =
        RowValue<double>(j["trajectory_prior"], "height_m", path + ": trajectory_prior");
  }
  if (j.contains("shard")) {
    r.shard_index = RowValue<int>(j["shard"], "index", path + ": shard");
    r.shard_count = RowValue<int>(j["shard"], "count", path + ": shard");
  }
  r.software = eval_internal::SoftwarePairs(j);
  if (!j.contains("samples") || !j["samples"].is_array())
    throw std::runtime_error(path + ": missing array 'samples'");
  for (std::size_t i = 0; i < j["samples"].size(); ++i) {
    const json& row = j["samples"][i];
    const std::string w = path + ": samples[" + std::to_string(i) + "]";
    EvalSample x;
    x.frame_id = RowValue<std::string>(row, "frame", w);
    x.trial = RowValue<int>(row, "trial", w);
    x.index = RowValue<int>(row, "index", w);
    LocalizationResult& res = x.result;
    res.success = RowValue<bool>(row, "success", w);
    res.failure_reason = RowValue<std::string>(row, "failure_reason", w);
    res.verdict_source = RowValue<std::string>(row, "verdict_source", w);
    res.final_matcher = RowValue<std::string>(row, "final_matcher", w);
    if (row.contains("finish_start"))  // absent in summaries before session 31
      res.finish_start = RowValue<std::string>(row, "finish_start", w);
    if (row.contains("hypothesis"))  // absent in summaries before session 34
      res.hypothesis = RowValue<int>(row, "hypothesis", w);
    if (row.contains("map_scans"))  // absent in summaries before session 43
      res.map_scans = RowValue<int>(row, "map_scans", w);
    if (row.contains("retried_map_scans"))  // absent before session 44
      res.retried_map_scans = RowValue<bool>(row, "retried_map_scans", w);
    res.num_matches = RowValue<int>(row, "matches", w);
    res.num_inliers = RowValue<int>(row, "inliers", w);
    res.num_raw_matches = RowValue<int>(row, "raw_matches", w);
    res.iterations = RowValue<int>(row, "iterations", w);
    res.spread = RowNumber(row, "spread", w);
    res.rms_reproj_error_px = RowNumber(row, "rms_reproj_error_px", w);
    res.final_update_deg = RowNumber(row, "final_update_deg", w);
    res.final_update_m = RowNumber(row, "final_update_m", w);
    res.sigma_rotation_deg = RowNumber(row, "sigma_rotation_deg", w);
    res.sigma_translation_m = RowNumber(row, "sigma_translation_m", w);
    res.reproduction_deg = RowNumber(row, "reproduction_deg", w);
    res.reproduction_m = RowNumber(row, "reproduction_m", w);
    if (row.contains("along_competitor_inliers")) {  // absent in summaries before session 35
      res.along_competitor_inliers = RowValue<int>(row, "along_competitor_inliers", w);
      res.along_competitor_m = RowNumber(row, "along_competitor_m", w);
      res.along_switch_m = RowNumber(row, "along_switch_m", w);
    }
    res.timings.total_ms = RowNumber(row, "time_ms", w);
    res.timings.render_ms = RowNumber(row, "render_ms", w);
    res.timings.match_ms = RowNumber(row, "match_ms", w);
    res.timings.pnp_ms = RowNumber(row, "pnp_ms", w);
    if (row.contains("finish_ms"))  // absent in summaries before session 31
      res.timings.finish_ms = RowNumber(row, "finish_ms", w);
    x.inliers_at_gt = RowValue<int>(row, "inliers_at_gt", w);
    x.error.rotation_deg = RowNumber(row, "e_r_deg", w);
    x.error.center_m = RowNumber(row, "e_t_m", w);
    x.error.translation_m = RowNumber(row, "e_t_paper_m", w);
    x.prior_error.rotation_deg = RowNumber(row, "prior_e_r_deg", w);
    x.prior_error.center_m = RowNumber(row, "prior_e_t_m", w);
    x.prior = PoseFromJson(row.value("prior_cam_from_map", json()), w + ".prior_cam_from_map");
    if (row.contains("trajectory_prior_cam_from_map") &&
        !row["trajectory_prior_cam_from_map"].is_null()) {
      x.trajectory_prior =
          PoseFromJson(row["trajectory_prior_cam_from_map"], w + ".trajectory_prior_cam_from_map");
    }
    res.cam_from_map = PoseFromJson(row.value("cam_from_map", json()), w + ".cam_from_map");
    x.cam_from_map_gt = PoseFromJson(row.value("cam_from_map_gt", json()), w + ".cam_from_map_gt");
    r.samples.push_back(std::move(x));
  }
  r.summary = Summarize(r.samples);
  return r;
}

EvalReport MergeEvalReports(const std::vector<EvalReport>& shards) {
  if (shards.empty()) throw std::invalid_argument("merge: no shards");
  const EvalReport& first = shards.front();
  const int count = first.shard_count;
  std::set<int> seen_shards, seen_samples;
  EvalReport merged = first;
  merged.samples.clear();
  merged.shard_index = 0;
  merged.shard_count = 1;
  for (std::size_t s = 0; s < shards.size(); ++s) {
    const EvalReport& r = shards[s];
    const std::string which = "merge: shard " + std::to_string(r.shard_index) + "/" +
                              std::to_string(r.shard_count) + " (input " + std::to_string(s + 1) +
                              ")";
    if (r.dataset != first.dataset || r.matcher != first.matcher || r.protocol != first.protocol ||
        r.mode != first.mode || r.shard_count != count ||
        r.prior_tilt_sigma_deg != first.prior_tilt_sigma_deg ||
        r.prior_height_sigma_m != first.prior_height_sigma_m ||
        r.tilt_offsets_deg != first.tilt_offsets_deg || r.beams != first.beams ||
        r.lateral_offsets_m != first.lateral_offsets_m ||
        r.retry_forward_offsets_m != first.retry_forward_offsets_m ||
        r.map_scans != first.map_scans || r.max_scan_offset_m != first.max_scan_offset_m ||
        r.retry_map_scans != first.retry_map_scans ||
        r.trajectory_prior != first.trajectory_prior ||
        r.trajectory_tilt_sigma_deg != first.trajectory_tilt_sigma_deg ||
        r.trajectory_height_sigma_m != first.trajectory_height_sigma_m)
      throw std::invalid_argument(
          which +
          ": another run (dataset, matcher, protocol, mode, prior sigmas, "
          "tilt hypotheses, lateral hypotheses, retry along the view, map scans, "
          "trajectory prior, beams or "
          "shard count differ from the first "
          "input's)");
    if (!seen_shards.insert(r.shard_index).second)
      throw std::invalid_argument(which + ": given twice");
    for (const EvalSample& x : r.samples) {
      if (x.index % count != r.shard_index)
        throw std::invalid_argument(which + ": sample " + std::to_string(x.index) +
                                    " does not belong to this shard");
      if (!seen_samples.insert(x.index).second)
        throw std::invalid_argument(which + ": sample " + std::to_string(x.index) + " twice");
      merged.samples.push_back(x);
    }
  }
  if (static_cast<int>(seen_shards.size()) != count) {
    std::string missing;
    for (int i = 0; i < count; ++i)
      if (!seen_shards.count(i)) missing += (missing.empty() ? "" : ", ") + std::to_string(i);
    throw std::invalid_argument("merge: shard(s) " + missing + " of " + std::to_string(count) +
                                " missing");
  }
  std::sort(merged.samples.begin(), merged.samples.end(),
            [](const EvalSample& a, const EvalSample& b) { return a.index < b.index; });
  merged.summary = Summarize(merged.samples);
  return merged;
}

std::string ResultFileKind(const std::string& path) { return eval_internal::ResultFileKind(path); }

void ParseShard(const std::string& text, int* index, int* count) {
  const std::size_t slash = text.find('/');
  try {
    if (slash == std::string::npos) throw std::invalid_argument("");
    std::size_t a = 0, b = 0;
    *index = std::stoi(text.substr(0, slash), &a);
    *count = std::stoi(text.substr(slash + 1), &b);
    if (a != slash || b != text.size() - slash - 1 || *count < 1 || *index < 0 || *index >= *count)
      throw std::invalid_argument("");
  } catch (const std::exception&) {
    throw std::invalid_argument("--shard '" + text + "': expected I/N with 0 <= I < N");
  }
}

std::string WriteEvalReport(const EvalReport& report, const std::string& dir) {
  namespace fs = std::filesystem;
  fs::create_directories(dir);
  const EvalSummary& s = report.summary;
  json j;
  j["dataset"] = report.dataset;
  j["matcher"] = report.matcher;
  j["protocol"] = report.protocol;
  j["mode"] = report.mode;
  j["prior_sigmas"] = {{"tilt_deg", report.prior_tilt_sigma_deg},
                       {"height_m", report.prior_height_sigma_m}};
  j["tilt_hypotheses_deg"] = report.tilt_offsets_deg;
  j["lateral_hypotheses_m"] = report.lateral_offsets_m;
  j["retry_forward_m"] = report.retry_forward_offsets_m;
  j["trajectory_prior"] = report.trajectory_prior
                              ? json{{"tilt_deg", report.trajectory_tilt_sigma_deg},
                                     {"height_m", report.trajectory_height_sigma_m}}
                              : json();
  j["beams"] = report.beams;
  j["map_scans"] = report.map_scans == kAgreeingScans ? json("auto") : json(report.map_scans);
  j["max_scan_offset_m"] = report.max_scan_offset_m;
  j["retry_map_scans"] = report.retry_map_scans;
  j["shard"] = {{"index", report.shard_index}, {"count", report.shard_count}};
  std::set<std::string> verdicts;
  for (const EvalSample& x : report.samples) {
    if (!x.result.verdict_source.empty()) verdicts.insert(x.result.verdict_source);
  }
  j["verdict"] = std::vector<std::string>(verdicts.begin(), verdicts.end());
  j["n"] = s.n;
  j["failures"] = s.failures;
  j["success_rate"] = s.success_rate;
  j["success_precision_2deg_0p5m"] = s.success_precision_2deg_0p5m;
  j["e_t_mean_m"] = s.e_t_mean_m;
  j["e_t_std_m"] = s.e_t_std_m;
  j["e_t_median_m"] = s.e_t_median_m;
  j["e_t_paper_mean_m"] = s.e_t_paper_mean_m;
  j["e_r_mean_deg"] = s.e_r_mean_deg;
  j["e_r_std_deg"] = s.e_r_std_deg;
  j["e_r_median_deg"] = s.e_r_median_deg;
  j["acc_5deg_2m"] = s.acc_5deg_2m;
  j["acc_2deg_0p5m"] = s.acc_2deg_0p5m;
  j["acc_1deg_0p25m"] = s.acc_1deg_0p25m;
  j["prior_acc_5deg_2m"] = s.prior_acc_5deg_2m;
  j["prior_acc_2deg_0p5m"] = s.prior_acc_2deg_0p5m;
  j["estimate_acc_2deg_0p5m"] = s.estimate_acc_2deg_0p5m;
  j["time_ms_median"] = s.time_ms_median;
  j["render_ms_median"] = s.render_ms_median;
  j["match_ms_median"] = s.match_ms_median;
  j["pnp_ms_median"] = s.pnp_ms_median;
  j["finish_ms_median"] = s.finish_ms_median;
  j["inliers_at_gt_median"] = s.inliers_at_gt_median;
  j["inliers_median"] = s.inliers_median;
  j["camreloc"] = json::object();
  for (const auto& [key, value] : report.software) j["camreloc"][key] = value;
  j["warnings"] = report.warnings;
  j["samples"] = json::array();
  for (const EvalSample& x : report.samples) {
    j["samples"].push_back({{"frame", x.frame_id},
                            {"trial", x.trial},
                            {"index", x.index},
                            {"verdict_source", x.result.verdict_source},
                            {"e_t_paper_m", x.error.translation_m},
                            {"render_ms", x.result.timings.render_ms},
                            {"match_ms", x.result.timings.match_ms},
                            {"pnp_ms", x.result.timings.pnp_ms},
                            {"finish_ms", x.result.timings.finish_ms},
                            {"success", x.result.success},
                            {"failure_reason", x.result.failure_reason},
                            {"e_r_deg", x.error.rotation_deg},
                            {"e_t_m", x.error.center_m},
                            {"prior_e_r_deg", x.prior_error.rotation_deg},
                            {"prior_e_t_m", x.prior_error.center_m},
                            {"matches", x.result.num_matches},
                            {"inliers", x.result.num_inliers},
                            {"raw_matches", x.result.num_raw_matches},
                            {"inliers_at_gt", x.inliers_at_gt},
                            {"iterations", x.result.iterations},
                            {"final_matcher", x.result.final_matcher},
                            {"finish_start", x.result.finish_start},
                            {"hypothesis", x.result.hypothesis},
                            {"map_scans", x.result.map_scans},
                            {"retried_map_scans", x.result.retried_map_scans},
                            {"spread", x.result.spread},
                            {"rms_reproj_error_px", x.result.rms_reproj_error_px},
                            {"final_update_deg", x.result.final_update_deg},
                            {"final_update_m", x.result.final_update_m},
                            {"sigma_rotation_deg", x.result.sigma_rotation_deg},
                            {"sigma_translation_m", x.result.sigma_translation_m},
                            {"reproduction_deg", JsonNumber(x.result.reproduction_deg)},
                            {"reproduction_m", JsonNumber(x.result.reproduction_m)},
                            {"along_competitor_inliers", x.result.along_competitor_inliers},
                            {"along_competitor_m", JsonNumber(x.result.along_competitor_m)},
                            {"along_switch_m", JsonNumber(x.result.along_switch_m)},
                            {"time_ms", x.result.timings.total_ms},
                            {"prior_cam_from_map", RowMajor(x.prior)},
                            {"trajectory_prior_cam_from_map",
                             x.trajectory_prior ? json(RowMajor(*x.trajectory_prior)) : json()},
                            {"cam_from_map", RowMajor(x.result.cam_from_map)},
                            {"cam_from_map_gt", RowMajor(x.cam_from_map_gt)}});
  }
  auto write = [&](const std::string& name, const std::string& text) {
    WriteFileAtomic(dir + "/" + name, text);
  };
  write("summary.json", j.dump(2) + "\n");
  // Undefined statistics (nothing succeeded) read "-" in the table and the summary line.
  const auto num = [](double x) {
    if (std::isnan(x)) return std::string("-");
    char buf[32];
    std::snprintf(buf, sizeof(buf), "%.3f", x);
    return std::string(buf);
  };
  std::ostringstream md;
  md.precision(3);
  md << std::fixed;
  md << "| dataset | mode | protocol | matcher | n | success | precision(2deg/0.5m) | e_r median "
        "(deg) | e_t median (m) "
        "| e_r mean (deg) | e_t mean (m) | Acc 5deg/2m | Acc 2deg/0.5m | Acc 1deg/0.25m | prior "
        "Acc 5/2 | time median (ms) |\n"
     << "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
     << "| " << report.dataset << " | " << report.mode << " | " << report.protocol << " | "
     << report.matcher << " | " << s.n << " | " << s.success_rate << " | "
     << num(s.success_precision_2deg_0p5m) << " | " << num(s.e_r_median_deg) << " | "
     << num(s.e_t_median_m) << " | " << num(s.e_r_mean_deg) << " | " << num(s.e_t_mean_m) << " | "
     << s.acc_5deg_2m << " | " << s.acc_2deg_0p5m << " | " << s.acc_1deg_0p25m << " | "
     << s.prior_acc_5deg_2m << " | " << s.time_ms_median << " |\n";
  write("summary.md", md.str());
  std::ostringstream line;
  line.precision(3);
  line << std::fixed << "eval " << report.matcher << " " << report.protocol << " " << report.mode;
  if (report.prior_tilt_sigma_deg > 0.0 || report.prior_height_sigma_m > 0.0) {
    line << " prior-sigmas=" << report.prior_tilt_sigma_deg << "deg/" << report.prior_height_sigma_m
         << "m";
  }
  if (!report.tilt_offsets_deg.empty()) {
    line << " tilt-hypotheses=";
    for (std::size_t k = 0; k < report.tilt_offsets_deg.size(); ++k)
      line << (k ? "," : "") << report.tilt_offsets_deg[k];
  }
  if (report.lateral_offsets_m != std::vector<double>{0.0}) {
    line << " lateral-hypotheses=";
    for (std::size_t k = 0; k < report.lateral_offsets_m.size(); ++k)
      line << (k ? "," : "") << report.lateral_offsets_m[k];
  }
  if (!report.retry_forward_offsets_m.empty()) {
    line << " retry-forward=";
    for (std::size_t k = 0; k < report.retry_forward_offsets_m.size(); ++k)
      line << (k ? "," : "") << report.retry_forward_offsets_m[k];
  }
  if (report.trajectory_prior) {
    int applied = 0;
    for (const EvalSample& x : report.samples) applied += x.trajectory_prior.has_value();
    line << " trajectory-prior=" << report.trajectory_tilt_sigma_deg << "deg/"
         << report.trajectory_height_sigma_m << "m(" << applied << ")";
  }
  if (report.beams > 0) line << " beams=" << report.beams;
  line << ": n=" << s.n << " success=" << s.success_rate
       << " precision=" << num(s.success_precision_2deg_0p5m) << " Acc(5/2)=" << s.acc_5deg_2m
       << " Acc(2/0.5)=" << s.acc_2deg_0p5m << " Acc(1/0.25)=" << s.acc_1deg_0p25m
       << " estimates(2/0.5)=" << s.estimate_acc_2deg_0p5m << " e_r_med=" << num(s.e_r_median_deg)
       << "deg e_t_med=" << num(s.e_t_median_m) << "m time_med=" << s.time_ms_median << "ms";
  return line.str();
}

}  // namespace camreloc
