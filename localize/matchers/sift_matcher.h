// OpenCV SIFT with Lowe's ratio test between the rendered intensity and the query: the weak
// baseline of the paper's comparison.
#pragma once

#include "localize/matcher.h"

namespace camreloc {

struct SiftMatcherOptions {
  static constexpr const char* kType = "sift";
  int max_features = 4000;
  double ratio = 0.8;  // Lowe's ratio test
  void Check() const;
};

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
