// The dense matcher's render clean-up: the column fill that closes the gaps between LiDAR rings.
#include "localize/matchers/dense_matcher.h"

#include <gtest/gtest.h>

#include <vector>

namespace camreloc {
namespace {

// Rows y with y % period == 0 valid, the rest not (a ring every `period` px).
cv::Mat RingMask(int rows, int cols, int period) {
  cv::Mat mask(rows, cols, CV_8U, cv::Scalar(0));
  for (int y = 0; y < rows; y += period) mask.row(y).setTo(255);
  return mask;
}

TEST(ColumnFill, InterpolatesShortGapsOnOneSurface) {
  cv::Mat valid = RingMask(31, 3, 10);  // rows 0, 10, 20, 30
  cv::Mat value(31, 3, CV_32F, cv::Scalar(0)), surface(31, 3, CV_32F, cv::Scalar(1));
  for (int y : {0, 10, 20, 30}) value.row(y).setTo(y);
  surface.row(30).setTo(3.0);  // a depth jump between rows 20 and 30
  std::vector<cv::Mat> values{value};
  ColumnFill(surface, 0.1, 9, &values, &valid);
  EXPECT_FLOAT_EQ(values[0].at<float>(5, 1), 5.0f);  // interpolated along the surface
  EXPECT_EQ(valid.at<uchar>(5, 1), 255);
  EXPECT_FLOAT_EQ(values[0].at<float>(22, 1), 20.0f);  // across the jump: the nearer end
  EXPECT_FLOAT_EQ(values[0].at<float>(28, 1), 30.0f);
  cv::Mat sparse = RingMask(31, 3, 11);  // gaps of 10 > 9: left alone
  std::vector<cv::Mat> untouched{cv::Mat(31, 3, CV_32F, cv::Scalar(0))};
  ColumnFill(surface, 0.1, 9, &untouched, &sparse);
  EXPECT_EQ(cv::countNonZero(sparse), 3 * 3);
}

}  // namespace
}  // namespace camreloc
