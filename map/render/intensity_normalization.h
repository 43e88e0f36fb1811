// LiDAR intensity differs between sensors by an order of magnitude once read at a fixed scale
// (ScanReadOptions::intensity_scale): rendered KITTI HDL-64E views have a median of about 0.27,
// Pandar, Ouster, RoboSense and HDL-32E ones 0.005-0.05 (measured on ../shared/data/real). A
// matcher trained on one sees the others as nearly black. NormalizeViewIntensity maps a view whose
// median is far from the reference onto the reference distribution (histogram specification:
// each measured pixel keeps its rank and takes the reference quantile of that rank), so every
// sensor reaches the matcher with KITTI-like intensities; views near the reference are kept as
// they are.
#pragma once

#include <opencv2/core.hpp>

namespace camreloc {

struct IntensityNormalizationOptions {
  bool enabled = true;
  // Views whose median measured intensity is within this factor of the reference median are left
  // unchanged (KITTI views: 0.25-0.31 against the reference 0.271).
  double max_median_ratio = 2.0;
  void Check() const;  // throws std::invalid_argument naming the bad field
};

// The reference quantile function: the intensity of rank p in [0, 1] (piecewise linear through
// the median quantiles of six KITTI HDL-64E renders of ../shared/data/real).
double ReferenceIntensityQuantile(double p);

// intensity: CV_32F in [0, 1]; measured: CV_8U (non-zero = a measured pixel) of the same size, or
// empty (then every pixel with intensity > 0). Returns the normalized copy (unmeasured pixels keep
// their value) or `intensity` itself when it needs no change; *changed (may be null) says which.
cv::Mat NormalizeViewIntensity(const IntensityNormalizationOptions& options,
                               const cv::Mat& intensity, const cv::Mat& measured = cv::Mat(),
                               bool* changed = nullptr);

}  // namespace camreloc
