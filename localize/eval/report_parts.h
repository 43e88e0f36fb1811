// The pieces the run reports share (localize/eval/report.h and the calibrate and track pages in
// localize/calib/calibration_report.h, localize/track/track_report.h): number formatting, key-value
// tables, the page head, the facts and pictures of a localization, time per stage, and the choice
// of the rows shown in detail.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "localize/eval/html_page.h"
#include "localize/eval/report.h"
#include "localize/eval/svg_plot.h"
#include "localize/localizer.h"
#include "localize/pose_metrics.h"
#include "localize/result_pictures.h"

namespace camreloc::report {

using Facts = std::vector<std::pair<std::string, std::string>>;

// A number for the page: "-" when undefined, "inf" when infinite.
std::string Fmt(double x, int decimals = 3);
// A number as a sort key (the table's script reads "Infinity"; undefined sorts as text, last).
std::string SortKey(double x);
HtmlCell Text(const std::string& text);
HtmlCell Number(double x, int decimals = 3);
HtmlCell YesNo(bool yes);

std::string KeyValueTable(const Facts& rows);

// The page's head: title, the command line, then the run's inputs and build beside `second` (a
// heading and a table).
std::string PageHead(const std::string& title, const RunInfo& run, Facts inputs,
                     const std::string& second);

// A failure reason without its numbers (the parenthesized parts): a histogram's bucket.
std::string ReasonCategory(const std::string& reason);
// Bars of the failure reasons' categories, most frequent first.
std::string FailureHistogram(const std::vector<std::string>& reasons, const std::string& title);

// The fraction of all `n` samples whose value is at most x, as a step curve (non-finite values
// never count), for SvgLinePlot.
PlotSeries Cumulative(std::vector<double> values, std::size_t n, const std::string& name,
                      const char* colour, bool dashed);

double Quantile(std::vector<double> v, double q);

// Median time of each stage of `results`, the 90th percentile as the whisker (one result: its
// times). `title` empty: "Time per stage".
std::string StageTimes(const std::vector<const LocalizationResult*>& results,
                       const std::string& title = "");

// The facts of one localization (success, reason, matches, inliers, sigmas, times...).
Facts ResultFacts(const LocalizationResult& r);

// e_r / e_t of the estimate and of the prior.
Facts ErrorFacts(const PoseError& error, const PoseError& prior_error);

// <figure> of `image` scaled to the report's width, with its caption.
std::string Figure(const cv::Mat& image, const std::string& caption, const ReportOptions& o);
// The caption of DrawMatchPairs' picture: inliers green, outliers red.
std::string MatchCaption(const LocalizationResult& r);

// The map at the prior, the estimate (and the truth when known), the rendered intensity and the
// match picture.
std::string PictureFigures(const ResultPictures& p, const LocalizationResult& r,
                           const ReportOptions& o);

// The rows shown in detail by `badness` (larger: worse; NaN counts as the worst): all of them,
// worst first, when there are at most options.detailed_samples; else a third the worst, a third
// the best and the rest at random (options.seed) from between them.
std::vector<DetailedSample> PickDetailed(const ReportOptions& options,
                                         const std::vector<double>& badness);

// Which rows of `n` are picked.
std::vector<bool> DetailedMask(const std::vector<DetailedSample>& picks, std::size_t n);
// The first cell of row `index`: its name, linked to its detail at #anchor when it has one; sorts
// by the index.
HtmlCell RowName(const std::string& name, const std::string& anchor, bool linked,
                 std::size_t index);
// "<h2>heading</h2>", how to sort, and the sortable per-row `table` (`noun`: "samples", "frames").
std::string RowsSection(const std::string& heading, const std::string& noun,
                        const HtmlTable& table);
// The heading of one detail, with the anchor its row links to and why it was picked.
std::string DetailHeading(const std::string& anchor, const std::string& name,
                          const std::string& why);

// What the details hold and what they leave out ("samples" / "frames": `noun`).
std::string DetailsNote(const std::vector<DetailedSample>& picks, std::size_t n,
                        const ReportOptions& o, const std::string& noun,
                        const std::string& ranking);

}  // namespace camreloc::report
