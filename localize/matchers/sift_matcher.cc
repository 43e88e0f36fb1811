#include "localize/matchers/sift_matcher.h"

#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <stdexcept>

#include "map/render/renderer.h"

namespace camreloc {

void SiftMatcherOptions::Check() const {
  if (max_features < 10)
    throw std::invalid_argument("SiftMatcherOptions.max_features must be >= 10");
  if (!(ratio > 0.0 && ratio <= 1.0))
    throw std::invalid_argument("SiftMatcherOptions.ratio must be in (0, 1]");
}

SiftMatcher::SiftMatcher(const SiftMatcherOptions& options) : options_(options) {
  options_.Check();
}

std::vector<Match> SiftMatcher::FindMatches(const RenderedView& view, const cv::Mat& query_gray,
                                            const MatchRequest& request) const {
  if (query_gray.cols != view.camera.width || query_gray.rows != view.camera.height ||
      query_gray.channels() != 1) {
    throw std::invalid_argument(
        "SiftMatcher: query must be a single-channel image of the view's size");
  }
  cv::Mat query8;
  if (query_gray.depth() == CV_8U) {
    query8 = query_gray;
  } else {
    query_gray.convertTo(query8, CV_8U, 255.0);
  }
  const cv::Mat render8 = view.Intensity8U();
  cv::Mat render_mask;
  cv::dilate(view.index >= 0, render_mask, cv::Mat(), cv::Point(-1, -1), 2);
  auto sift = cv::SIFT::create(options_.max_features);
  std::vector<cv::KeyPoint> kr, kq;
  cv::Mat dr, dq;
  sift->detectAndCompute(render8, render_mask, kr, dr);
  sift->detectAndCompute(query8, cv::noArray(), kq, dq);
  std::vector<Match> matches;
  if (kr.size() < 2 || kq.size() < 2) return matches;
  cv::BFMatcher bf(cv::NORM_L2);
  std::vector<std::vector<cv::DMatch>> knn;
  bf.knnMatch(dr, dq, knn, 2);
  std::vector<int> used(kq.size(), -1);
  // SIFT may place several keypoints (orientations) at one location: one match per location.
  std::set<std::pair<float, float>> render_used, query_used;
  for (const auto& m : knn) {
    if (m.size() < 2 || m[0].distance > options_.ratio * m[1].distance) continue;
    const cv::Point2f pr = kr[m[0].queryIdx].pt, pq = kq[m[0].trainIdx].pt;
    if (cv::norm(pr - pq) > request.search_radius_px) continue;
    if (used[m[0].trainIdx] >= 0) continue;  // one-to-one
    if (render_used.count({pr.x, pr.y}) || query_used.count({pq.x, pq.y})) continue;
    render_used.insert({pr.x, pr.y});
    query_used.insert({pq.x, pq.y});
    used[m[0].trainIdx] = static_cast<int>(matches.size());
    Match match;
    match.render_px = {pr.x, pr.y};
    match.query_px = {pq.x, pq.y};
    match.confidence = 1.0 - m[0].distance / std::max(1e-6f, m[1].distance);
    matches.push_back(match);
  }
  return matches;
}

}  // namespace camreloc
