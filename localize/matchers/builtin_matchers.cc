#include "localize/matchers/builtin_matchers.h"

#include "localize/matchers/dense_matcher.h"
#include "localize/matchers/sift_matcher.h"

namespace camreloc {
namespace {

// The registry entry of a matcher M whose options struct is Options.
template <typename M, typename Options>
std::pair<std::string, RegisteredMatcherType> Entry() {
  RegisteredMatcherType entry;
  entry.create = [](const MatcherOptions& options) -> std::unique_ptr<Matcher> {
    return std::make_unique<M>(options.Get<Options>());
  };
  entry.check = [](const MatcherOptions& options) { options.Get<Options>().Check(); };
  return {Options::kType, std::move(entry)};
}

}  // namespace

std::vector<std::pair<std::string, RegisteredMatcherType>> BuiltinMatcherTypes() {
  return {Entry<DenseMatcher, DenseMatcherOptions>(), Entry<SiftMatcher, SiftMatcherOptions>()};
}

}  // namespace camreloc
