// Normalized correlation of a small template over a small image, computed directly.
//
// The score is OpenCV's cv::TM_CCOEFF_NORMED: the template and each window have their means
// removed per channel, the products are summed over the channels, and the sum is divided by the
// product of the two norms. Where a window has no variance the score is 0 (OpenCV's convention).
// The dense matcher correlates ~1000 keypoints per round, each over a few dozen placements of a
// 21 or 41 px template; at those sizes OpenCV's DFT-based correlation spends most of its time on
// transforms and buffers, and this direct sum (vectorized, one pass of window statistics) is
// several times faster (tests/bench: BM_TemplateCorrelation*).
#pragma once

#include <opencv2/core.hpp>

namespace camreloc {

// An image prepared for many correlations over windows of it: a copy with non-finite values set
// to 0, and its integral images (window sums and sums of squares).
class CorrelationImage {
 public:
  // `image`: CV_32F, 1 to 4 channels. Throws std::invalid_argument otherwise.
  explicit CorrelationImage(const cv::Mat& image);
  const cv::Mat& image() const { return image_; }
  const cv::Mat& sum() const { return sum_; }        // CV_64F integral
  const cv::Mat& sq_sum() const { return sq_sum_; }  // CV_64F integral of the squares

 private:
  cv::Mat image_, sum_, sq_sum_;
};

// `templ` over `window` of `image` (result(v, u): the template's top-left corner at window pixel
// (u, v)). Throws std::invalid_argument when the types differ, the window leaves the image or
// the template does not fit it.
void CorrelationCoefficientNormed(const CorrelationImage& image, const cv::Rect& window,
                                  const cv::Mat& templ, cv::Mat* result);

// `image` and `templ`: CV_32F with the same number of channels (1 to 4), `templ` no larger than
// `image` (either may be a view into a larger matrix). `result`: CV_32F, (image.rows - templ.rows
// + 1) x (image.cols - templ.cols + 1); result(v, u) scores `templ` with its top-left corner at
// image pixel (u, v); non-finite image values read as 0. Throws std::invalid_argument on other
// types or sizes.
void CorrelationCoefficientNormed(const cv::Mat& image, const cv::Mat& templ, cv::Mat* result);

}  // namespace camreloc
