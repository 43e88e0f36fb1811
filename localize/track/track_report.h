// The report page of `camreloc track --report` (localize/eval/report.h has the eval and localize
// pages): one self-contained HTML file, pictures embedded, no network.
//
// It holds the summary (frames tracked, lost, relocalized, ATE, RPE, time per tracking frame and
// per wide search); the trajectory against the ground truth (top view, failures marked); the
// errors over time with the lost frames marked, the time per stage of tracking frames and of
// wide-search frames, the frames' states and the failure reasons; a sortable per-frame table whose
// rows link to their details; and the details of at most ReportOptions::detailed_samples frames:
// the map on the image at the prediction, the estimate and the truth, the rendered intensity and
// the match picture (inliers green, outliers red).
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "localize/eval/report.h"
#include "localize/track/tracker.h"

namespace camreloc {

// One `track` run.
struct TrackRecord {
  std::string dataset, map_dir, matcher;
  Eigen::Vector3d up_in_map = Eigen::Vector3d::UnitZ();  // for the top view
  std::vector<TrackFrame> frames;                        // RunTracking's output
};

// The page of `record`, tracked through `map` from `inputs` (the same frames, in order); the
// pictures are rendered from `map` with `render` (holes not filled). Throws std::invalid_argument
// for bad options or when inputs and frames differ.
std::string TrackHtmlReport(const ReportOptions& options, const RunInfo& run,
                            const RenderOptions& render, const MapSource& map,
                            const TrackRecord& record, const std::vector<TrackInput>& inputs);

}  // namespace camreloc
