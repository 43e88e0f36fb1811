// The learned cross-modal matcher (paper: dual backbones, LoFTR attention, repeatability scoring,
// coarse-to-fine matching) behind the Matcher interface. Its LibTorch stays private to
// camreloc_learned: this header includes no torch (pimpl). LearnedMatcherOptions travel in
// MatcherOptions (MatcherOptions::Of<LearnedMatcherOptions>()) once RegisterLearnedMatcher() has
// added the type.
#pragma once

#include <memory>
#include <string>

#include "map/render/intensity_normalization.h"

namespace camreloc {

class Matcher;  // localize/matcher.h

struct LearnedMatcherOptions {
  static constexpr const char* kType = "learned";
  std::string model_path;  // weights file (format in localize/learned_model.h)
  // theta_c: minimum S(i, j) of a coarse match (Eq. 4). Negative: the value the weights file
  // recommends (metadata "inference.coarse_threshold", chosen on validation pairs), else 0.2.
  double coarse_threshold = -1.0;
  // At least this many coarse matches per view (SelectByConfidence in learned_model.h): the most
  // confident mutual nearest neighbours inside the search window, below theta_c when fewer than
  // this reach it. 0: theta_c alone.
  int min_coarse_matches = 50;
  // The view and the query are resized to input_width (and the height in proportion), both
  // rounded to multiples of 8, before the network sees them; matches come back in view pixels.
  int input_width = 640;
  // The view's intensity is mapped onto KITTI's distribution when its median is far from it
  // (other LiDARs read 10x darker; map/render/intensity_normalization.h).
  IntensityNormalizationOptions intensity_normalization;
  // A view taller than KITTI's aspect (4:3, 16:9 cameras) is matched on the band of rows at KITTI's
  // aspect where its LiDAR points are (the camera branch still sees the whole image).
  bool crop_to_band = true;
  // Sub-pixel refinement by the fine stage: 1 on, 0 off, -1 as the weights' metadata says
  // ("inference.use_fine", default on). Without it, coarse_subcell places each match at the
  // confidence-weighted mean of the 3 x 3 camera cells around the coarse match (else: the cell
  // anchor itself).
  int use_fine = -1;
  bool coarse_subcell = true;
  void Check() const;  // throws std::invalid_argument naming the bad field
};

// Loads the weights (throws std::runtime_error naming the file and the tensor on a missing,
// corrupt or mismatched file; std::invalid_argument on bad options).
// Network inputs: the view's intensity in [0, 1] (0 where no point) and the query gray / 255.
// Threads: LibTorch's intra-op pool, set once by the application (at::set_num_threads).
std::unique_ptr<Matcher> CreateLearnedMatcher(const LearnedMatcherOptions& options);

// Adds "learned" to CreateMatcher (localize/matcher.h), configured by
// MatcherOptions::Of<LearnedMatcherOptions>().
void RegisterLearnedMatcher();

// Writes weights_out: the weights of weights_in with metadata "verdict" = `verdict_json` (a
// verdict file of `camreloc verdict fit`: VerdictOptions' fields, checked, plus its "fit" record).
// The learned matcher of weights_out then judges its estimates with that verdict
// (Matcher::CalibratedVerdict). With finished_by (a matcher type, e.g. "dense"), the verdict is
// for the estimates that matcher finishes (metadata "finish_verdicts.<type>"), and the weights
// recommend that finishing matcher ("inference.finish_matcher": LocalizerOptions::finish_matcher
// "auto"). finished_by "<type>+prior" (kWithPriorVerdictSuffix) stores the verdict the localizer
// uses instead for queries whose prior tilt and height it is told (LocalizerOptions::
// prior_tilt_sigma_deg / prior_height_sigma_m); kFromOtherScansVerdictSuffix last ("<type>+map",
// "<type>+prior+map") the one for queries in maps built from other scans (MapSource::
// from_other_scans). Throws std::runtime_error naming the file on bad input.
void AttachVerdict(const std::string& weights_in, const std::string& verdict_json,
                   const std::string& verdict_origin, const std::string& weights_out,
                   const std::string& finished_by = "");

// LibTorch's intra-op threads for the learned matcher (call once, before matching).
void SetLearnedMatcherThreads(int num_threads);

// The LibTorch version camreloc_learned was built with ("1.13.0").
const char* LibTorchVersion();

}  // namespace camreloc
