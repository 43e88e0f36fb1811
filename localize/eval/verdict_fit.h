// Calibrating the verdict (localize/verdict.h) on evaluation samples with ground truth: the
// thresholds that accept the most correct estimates at a required success precision.
//
// The samples come from `camreloc eval --verdict permissive` (every gate open, the reproduction
// check measured on every estimate with support), on places the matcher was not trained on.
#pragma once

#include <string>
#include <vector>

#include "localize/verdict.h"

namespace camreloc {

struct VerdictSample {
  VerdictFeatures features;
  bool correct = false;       // within the fit's tolerance of the ground truth
  bool eligible = false;      // has a final estimate that did not diverge from the prior
  std::string final_matcher;  // the matcher whose round gave the estimate (cascade: either one)
};

struct VerdictFitOptions {
  // Required precision of the accepted samples, counted as if one more accepted sample were wrong
  // (tp / (accepted + 1)), so a handful of lucky samples does not pass for a calibration.
  double min_precision = 0.95;
  double correct_deg = 2.0, correct_m = 0.5;  // what counts as a correct estimate
  VerdictOptions base;  // fields the fit does not search (verify_yaw_deg, verify_shift_m) from here
  // Only the samples whose estimate this matcher gave (a cascade has two verdicts: the finishing
  // matcher's and the first matcher's own, when the finish verified no pose); empty: all.
  std::string final_matcher;
  void Check() const;
};

struct VerdictOperatingPoint {
  double min_precision = 0.0;  // the target this point was fitted for
  int accepted = 0, correct_accepted = 0;
  double precision = 0.0, recall = 0.0;  // precision NaN when nothing is accepted
};

struct VerdictFit {
  VerdictOptions verdict;  // with verify on and the searched thresholds set
  int n = 0, eligible = 0, correct = 0;
  VerdictOperatingPoint point;               // of `verdict` on the samples
  std::vector<VerdictOperatingPoint> curve;  // refitted at a range of targets: precision/recall
  bool feasible = false;  // false: no setting reaches min_precision (verdict rejects everything)
};

// Coordinate ascent over each threshold's observed values, starting with every gate open; the
// objective is the number of correct accepted samples under the precision constraint. Throws
// std::invalid_argument when there are no samples.
VerdictFit FitVerdict(const std::vector<VerdictSample>& samples, const VerdictFitOptions& options);

// (accepted, correct accepted) of `verdict` on the eligible samples.
VerdictOperatingPoint Evaluate(const VerdictOptions& verdict,
                               const std::vector<VerdictSample>& samples);

// The samples of an eval summary.json ("samples" rows). Throws std::runtime_error naming the file
// and the row on malformed input, and when the run was not permissive (no reproduction measured).
std::vector<VerdictSample> ReadVerdictSamples(const std::string& summary_json,
                                              const VerdictFitOptions& options);

// The calibrated verdict as a JSON object (VerdictToJson's fields) plus "fit": what it was fitted
// on, its operating point and the precision/recall curve.
std::string VerdictFitToJson(const VerdictFit& fit, const VerdictFitOptions& options,
                             const std::vector<std::string>& sources);

}  // namespace camreloc
