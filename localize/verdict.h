// The localizer's verdict: when a final estimate is reported as a result. Its thresholds are
// calibrated per matcher on validation samples with ground truth (localize/eval/verdict_fit.h)
// and travel with the matcher (the learned weights' metadata, a verdict file for the others).
#pragma once

#include <limits>
#include <string>

namespace camreloc {

// A matcher's calibrated verdict for estimates finished by matcher type T is stored as T; the one
// for queries whose prior tilt is known (LocalizerOptions::prior_tilt_sigma_deg within
// PnpPosePrior::kUprightMaxTiltSigmaDeg) as T + kWithPriorVerdictSuffix ("dense+prior"), used
// first for such queries.
inline constexpr const char* kWithPriorVerdictSuffix = "+prior";
// The one for queries in a map built from other scans than the query's own (map mode: MapSource::
// from_other_scans) gets kFromOtherScansVerdictSuffix last ("dense+map", "dense+prior+map"); used
// first for such queries, where the render shows another time and the scans' registration.
inline constexpr const char* kFromOtherScansVerdictSuffix = "+map";
// The one for a sparse LiDAR's own scan (single-frame mode: MapSource::ring_spacing_deg at or above
// LocalizerOptions::sparse_ring_spacing_deg) gets kSparseScanVerdictSuffix last ("dense+sparse",
// "dense+prior+sparse"); used first for such queries, whose renders give fewer matches.
inline constexpr const char* kSparseScanVerdictSuffix = "+sparse";

struct VerdictOptions {
  // The final round (a re-render at the estimate) must be backed by this many inliers, this inlier
  // ratio and image coverage (fraction of 4x4 cells with an inlier); its 1-sigma uncertainty (from
  // the covariance) must stay below the bounds, and its update over the pose it was rendered at
  // must be small (the estimate re-renders onto itself). min_inliers = kAcceptsNothing: no
  // estimate passes (what `verdict fit` writes when no setting reaches the required precision).
  static constexpr int kAcceptsNothing = std::numeric_limits<int>::max();
  int min_inliers = 35;
  double min_inlier_ratio = 0.4;
  double min_spread = 0.3;
  double max_sigma_rotation_deg = 0.15;
  double max_sigma_translation_m = 0.1;
  double max_step_deg = 1.0;
  double max_step_m = 0.4;
  // Reproduction check (when verify): refine again from the estimate turned by verify_yaw_deg and
  // shifted sideways by verify_shift_m, both ways; both must land within the tolerances.
  bool verify = true;
  double verify_yaw_deg = 1.0;
  double verify_shift_m = 0.4;
  double verify_tolerance_deg = 0.75;
  double verify_tolerance_m = 0.2;
  // When > 0 (and verify), also refine again from the accepted estimate moved along the view (on
  // the ground) by verify_forward_m, both ways: against near structure seen at another scale, an
  // estimate metres off along the view can hold a consensus of its own. A start that lands
  // outside the tolerances with at least verify_forward_switch_ratio times the estimate's inliers
  // is the better-supported optimum: the estimate becomes that pose, judged by the same verdict
  // (once). A start that lands on a weaker pose only shows the basin's width.
  double verify_forward_m = 0.0;
  double verify_forward_switch_ratio = 1.5;
  // Those starts (and the sideways ones below) run one round first; only a start whose round has
  // at least this fraction of the estimate's inliers runs the rest of its rounds (the others
  // could hardly reach the switch ratio). 0: every start runs all its rounds.
  double verify_screen_ratio = 0.5;
  // Same, from the estimate moved sideways (on the ground) by verify_lateral_m, both ways (0: no
  // such starts): the competing optimum of a camera whose tilt is not known is often a metre
  // sideways, turned and tilted by 1-3 deg, with its own consensus. Same switch ratio.
  double verify_lateral_m = 0.0;
  // Where these values come from ("built-in", a file path, "<weights>: metadata.verdict").
  std::string source = "built-in";

  // Every gate open and the reproduction still measured: for collecting calibration samples.
  static VerdictOptions Permissive();
  void Check() const;  // throws std::invalid_argument naming the bad field
};

// What the verdict looks at, of one final estimate.
struct VerdictFeatures {
  int inliers = 0;
  int matches = 0;
  double spread = 0.0;
  double sigma_rotation_deg = 0.0, sigma_translation_m = 0.0;
  double step_deg = 0.0, step_m = 0.0;  // the final round's update
  // Largest distance of the re-refined poses from the estimate: NaN when not measured, infinite
  // when a perturbed start verified no pose.
  double reproduction_deg = 0.0, reproduction_m = 0.0;
};

// Empty when `f` passes every gate but the reproduction check, else the failure reason.
std::string SupportFailure(const VerdictOptions& o, const VerdictFeatures& f);
// Empty when the reproduction distances pass (or !o.verify), else the failure reason.
std::string ReproductionFailure(const VerdictOptions& o, const VerdictFeatures& f);
// Both: whether a reported estimate with these features would be accepted.
bool Accepts(const VerdictOptions& o, const VerdictFeatures& f);

// JSON object with the fields above (all optional: a missing one keeps its default). Throws
// std::runtime_error naming `origin` and the field on malformed input. Sets source = origin.
VerdictOptions VerdictFromJson(const std::string& text, const std::string& origin);
std::string VerdictToJson(const VerdictOptions& o);  // without `source`
VerdictOptions ReadVerdictFile(const std::string& path);

}  // namespace camreloc
