// Intensity normalization across LiDARs: views near KITTI's distribution are kept, dark views
// (other sensors) are mapped onto it by rank, unmeasured pixels stay empty, bad input throws.
#include "map/render/intensity_normalization.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <vector>

namespace camreloc {
namespace {

// A 64 x 48 view whose measured pixels (every other column) draw their intensity by rank from
// the reference distribution times `gain`; the others are empty (0, unmeasured).
cv::Mat View(double gain, cv::Mat* measured) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  cv::Mat intensity(48, 64, CV_32F, cv::Scalar(0));
  *measured = cv::Mat(48, 64, CV_8U, cv::Scalar(0));
  for (int y = 0; y < intensity.rows; ++y) {
    for (int x = 0; x < intensity.cols; x += 2) {
      intensity.at<float>(y, x) = static_cast<float>(
          std::clamp(gain * ReferenceIntensityQuantile(u(rng)), 1.0 / 255.0, 1.0));
      measured->at<std::uint8_t>(y, x) = 255;
    }
  }
  return intensity;
}

double Median(const cv::Mat& intensity, const cv::Mat& measured) {
  std::vector<float> v;
  for (int y = 0; y < intensity.rows; ++y)
    for (int x = 0; x < intensity.cols; ++x)
      if (measured.at<std::uint8_t>(y, x)) v.push_back(intensity.at<float>(y, x));
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

TEST(IntensityNormalization, TheReferenceQuantilesAreMonotoneFromZeroToOne) {
  EXPECT_DOUBLE_EQ(ReferenceIntensityQuantile(0.0), 0.0);
  EXPECT_DOUBLE_EQ(ReferenceIntensityQuantile(1.0), 1.0);
  EXPECT_NEAR(ReferenceIntensityQuantile(0.5), 0.271, 1e-9);
  for (double p = 0.0; p < 1.0; p += 0.01)
    EXPECT_LT(ReferenceIntensityQuantile(p), ReferenceIntensityQuantile(p + 0.01));
}

TEST(IntensityNormalization, AViewLikeTheReferenceIsKept) {
  cv::Mat measured;
  for (const double gain : {0.7, 1.0, 1.5}) {
    const cv::Mat view = View(gain, &measured);
    bool changed = true;
    const cv::Mat out = NormalizeViewIntensity({}, view, measured, &changed);
    EXPECT_FALSE(changed) << "gain " << gain;
    EXPECT_EQ(cv::norm(out, view, cv::NORM_INF), 0.0);
  }
}

TEST(IntensityNormalization, ADarkViewTakesTheReferenceDistributionAndKeepsItsOrder) {
  cv::Mat measured;
  const cv::Mat view = View(0.05, &measured);  // a sensor read 20 times darker
  bool changed = false;
  const cv::Mat out = NormalizeViewIntensity({}, view, measured, &changed);
  ASSERT_TRUE(changed);
  EXPECT_NEAR(Median(out, measured), ReferenceIntensityQuantile(0.5), 0.03);
  // Order is kept and unmeasured pixels stay empty; measured ones stay non-zero.
  for (int y = 0; y < view.rows; ++y) {
    for (int x = 0; x + 2 < view.cols; x += 2) {
      const float a = view.at<float>(y, x), b = view.at<float>(y, x + 2);
      const float na = out.at<float>(y, x), nb = out.at<float>(y, x + 2);
      if (a < b) EXPECT_LE(na, nb);
      EXPECT_GT(na, 0.0f);
      EXPECT_EQ(out.at<float>(y, x + 1), 0.0f);
    }
  }
  // Disabled: unchanged.
  IntensityNormalizationOptions off;
  off.enabled = false;
  EXPECT_EQ(cv::norm(NormalizeViewIntensity(off, view, measured), view, cv::NORM_INF), 0.0);
  // Without a mask, the pixels with intensity > 0 are the measured ones: the same result here.
  EXPECT_LT(cv::norm(NormalizeViewIntensity({}, view), out, cv::NORM_INF), 1e-6);
}

TEST(IntensityNormalization, BadInputThrows) {
  cv::Mat measured;
  const cv::Mat view = View(0.05, &measured);
  cv::Mat as_double;
  view.convertTo(as_double, CV_64F);
  EXPECT_THROW(NormalizeViewIntensity({}, as_double, measured), std::invalid_argument);
  EXPECT_THROW(NormalizeViewIntensity({}, view, measured(cv::Rect(0, 0, 10, 10))),
               std::invalid_argument);
  IntensityNormalizationOptions bad;
  bad.max_median_ratio = 0.5;
  EXPECT_THROW(NormalizeViewIntensity(bad, view, measured), std::invalid_argument);
  // An empty view (no measured pixel) is returned as it is.
  const cv::Mat empty(8, 8, CV_32F, cv::Scalar(0));
  bool changed = true;
  EXPECT_EQ(cv::norm(NormalizeViewIntensity({}, empty, cv::Mat(), &changed)), 0.0);
  EXPECT_FALSE(changed);
}

}  // namespace
}  // namespace camreloc
