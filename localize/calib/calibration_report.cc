#include "localize/calib/calibration_report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "localize/eval/html_page.h"
#include "localize/eval/report_parts.h"
#include "localize/eval/svg_plot.h"
#include "map/render/renderer.h"

namespace camreloc {
namespace {

using namespace report;

// A frame's distance from the joint estimate, in units of the outlier gate's floors.
constexpr double kConsistentDeg = 0.5, kConsistentM = 0.10;

std::string FrameAnchor(std::size_t index) { return "frame-" + std::to_string(index); }

// The 4x4 matrix as fixed-width rows.
std::string Matrix(const Eigen::Isometry3d& t) {
  std::string out;
  char buf[96];
  for (int r = 0; r < 4; ++r) {
    std::snprintf(buf, sizeof(buf), "%10.6f %10.6f %10.6f %10.5f\n", t(r, 0), t(r, 1), t(r, 2),
                  t(r, 3));
    out += buf;
  }
  return out;
}

std::string QuaternionText(const Eigen::Isometry3d& t) {
  const Eigen::Quaterniond q(t.linear());
  char buf[160];
  std::snprintf(buf, sizeof(buf), "q (x y z w) %.6f %.6f %.6f %.6f, t %.4f %.4f %.4f m", q.x(),
                q.y(), q.z(), q.w(), t.translation().x(), t.translation().y(), t.translation().z());
  return buf;
}

std::string Vec(const Eigen::Vector3d& v, int decimals) {
  return Fmt(v.x(), decimals) + ", " + Fmt(v.y(), decimals) + ", " + Fmt(v.z(), decimals);
}

std::string ResultSection(const CalibrationRecord& rec) {
  const CalibrationResult& r = rec.result;
  Facts facts = {
      {"verdict", ToString(r.verdict)},
      {"reason", r.reason},
      {"correction (deg / m)",
       r.has_estimate ? Fmt(r.correction_deg) + " / " + Fmt(r.correction_m) : "-"},
      {"1-sigma largest (deg / m)",
       r.has_estimate ? Fmt(r.sigma_rotation_max_deg) + " / " + Fmt(r.sigma_translation_max_m)
                      : "-"},
      {"1-sigma rotation x, y, z (deg)", r.has_estimate ? Vec(r.sigma_rotation_deg, 3) : "-"},
      {"1-sigma translation x, y, z (m)", r.has_estimate ? Vec(r.sigma_translation_m, 3) : "-"},
      {"correspondences / inliers",
       std::to_string(r.num_correspondences) + " / " + std::to_string(r.num_inliers)},
      {"reprojection rms / median at the estimate (px)",
       Fmt(r.rms_px, 2) + " / " + Fmt(r.median_px, 2)},
      {"reprojection rms / median at the guess (px)",
       Fmt(r.rms_init_px, 2) + " / " + Fmt(r.median_init_px, 2)},
      {"frames used / rejected / given", std::to_string(r.frames_used) + " / " +
                                             std::to_string(r.frames_rejected) + " / " +
                                             std::to_string(r.frames.size())},
      {"time (s)", Fmt(r.total_ms / 1000.0, 1)}};
  if (rec.check) {
    const DecalibrationCheck& c = *rec.check;
    facts.push_back({"check", !c.decided ? "unknown" : c.decalibrated ? "decalibrated" : "ok"});
    facts.push_back({"check: reason", c.reason});
    facts.push_back({"check: thresholds (deg / m)",
                     Fmt(rec.check_rotation_deg) + " / " + Fmt(rec.check_translation_m)});
    facts.push_back({"check: Mahalanobis distance / confidence",
                     Fmt(c.mahalanobis, 2) + " / " + Fmt(c.confidence)});
  }
  return "<h2>Result</h2>\n" + KeyValueTable(facts);
}

std::string ExtrinsicSection(const CalibrationRecord& rec,
                             const std::vector<CalibrationFrame>& frames) {
  const CalibrationResult& r = rec.result;
  std::string html =
      "<h2>Extrinsic cam_from_lidar</h2>\n<div class=\"columns\"><div><h3>Guess (" +
      HtmlEscape(frames.front().id) + ")</h3><pre>" + Matrix(frames.front().cam_from_lidar_init) +
      HtmlEscape(QuaternionText(frames.front().cam_from_lidar_init)) + "</pre></div>\n";
  if (r.has_estimate) {
    html += "<div><h3>Estimate" +
            std::string(r.verdict == CalibrationVerdict::kUnreliable ? " (unreliable: not written)"
                                                                     : "") +
            "</h3><pre>" + Matrix(r.cam_from_lidar) + HtmlEscape(QuaternionText(r.cam_from_lidar)) +
            "</pre></div>\n";
  }
  return html + "</div>\n";
}

std::string PlotsSection(const CalibrationResult& r) {
  std::vector<PlotBar> deg, cm;
  std::vector<std::string> reasons;
  std::vector<const LocalizationResult*> results;
  for (const FrameCalibration& f : r.frames) {
    results.push_back(&f.result);
    if (!f.result.success) reasons.push_back(f.result.failure_reason);
    if (!std::isfinite(f.to_joint_deg)) continue;
    const char* colour = f.outlier ? "#d62728" : "#4c78a8";
    deg.push_back({f.id, f.to_joint_deg, NAN, colour});
    cm.push_back({f.id, 100.0 * f.to_joint_m, NAN, colour});
  }
  return "<h2>Plots</h2>\n<div class=\"plots\">" +
         SvgBarChart("Each frame's estimate to the joint one: rotation", " deg", deg) +
         SvgBarChart("Each frame's estimate to the joint one: translation", " cm", cm) +
         "</div>\n<div class=\"plots\">" +
         FailureHistogram(reasons, "Why frames were not verified (frames)") +
         StageTimes(results, "Time per frame and stage") +
         "</div>\n<p class=\"note\">Red bars: frames rejected as inconsistent with the joint "
         "estimate.</p>\n";
}

std::string FramesSection(const CalibrationResult& r, const std::vector<bool>& detailed) {
  HtmlTable table;
  table.id = "samples";
  table.sortable = true;
  table.header = {"frame", "verified", "failure reason", "inliers",      "rms (px)",
                  "used",  "outlier",  "to joint (deg)", "to joint (m)", "time (ms)"};
  for (std::size_t i = 0; i < r.frames.size(); ++i) {
    const FrameCalibration& f = r.frames[i];
    table.rows.push_back({RowName(f.id, FrameAnchor(i), detailed[i], i), YesNo(f.result.success),
                          Text(f.result.success ? "" : f.result.failure_reason),
                          Number(f.result.num_inliers, 0), Number(f.result.rms_reproj_error_px, 2),
                          YesNo(f.used), YesNo(f.outlier), Number(f.to_joint_deg),
                          Number(f.to_joint_m), Number(f.result.timings.total_ms, 0)});
  }
  return RowsSection("Frames", "frames", table);
}

double FrameBadness(const FrameCalibration& f) {
  if (!f.result.success) return INFINITY;
  if (!std::isfinite(f.to_joint_deg)) return 0.0;  // verified, no joint estimate to compare
  return std::max(f.to_joint_deg / kConsistentDeg, f.to_joint_m / kConsistentM);
}

std::string DetailsSection(const ReportOptions& o, const RenderOptions& render,
                           const CalibrationResult& r, const std::vector<CalibrationFrame>& frames,
                           const std::vector<DetailedSample>& picks) {
  std::string html =
      "<h2>Details</h2>\n" +
      DetailsNote(picks, r.frames.size(), o, "frames",
                  "unverified frames first, then by the larger of the distance to the joint "
                  "estimate / 0.5 deg and / 0.1 m");
  RenderOptions overlay = render;
  overlay.fill_holes = false;
  for (const DetailedSample& d : picks) {
    const FrameCalibration& f = r.frames[d.index];
    const CalibrationFrame& frame = frames[d.index];
    Facts facts = ResultFacts(f.result);
    facts.insert(facts.begin(), {{"used in the joint estimate", f.used ? "yes" : "no"},
                                 {"rejected as an outlier", f.outlier ? "yes" : "no"},
                                 {"to the joint estimate (deg / m)",
                                  Fmt(f.to_joint_deg) + " / " + Fmt(f.to_joint_m)}});
    const ResultPictures p =
        DrawResultPictures(render, MapSourceFromClouds({frame.scan}), frame.camera, frame.image,
                           frame.cam_from_lidar_init, f.result, std::nullopt);
    std::string figures = Figure(p.overlay_prior, "scan at the guess", o) +
                          Figure(p.overlay_estimate, "scan at this frame's own estimate", o);
    if (r.has_estimate) {
      const RenderedView joint =
          Render(overlay, frame.camera, r.correction * frame.cam_from_lidar_init, {frame.scan});
      figures += Figure(DrawOverlay(joint, frame.image, 60.0), "scan at the joint estimate", o);
    }
    figures += Figure(p.intensity, "rendered intensity at the frame's estimate", o) +
               Figure(p.matches, MatchCaption(f.result), o);
    html += DetailHeading(FrameAnchor(d.index), f.id, d.why) + KeyValueTable(facts) + figures;
  }
  return html;
}

// ------------------------------------------------------------------------------- evaluation

std::string EvalSummarySection(const CalibrationEvalReport& report) {
  HtmlTable table;
  table.header = {
      "beams",     "frames",      "accepted",       "median e_t (cm)", "median e_r (deg)",
      "Acc 5/2",   "Acc 2/0.5",   "Acc 0.5/0.1",    "Acc 0.1/0.02",    "improved right",
      "detection", "false alarm", "joint e_t (cm)", "joint e_r (deg)", "joint accepted",
      "s/frame"};
  for (const CalibrationEvalSummary& s : report.summaries) {
    table.rows.push_back(
        {Number(s.beams, 0), Number(s.frames, 0), Number(s.accepted, 0), Number(s.e_t_median_cm, 2),
         Number(s.e_r_median_deg), Number(s.acc_5deg_2m), Number(s.acc_2deg_0p5m),
         Number(s.acc_0p5deg_0p1m), Number(s.acc_0p1deg_0p02m),
         Text(Fmt(s.improved_right) + " (" + std::to_string(s.improved) + ")"),
         Number(s.detection_rate), Number(s.false_alarm_rate), Number(s.joint_e_t_median_cm, 2),
         Number(s.joint_e_r_median_deg),
         Text(std::to_string(s.joint_accepted) + "/" + std::to_string(s.joint_trials)),
         Number(s.time_ms_median / 1000.0, 1)});
  }
  return "<h2>Summary</h2>\n" + HtmlTableMarkup(table) +
         "<p class=\"note\">Accepted: verdict improved or unchanged; errors over accepted "
         "frames; Acc tiers over all frames (unreliable counts as a miss); improved right: the "
         "share of improved verdicts closer to the truth than the guess.</p>\n";
}

std::string EvalCurves(const CalibrationEvalReport& report, bool rotation) {
  static const char* kColours[] = {"#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd"};
  std::vector<PlotSeries> series;
  double max_init = 0.0;
  for (std::size_t b = 0; b < report.summaries.size(); ++b) {
    const int beams = report.summaries[b].beams;
    std::vector<double> accepted, init;
    for (const CalibrationEvalTrial& t : report.trials) {
      if (t.beams != beams) continue;
      for (const CalibrationEvalFrame& f : t.frames) {
        const bool ok = f.verdict != CalibrationVerdict::kUnreliable;
        accepted.push_back(!ok        ? INFINITY
                           : rotation ? f.error.rotation_deg
                                      : 100.0 * f.error.center_m);
        init.push_back(rotation ? f.init_error.rotation_deg : 100.0 * f.init_error.center_m);
      }
    }
    max_init = std::max(max_init, *std::max_element(init.begin(), init.end()));
    series.push_back(Cumulative(accepted, accepted.size(), std::to_string(beams) + " beams",
                                kColours[b % 5], false));
    if (b == 0) series.push_back(Cumulative(init, init.size(), "perturbations", "#888", true));
  }
  PlotAxes axes;
  axes.title = rotation ? "Cumulative rotation error e_r, single frame"
                        : "Cumulative translation error e_t, single frame";
  axes.x_label = rotation ? "e_r (deg)" : "e_t (cm)";
  axes.y_label = "fraction of frames";
  const double tier = rotation ? 0.5 : 10.0;
  axes.x_max = std::max(2.0 * tier, 1.05 * max_init);
  axes.x_marks = {tier};
  axes.legend = PlotAxes::Legend::kBottomRight;
  return SvgLinePlot(axes, series);
}

std::string EvalTrialsSection(const CalibrationEvalReport& report) {
  HtmlTable table;
  table.id = "samples";
  table.sortable = true;
  table.header = {"beams",          "trial",     "frame",       "guess e_r (deg)",
                  "guess e_t (cm)", "e_r (deg)", "e_t (cm)",    "verdict",
                  "reason",         "detected",  "false alarm", "time (ms)"};
  for (const CalibrationEvalTrial& t : report.trials) {
    const auto row = [&](const std::string& frame, const PoseError& init, const PoseError& e,
                         CalibrationVerdict v, const std::string& reason, bool detected,
                         bool checked, bool alarm, double ms) {
      table.rows.push_back({Number(t.beams, 0), Number(t.trial, 0), Text(frame),
                            Number(init.rotation_deg), Number(100.0 * init.center_m, 2),
                            Number(e.rotation_deg), Number(100.0 * e.center_m, 2),
                            Text(ToString(v)), Text(reason), YesNo(detected),
                            checked ? YesNo(alarm) : Text("-"), Number(ms, 0)});
    };
    for (const CalibrationEvalFrame& f : t.frames)
      row(f.id, f.init_error, f.error, f.verdict, f.reason, f.detected, f.truth_checked,
          f.false_alarm, f.time_ms);
    // A joint estimate from no frame has no pose: its error is not shown.
    const PoseError none{NAN, NAN, NAN};
    row("joint (" + std::to_string(t.frames_used) + " used, " + std::to_string(t.frames_rejected) +
            " rejected)",
        t.perturbation, t.frames_used > 0 ? t.joint_error : none, t.joint_verdict, t.joint_reason,
        t.joint_detected, t.joint_truth_checked, t.joint_false_alarm, NAN);
  }
  return "<h2>Trials</h2>\n<p class=\"note\">Every frame of every trial and each trial's joint "
         "estimate; click a column's header to sort by it.</p>\n" +
         HtmlTableMarkup(table);
}

}  // namespace

std::string CalibrationHtmlReport(const ReportOptions& options, const RunInfo& run,
                                  const RenderOptions& render, const CalibrationRecord& record,
                                  const std::vector<CalibrationFrame>& frames) {
  options.Check();
  const CalibrationResult& r = record.result;
  if (frames.empty() || frames.size() != r.frames.size())
    throw std::invalid_argument("CalibrationHtmlReport: " + std::to_string(frames.size()) +
                                " frames for a result of " + std::to_string(r.frames.size()));
  for (std::size_t i = 0; i < frames.size(); ++i) {
    if (frames[i].id != r.frames[i].id)
      throw std::invalid_argument("CalibrationHtmlReport: frame " + std::to_string(i) + " is '" +
                                  frames[i].id + "', the result's is '" + r.frames[i].id + "'");
  }
  std::vector<double> badness;
  for (const FrameCalibration& f : r.frames) badness.push_back(FrameBadness(f));
  const std::vector<DetailedSample> picks = PickDetailed(options, badness);
  const std::vector<bool> detailed = DetailedMask(picks, frames.size());
  const std::string title = "camreloc calibrate: " + record.dataset;
  const std::string body = PageHead(title, run,
                                    {{"dataset", record.dataset},
                                     {"frames", std::to_string(frames.size())},
                                     {"guess", record.init_source},
                                     {"matcher", record.matcher}},
                                    ResultSection(record)) +
                           ExtrinsicSection(record, frames) + PlotsSection(r) +
                           FramesSection(r, detailed) +
                           DetailsSection(options, render, r, frames, picks);
  return HtmlDocument(title, body);
}

std::string CalibrationEvalHtmlReport(const ReportOptions& options, const RunInfo& run,
                                      const CalibrationEvalReport& report) {
  options.Check();
  if (report.trials.empty() || report.summaries.empty())
    throw std::invalid_argument("CalibrationEvalHtmlReport: the evaluation has no trials");
  const std::string title = "camreloc calibrate --evaluate: " + report.dataset;
  std::string warnings;
  for (const std::string& w : report.warnings) warnings += "<li>" + HtmlEscape(w) + "</li>";
  const std::string body =
      PageHead(title, run,
               {{"dataset", report.dataset},
                {"protocol", report.protocol},
                {"matcher", report.matcher},
                {"trials x beam counts", std::to_string(report.trials.size())}},
               "") +
      EvalSummarySection(report) + "<h2>Plots</h2>\n<div class=\"plots\">" +
      EvalCurves(report, true) + EvalCurves(report, false) +
      "</div>\n<p class=\"note\">Single-frame estimates with a verdict other than unreliable "
      "(unreliable never counts); dashed: the perturbed guesses; dotted: 0.5 deg / 10 cm.</p>\n" +
      (warnings.empty() ? "" : "<h2>Warnings</h2>\n<ul>" + warnings + "</ul>\n") +
      EvalTrialsSection(report);
  return HtmlDocument(title, body);
}

}  // namespace camreloc
