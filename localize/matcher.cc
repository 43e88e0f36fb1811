#include "localize/matcher.h"

#include <mutex>
#include <stdexcept>
#include <utility>

#include "localize/matchers/builtin_matchers.h"

namespace camreloc {
namespace {

// Seeded with the built-in matchers on first use (no static-initialization order to depend on).
struct Registry {
  Registry() {
    for (auto& [type, entry] : BuiltinMatcherTypes()) types[type] = std::move(entry);
  }
  std::mutex mutex;
  std::map<std::string, RegisteredMatcherType> types;
};

Registry& GetRegistry() {
  static Registry registry;
  return registry;
}

std::optional<RegisteredMatcherType> FindType(const std::string& type) {
  Registry& r = GetRegistry();
  std::lock_guard<std::mutex> lock(r.mutex);
  const auto it = r.types.find(type);
  if (it == r.types.end()) return std::nullopt;
  return it->second;
}

std::string Joined(const std::vector<std::string>& names) {
  std::string out;
  for (const auto& name : names) out += (out.empty() ? "" : ", ") + name;
  return out;
}

}  // namespace

void RegisterMatcherType(const std::string& type, MatcherFactory factory,
                         MatcherOptionsCheck check) {
  if (type.empty() || !factory)
    throw std::invalid_argument("RegisterMatcherType: empty type or factory");
  Registry& r = GetRegistry();
  std::lock_guard<std::mutex> lock(r.mutex);
  r.types[type] = RegisteredMatcherType{std::move(factory), std::move(check)};
}

bool IsMatcherTypeAvailable(const std::string& type) { return FindType(type).has_value(); }

std::vector<std::string> RegisteredMatcherTypes() {
  Registry& r = GetRegistry();
  std::lock_guard<std::mutex> lock(r.mutex);
  std::vector<std::string> names;
  for (const auto& entry : r.types) names.push_back(entry.first);
  return names;
}

void MatcherOptions::Check() const {
  const auto entry = FindType(type);
  if (!entry) {
    throw std::invalid_argument(
        "MatcherOptions.type: no matcher '" + type +
        "' is registered in this program (registered: " + Joined(RegisteredMatcherTypes()) +
        "; a matcher of another library registers itself, e.g. "
        "RegisterLearnedMatcher() of camreloc::learned, built with LibTorch)");
  }
  if (entry->check) entry->check(*this);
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
  return FindType(options.type)->create(options);
}

}  // namespace camreloc
