// 2D-2D matching between a rendered LiDAR view and the query camera image. Implementations live
// behind this interface (the learned matcher's LibTorch stays out of this header).
#pragma once

#include <Eigen/Core>
#include <functional>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "localize/learned_matcher.h"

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
};

struct DenseMatcherOptions {
  // Pixel sizes below refer to the full-resolution camera (scale 1); at MatchRequest::scale they
  // shrink with the image (patches rounded to odd sizes).
  int cell_px = 20;               // one keypoint per cell of the rendered view
  int coarse_level = 2;           // deepest pyramid level of the first search (1/4 resolution)
  double coarse_radius_px = 8.0;  // the search uses the shallowest level where the radius fits this
  int coarse_patch_px = 21;       // template size at the coarse level (odd, at scale 1)
  int fine_patch_px = 41;         // template size at the view's resolution (odd, at scale 1)
  int fine_search_px = 3;         // refinement window at the view's resolution (view pixels)
  double min_score = 0.35;        // normalized correlation of the descriptors
  double min_peak_ratio = 1.05;   // best / second-best score outside the peak
  double mutual_tolerance_px = 1.5;  // reverse coarse match must return within this distance
  double min_render_coverage =
      0.5;  // fraction of the template with rendered (or gap-filled) points
  // Render clean-up against scan-line artefacts: vertical gaps between laser rings up to this size
  // are interpolated along the column (same surface) before any gradient is taken, and the
  // intensity is smoothed vertically by ring_blur_sigma_px so per-laser intensity offsets do not
  // read as horizontal edges.
  int max_ring_gap_px = 14;
  double ring_blur_sigma_px = 2.0;
  double render_fill_sigma_px = 1.5;  // normalized convolution for the remaining (small) holes
  double render_blur_sigma_px = 2.0;  // smoothing before gradients: LiDAR intensity is speckled
  double query_blur_sigma_px = 1.0;
  double gradient_floor = 3.0;  // see OrientationField: noise suppression, fraction of the mean
  // Depth discontinuities (exact in the render, image edges in the query): |d log(depth)/dpx|
  // above depth_edge_threshold starts to count, fully at twice that; weight vs intensity edges.
  double depth_edge_threshold = 0.05;
  double depth_edge_weight = 1.0;
  // Keypoints need 2D structure: smallest / largest eigenvalue of the render field's structure
  // tensor over the patch (rejects straight lines, where the match slides along the line).
  double min_cornerness = 0.12;
  void Check() const;
};

struct SiftMatcherOptions {
  int max_features = 4000;
  double ratio = 0.8;  // Lowe's ratio test
  void Check() const;
};

struct MatcherOptions {
  std::string type = "dense";  // dense | sift | learned (registered, see RegisterMatcherType)
  DenseMatcherOptions dense;
  SiftMatcherOptions sift;
  LearnedMatcherOptions learned;
  void Check() const;  // throws std::invalid_argument naming the bad field
};

// What a matcher computes from the query alone (descriptor fields, pyramids), once per query and
// reused for every rendered view of the same size. Matchers derive their own.
class PreparedQuery {
 public:
  virtual ~PreparedQuery() = default;
  cv::Mat gray;  // the query image as given to Prepare
};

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
  virtual double LiftRadiusPx(const RenderedView& view) const { return 0.0; }
  // Typical position error of a correct match (1 sigma, view pixels); the pose solver's inlier
  // threshold is at least 2.5 times this. 0: as precise as the solver's options assume.
  virtual double MatchNoisePx(const RenderedView& view) const { return 0.0; }
};

// Throws std::invalid_argument for an unknown or unavailable type or bad options; whatever the
// factory throws (e.g. std::runtime_error for an unreadable weights file).
std::unique_ptr<Matcher> CreateMatcher(const MatcherOptions& options);

// Matchers from other libraries join the factory by type name: "dense" and "sift" are built in;
// camreloc::learned registers "learned" with RegisterLearnedMatcher() (localize/learned_matcher.h),
// so camreloc::localize itself needs no LibTorch. Registering a type again replaces its factory.
// Thread-safe.
using MatcherFactory = std::function<std::unique_ptr<Matcher>(const MatcherOptions&)>;
void RegisterMatcherType(const std::string& type, MatcherFactory factory);
bool IsMatcherTypeAvailable(const std::string& type);

}  // namespace camreloc
