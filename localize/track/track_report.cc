#include "localize/track/track_report.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <stdexcept>

#include "localize/eval/html_page.h"
#include "localize/eval/report_parts.h"
#include "localize/eval/svg_plot.h"

namespace camreloc {
namespace {

using namespace report;

// The tier frames are ranked by (the eval page's middle one).
constexpr double kGoodDeg = 2.0, kGoodM = 0.5;

std::string FrameAnchor(std::size_t index) { return "frame-" + std::to_string(index); }

std::string SummarySection(const TrackSummary& s) {
  return "<h2>Summary</h2>\n" +
         KeyValueTable({{"frames", std::to_string(s.frames)},
                        {"lost", std::to_string(s.lost)},
                        {"relocalized", std::to_string(s.relocalized)},
                        {"fraction tracked", Fmt(s.fraction_tracked)},
                        {"ATE rmse / max (m)", Fmt(s.ate_rmse_m) + " / " + Fmt(s.ate_max_m)},
                        {"rotation rmse (deg)", Fmt(s.rotation_rmse_deg)},
                        {"RPE translation rmse (m) / rotation rmse (deg)",
                         Fmt(s.rpe_translation_rmse_m) + " / " + Fmt(s.rpe_rotation_rmse_deg)},
                        {"median time per tracking frame (ms)", Fmt(s.tracking_ms_median, 0)},
                        {"median time per wide search (ms)", Fmt(s.relocalization_ms_median, 0)}});
}

std::string ErrorsOverTime(const std::vector<TrackFrame>& frames, bool rotation) {
  PlotSeries est{rotation ? "e_r of the estimate" : "e_t of the estimate", "#1f77b4", {}, {}};
  PlotSeries prior{
      rotation ? "e_r of the prediction" : "e_t of the prediction", "#888", {}, {}, true};
  PlotAxes axes;
  double y_max = rotation ? 1.0 : 0.2;
  for (const TrackFrame& f : frames) {
    if (!f.cam_from_map_gt) continue;
    const PoseError p = ComputePoseError(f.prior, *f.cam_from_map_gt);
    prior.x.push_back(f.time_s);
    prior.y.push_back(rotation ? p.rotation_deg : p.center_m);
    est.x.push_back(f.time_s);
    est.y.push_back(!f.error ? NAN : rotation ? f.error->rotation_deg : f.error->center_m);
    if (std::isfinite(est.y.back())) y_max = std::max(y_max, 1.1 * est.y.back());
    if (f.state == TrackState::kLost) axes.x_marks.push_back(f.time_s);
  }
  axes.title = rotation ? "Rotation error over time" : "Position error over time";
  axes.x_label = "time (s)";
  axes.y_label = rotation ? "deg" : "m";
  axes.x_min = frames.front().time_s;
  axes.x_max = std::max(frames.back().time_s, axes.x_min + 1e-3);
  axes.y_max = y_max;
  if (est.x.empty()) return "";
  return SvgLinePlot(axes, {est, prior});
}

std::string PlotsSection(const TrackRecord& record) {
  const std::vector<TrackFrame>& frames = record.frames;
  std::vector<const LocalizationResult*> tracking, wide;
  std::map<TrackState, int> states;
  std::vector<std::string> reasons;
  for (const TrackFrame& f : frames) {
    (f.relocalization ? wide : tracking).push_back(&f.result);
    ++states[f.state];
    if (f.state == TrackState::kLost) reasons.push_back(f.result.failure_reason);
  }
  std::vector<PlotBar> state_bars;
  for (const TrackState s : {TrackState::kInitialized, TrackState::kTracked,
                             TrackState::kRelocalized, TrackState::kLost}) {
    state_bars.push_back(
        {ToString(s), double(states[s]), NAN, s == TrackState::kLost ? "#d62728" : "#4c78a8"});
  }
  std::string times;
  if (!tracking.empty()) times += StageTimes(tracking, "Tracking frames");
  if (!wide.empty()) times += StageTimes(wide, "Wide-search frames");
  const bool truth = std::any_of(frames.begin(), frames.end(),
                                 [](const TrackFrame& f) { return f.cam_from_map_gt.has_value(); });
  return "<h2>Plots</h2>\n<div class=\"plots\">" +
         (truth ? ErrorsOverTime(frames, true) + ErrorsOverTime(frames, false) : "") +
         "</div>\n<div class=\"plots\">" + times + "</div>\n<div class=\"plots\">" +
         SvgBarChart("Frames by state", "", state_bars) +
         FailureHistogram(reasons, "Why frames were lost (frames)") + "</div>\n<p class=\"note\">" +
         (truth ? "Dotted vertical lines: lost frames (no estimate). " : "") +
         "A wide search runs on the first frame, after a loss, and on a frame whose narrow search "
         "failed.</p>\n";
}

std::string FramesSection(const std::vector<TrackFrame>& frames,
                          const std::vector<bool>& detailed) {
  HtmlTable table;
  table.id = "samples";
  table.sortable = true;
  table.header = {"frame",    "time (s)",  "state",   "wide search",          "failure reason",
                  "inliers",  "e_r (deg)", "e_t (m)", "prediction e_r (deg)", "prediction e_t (m)",
                  "time (ms)"};
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const TrackFrame& f = frames[i];
    PoseError prior{NAN, NAN, NAN};
    if (f.cam_from_map_gt) prior = ComputePoseError(f.prior, *f.cam_from_map_gt);
    table.rows.push_back({RowName(f.id, FrameAnchor(i), detailed[i], i), Number(f.time_s, 2),
                          Text(ToString(f.state)), YesNo(f.relocalization),
                          Text(f.state == TrackState::kLost ? f.result.failure_reason : ""),
                          Number(f.result.num_inliers, 0),
                          Number(f.error ? f.error->rotation_deg : NAN),
                          Number(f.error ? f.error->center_m : NAN), Number(prior.rotation_deg),
                          Number(prior.center_m), Number(f.result.timings.total_ms, 0)});
  }
  return RowsSection("Frames", "frames", table);
}

double FrameBadness(const TrackFrame& f) {
  if (f.state == TrackState::kLost) return INFINITY;
  if (!f.error) return 0.0;
  return std::max(f.error->rotation_deg / kGoodDeg, f.error->center_m / kGoodM);
}

std::string DetailsSection(const ReportOptions& o, const RenderOptions& render,
                           const MapSource& map, const TrackRecord& record,
                           const std::vector<TrackInput>& inputs,
                           const std::vector<DetailedSample>& picks) {
  std::string html =
      "<h2>Details</h2>\n" + DetailsNote(picks, record.frames.size(), o, "frames",
                                         "lost frames first, then by the larger of e_r / 2 deg and "
                                         "e_t / 0.5 m");
  for (const DetailedSample& d : picks) {
    const TrackFrame& f = record.frames[d.index];
    const TrackInput& in = inputs[d.index];
    Facts facts = {{"state", ToString(f.state)},
                   {"wide search", f.relocalization ? "yes" : "no"},
                   {"time (s)", Fmt(f.time_s, 3)}};
    if (f.cam_from_map_gt) {
      const Facts e = ErrorFacts(ComputePoseError(f.result.cam_from_map, *f.cam_from_map_gt),
                                 ComputePoseError(f.prior, *f.cam_from_map_gt));
      facts.insert(facts.end(), e.begin(), e.end());
      if (f.state == TrackState::kLost)
        facts.push_back({"note", "lost: the estimate above is the last one tried, not a result"});
    }
    const Facts result = ResultFacts(f.result);
    facts.insert(facts.end(), result.begin(), result.end());
    const ResultPictures p =
        DrawResultPictures(render, map, in.camera, in.image, f.prior, f.result, f.cam_from_map_gt);
    html += DetailHeading(FrameAnchor(d.index), f.id, d.why) + KeyValueTable(facts) +
            Figure(p.overlay_prior, "map at the prediction", o) +
            Figure(p.overlay_estimate,
                   f.state == TrackState::kLost ? "map at the last estimate tried (lost)"
                                                : "map at the estimate",
                   o) +
            (p.overlay_truth.empty() ? "" : Figure(p.overlay_truth, "map at the ground truth", o)) +
            Figure(p.intensity, "rendered intensity at the estimate", o) +
            Figure(p.matches, MatchCaption(f.result), o);
  }
  return html;
}

}  // namespace

std::string TrackHtmlReport(const ReportOptions& options, const RunInfo& run,
                            const RenderOptions& render, const MapSource& map,
                            const TrackRecord& record, const std::vector<TrackInput>& inputs) {
  options.Check();
  const std::vector<TrackFrame>& frames = record.frames;
  if (frames.empty() || frames.size() != inputs.size())
    throw std::invalid_argument("TrackHtmlReport: " + std::to_string(inputs.size()) +
                                " inputs for " + std::to_string(frames.size()) + " frames");
  for (std::size_t i = 0; i < frames.size(); ++i) {
    if (frames[i].id != inputs[i].id)
      throw std::invalid_argument("TrackHtmlReport: frame " + std::to_string(i) + " is '" +
                                  frames[i].id + "', its input '" + inputs[i].id + "'");
  }
  std::vector<double> badness;
  for (const TrackFrame& f : frames) badness.push_back(FrameBadness(f));
  const std::vector<DetailedSample> picks = PickDetailed(options, badness);
  const std::vector<bool> detailed = DetailedMask(picks, frames.size());
  const std::string title = "camreloc track: " + record.dataset;
  const std::string body =
      PageHead(title, run,
               {{"dataset", record.dataset},
                {"map", record.map_dir},
                {"matcher", record.matcher},
                {"frames", std::to_string(frames.size())}},
               SummarySection(SummarizeTrack(frames))) +
      "<h2>Trajectory</h2>\n" +
      Figure(DrawTrajectory(frames, record.up_in_map),
             "top view: the estimate (blue) against the ground truth (green); lost frames red "
             "crosses, relocalizations circled",
             options) +
      PlotsSection(record) + FramesSection(frames, detailed) +
      DetailsSection(options, render, map, record, inputs, picks);
  return HtmlDocument(title, body);
}

}  // namespace camreloc
