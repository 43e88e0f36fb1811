#include "localize/matcher.h"

#include <cmath>
#include <map>
#include <mutex>
#include <stdexcept>

#include "localize/dense_matcher.h"
#include "localize/sift_matcher.h"

namespace camreloc {
namespace {

struct Registry {
  std::mutex mutex;
  std::map<std::string, MatcherFactory> factories;
};

Registry& GetRegistry() {
  static Registry registry;
  return registry;
}

MatcherFactory FindFactory(const std::string& type) {
  Registry& r = GetRegistry();
  std::lock_guard<std::mutex> lock(r.mutex);
  const auto it = r.factories.find(type);
  return it == r.factories.end() ? MatcherFactory{} : it->second;
}

}  // namespace

void RegisterMatcherType(const std::string& type, MatcherFactory factory) {
  if (type.empty() || !factory)
    throw std::invalid_argument("RegisterMatcherType: empty type or factory");
  Registry& r = GetRegistry();
  std::lock_guard<std::mutex> lock(r.mutex);
  r.factories[type] = std::move(factory);
}

bool IsMatcherTypeAvailable(const std::string& type) {
  return type == "dense" || type == "sift" || static_cast<bool>(FindFactory(type));
}

void LearnedMatcherOptions::Check() const {
  if (model_path.empty())
    throw std::invalid_argument("LearnedMatcherOptions.model_path: empty (give the weights file)");
  if (!std::isfinite(coarse_threshold) || coarse_threshold > 1.0) {
    throw std::invalid_argument(
        "LearnedMatcherOptions.coarse_threshold: must be <= 1 (negative: the weights' own)");
  }
  if (input_width < 64 || input_width > 4096)
    throw std::invalid_argument("LearnedMatcherOptions.input_width: must be in [64, 4096]");
}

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
  } else if (type == "learned") {
    if (!IsMatcherTypeAvailable(type))
      throw std::invalid_argument(
          "MatcherOptions.type: 'learned' is not available in this build (camreloc::learned needs "
          "LibTorch: configure with CAMRELOC_WITH_TORCH=ON and call RegisterLearnedMatcher())");
    learned.Check();
  } else if (!IsMatcherTypeAvailable(type)) {
    throw std::invalid_argument("MatcherOptions.type: unknown matcher '" + type +
                                "' (expected dense, sift or learned)");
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
  if (options.type == "dense") return std::make_unique<DenseMatcher>(options.dense);
  return FindFactory(options.type)(options);
}

}  // namespace camreloc
