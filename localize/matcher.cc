#include "localize/matcher.h"

#include <stdexcept>

#include "localize/dense_matcher.h"
#include "localize/sift_matcher.h"

namespace camreloc {

void SiftMatcherOptions::Check() const {
  if (max_features < 10)
    throw std::invalid_argument("SiftMatcherOptions.max_features must be >= 10");
  if (!(ratio > 0.0 && ratio <= 1.0))
    throw std::invalid_argument("SiftMatcherOptions.ratio must be in (0, 1]");
}

void MatcherOptions::Check() const {
  if (type == "dense") {
    dense.Check();
  } else if (type == "sift") {
    sift.Check();
  } else {
    throw std::invalid_argument("MatcherOptions.type: unknown matcher '" + type +
                                "' (expected dense or sift)");
  }
}

std::shared_ptr<const PreparedQuery> Matcher::Prepare(const cv::Mat& query_gray) const {
  auto prepared = std::make_shared<PreparedQuery>();
  prepared->gray = query_gray;
  return prepared;
}

std::vector<Match> Matcher::FindMatchesPrepared(const RenderedView& view,
                                                const PreparedQuery& query,
                                                const MatchRequest& request) const {
  return FindMatches(view, query.gray, request);
}

std::unique_ptr<Matcher> CreateMatcher(const MatcherOptions& options) {
  options.Check();
  if (options.type == "sift") return std::make_unique<SiftMatcher>(options.sift);
  return std::make_unique<DenseMatcher>(options.dense);
}

}  // namespace camreloc
