#include "localize/result_pictures.h"

#include <opencv2/imgproc.hpp>

namespace camreloc {
namespace {

cv::Mat ToBgr(const cv::Mat& image) {
  cv::Mat out;
  if (image.channels() == 1)
    cv::cvtColor(image, out, cv::COLOR_GRAY2BGR);
  else
    out = image.clone();
  return out;
}

cv::Scalar MatchColour(const LocalizationResult& r, std::size_t i) {
  return i < r.inlier_mask.size() && r.inlier_mask[i] ? cv::Scalar(0, 220, 0)
                                                      : cv::Scalar(0, 0, 220);
}

}  // namespace

cv::Mat DrawMatchPairs(const cv::Mat& render8, const cv::Mat& query, const LocalizationResult& r) {
  cv::Mat out;
  cv::vconcat(ToBgr(render8), ToBgr(query), out);
  for (std::size_t i = 0; i < r.matches.size(); ++i) {
    const cv::Point2d a(r.matches[i].render_px.x(), r.matches[i].render_px.y());
    const cv::Point2d b(r.matches[i].query_px.x(), r.matches[i].query_px.y() + render8.rows);
    cv::line(out, a, b, MatchColour(r, i), 1, cv::LINE_AA);
  }
  return out;
}

cv::Mat DrawMatchDisplacements(const cv::Mat& gray, const LocalizationResult& r) {
  cv::Mat out = ToBgr(gray);
  for (std::size_t i = 0; i < r.matches.size(); ++i) {
    const cv::Point2d a(r.matches[i].render_px.x(), r.matches[i].render_px.y());
    const cv::Point2d b(r.matches[i].query_px.x(), r.matches[i].query_px.y());
    cv::circle(out, a, 2, MatchColour(r, i), cv::FILLED, cv::LINE_AA);
    cv::line(out, a, b, MatchColour(r, i), 1, cv::LINE_AA);
  }
  return out;
}

}  // namespace camreloc
