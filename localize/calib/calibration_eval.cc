#include "localize/calib/calibration_eval.h"

#include <algorithm>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <stdexcept>

#include "localize/statistics.h"
#include "map/io/atomic_file.h"
#include "map/lidar_beams.h"

namespace camreloc {
namespace {

using nlohmann::json;

bool Accepted(CalibrationVerdict v) { return v != CalibrationVerdict::kUnreliable; }

bool Within(const PoseError& e, double deg, double m) {
  return e.rotation_deg < deg && e.center_m < m;
}

json Number(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

json ErrorJson(const PoseError& e) {
  return {{"e_r_deg", Number(e.rotation_deg)}, {"e_t_cm", Number(100.0 * e.center_m)}};
}

std::string Cell(double v, int precision = 2) {
  if (!std::isfinite(v)) return "-";
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(precision);
  s << v;
  return s.str();
}

}  // namespace

void CalibrationEvalOptions::Check() const {
  calibration.Check();
  perturbation.Check();
  if (trials < 1) throw std::invalid_argument("CalibrationEvalOptions.trials: must be >= 1");
  if (beams.empty()) throw std::invalid_argument("CalibrationEvalOptions.beams: empty");
  for (int b : beams)
    if (b < 1) throw std::invalid_argument("CalibrationEvalOptions.beams: must be >= 1");
  if (source_beams < 1)
    throw std::invalid_argument("CalibrationEvalOptions.source_beams: must be >= 1");
}

CalibrationEvalReport RunCalibrationEvaluation(const CalibrationEvalOptions& options,
                                               const std::vector<CalibrationFrame>& frames,
                                               const CalibrationEvalProgress& progress) {
  options.Check();
  if (frames.empty()) throw std::invalid_argument("RunCalibrationEvaluation: no frames");
  CalibrationEvalReport report;
  report.matcher = options.calibration.localizer.matcher.type;
  report.protocol =
      options.perturbation.protocol == PerturbationProtocol::kPaper ? "paper" : "cmrnet";
  PerturbationOptions po = options.perturbation;
  po.up_in_map = Eigen::Vector3d::UnitZ();  // the LiDAR's z axis
  const std::size_t per_frame = options.check_at_truth ? 2 : 1;
  const std::size_t total = options.beams.size() * options.trials * frames.size() * per_frame;
  std::size_t done = 0;
  const std::vector<CameraGroup> groups = GroupFramesByCamera(frames);
  for (int beams : options.beams) {
    std::vector<CalibrationFrame> sparse = frames;
    for (CalibrationFrame& f : sparse)
      f.scan = std::make_shared<PointCloud>(KeepBeams(*f.scan, options.source_beams, beams));
    std::vector<CalibrationEvalTrial> trials;
    for (int trial = 0; trial < options.trials; ++trial) {
      std::seed_seq seq{static_cast<std::uint64_t>(options.seed),
                        static_cast<std::uint64_t>(trial)};
      std::mt19937_64 rng(seq);
      // Each camera of the rig is decalibrated by its own draw and calibrated on its own.
      for (const CameraGroup& group : groups) {
        const Eigen::Isometry3d truth0 = sparse[group.frames.front()].cam_from_lidar_init;
        const Eigen::Isometry3d perturbation = SamplePrior(po, truth0, &rng) * truth0.inverse();
        CalibrationEvalTrial t;
        t.beams = beams;
        t.trial = trial;
        if (groups.size() > 1) t.camera = group.name;
        t.perturbation = ComputePoseError(perturbation * truth0, truth0);
        std::vector<FrameCalibration> perturbed, at_truth;
        for (const std::size_t index : group.frames) {
          const CalibrationFrame& f = sparse[index];
          CalibrationFrame start = f;
          start.cam_from_lidar_init = perturbation * f.cam_from_lidar_init;
          FrameCalibration fc = CalibrateFrame(options.calibration, start);
          if (progress) progress(++done, total);
          const CalibrationResult alone = CombineFrames(options.calibration, {fc});
          CalibrationEvalFrame row;
          row.id = f.id;
          row.init_error = ComputePoseError(start.cam_from_lidar_init, f.cam_from_lidar_init);
          // Scored as `calibrate` reports this frame alone (a held rotation included), else its
          // own last estimate.
          row.error =
              ComputePoseError(alone.has_estimate ? alone.cam_from_lidar : fc.result.cam_from_map,
                               f.cam_from_lidar_init);
          row.verdict = alone.verdict;
          row.reason = alone.reason;
          row.detected = CheckDecalibration(options.calibration, alone).decalibrated;
          row.edge_score_estimate = alone.edge_score_estimate;
          row.edge_score_guess = alone.edge_score_guess;
          row.time_ms = fc.result.timings.total_ms;
          perturbed.push_back(std::move(fc));
          if (options.check_at_truth) {
            FrameCalibration truth_fc = CalibrateFrame(options.calibration, f);
            if (progress) progress(++done, total);
            row.truth_checked = true;
            const CalibrationResult at = CombineFrames(options.calibration, {truth_fc});
            row.false_alarm = CheckDecalibration(options.calibration, at).decalibrated;
            row.truth_edge_score_estimate = at.edge_score_estimate;
            row.truth_edge_score_guess = at.edge_score_guess;
            row.truth_error =
                ComputePoseError(at.has_estimate ? at.cam_from_lidar : truth_fc.result.cam_from_map,
                                 f.cam_from_lidar_init);
            at_truth.push_back(std::move(truth_fc));
          }
          t.frames.push_back(row);
        }
        const CalibrationResult joint = CombineFrames(options.calibration, perturbed);
        t.joint_verdict = joint.verdict;
        t.joint_reason = joint.reason;
        t.joint_edges_applied = joint.edge_alignment.applied;
        t.joint_edges_moved_deg = joint.edge_alignment.moved_deg;
        t.joint_edges_moved_m = joint.edge_alignment.moved_m;
        t.joint_error = ComputePoseError(joint.cam_from_lidar, truth0);
        t.frames_used = joint.frames_used;
        t.frames_rejected = joint.frames_rejected;
        t.joint_detected = CheckDecalibration(options.calibration, joint).decalibrated;
        if (options.check_at_truth) {
          t.joint_truth_checked = true;
          t.joint_false_alarm =
              CheckDecalibration(options.calibration, CombineFrames(options.calibration, at_truth))
                  .decalibrated;
        }
        trials.push_back(std::move(t));
      }
    }
    report.summaries.push_back(SummarizeCalibrationTrials(beams, trials));
    for (auto& t : trials) report.trials.push_back(std::move(t));
  }
  return report;
}

CalibrationEvalSummary SummarizeCalibrationTrials(int beams,
                                                  const std::vector<CalibrationEvalTrial>& trials) {
  CalibrationEvalSummary s;
  s.beams = beams;
  std::vector<double> et, er, times, jet, jer;
  int a5 = 0, a2 = 0, a1 = 0, a05 = 0, a01 = 0, right = 0, detected = 0, alarms = 0, checked = 0;
  int jdetected = 0, jalarms = 0, jchecked = 0;
  for (const CalibrationEvalTrial& t : trials) {
    for (const CalibrationEvalFrame& f : t.frames) {
      ++s.frames;
      times.push_back(f.time_ms);
      detected += f.detected;
      if (f.truth_checked) {
        ++checked;
        alarms += f.false_alarm;
      }
      if (!Accepted(f.verdict)) continue;
      ++s.accepted;
      et.push_back(100.0 * f.error.center_m);
      er.push_back(f.error.rotation_deg);
      a5 += Within(f.error, 5.0, 2.0);
      a2 += Within(f.error, 2.0, 0.5);
      a1 += Within(f.error, 1.0, 0.25);
      a05 += Within(f.error, 0.5, 0.1);
      a01 += Within(f.error, 0.1, 0.02);
      if (f.verdict == CalibrationVerdict::kImproved) {
        ++s.improved;
        // Right: no farther from the truth in rotation or translation (a part held at the guess
        // keeps its error), and closer in one.
        const bool no_worse = f.error.rotation_deg <= f.init_error.rotation_deg + 1e-9 &&
                              f.error.center_m <= f.init_error.center_m + 1e-9;
        right += no_worse && (f.error.rotation_deg < f.init_error.rotation_deg - 1e-9 ||
                              f.error.center_m < f.init_error.center_m - 1e-9);
      }
    }
    ++s.joint_trials;
    jdetected += t.joint_detected;
    if (t.joint_truth_checked) {
      ++jchecked;
      jalarms += t.joint_false_alarm;
    }
    if (Accepted(t.joint_verdict)) {
      ++s.joint_accepted;
      jet.push_back(100.0 * t.joint_error.center_m);
      jer.push_back(t.joint_error.rotation_deg);
    }
  }
  const double n = std::max(1, s.frames);
  s.acc_5deg_2m = a5 / n;
  s.acc_2deg_0p5m = a2 / n;
  s.acc_1deg_0p25m = a1 / n;
  s.acc_0p5deg_0p1m = a05 / n;
  s.acc_0p1deg_0p02m = a01 / n;
  s.e_t_median_cm = Median(et);
  s.e_r_median_deg = Median(er);
  s.e_t_mean_cm = Mean(et);
  s.e_r_mean_deg = Mean(er);
  s.improved_right = s.improved > 0 ? static_cast<double>(right) / s.improved : NAN;
  s.detection_rate = s.frames > 0 ? detected / n : NAN;
  s.false_alarm_rate = checked > 0 ? static_cast<double>(alarms) / checked : NAN;
  s.time_ms_median = times.empty() ? 0.0 : Median(times);
  s.joint_e_t_median_cm = Median(jet);
  s.joint_e_r_median_deg = Median(jer);
  s.joint_detection_rate =
      s.joint_trials > 0 ? static_cast<double>(jdetected) / s.joint_trials : NAN;
  s.joint_false_alarm_rate = jchecked > 0 ? static_cast<double>(jalarms) / jchecked : NAN;
  return s;
}

std::string WriteCalibrationEvalReport(const CalibrationEvalReport& report,
                                       const std::string& dir) {
  std::filesystem::create_directories(dir);
  json software = json::object();
  for (const auto& [k, v] : report.software) software[k] = v;
  json summaries = json::array(), trials = json::array();
  for (const CalibrationEvalSummary& s : report.summaries) {
    summaries.push_back({{"beams", s.beams},
                         {"frames", s.frames},
                         {"accepted", s.accepted},
                         {"e_t_median_cm", Number(s.e_t_median_cm)},
                         {"e_r_median_deg", Number(s.e_r_median_deg)},
                         {"e_t_mean_cm", Number(s.e_t_mean_cm)},
                         {"e_r_mean_deg", Number(s.e_r_mean_deg)},
                         {"acc_5deg_2m", s.acc_5deg_2m},
                         {"acc_2deg_0p5m", s.acc_2deg_0p5m},
                         {"acc_1deg_0p25m", s.acc_1deg_0p25m},
                         {"acc_0p5deg_0p1m", s.acc_0p5deg_0p1m},
                         {"acc_0p1deg_0p02m", s.acc_0p1deg_0p02m},
                         {"improved", s.improved},
                         {"improved_right", Number(s.improved_right)},
                         {"detection_rate", Number(s.detection_rate)},
                         {"false_alarm_rate", Number(s.false_alarm_rate)},
                         {"time_ms_median", s.time_ms_median},
                         {"joint_trials", s.joint_trials},
                         {"joint_accepted", s.joint_accepted},
                         {"joint_e_t_median_cm", Number(s.joint_e_t_median_cm)},
                         {"joint_e_r_median_deg", Number(s.joint_e_r_median_deg)},
                         {"joint_detection_rate", Number(s.joint_detection_rate)},
                         {"joint_false_alarm_rate", Number(s.joint_false_alarm_rate)}});
  }
  for (const CalibrationEvalTrial& t : report.trials) {
    json frames = json::array();
    for (const CalibrationEvalFrame& f : t.frames) {
      json row = {{"id", f.id},
                  {"init", ErrorJson(f.init_error)},
                  {"error", ErrorJson(f.error)},
                  {"verdict", ToString(f.verdict)},
                  {"reason", f.reason},
                  {"detected", f.detected},
                  {"time_ms", f.time_ms}};
      if (f.truth_checked) row["false_alarm"] = f.false_alarm;
      if (std::isfinite(f.edge_score_estimate))
        row["edge_score"] = {{"estimate", f.edge_score_estimate}, {"guess", f.edge_score_guess}};
      if (f.truth_checked && std::isfinite(f.truth_edge_score_estimate))
        row["truth_edge_score"] = {{"estimate", f.truth_edge_score_estimate},
                                   {"guess", f.truth_edge_score_guess},
                                   {"error", ErrorJson(f.truth_error)}};
      frames.push_back(row);
    }
    json row = {{"beams", t.beams},
                {"trial", t.trial},
                {"camera", t.camera},
                {"perturbation", ErrorJson(t.perturbation)},
                {"joint",
                 {{"error", ErrorJson(t.joint_error)},
                  {"verdict", ToString(t.joint_verdict)},
                  {"reason", t.joint_reason},
                  {"frames_used", t.frames_used},
                  {"frames_rejected", t.frames_rejected},
                  {"edges_applied", t.joint_edges_applied},
                  {"edges_moved_deg", t.joint_edges_moved_deg},
                  {"edges_moved_m", t.joint_edges_moved_m},
                  {"detected", t.joint_detected}}},
                {"frames", frames}};
    if (t.joint_truth_checked) row["joint"]["false_alarm"] = t.joint_false_alarm;
    trials.push_back(row);
  }
  const json j = {{"camreloc", software},       {"dataset", report.dataset},
                  {"matcher", report.matcher},  {"protocol", report.protocol},
                  {"summaries", summaries},     {"trials", trials},
                  {"warnings", report.warnings}};
  WriteFileAtomic(dir + "/calibration_eval.json", j.dump(2) + "\n");
  std::ostringstream md;
  md << "# Calibration evaluation: " << report.dataset << "\n\nmatcher " << report.matcher
     << ", protocol " << report.protocol << "\n\n"
     << "| beams | frames | accepted | median e_t (cm) | median e_r (deg) | Acc 5/2 | Acc 2/0.5 | "
        "Acc 0.5/0.1 | Acc 0.1/0.02 | improved right | detection | false alarm | joint e_t "
        "(cm) | joint e_r (deg) | joint accepted | s/frame |\n"
     << "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const CalibrationEvalSummary& s : report.summaries) {
    md << "| " << s.beams << " | " << s.frames << " | " << s.accepted << " | "
       << Cell(s.e_t_median_cm) << " | " << Cell(s.e_r_median_deg, 3) << " | "
       << Cell(s.acc_5deg_2m) << " | " << Cell(s.acc_2deg_0p5m) << " | " << Cell(s.acc_0p5deg_0p1m)
       << " | " << Cell(s.acc_0p1deg_0p02m) << " | " << Cell(s.improved_right) << " (" << s.improved
       << ") | " << Cell(s.detection_rate) << " | " << Cell(s.false_alarm_rate) << " | "
       << Cell(s.joint_e_t_median_cm) << " | " << Cell(s.joint_e_r_median_deg, 3) << " | "
       << s.joint_accepted << "/" << s.joint_trials << " | " << Cell(s.time_ms_median / 1000.0, 1)
       << " |\n";
  }
  WriteFileAtomic(dir + "/calibration_eval.md", md.str());
  return md.str();
}

}  // namespace camreloc
