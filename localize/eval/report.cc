#include "localize/eval/report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <numeric>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <stdexcept>

#include "localize/eval/html_page.h"
#include "localize/eval/report_parts.h"
#include "localize/eval/svg_plot.h"
#include "map/store/tiled_map.h"

namespace camreloc {
namespace report {

std::string Fmt(double x, int decimals) {
  if (std::isnan(x)) return "-";
  if (std::isinf(x)) return x > 0 ? "inf" : "-inf";
  char buf[48];
  std::snprintf(buf, sizeof(buf), "%.*f", decimals, x);
  return buf;
}

std::string SortKey(double x) {
  if (std::isnan(x)) return "";
  if (std::isinf(x)) return x > 0 ? "Infinity" : "-Infinity";
  char buf[48];
  std::snprintf(buf, sizeof(buf), "%.9g", x);
  return buf;
}

HtmlCell Text(const std::string& text) { return {HtmlEscape(text), ""}; }
HtmlCell Number(double x, int decimals) { return {Fmt(x, decimals), SortKey(x)}; }
HtmlCell YesNo(bool yes) { return {yes ? "yes" : "no", yes ? "1" : "0"}; }

std::string KeyValueTable(const Facts& rows) {
  HtmlTable table;
  for (const auto& [key, value] : rows) table.rows.push_back({Text(key), Text(value)});
  return HtmlTableMarkup(table);
}

std::string PageHead(const std::string& title, const RunInfo& run, Facts inputs,
                     const std::string& second) {
  for (const auto& entry : run.software) inputs.push_back(entry);
  return "<h1>" + HtmlEscape(title) + "</h1>\n<pre>" + HtmlEscape(run.command_line) +
         "</pre>\n<div class=\"columns\"><div><h2>Run</h2>\n" + KeyValueTable(inputs) +
         "</div>\n<div>" + second + "</div></div>\n";
}

std::string ReasonCategory(const std::string& reason) {
  std::string out;
  int depth = 0;
  for (const char c : reason) {
    depth += c == '(';
    if (depth == 0 && !(c == ' ' && (out.empty() || out.back() == ' '))) out += c;
    depth -= c == ')' && depth > 0;
  }
  while (!out.empty() && (out.back() == ' ' || out.back() == ':')) out.pop_back();
  return out.empty() ? reason : out;
}

std::string FailureHistogram(const std::vector<std::string>& reasons, const std::string& title) {
  std::map<std::string, int> counts;
  for (const std::string& r : reasons) ++counts[ReasonCategory(r)];
  std::vector<PlotBar> bars;
  for (const auto& [reason, count] : counts)
    bars.push_back({reason, double(count), NAN, "#d62728"});
  std::stable_sort(bars.begin(), bars.end(),
                   [](const PlotBar& a, const PlotBar& b) { return a.value > b.value; });
  return SvgBarChart(title, "", bars, 640);
}

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(std::lround(q * (v.size() - 1)))];
}

std::string StageTimes(const std::vector<const LocalizationResult*>& results,
                       const std::string& title) {
  std::vector<double> render, match, pnp, other, total;
  for (const LocalizationResult* r : results) {
    const StageTimings& t = r->timings;
    render.push_back(t.render_ms);
    match.push_back(t.match_ms);
    pnp.push_back(t.pnp_ms);
    other.push_back(std::max(0.0, t.total_ms - t.render_ms - t.match_ms - t.pnp_ms));
    total.push_back(t.total_ms);
  }
  const bool spread = results.size() > 1;
  const auto bar = [spread](const std::string& name, const std::vector<double>& v) {
    return PlotBar{name, Quantile(v, 0.5), spread ? Quantile(v, 0.9) : NAN, "#4c78a8"};
  };
  const std::string heading = title.empty() ? "Time per stage" : title;
  return SvgBarChart(spread ? heading + ": median (90th percentile)" : heading, " ms",
                     {bar("render", render), bar("match", match), bar("EPnP + RANSAC + LM", pnp),
                      bar("other", other), bar("total", total)},
                     460);
}

Facts ResultFacts(const LocalizationResult& r) {
  return {
      {"success", r.success ? "yes" : "no"},
      {"failure reason", r.success ? "-" : r.failure_reason},
      {"final matcher", r.final_matcher.empty() ? "-" : r.final_matcher},
      {"matches / inliers", std::to_string(r.num_matches) + " / " + std::to_string(r.num_inliers)},
      {"raw matches (final round)", std::to_string(r.num_raw_matches)},
      {"rms reprojection error (px)", Fmt(r.rms_reproj_error_px, 2)},
      {"hypothesis / rounds", std::to_string(r.hypothesis) + " / " + std::to_string(r.iterations)},
      {"inlier spread (4x4 cells)", Fmt(r.spread, 3)},
      {"sigma rotation (deg) / translation (m)",
       Fmt(r.sigma_rotation_deg) + " / " + Fmt(r.sigma_translation_m)},
      {"final update (deg / m)", Fmt(r.final_update_deg) + " / " + Fmt(r.final_update_m)},
      {"reproduction (deg / m)", Fmt(r.reproduction_deg) + " / " + Fmt(r.reproduction_m)},
      {"verdict", r.verdict_source.empty() ? "-" : r.verdict_source},
      {"time total / render / match / pnp (ms)",
       Fmt(r.timings.total_ms, 0) + " / " + Fmt(r.timings.render_ms, 0) + " / " +
           Fmt(r.timings.match_ms, 0) + " / " + Fmt(r.timings.pnp_ms, 0)}};
}

std::string Figure(const cv::Mat& image, const std::string& caption, const ReportOptions& o) {
  ImageEmbedOptions embed;
  embed.max_width_px = o.image_width_px;
  embed.jpeg_quality = o.jpeg_quality;
  return "<figure>" + HtmlImage(image, caption, embed) + "<figcaption>" + HtmlEscape(caption) +
         "</figcaption></figure>\n";
}

std::string MatchCaption(const LocalizationResult& r) {
  if (r.matches.empty())
    return "rendered view at the estimate (top), query (bottom): no final round";
  return "matches of the final round, rendered view at the estimate (top) to query (bottom): " +
         std::to_string(r.num_inliers) + " inliers green, " +
         std::to_string(r.matches.size() - r.num_inliers) + " outliers red";
}

std::vector<DetailedSample> PickDetailed(const ReportOptions& options,
                                         const std::vector<double>& badness) {
  options.Check();
  const auto bad = [&](std::size_t i) { return std::isnan(badness[i]) ? INFINITY : badness[i]; };
  std::vector<std::size_t> order(badness.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return bad(a) > bad(b); });
  const std::size_t n = std::min<std::size_t>(options.detailed_samples, badness.size());
  std::vector<DetailedSample> picks;
  if (n == badness.size()) {
    for (const std::size_t i : order) picks.push_back({i, ""});
    return picks;
  }
  const std::size_t worst = (n + 2) / 3, best = (n - worst + 1) / 2;
  for (std::size_t k = 0; k < worst; ++k)
    picks.push_back({order[k], "worst " + std::to_string(k + 1)});
  for (std::size_t k = 0; k < best; ++k)
    picks.push_back({order[order.size() - 1 - k], "best " + std::to_string(k + 1)});
  // The random few: from the rows between the worst and the best.
  std::vector<std::size_t> middle(order.begin() + worst, order.end() - best);
  std::mt19937_64 rng(options.seed);
  std::shuffle(middle.begin(), middle.end(), rng);
  middle.resize(n - worst - best);
  std::sort(middle.begin(), middle.end());
  for (const std::size_t i : middle) picks.push_back({i, "random"});
  return picks;
}

std::string DetailsNote(const std::vector<DetailedSample>& picks, std::size_t n,
                        const ReportOptions& o, const std::string& noun,
                        const std::string& ranking) {
  std::map<std::string, int> kinds;
  for (const DetailedSample& d : picks) ++kinds[d.why.substr(0, d.why.find(' '))];
  if (picks.size() == n)
    return "<p>All " + std::to_string(n) + " " + noun + " are shown, worst first.</p>\n";
  const std::string left_out = "Left out: the other " + std::to_string(n - picks.size()) + " " +
                               noun +
                               ", which are in the table only (camreloc: --report-samples N "
                               "shows more).";
  if (picks.empty()) return "<p>No " + noun + " shown in detail. " + left_out + "</p>\n";
  return "<p>" + std::to_string(picks.size()) + " of " + std::to_string(n) + " " + noun +
         " are shown: the " + std::to_string(kinds["worst"]) + " worst and the " +
         std::to_string(kinds["best"]) + " best (" + ranking + ") and " +
         std::to_string(kinds["random"]) + " at random (seed " + std::to_string(o.seed) + "). " +
         left_out + "</p>\n";
}

Facts ErrorFacts(const PoseError& error, const PoseError& prior_error) {
  return {{"e_r / e_t of the estimate",
           Fmt(error.rotation_deg) + " deg / " + Fmt(error.center_m) + " m"},
          {"e_r / e_t of the prior",
           Fmt(prior_error.rotation_deg) + " deg / " + Fmt(prior_error.center_m) + " m"}};
}

std::string PictureFigures(const ResultPictures& p, const LocalizationResult& r,
                           const ReportOptions& o) {
  std::string html = Figure(p.overlay_prior, "map at the prior", o) +
                     Figure(p.overlay_estimate, "map at the estimate", o);
  if (!p.overlay_truth.empty()) html += Figure(p.overlay_truth, "map at the ground truth", o);
  html += Figure(p.intensity, "rendered intensity at the estimate", o);
  return html + Figure(p.matches, MatchCaption(r), o);
}

PlotSeries Cumulative(std::vector<double> values, std::size_t n, const std::string& name,
                      const char* colour, bool dashed) {
  PlotSeries s{name, colour, {0.0}, {0.0}, dashed};
  values.erase(
      std::remove_if(values.begin(), values.end(), [](double v) { return !std::isfinite(v); }),
      values.end());
  std::sort(values.begin(), values.end());
  for (std::size_t i = 0; i < values.size(); ++i) {
    s.x.insert(s.x.end(), {values[i], values[i]});
    s.y.insert(s.y.end(), {static_cast<double>(i) / n, static_cast<double>(i + 1) / n});
  }
  s.x.push_back(1e300);  // flat to the right edge
  s.y.push_back(static_cast<double>(values.size()) / n);
  return s;
}

std::vector<bool> DetailedMask(const std::vector<DetailedSample>& picks, std::size_t n) {
  std::vector<bool> detailed(n, false);
  for (const DetailedSample& d : picks) detailed.at(d.index) = true;
  return detailed;
}

HtmlCell RowName(const std::string& name, const std::string& anchor, bool linked,
                 std::size_t index) {
  const std::string text = HtmlEscape(name);
  return {linked ? "<a href=\"#" + anchor + "\">" + text + "</a>" : text,
          SortKey(static_cast<double>(index))};
}

std::string RowsSection(const std::string& heading, const std::string& noun,
                        const HtmlTable& table) {
  return "<h2>" + HtmlEscape(heading) +
         "</h2>\n<p class=\"note\">Click a column's header to sort by it; linked " + noun +
         " have details below.</p>\n" + HtmlTableMarkup(table);
}

std::string DetailHeading(const std::string& anchor, const std::string& name,
                          const std::string& why) {
  return "<h3 id=\"" + anchor + "\">" + HtmlEscape(name) +
         (why.empty() ? "" : " (" + HtmlEscape(why) + ")") + "</h3>\n";
}

}  // namespace report

namespace {

using namespace report;

// The accuracy tier the page ranks and marks by (the paper's middle one).
constexpr double kGoodDeg = 2.0, kGoodM = 0.5;
constexpr char kEstimateColour[] = "#1f77b4", kAllColour[] = "#9467bd", kPriorColour[] = "#888";

// The sample's distance from the accuracy tier: below 1 is within 2 deg / 0.5 m.
double Badness(const PoseError& e) {
  return std::max(e.rotation_deg / kGoodDeg, e.center_m / kGoodM);
}

std::string SampleName(const EvalSample& s) { return s.frame_id + " #" + std::to_string(s.trial); }

// ------------------------------------------------------------------------------------- plots

// e_r (rotation) or e_t (centre) curves: accepted estimates, all estimates, the priors.
std::string ErrorCurves(const std::vector<EvalSample>& samples, bool rotation) {
  std::vector<double> accepted, all, prior;
  const auto value = [rotation](const PoseError& e) {
    return rotation ? e.rotation_deg : e.center_m;
  };
  for (const EvalSample& s : samples) {
    accepted.push_back(s.result.success ? value(s.error) : INFINITY);
    all.push_back(value(s.error));
    prior.push_back(value(s.prior_error));
  }
  PlotAxes axes;
  axes.title = rotation ? "Cumulative rotation error e_r" : "Cumulative position error e_t";
  axes.x_label = rotation ? "e_r (deg)" : "e_t (m)";
  axes.y_label = "fraction of samples";
  const double tier = rotation ? kGoodDeg : kGoodM;
  axes.x_max = std::max(2.0 * tier, 1.05 * *std::max_element(prior.begin(), prior.end()));
  axes.x_marks = {tier};
  axes.legend = PlotAxes::Legend::kBottomRight;  // below the rising curves
  const std::size_t n = samples.size();
  return SvgLinePlot(axes, {Cumulative(accepted, n, "accepted estimates", kEstimateColour, false),
                            Cumulative(all, n, "all estimates", kAllColour, true),
                            Cumulative(prior, n, "priors", kPriorColour, false)});
}

std::string FailureHistogram(const std::vector<EvalSample>& samples) {
  std::vector<std::string> reasons;
  for (const EvalSample& s : samples)
    if (!s.result.success) reasons.push_back(s.result.failure_reason);
  return report::FailureHistogram(reasons, "Failure reasons (samples)");
}

// ------------------------------------------------------------------------------------ details

// ------------------------------------------------------------------------------------- eval

std::string SummarySection(const EvalReport& report) {
  const EvalSummary& s = report.summary;
  return "<h2>Summary</h2>\n" +
         KeyValueTable(
             {{"samples", std::to_string(s.n)},
              {"failures", std::to_string(s.failures)},
              {"success rate", Fmt(s.success_rate)},
              {"precision of successes (2 deg / 0.5 m)", Fmt(s.success_precision_2deg_0p5m)},
              {"Acc 5 deg / 2 m", Fmt(s.acc_5deg_2m)},
              {"Acc 2 deg / 0.5 m", Fmt(s.acc_2deg_0p5m)},
              {"Acc 1 deg / 0.25 m", Fmt(s.acc_1deg_0p25m)},
              {"prior Acc 5 deg / 2 m, 2 deg / 0.5 m",
               Fmt(s.prior_acc_5deg_2m) + ", " + Fmt(s.prior_acc_2deg_0p5m)},
              {"all estimates within 2 deg / 0.5 m", Fmt(s.estimate_acc_2deg_0p5m)},
              {"e_r median / mean (deg), successes",
               Fmt(s.e_r_median_deg) + " / " + Fmt(s.e_r_mean_deg)},
              {"e_t median / mean (m), successes", Fmt(s.e_t_median_m) + " / " + Fmt(s.e_t_mean_m)},
              {"inliers median, at the ground truth",
               Fmt(s.inliers_median, 1) + ", " + Fmt(s.inliers_at_gt_median, 1)},
              {"time median (ms)", Fmt(s.time_ms_median, 0)}});
}

std::string SampleAnchor(std::size_t index) { return "sample-" + std::to_string(index); }

std::string SamplesSection(const EvalReport& report, const std::vector<bool>& detailed) {
  HtmlTable table;
  table.id = "samples";
  table.sortable = true;
  table.header = {"sample",  "success",         "failure reason", "e_r (deg)",
                  "e_t (m)", "prior e_r (deg)", "prior e_t (m)",  "inliers",
                  "matches", "final matcher",   "time (ms)"};
  for (std::size_t i = 0; i < report.samples.size(); ++i) {
    const EvalSample& s = report.samples[i];
    table.rows.push_back({RowName(SampleName(s), SampleAnchor(i), detailed[i], i),
                          YesNo(s.result.success),
                          Text(s.result.success ? "" : s.result.failure_reason),
                          Number(s.error.rotation_deg), Number(s.error.center_m),
                          Number(s.prior_error.rotation_deg), Number(s.prior_error.center_m),
                          Number(s.result.num_inliers, 0), Number(s.result.num_matches, 0),
                          Text(s.result.final_matcher), Number(s.result.timings.total_ms, 0)});
  }
  return RowsSection("Samples", "samples", table);
}

std::string PlotsSection(const EvalReport& report) {
  std::vector<const LocalizationResult*> results;
  for (const EvalSample& s : report.samples) results.push_back(&s.result);
  return "<h2>Plots</h2>\n<div class=\"plots\">" + ErrorCurves(report.samples, true) +
         ErrorCurves(report.samples, false) + "</div>\n<div class=\"plots\">" +
         FailureHistogram(report.samples) + StageTimes(results) +
         "</div>\n<p class=\"note\">Accepted estimates: successes within the error (failures never "
         "count); all estimates: the final estimate of every sample, accepted or not; dotted: "
         "2 deg / 0.5 m.</p>\n";
}

// The pictures of the picked samples, rendered again frame by frame.
std::map<std::size_t, ResultPictures> RenderPicks(const EvalOptions& eval,
                                                  const std::vector<Frame>& frames,
                                                  const EvalReport& report,
                                                  const std::vector<DetailedSample>& picks) {
  std::map<std::size_t, ResultPictures> pictures;
  if (picks.empty()) return pictures;
  std::unique_ptr<TiledMap> map;
  if (!eval.map_dir.empty()) map = std::make_unique<TiledMap>(eval.map_dir);
  std::map<std::string, std::vector<std::size_t>> by_frame;
  for (const DetailedSample& d : picks)
    by_frame[report.samples[d.index].frame_id].push_back(d.index);
  for (const auto& [id, indices] : by_frame) {
    const auto frame =
        std::find_if(frames.begin(), frames.end(), [&](const Frame& f) { return f.id == id; });
    if (frame == frames.end()) throw std::runtime_error("report: no frame with id '" + id + "'");
    const cv::Mat image = cv::imread(frame->image_path, cv::IMREAD_COLOR);
    if (image.empty()) throw std::runtime_error(frame->image_path + ": cannot read image");
    const MapSource source = MapSourceForFrame(*frame, map.get());
    for (const std::size_t i : indices) {
      const EvalSample& s = report.samples[i];
      pictures[i] = DrawResultPictures(eval.localizer.render, source, frame->camera, image, s.prior,
                                       s.result, s.cam_from_map_gt);
    }
  }
  return pictures;
}

std::string DetailsSection(const ReportOptions& o, const EvalOptions& eval,
                           const std::vector<Frame>& frames, const EvalReport& report,
                           const std::vector<DetailedSample>& picks) {
  std::string html =
      "<h2>Details</h2>\n" +
      DetailsNote(picks, report.samples.size(), o, "samples",
                  "by the larger of e_r / 2 deg and e_t / 0.5 m of the final estimate");
  const std::map<std::size_t, ResultPictures> pictures = RenderPicks(eval, frames, report, picks);
  for (const DetailedSample& d : picks) {
    const EvalSample& s = report.samples[d.index];
    Facts facts = ErrorFacts(s.error, s.prior_error);
    const auto result = ResultFacts(s.result);
    facts.insert(facts.end(), result.begin(), result.end());
    facts.push_back({"final matches the ground truth explains", std::to_string(s.inliers_at_gt)});
    html += DetailHeading(SampleAnchor(d.index), SampleName(s), d.why) + KeyValueTable(facts) +
            PictureFigures(pictures.at(d.index), s.result, o);
  }
  return html;
}

}  // namespace

void ReportOptions::Check() const {
  if (detailed_samples < 0)
    throw std::invalid_argument("ReportOptions.detailed_samples must be >= 0");
  ImageEmbedOptions embed;
  embed.max_width_px = image_width_px;
  embed.jpeg_quality = jpeg_quality;
  try {
    embed.Check();
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("ReportOptions: ") + e.what());
  }
}

std::vector<DetailedSample> PickDetailedSamples(const ReportOptions& options,
                                                const std::vector<EvalSample>& samples) {
  std::vector<double> badness;
  for (const EvalSample& s : samples) badness.push_back(Badness(s.error));
  return PickDetailed(options, badness);
}

std::string EvalHtmlReport(const ReportOptions& options, const RunInfo& run,
                           const EvalOptions& eval, const std::vector<Frame>& frames,
                           const EvalReport& report) {
  options.Check();
  if (report.samples.empty())
    throw std::invalid_argument("EvalHtmlReport: the eval has no samples");
  const std::vector<DetailedSample> picks = PickDetailedSamples(options, report.samples);
  const std::vector<bool> detailed = DetailedMask(picks, report.samples.size());
  const std::string title = "camreloc eval: " + report.dataset;
  const std::string body =
      PageHead(title, run,
               {{"dataset", report.dataset},
                {"mode", report.mode},
                {"map", eval.map_dir.empty() ? "each frame's own scan" : eval.map_dir},
                {"protocol", report.protocol},
                {"matcher", report.matcher}},
               SummarySection(report)) +
      PlotsSection(report) + SamplesSection(report, detailed) +
      DetailsSection(options, eval, frames, report, picks);
  return HtmlDocument(title, body);
}

std::string LocalizeHtmlReport(const ReportOptions& options, const RunInfo& run,
                               const LocalizeRecord& record, const ResultPictures& pictures) {
  options.Check();
  const std::string title = "camreloc localize: " + record.frame_id;
  Facts facts;
  if (record.cam_from_map_gt) {
    facts = ErrorFacts(ComputePoseError(record.result.cam_from_map, *record.cam_from_map_gt),
                       ComputePoseError(record.prior, *record.cam_from_map_gt));
  } else {
    facts.push_back({"ground truth", "unknown (errors not shown)"});
  }
  const auto result = ResultFacts(record.result);
  facts.insert(facts.end(), result.begin(), result.end());
  const std::string body =
      PageHead(title, run,
               {{"dataset", record.dataset},
                {"frame", record.frame_id},
                {"image", record.image},
                {"map", record.map_dir.empty() ? "the frame's own scan" : record.map_dir},
                {"matcher", record.matcher}},
               "<h2>Result</h2>\n" + KeyValueTable(facts)) +
      "<div class=\"plots\">" + StageTimes({&record.result}) + "</div>\n<h2>Pictures</h2>\n" +
      PictureFigures(pictures, record.result, options);
  return HtmlDocument(title, body);
}

}  // namespace camreloc
