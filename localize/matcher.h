// 2D-2D matching between a rendered LiDAR view and the query camera image: the interface and the
// factory. It includes no implementation; matchers live in localize/matchers (dense, sift) and
// localize/learned (learned), each with its own options struct.
#pragma once

#include <Eigen/Core>
#include <any>
#include <functional>
#include <map>
#include <memory>
#include <opencv2/core.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "localize/verdict.h"

namespace camreloc {

struct RenderedView;

struct Match {
  Eigen::Vector2d render_px;  // pixel in the rendered view (same camera as the query)
  Eigen::Vector2d query_px;   // pixel in the query image
  double confidence = 0.0;    // in [0, 1], higher is better
};

// What the caller knows about how far apart corresponding pixels can be.
struct MatchRequest {
  double search_radius_px =
      48.0;  // max displacement between render and query pixels (in the view's pixels)
  // The view (and query) are the original camera resized by this factor; sizes in the matcher
  // options that set keypoint density (cell_px) refer to scale 1.
  double scale = 1.0;
  // The camera's focal length over the reference one (LocalizerOptions::reference_focal_px);
  // 1: a camera like the reference. `scale` and the pixel sizes then refer to the camera resized
  // to the reference focal length; matchers with a fixed input size (learned) keep the
  // reference's pixels per degree instead.
  double focal_factor = 1.0;
  // Multiplies the matcher's keypoint spacing (DenseMatcherOptions::cell_px): 0.5 = four times
  // the keypoints. Matchers on a fixed grid (learned) ignore it.
  double keypoint_spacing = 1.0;
};

// The options of a matcher: its type, and for each type the matcher's own options struct. A
// matcher's struct is any copyable struct with `static constexpr const char* kType` (its type
// name) and `void Check() const`; it lives with the matcher (DenseMatcherOptions in
// localize/matchers/dense_matcher.h), so this interface knows no implementation.
class MatcherOptions {
 public:
  // A registered type (RegisterMatcherType): "dense" and "sift" are built in, others (the learned
  // matcher of camreloc::learned) register themselves.
  std::string type = "dense";

  // The options of matcher type T, created with T's defaults on first use; the reference stays
  // valid as long as this object lives. Throws std::invalid_argument when T::kType holds another
  // struct.
  template <typename T>
  T& Of() {
    std::any& slot = by_type_[T::kType];
    if (!slot.has_value()) slot = T{};
    return *Cast<T>(&slot);
  }
  // T's options as set, or T's defaults.
  template <typename T>
  T Get() const {
    const auto it = by_type_.find(T::kType);
    if (it == by_type_.end()) return T{};
    return *Cast<const T>(&it->second);
  }
  // The type is registered and its own options pass its check (std::invalid_argument naming the
  // bad field otherwise).
  void Check() const;

 private:
  // T or const T; Slot is std::any or const std::any to match.
  template <typename T, typename Slot>
  static T* Cast(Slot* slot) {
    T* value = std::any_cast<std::remove_const_t<T>>(slot);
    if (value == nullptr)
      throw std::invalid_argument(std::string("MatcherOptions: the options of '") + T::kType +
                                  "' hold another type");
    return value;
  }
  std::map<std::string, std::any> by_type_;
};

// What a matcher computes from the query alone (descriptor fields, pyramids), once per query and
// reused for every rendered view of the same size. Matchers derive their own.
class PreparedQuery {
 public:
  virtual ~PreparedQuery() = default;
  cv::Mat gray;  // the query image as given to Prepare
};

// Implementations must allow concurrent calls of their const methods: the localizer matches its
// hypotheses' renders side by side on the worker threads.
class Matcher {
 public:
  virtual ~Matcher() = default;
  virtual std::string name() const = 0;
  // query_gray: CV_8U or CV_32F single channel, the size of view.camera. Matches are one-to-one.
  virtual std::vector<Match> FindMatches(const RenderedView& view, const cv::Mat& query_gray,
                                         const MatchRequest& request) const = 0;
  // Per-query work done once. Default: keeps the image only.
  virtual std::shared_ptr<const PreparedQuery> Prepare(const cv::Mat& query_gray) const;
  // Same as FindMatches with a query from this matcher's Prepare. Default: FindMatches(query.gray).
  virtual std::vector<Match> FindMatchesPrepared(const RenderedView& view,
                                                 const PreparedQuery& query,
                                                 const MatchRequest& request) const;
  // Matches whose render pixel shows no point may be lifted through the nearest point within this
  // distance (view pixels; the query pixel moves by the same offset). 0: exact pixels only.
  // Matchers on a fixed grid (learned: 1/8 cells) need this on sparse renders.
  virtual double LiftRadiusPx(const RenderedView& view, const MatchRequest& request) const {
    return 0.0;
  }
  // Typical position error of a correct match (1 sigma, view pixels); the pose solver's inlier
  // threshold is at least 2.5 times this. 0: as precise as the solver's options assume.
  virtual double MatchNoisePx(const RenderedView& view, const MatchRequest& request) const {
    return 0.0;
  }
  // The verdict calibrated for this matcher's estimates (the learned weights carry theirs), or,
  // with finished_by, for its estimates refined again by that finishing matcher; if any.
  virtual std::optional<VerdictOptions> CalibratedVerdict(
      const std::string& finished_by = "") const {
    return std::nullopt;
  }
  // The finishing matcher this matcher's estimates are best refined by (LocalizerOptions::
  // finish_matcher "auto"); empty: none.
  virtual std::string RecommendedFinish() const { return ""; }
};

// Throws std::invalid_argument for an unknown or unavailable type or bad options; whatever the
// factory throws (e.g. std::runtime_error for an unreadable weights file).
std::unique_ptr<Matcher> CreateMatcher(const MatcherOptions& options);

// Matchers join the factory by type name: "dense" and "sift" (localize/matchers) are built in;
// matchers of other libraries register themselves (camreloc::learned: RegisterLearnedMatcher()),
// so camreloc::localize itself needs no LibTorch. `check` validates the type's own options
// (MatcherOptions::Check calls it; may be empty). Registering a type again replaces it.
// Thread-safe.
using MatcherFactory = std::function<std::unique_ptr<Matcher>(const MatcherOptions&)>;
using MatcherOptionsCheck = std::function<void(const MatcherOptions&)>;
struct RegisteredMatcherType {
  MatcherFactory create;
  MatcherOptionsCheck check;
};
void RegisterMatcherType(const std::string& type, MatcherFactory factory,
                         MatcherOptionsCheck check = {});
bool IsMatcherTypeAvailable(const std::string& type);
std::vector<std::string> RegisteredMatcherTypes();  // sorted

}  // namespace camreloc
