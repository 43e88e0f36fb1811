#include "map/render/intensity_normalization.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>
#include <vector>

namespace camreloc {
namespace {

// Rank -> intensity of the reference (KITTI HDL-64E renders at their true pose: kitti_object_
// kuixu3, testing000007, zydczqcnydx, 000114, pointpillars and odometry minikitti; the median over
// the six frames of each quantile of the measured pixels).
constexpr std::array<double, 15> kRank = {0.0, 0.01, 0.05, 0.1, 0.2,  0.3,  0.4, 0.5,
                                          0.6, 0.7,  0.8,  0.9, 0.95, 0.99, 1.0};
constexpr std::array<double, 15> kIntensity = {0.0,   0.039, 0.078, 0.110, 0.180,
                                               0.200, 0.239, 0.271, 0.298, 0.329,
                                               0.369, 0.420, 0.510, 0.749, 1.0};
constexpr int kBins = 1024;

}  // namespace

void IntensityNormalizationOptions::Check() const {
  if (!(max_median_ratio >= 1.0) || !std::isfinite(max_median_ratio))
    throw std::invalid_argument("IntensityNormalizationOptions.max_median_ratio must be >= 1");
}

double ReferenceIntensityQuantile(double p) {
  p = std::clamp(p, 0.0, 1.0);
  const auto it = std::upper_bound(kRank.begin(), kRank.end(), p);
  if (it == kRank.end()) return kIntensity.back();
  const std::size_t k = static_cast<std::size_t>(it - kRank.begin());
  const double t = (p - kRank[k - 1]) / (kRank[k] - kRank[k - 1]);
  return kIntensity[k - 1] + t * (kIntensity[k] - kIntensity[k - 1]);
}

cv::Mat NormalizeViewIntensity(const IntensityNormalizationOptions& options,
                               const cv::Mat& intensity, const cv::Mat& measured, bool* changed) {
  options.Check();
  if (changed) *changed = false;
  if (intensity.empty()) return intensity;
  if (intensity.type() != CV_32FC1)
    throw std::invalid_argument("NormalizeViewIntensity: intensity must be CV_32F single channel");
  if (!measured.empty() && (measured.type() != CV_8UC1 || measured.size() != intensity.size()))
    throw std::invalid_argument(
        "NormalizeViewIntensity: the measured mask must be CV_8U of the intensity's size");
  if (!options.enabled) return intensity;
  const auto is_measured = [&](int y, int x, float v) {
    return measured.empty() ? v > 0.0f : measured.at<std::uint8_t>(y, x) != 0;
  };
  // Histogram of the measured pixels (intensity in [0, 1]).
  std::vector<double> histogram(kBins, 0.0);
  double count = 0.0;
  for (int y = 0; y < intensity.rows; ++y) {
    const float* row = intensity.ptr<float>(y);
    for (int x = 0; x < intensity.cols; ++x) {
      if (!is_measured(y, x, row[x]) || !std::isfinite(row[x])) continue;
      const int bin = std::clamp(static_cast<int>(row[x] * kBins), 0, kBins - 1);
      histogram[bin] += 1.0;
      count += 1.0;
    }
  }
  if (count < 1.0) return intensity;
  // Cumulative rank at each bin's centre (mid-rank of the bin's pixels).
  std::vector<double> rank(kBins);
  double below = 0.0, median = 1.0;
  bool median_found = false;
  for (int b = 0; b < kBins; ++b) {
    rank[b] = (below + 0.5 * histogram[b]) / count;
    below += histogram[b];
    if (!median_found && below >= 0.5 * count) {
      median = (b + 0.5) / kBins;
      median_found = true;
    }
  }
  const double reference_median = ReferenceIntensityQuantile(0.5);
  if (median >= reference_median / options.max_median_ratio &&
      median <= reference_median * options.max_median_ratio)
    return intensity;
  std::vector<float> lookup(kBins);
  for (int b = 0; b < kBins; ++b)
    lookup[b] = static_cast<float>(ReferenceIntensityQuantile(rank[b]));
  cv::Mat out = intensity.clone();
  for (int y = 0; y < out.rows; ++y) {
    float* row = out.ptr<float>(y);
    for (int x = 0; x < out.cols; ++x) {
      if (!is_measured(y, x, row[x]) || !std::isfinite(row[x])) continue;
      // A measured pixel keeps a non-zero value (0 means "no point" to the matchers).
      const int bin = std::clamp(static_cast<int>(row[x] * kBins), 0, kBins - 1);
      row[x] = std::max(lookup[bin], 1.0f / 255.0f);
    }
  }
  if (changed) *changed = true;
  return out;
}

}  // namespace camreloc
