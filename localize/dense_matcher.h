// Classical detector-free cross-modal matcher: keypoints on a grid of the rendered view, matched by
// correlating polarity-invariant gradient-orientation fields (doubled-angle vectors) coarse to fine.
#pragma once

#include "localize/matcher.h"

namespace camreloc {

// Doubled-angle gradient field of a single-channel CV_32F image: CV_32FC2 with
// m * (cos 2t, sin 2t) / local mean of m, so edges of either polarity and any contrast look alike.
cv::Mat OrientationField(const cv::Mat& image, double blur_sigma_px);

// Sparse rendered intensity smoothed by normalized convolution (holes filled from neighbours);
// *weight receives the smoothed validity in [0, 1].
cv::Mat FillSparse(const cv::Mat& values, const cv::Mat& valid_mask, double sigma_px, cv::Mat* weight);

class DenseMatcher : public Matcher {
 public:
  explicit DenseMatcher(const DenseMatcherOptions& options);
  std::string name() const override { return "dense"; }
  std::vector<Match> FindMatches(const RenderedView& view, const cv::Mat& query_gray,
                           const MatchRequest& request) const override;

 private:
  DenseMatcherOptions options_;
};

}  // namespace camreloc
