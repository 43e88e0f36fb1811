// The report pages of `camreloc calibrate --report` (localize/eval/report.h has the eval and
// localize pages): one self-contained HTML file each, pictures embedded, no network.
//
// A calibration page holds the verdict and its reason, the correction with its 1-sigma bounds, the
// reprojection statistics at the guess and at the estimate, the decalibration check when it ran,
// the extrinsic before and after; plots of each frame's consistency with the joint estimate, the
// reasons frames failed and the time per stage; a sortable per-frame table whose rows link to their
// details; and the details of at most ReportOptions::detailed_samples frames: the scan drawn on the
// image at the guess, at the frame's own estimate and at the joint estimate, the rendered intensity
// and the match picture (inliers green, outliers red).
//
// An evaluation page (`calibrate --evaluate --report`) holds the table per emulated beam count, the
// cumulative e_r and e_t curves of the single-frame estimates against the perturbations', and a
// sortable table of every frame of every trial (no pictures: the evaluation keeps no images).
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "localize/calib/calibration.h"
#include "localize/calib/calibration_eval.h"
#include "localize/eval/report.h"

namespace camreloc {

// One `calibrate` run.
struct CalibrationRecord {
  std::string dataset, matcher;
  std::string init_source;  // where the guess came from ("the dataset's extrinsic", a file)
  CalibrationResult result;
  // `--check`, when it ran, with its thresholds.
  std::optional<DecalibrationCheck> check;
  double check_rotation_deg = 0.0, check_translation_m = 0.0;
};

// The page of `record`, whose result came from Calibrate(..., frames, ...). The pictures are
// rendered from each frame's scan with `render` (holes not filled). Throws std::invalid_argument
// for bad options or when frames and the result's frames differ.
std::string CalibrationHtmlReport(const ReportOptions& options, const RunInfo& run,
                                  const RenderOptions& render, const CalibrationRecord& record,
                                  const std::vector<CalibrationFrame>& frames);

// The page of a calibration evaluation. Throws std::invalid_argument for bad options or a report
// without trials.
std::string CalibrationEvalHtmlReport(const ReportOptions& options, const RunInfo& run,
                                      const CalibrationEvalReport& report);

}  // namespace camreloc
