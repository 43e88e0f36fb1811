// The dense matcher's treatment of the LiDAR render's low vertical resolution: the column fill
// that closes the gaps between rings, and the query's matching vertical blur (real KITTI frames,
// full and thinned to 32 beams).
#include "localize/matchers/dense_matcher.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <vector>

#include "map/io/frames_io.h"
#include "map/io/scan_io.h"
#include "map/lidar_beams.h"
#include "map/render/renderer.h"
#include "test_support.h"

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

// Correct matches (within 3 px of their render pixel) of each of `options` on `gray`, matched
// against `scan` rendered at the frame's true pose as the finish matches (full resolution, 0.05 m
// splats, denser cells): one render for all of them.
std::vector<int> CorrectAtTruth(const std::vector<DenseMatcherOptions>& options, const Frame& frame,
                                const cv::Mat& gray, const PointCloud& scan) {
  RenderOptions render;
  render.surface_spacing_m = 0.05;
  const RenderedView view =
      Render(render, frame.camera, frame.cam_from_lidar, {std::make_shared<PointCloud>(scan)});
  MatchRequest request;
  request.search_radius_px = 16.0;
  request.keypoint_spacing = 0.7;
  std::vector<int> correct;
  for (const DenseMatcherOptions& o : options) {
    correct.push_back(0);
    for (const Match& m : DenseMatcher(o).FindMatches(view, gray, request))
      correct.back() += (m.render_px - m.query_px).norm() < 3.0;
  }
  return correct;
}

TEST(DenseMatcher, QueryVerticalBlurFindsMoreCorrectMatches) {
  const std::string dir = test::RealDataDir() + "/kitti_object_kuixu3";
  if (!std::filesystem::exists(dir)) GTEST_SKIP() << "no shared data at " << dir;
  const std::vector<Frame> frames = LoadFrames(dir);
  ASSERT_EQ(frames.size(), 3u);
  DenseMatcherOptions sharp;
  sharp.query_vertical_blur_sigma_px = 0.0;
  const std::vector<int> beam_counts = {64, 32};
  std::vector<int> with(beam_counts.size(), 0), without(beam_counts.size(), 0);
  for (std::size_t k = 1; k < frames.size(); ++k) {
    const PointCloud scan = ReadScan(frames[k].scan_path, frames[k].scan_options);
    const cv::Mat gray = cv::imread(frames[k].image_path, cv::IMREAD_GRAYSCALE);
    for (std::size_t b = 0; b < beam_counts.size(); ++b) {
      const std::vector<int> c = CorrectAtTruth({DenseMatcherOptions{}, sharp}, frames[k], gray,
                                                KeepBeams(scan, 64, beam_counts[b]));
      with[b] += c[0];
      without[b] += c[1];
    }
  }
  // Measured: 64 beams 84 against 57, 32 beams 36 against 17.
  for (std::size_t b = 0; b < beam_counts.size(); ++b)
    EXPECT_GT(with[b], 1.2 * without[b]) << beam_counts[b] << " beams";
}

TEST(DenseMatcher, PrepareLeavesTheCallersImageAlone) {
  cv::Mat gray(60, 80, CV_32F);
  cv::randu(gray, 0.0f, 1.0f);
  const cv::Mat before = gray.clone();
  DenseMatcher(DenseMatcherOptions{}).Prepare(gray);
  EXPECT_EQ(cv::norm(gray, before, cv::NORM_INF), 0.0);
  DenseMatcherOptions bad;
  bad.query_vertical_blur_sigma_px = -1.0;
  test::ExpectError([&] { bad.Check(); }, {"DenseMatcherOptions.query_vertical_blur_sigma_px"});
}

}  // namespace
}  // namespace camreloc
