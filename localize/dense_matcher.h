// Classical detector-free cross-modal matcher: keypoints with 2D structure on the rendered view,
// matched by correlating polarity-invariant gradient-orientation fields (doubled-angle vectors)
// coarse to fine. The render is cleaned of scan-line artefacts first (ring gaps interpolated along
// columns, per-laser intensity offsets smoothed vertically) and adds its exact depth
// discontinuities, which appear as edges in the camera image.
#pragma once

#include "localize/matcher.h"

namespace camreloc {

// Doubled-angle gradient field of a single-channel CV_32F image: CV_32FC2 with
// m * (cos 2t, sin 2t) / local mean of m, so edges of either polarity and any contrast look alike.
cv::Mat OrientationField(const cv::Mat& image, double blur_sigma_px);
// Same, with the local mean of m raised by floor_fraction * (mean m over the image's pixels with a
// gradient), so weak texture and noise in low-contrast regions are not amplified to full strength.
cv::Mat OrientationField(const cv::Mat& image, double blur_sigma_px, double floor_fraction);

// Sparse rendered intensity smoothed by normalized convolution (holes filled from neighbours);
// *weight receives the smoothed validity in [0, 1].
cv::Mat FillSparse(const cv::Mat& values, const cv::Mat& valid_mask, double sigma_px,
                   cv::Mat* weight);

// Interpolates runs of invalid pixels along each column (CV_32F values, CV_8U mask, in place) when
// the run is at most max_gap_px long and bounded by valid pixels on both sides; where the two ends
// differ (|a - b| > max_jump in `same_surface`, e.g. log depth) each half takes its nearer end.
// Every values image is filled the same way; the mask marks the filled pixels valid.
void ColumnFill(const cv::Mat& same_surface, double max_jump, int max_gap_px,
                std::vector<cv::Mat>* values, cv::Mat* valid_mask);

class DenseMatcher : public Matcher {
 public:
  explicit DenseMatcher(const DenseMatcherOptions& options);
  std::string name() const override { return "dense"; }
  std::vector<Match> FindMatches(const RenderedView& view, const cv::Mat& query_gray,
                                 const MatchRequest& request) const override;
  // Computes the query's orientation field and its pyramid once.
  std::shared_ptr<const PreparedQuery> Prepare(const cv::Mat& query_gray) const override;
  std::vector<Match> FindMatchesPrepared(const RenderedView& view, const PreparedQuery& query,
                                         const MatchRequest& request) const override;

 private:
  DenseMatcherOptions options_;
};

}  // namespace camreloc
