// 2D-2D matching between a rendered LiDAR view and the query camera image. Implementations live
// behind this interface (the learned matcher's LibTorch stays out of this header).
#pragma once

#include <Eigen/Core>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace camreloc {

struct RenderedView;

struct Match {
  Eigen::Vector2d render_px;  // pixel in the rendered view (same camera as the query)
  Eigen::Vector2d query_px;   // pixel in the query image
  double confidence = 0.0;    // in [0, 1], higher is better
};

// What the caller knows about how far apart corresponding pixels can be.
struct MatchRequest {
  double search_radius_px = 48.0;  // max displacement between render and query pixels
};

struct DenseMatcherOptions {
  int cell_px = 24;                // one keypoint per cell of the rendered view (at full resolution)
  int coarse_level = 2;            // pyramid level of the first search (1/4 resolution)
  int coarse_patch_px = 11;        // template size at the coarse level (odd)
  int fine_patch_px = 21;          // template size at full resolution (odd)
  int fine_search_px = 4;          // refinement window at full resolution
  double min_score = 0.35;         // normalized correlation of the descriptors
  double min_peak_ratio = 1.05;    // best / second-best score outside the peak
  double mutual_tolerance_px = 2.0;  // reverse match must return within this distance
  double min_render_coverage = 0.5;  // fraction of the template with rendered points
  double render_fill_sigma_px = 2.0;  // normalized-convolution smoothing of the sparse render
  void Check() const;
};

struct SiftMatcherOptions {
  int max_features = 4000;
  double ratio = 0.8;  // Lowe's ratio test
  void Check() const;
};

struct MatcherOptions {
  std::string type = "dense";  // dense | sift
  DenseMatcherOptions dense;
  SiftMatcherOptions sift;
  void Check() const;  // throws std::invalid_argument naming the bad field
};

class Matcher {
 public:
  virtual ~Matcher() = default;
  virtual std::string name() const = 0;
  // query_gray: CV_8U or CV_32F single channel, the size of view.camera. Matches are one-to-one.
  virtual std::vector<Match> FindMatches(const RenderedView& view, const cv::Mat& query_gray,
                                   const MatchRequest& request) const = 0;
};

// Throws std::invalid_argument for an unknown type or bad options.
std::unique_ptr<Matcher> CreateMatcher(const MatcherOptions& options);

}  // namespace camreloc
