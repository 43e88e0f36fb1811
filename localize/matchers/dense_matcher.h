// Classical detector-free cross-modal matcher: keypoints with 2D structure on the rendered view,
// matched by correlating polarity-invariant gradient-orientation fields (doubled-angle vectors)
// coarse to fine. The render is cleaned of scan-line artefacts first (ring gaps interpolated along
// columns, per-laser intensity offsets smoothed vertically) and adds its exact depth
// discontinuities, which appear as edges in the camera image.
#pragma once

#include "localize/matcher.h"

namespace camreloc {

struct DenseMatcherOptions {
  static constexpr const char* kType = "dense";
  // Pixel sizes below refer to the full-resolution camera (scale 1); at MatchRequest::scale they
  // shrink with the image (patches rounded to odd sizes).
  int cell_px = 20;               // one keypoint per cell of the rendered view
  int coarse_level = 2;           // deepest pyramid level of the first search (1/4 resolution)
  double coarse_radius_px = 8.0;  // the search uses the shallowest level where the radius fits this
  int coarse_patch_px = 21;       // template size at the coarse level (odd, at scale 1)
  int fine_patch_px = 41;         // template size at the view's resolution (odd, at scale 1)
  int fine_search_px = 3;         // refinement window at the view's resolution (view pixels)
  double min_score = 0.35;        // normalized correlation of the descriptors
  double min_peak_ratio = 1.05;   // best / second-best score outside the peak
  double mutual_tolerance_px = 1.5;  // reverse coarse match must return within this distance
  double min_render_coverage =
      0.5;  // fraction of the template with rendered (or gap-filled) points
  // Render clean-up against scan-line artefacts: vertical gaps between laser rings up to this size
  // are interpolated along the column (same surface) before any gradient is taken, and the
  // intensity is smoothed vertically by ring_blur_sigma_px so per-laser intensity offsets do not
  // read as horizontal edges.
  int max_ring_gap_px = 14;
  double ring_blur_sigma_px = 2.0;
  double render_fill_sigma_px = 1.5;  // normalized convolution for the remaining (small) holes
  double render_blur_sigma_px = 2.0;  // smoothing before gradients: LiDAR intensity is speckled
  double query_blur_sigma_px = 1.0;
  // The render's vertical resolution is its LiDAR's ring spacing, interpolated and smoothed by
  // ring_blur_sigma_px; the query image is blurred vertically by this much too, so both fields
  // carry the same vertical detail. 0: off. Like query_blur_sigma_px, in the pixels of the image
  // Prepare is given (not scaled: the finish matches at scale 1).
  double query_vertical_blur_sigma_px = 2.0;
  double gradient_floor = 3.0;  // see OrientationField: noise suppression, fraction of the mean
  // Depth discontinuities (exact in the render, image edges in the query): |d log(depth)/dpx|
  // above depth_edge_threshold starts to count, fully at twice that; weight vs intensity edges.
  double depth_edge_threshold = 0.05;
  double depth_edge_weight = 1.0;
  // Keypoints need 2D structure: smallest / largest eigenvalue of the render field's structure
  // tensor over the patch (rejects straight lines, where the match slides along the line).
  double min_cornerness = 0.12;
  void Check() const;
};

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
