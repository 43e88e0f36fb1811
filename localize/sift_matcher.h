// OpenCV SIFT with Lowe's ratio test between the rendered intensity and the query: the weak
// baseline of the paper's comparison.
#pragma once

#include "localize/matcher.h"

namespace camreloc {

class SiftMatcher : public Matcher {
 public:
  explicit SiftMatcher(const SiftMatcherOptions& options);
  std::string name() const override { return "sift"; }
  std::vector<Match> FindMatches(const RenderedView& view, const cv::Mat& query_gray,
                                 const MatchRequest& request) const override;

 private:
  SiftMatcherOptions options_;
};

}  // namespace camreloc
