// The report people look at: one self-contained HTML page per run (report.html of `eval
// --report`, `localize --report`). Pictures are embedded (JPEG data: URIs at a bounded width),
// plots are inline SVG, and nothing refers to the network; the only script sorts the tables.
//
// An eval page holds the summary and the run (command line, version, git commit); a sortable
// per-sample table (errors, success, failure reason, time) whose rows link to their details; the
// cumulative e_r and e_t curves of the estimates against the priors', a histogram of the failure
// reasons and the time per stage; and the details of at most ReportOptions::detailed_samples
// samples (the worst, the best and a random few), saying which ones it left out. A detail shows
// the map drawn on the image at the prior, the estimate and the ground truth, the match picture
// (inliers green, outliers red) and the rendered intensity view (localize/result_pictures.h).
#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "localize/eval/evaluation.h"
#include "localize/result_pictures.h"

namespace camreloc {

struct ReportOptions {
  // Eval: samples shown with pictures, at most (0: none). A third are the worst, a third the
  // best (by the larger of e_r / 2 deg and e_t / 0.5 m of the final estimate, accepted or not),
  // the rest drawn at random from the others with `seed`.
  int detailed_samples = 12;
  std::uint64_t seed = 0;
  int image_width_px = 560;  // embedded pictures wider than this are scaled down
  int jpeg_quality = 75;
  void Check() const;  // throws std::invalid_argument naming the bad field
};

// What ran: shown at the top of every report.
struct RunInfo {
  std::string command_line;
  std::vector<std::pair<std::string, std::string>> software;  // apps/build_info.h: version, ...
};

// Samples of a detailed eval page, in the page's order, with why each was picked.
struct DetailedSample {
  std::size_t index = 0;  // into EvalReport::samples
  std::string why;        // "worst 1", "best 2", "random"
};

// The detailed samples of `samples` by options.detailed_samples and options.seed (all of them,
// worst first, when there are no more than that).
std::vector<DetailedSample> PickDetailedSamples(const ReportOptions& options,
                                                const std::vector<EvalSample>& samples);

// The page of `report`, the result of RunEvaluation(eval, frames): the pictures of the detailed
// samples are rendered again from `frames` (their images) and the map of `eval` (map_dir, else
// each frame's own scan). Throws std::runtime_error naming the file when an image or scan cannot
// be read, std::invalid_argument for bad options.
std::string EvalHtmlReport(const ReportOptions& options, const RunInfo& run,
                           const EvalOptions& eval, const std::vector<Frame>& frames,
                           const EvalReport& report);

// One `localize` run.
struct LocalizeRecord {
  std::string dataset, frame_id, image, map_dir, matcher;
  Eigen::Isometry3d prior = Eigen::Isometry3d::Identity();
  // The frame's pose from the dataset, when known (errors and the truth overlay are shown then).
  std::optional<Eigen::Isometry3d> cam_from_map_gt;
  LocalizationResult result;
};

// The page of one localization, with `pictures` (DrawResultPictures of the run).
std::string LocalizeHtmlReport(const ReportOptions& options, const RunInfo& run,
                               const LocalizeRecord& record, const ResultPictures& pictures);

}  // namespace camreloc
