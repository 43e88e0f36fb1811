#include "localize/matchers/template_correlation.h"

#include <gtest/gtest.h>

#include <limits>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

namespace camreloc {
namespace {

cv::Mat RandomField(int rows, int cols, int channels, uint64_t seed) {
  cv::Mat m(rows, cols, CV_32FC(channels));
  cv::RNG rng(seed);
  rng.fill(m, cv::RNG::UNIFORM, -1.0, 1.0);
  return m;
}

// OpenCV's TM_CCOEFF_NORMED is the reference, at the dense matcher's sizes (21 px templates over
// 33 px windows, 41 px over 49 px), on views into larger matrices, for 1 and 2 channels.
TEST(CorrelationCoefficientNormed, AgreesWithOpenCv) {
  for (int channels : {1, 2}) {
    for (auto [t, w] : {std::pair{21, 33}, std::pair{41, 49}, std::pair{5, 9}}) {
      const cv::Mat big = RandomField(120, 130, channels, 7 + t);
      const cv::Mat image = big(cv::Rect(11, 13, w, w + 3));
      cv::Mat templ = big(cv::Rect(60, 50, t, t)).clone();
      templ += RandomField(t, t, channels, 3) * 0.2;  // a noisy copy of a patch elsewhere
      cv::Mat expected, got;
      cv::matchTemplate(image, templ, expected, cv::TM_CCOEFF_NORMED);
      CorrelationCoefficientNormed(image, templ, &got);
      ASSERT_EQ(got.size(), expected.size());
      ASSERT_EQ(got.type(), CV_32F);
      EXPECT_LT(cv::norm(got, expected, cv::NORM_INF), 1e-4) << channels << " " << t;
    }
  }
}

// A prepared image, correlated over windows (as the dense matcher searches the query): the same
// scores as OpenCV on the window cut out, up to its right and bottom borders; non-finite values
// read as 0.
TEST(CorrelationCoefficientNormed, WindowsOfAPreparedImageAgreeWithOpenCv) {
  cv::Mat field = RandomField(60, 70, 2, 21);
  const CorrelationImage prepared(field);
  const cv::Mat templ = RandomField(21, 21, 2, 22);
  for (const cv::Rect window : {cv::Rect(0, 0, 33, 33), cv::Rect(37, 27, 33, 33),
                                cv::Rect(10, 5, 40, 30), cv::Rect(0, 0, 70, 60)}) {
    cv::Mat expected, got;
    cv::matchTemplate(field(window), templ, expected, cv::TM_CCOEFF_NORMED);
    CorrelationCoefficientNormed(prepared, window, templ, &got);
    ASSERT_EQ(got.size(), expected.size());
    EXPECT_LT(cv::norm(got, expected, cv::NORM_INF), 1e-4) << window;
  }
  cv::Mat result;
  EXPECT_THROW(CorrelationCoefficientNormed(prepared, cv::Rect(50, 40, 21, 21), templ, &result),
               std::invalid_argument);
  EXPECT_THROW(CorrelationCoefficientNormed(prepared, cv::Rect(0, 0, 20, 33), templ, &result),
               std::invalid_argument);

  cv::Mat with_nan = field.clone();
  with_nan.at<cv::Vec2f>(3, 4)[1] = std::numeric_limits<float>::quiet_NaN();
  with_nan.at<cv::Vec2f>(8, 9)[0] = std::numeric_limits<float>::infinity();
  cv::Mat zeroed = field.clone();
  zeroed.at<cv::Vec2f>(3, 4)[1] = 0.0f;
  zeroed.at<cv::Vec2f>(8, 9)[0] = 0.0f;
  cv::Mat expected, got;
  cv::matchTemplate(zeroed, templ, expected, cv::TM_CCOEFF_NORMED);
  CorrelationCoefficientNormed(with_nan, templ, &got);
  EXPECT_LT(cv::norm(got, expected, cv::NORM_INF), 1e-4);
}

// The template cut from the image scores 1 at its own place and below 1 elsewhere.
TEST(CorrelationCoefficientNormed, PeaksAtTheTemplatesOwnPlacement) {
  const cv::Mat image = RandomField(49, 49, 2, 11);
  const cv::Mat templ = image(cv::Rect(5, 3, 41, 41));
  cv::Mat result;
  CorrelationCoefficientNormed(image, templ, &result);
  double max_value;
  cv::Point max_at;
  cv::minMaxLoc(result, nullptr, &max_value, nullptr, &max_at);
  EXPECT_NEAR(max_value, 1.0, 1e-5);
  EXPECT_EQ(max_at, cv::Point(5, 3));
  result.at<float>(3, 5) = 0.0f;
  cv::minMaxLoc(result, nullptr, &max_value);
  EXPECT_LT(max_value, 0.5);
}

// Windows without variance (an empty part of a render) score 0, as in OpenCV; a constant
// template scores 1 everywhere, as in OpenCV.
TEST(CorrelationCoefficientNormed, FlatWindowsAndTemplatesFollowOpenCv) {
  cv::Mat image = RandomField(33, 33, 2, 5);
  image(cv::Rect(0, 0, 33, 21)).setTo(cv::Scalar(0.0, 0.0));
  const cv::Mat templ = RandomField(21, 21, 2, 6);
  cv::Mat result;
  CorrelationCoefficientNormed(image, templ, &result);
  EXPECT_EQ(result.at<float>(0, 0), 0.0f);
  EXPECT_EQ(result.at<float>(0, 12), 0.0f);
  EXPECT_NE(result.at<float>(12, 12), 0.0f);

  const cv::Mat flat(21, 21, CV_32FC2, cv::Scalar(0.3, -0.2));
  CorrelationCoefficientNormed(image, flat, &result);
  EXPECT_EQ(cv::countNonZero(result != 1.0f), 0);
}

TEST(CorrelationCoefficientNormed, RefusesOtherTypesAndSizes) {
  const cv::Mat image = RandomField(20, 20, 2, 1);
  cv::Mat result;
  EXPECT_THROW(CorrelationCoefficientNormed(image, RandomField(21, 5, 2, 2), &result),
               std::invalid_argument);
  EXPECT_THROW(CorrelationCoefficientNormed(image, RandomField(5, 5, 1, 2), &result),
               std::invalid_argument);
  cv::Mat as_double;
  image.convertTo(as_double, CV_64F);
  EXPECT_THROW(CorrelationCoefficientNormed(as_double, as_double(cv::Rect(0, 0, 5, 5)), &result),
               std::invalid_argument);
  EXPECT_THROW(CorrelationCoefficientNormed(image, cv::Mat(), &result), std::invalid_argument);
}

}  // namespace
}  // namespace camreloc
