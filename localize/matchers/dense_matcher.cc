#include "localize/matchers/dense_matcher.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "localize/matchers/template_correlation.h"
#include "map/render/renderer.h"

namespace camreloc {
namespace {

cv::Mat ToFloatGray(const cv::Mat& image) {
  if (image.channels() != 1)
    throw std::invalid_argument("DenseMatcher: query image must be single-channel");
  cv::Mat out;
  if (image.depth() == CV_8U) {
    image.convertTo(out, CV_32F, 1.0 / 255.0);
  } else if (image.depth() == CV_32F) {
    out = image;
  } else {
    throw std::invalid_argument("DenseMatcher: query image must be CV_8U or CV_32F");
  }
  return out;
}

// The query side: orientation field and its pyramid (level k = 1/2^k resolution), prepared for
// correlation.
struct DenseQuery : PreparedQuery {
  std::vector<CorrelationImage> pyramid;
};

// The render side: descriptor field, validity, and per-pixel keypoint scores.
struct RenderFeatures {
  cv::Mat field;       // CV_32FC2 doubled-angle field (intensity + depth edges), times weight
  cv::Mat weight;      // CV_32F validity in [0, 1]
  cv::Mat lambda_min;  // CV_32F smallest eigenvalue of the field's structure tensor over a patch
  cv::Mat lambda_max;  // CV_32F largest
};

cv::Mat VerticalBlur(const cv::Mat& m, double sigma) {
  if (sigma <= 0.0) return m;
  const int k = 2 * static_cast<int>(std::ceil(3.0 * sigma)) + 1;
  cv::Mat out;
  cv::sepFilter2D(m, out, CV_32F, cv::Mat::ones(1, 1, CV_32F),
                  cv::getGaussianKernel(k, sigma, CV_32F));
  return out;
}

// Doubled-angle field of the depth discontinuities of a filled log-depth image.
cv::Mat DepthEdgeField(const cv::Mat& log_depth, double threshold_per_px) {
  cv::Mat smooth, gx, gy, mag;
  cv::GaussianBlur(log_depth, smooth, cv::Size(), 1.0);
  cv::Sobel(smooth, gx, CV_32F, 1, 0, 3, 1.0 / 8.0);
  cv::Sobel(smooth, gy, CV_32F, 0, 1, 3, 1.0 / 8.0);
  cv::magnitude(gx, gy, mag);
  cv::Mat strength = cv::min(cv::max((mag - threshold_per_px) / threshold_per_px, 0.0), 1.0);
  cv::Mat inv_sq;
  cv::divide(strength, cv::max(mag.mul(mag), 1e-12f), inv_sq);
  cv::Mat c = (gx.mul(gx) - gy.mul(gy)).mul(inv_sq), s = 2.0 * gx.mul(gy).mul(inv_sq);
  cv::Mat field;
  cv::merge(std::vector<cv::Mat>{c, s}, field);
  cv::GaussianBlur(field, field, cv::Size(), 1.0);
  return field;
}

// Structure tensor of a 2-channel field integrated with a Gaussian of `sigma`: its eigenvalues.
void StructureEigenvalues(const cv::Mat& field, double sigma, cv::Mat* lambda_min,
                          cv::Mat* lambda_max) {
  std::vector<cv::Mat> ch;
  cv::split(field, ch);
  cv::Mat jxx = cv::Mat::zeros(field.size(), CV_32F), jxy = jxx.clone(), jyy = jxx.clone();
  for (const cv::Mat& c : ch) {
    cv::Mat gx, gy;
    cv::Sobel(c, gx, CV_32F, 1, 0, 3, 1.0 / 8.0);
    cv::Sobel(c, gy, CV_32F, 0, 1, 3, 1.0 / 8.0);
    jxx += gx.mul(gx);
    jxy += gx.mul(gy);
    jyy += gy.mul(gy);
  }
  // The widest blurs of a round (sigma ~10 px at full resolution), independent: one per thread.
  cv::Mat* const tensor[3] = {&jxx, &jxy, &jyy};
#pragma omp parallel for schedule(static, 1)
  for (int i = 0; i < 3; ++i) cv::GaussianBlur(*tensor[i], *tensor[i], cv::Size(), sigma);
  cv::Mat half_trace = 0.5 * (jxx + jyy), diff = 0.5 * (jxx - jyy), root;
  cv::sqrt(diff.mul(diff) + jxy.mul(jxy), root);
  *lambda_min = half_trace - root;
  *lambda_max = half_trace + root;
}

RenderFeatures ComputeRenderFeatures(const DenseMatcherOptions& o, const RenderedView& view,
                                     double scale) {
  cv::Mat valid = view.index >= 0;
  cv::Mat log_depth;
  cv::log(cv::max(view.depth, 0.1f), log_depth);
  std::vector<cv::Mat> values{view.intensity.clone(), log_depth};
  const int max_gap = std::max(1, static_cast<int>(std::lround(o.max_ring_gap_px * scale)));
  ColumnFill(values[1].clone(), 0.1, max_gap, &values, &valid);
  RenderFeatures f;
  const double fill_sigma = std::max(0.5, o.render_fill_sigma_px * scale);
  // The intensity and the depth fields are independent: one per thread.
  cv::Mat depth_field;
#pragma omp parallel sections
  {
#pragma omp section
    {
      const cv::Mat intensity = VerticalBlur(FillSparse(values[0], valid, fill_sigma, &f.weight),
                                             o.ring_blur_sigma_px * scale);
      f.field = OrientationField(intensity, o.render_blur_sigma_px, o.gradient_floor);
    }
#pragma omp section
    {
      cv::Mat unused;
      const cv::Mat depth = FillSparse(values[1], valid, fill_sigma, &unused);
      depth_field = DepthEdgeField(depth, o.depth_edge_threshold / scale);
    }
  }
  f.field += o.depth_edge_weight * depth_field;
  std::vector<cv::Mat> ch;
  cv::split(f.field, ch);
  for (auto& c : ch) c = c.mul(f.weight);
  cv::merge(ch, f.field);
  StructureEigenvalues(f.field, o.fine_patch_px / 4.0, &f.lambda_min, &f.lambda_max);
  return f;
}

struct Peak {
  cv::Point2d location;  // template top-left in the search image, sub-pixel
  double score = -1.0;
  double second = -1.0;  // best score outside the peak's neighbourhood
};

// Best placement of `templ` in `window` of `image` (CV_32FC2), with a quadratic sub-pixel fit.
Peak BestPlacement(const CorrelationImage& image, const cv::Rect& window, const cv::Mat& templ) {
  cv::Mat result;
  CorrelationCoefficientNormed(image, window, templ, &result);
  Peak peak;
  cv::Point best;
  double max_val;
  cv::minMaxLoc(result, nullptr, &max_val, nullptr, &best);
  peak.score = max_val;
  double dx = 0.0, dy = 0.0;
  if (best.x > 0 && best.x < result.cols - 1) {
    const float l = result.at<float>(best.y, best.x - 1), c = result.at<float>(best),
                r = result.at<float>(best.y, best.x + 1);
    const double den = l - 2 * c + r;
    if (den < 0) dx = std::clamp(0.5 * (l - r) / den, -0.5, 0.5);
  }
  if (best.y > 0 && best.y < result.rows - 1) {
    const float u = result.at<float>(best.y - 1, best.x), c = result.at<float>(best),
                d = result.at<float>(best.y + 1, best.x);
    const double den = u - 2 * c + d;
    if (den < 0) dy = std::clamp(0.5 * (u - d) / den, -0.5, 0.5);
  }
  peak.location = {best.x + dx, best.y + dy};
  const int excl = std::max(2, templ.cols / 4);
  cv::Mat masked = result.clone();
  cv::rectangle(masked, cv::Rect(best.x - excl, best.y - excl, 2 * excl + 1, 2 * excl + 1),
                cv::Scalar(-1.0), cv::FILLED);
  double second;
  cv::minMaxLoc(masked, nullptr, &second);
  peak.second = second;
  return peak;
}

// An image to search: prepared for correlation as a whole (the query's pyramid, once per query)
// or not (a render, whose windows are prepared one at a time: a round searches a fraction of it).
struct SearchImage {
  const cv::Mat& image;
  const CorrelationImage* prepared = nullptr;
};

// Search for the patch of `from` centred at `center` (half size h) inside `to` within radius r
// around `guess`. Returns false when the windows leave the images.
bool Search(const cv::Mat& from, const SearchImage& to, cv::Point center, int h, cv::Point guess,
            int r, Peak* peak, cv::Point2d* matched_center) {
  const cv::Rect templ_rect(center.x - h, center.y - h, 2 * h + 1, 2 * h + 1);
  if ((templ_rect & cv::Rect(0, 0, from.cols, from.rows)) != templ_rect) return false;
  cv::Rect search_rect(guess.x - h - r, guess.y - h - r, 2 * (h + r) + 1, 2 * (h + r) + 1);
  search_rect &= cv::Rect(0, 0, to.image.cols, to.image.rows);
  if (search_rect.width < templ_rect.width + 2 || search_rect.height < templ_rect.height + 2)
    return false;
  *peak = to.prepared ? BestPlacement(*to.prepared, search_rect, from(templ_rect))
                      : BestPlacement(CorrelationImage(to.image(search_rect)),
                                      cv::Rect(0, 0, search_rect.width, search_rect.height),
                                      from(templ_rect));
  *matched_center = {search_rect.x + peak->location.x + h, search_rect.y + peak->location.y + h};
  return true;
}

int OddScaled(int px, double scale) {
  return std::max(5, 2 * static_cast<int>(std::lround(0.5 * (px * scale - 1))) + 1);
}

// The options at the view's scale: template sizes follow the image, the keypoint cells also the
// request's keypoint spacing.
DenseMatcherOptions AtScale(DenseMatcherOptions o, double scale, double keypoint_spacing) {
  o.coarse_patch_px = OddScaled(o.coarse_patch_px, scale);
  o.fine_patch_px = OddScaled(o.fine_patch_px, scale);
  o.cell_px = std::max(4, static_cast<int>(std::lround(o.cell_px * scale * keypoint_spacing)));
  return o;
}

cv::Mat Downsample(const cv::Mat& m, int levels) {
  cv::Mat out = m;
  for (int i = 0; i < levels; ++i) cv::pyrDown(out, out);
  return out;
}

// Keypoints: per cell, the pixel whose patch has the most 2D structure, if it has enough of it,
// enough rendered support, and a measured point close by (it is moved onto that point).
std::vector<cv::Point> SelectKeypoints(const DenseMatcherOptions& o, const RenderedView& view,
                                       const RenderFeatures& f, int cell, int half_patch) {
  std::vector<cv::Point> keypoints;
  const cv::Rect image(0, 0, view.index.cols, view.index.rows);
  for (int y0 = 0; y0 + cell <= view.index.rows; y0 += cell) {
    for (int x0 = 0; x0 + cell <= view.index.cols; x0 += cell) {
      double best;
      cv::Point loc;
      cv::minMaxLoc(f.lambda_min(cv::Rect(x0, y0, cell, cell)), nullptr, &best, nullptr, &loc);
      cv::Point kp(x0 + loc.x, y0 + loc.y);
      const float lmax = f.lambda_max.at<float>(kp);
      if (!(best > 1e-6) || best < o.min_cornerness * lmax) continue;
      const cv::Rect patch(kp.x - half_patch, kp.y - half_patch, 2 * half_patch + 1,
                           2 * half_patch + 1);
      if ((patch & image) != patch) continue;
      if (cv::mean(f.weight(patch))[0] < o.min_render_coverage) continue;
      bool found = view.index.at<int32_t>(kp) >= 0;
      for (int r = 1; r <= 2 && !found; ++r) {
        for (int dy = -r; dy <= r && !found; ++dy) {
          for (int dx = -r; dx <= r && !found; ++dx) {
            const cv::Point q(kp.x + dx, kp.y + dy);
            if (q.inside(image) && view.index.at<int32_t>(q) >= 0) {
              kp = q;
              found = true;
            }
          }
        }
      }
      if (found &&
          (cv::Rect(kp.x - half_patch, kp.y - half_patch, 2 * half_patch + 1, 2 * half_patch + 1) &
           image)
                  .area() == (2 * half_patch + 1) * (2 * half_patch + 1)) {
        keypoints.push_back(kp);
      }
    }
  }
  return keypoints;
}

// Coarse level for a search radius: the shallowest one where the radius is at most
// coarse_radius_px.
int CoarseLevel(const DenseMatcherOptions& o, double radius_px) {
  int level = 0;
  while (level < o.coarse_level && radius_px / (1 << level) > o.coarse_radius_px) ++level;
  return level;
}

// One keypoint: coarse search, coarse mutual check, sub-pixel refinement at the view's resolution.
bool MatchKeypoint(const DenseMatcherOptions& o, const cv::Mat& render_coarse,
                   const CorrelationImage& query_coarse, const cv::Mat& render_fine,
                   const CorrelationImage& query_fine, cv::Point kp, int level, int radius_coarse,
                   Match* match) {
  const int scale = 1 << level, hc = o.coarse_patch_px / 2, hf = o.fine_patch_px / 2;
  const cv::Point kc(kp.x / scale, kp.y / scale);
  Peak coarse, back, fine;
  cv::Point2d qc, rc_back, qf;
  const SearchImage query_c{query_coarse.image(), &query_coarse}, render_c{render_coarse};
  if (!Search(render_coarse, query_c, kc, hc, kc, radius_coarse, &coarse, &qc)) return false;
  if (coarse.score < o.min_score || coarse.score < o.min_peak_ratio * coarse.second) return false;
  const cv::Point qci(static_cast<int>(std::lround(qc.x)), static_cast<int>(std::lround(qc.y)));
  if (!Search(query_coarse.image(), render_c, qci, hc, kc, radius_coarse, &back, &rc_back))
    return false;
  if (std::hypot(rc_back.x - kc.x, rc_back.y - kc.y) > o.mutual_tolerance_px) return false;
  // Pixel centres scale by (x + 0.5) * s - 0.5.
  const cv::Point guess(static_cast<int>(std::lround((qc.x + 0.5) * scale - 0.5)),
                        static_cast<int>(std::lround((qc.y + 0.5) * scale - 0.5)));
  if (!Search(render_fine, SearchImage{query_fine.image(), &query_fine}, kp, hf, guess,
              o.fine_search_px + scale / 2, &fine, &qf))
    return false;
  if (fine.score < o.min_score) return false;
  match->render_px = Eigen::Vector2d(kp.x, kp.y);
  match->query_px = Eigen::Vector2d(qf.x, qf.y);
  match->confidence = std::clamp(fine.score, 0.0, 1.0);
  return true;
}

}  // namespace

void ColumnFill(const cv::Mat& same_surface, double max_jump, int max_gap_px,
                std::vector<cv::Mat>* values, cv::Mat* valid_mask) {
  const int rows = valid_mask->rows, cols = valid_mask->cols;
  std::vector<int> last(cols, -1);
  for (int y = 0; y < rows; ++y) {
    const uchar* valid_row = valid_mask->ptr<uchar>(y);
    for (int x = 0; x < cols; ++x) {
      if (!valid_row[x]) continue;
      const int top = last[x], gap = y - top - 1;
      last[x] = y;
      if (top < 0 || gap <= 0 || gap > max_gap_px) continue;
      const bool smooth =
          std::abs(same_surface.at<float>(y, x) - same_surface.at<float>(top, x)) <= max_jump;
      for (cv::Mat& v : *values) {
        const float a = v.at<float>(top, x), b = v.at<float>(y, x);
        for (int r = top + 1; r < y; ++r) {
          const float t = static_cast<float>(r - top) / (y - top);
          v.at<float>(r, x) = smooth ? a + t * (b - a) : (t < 0.5f ? a : b);
        }
      }
      for (int r = top + 1; r < y; ++r) valid_mask->at<uchar>(r, x) = 255;
    }
  }
}

cv::Mat FillSparse(const cv::Mat& values, const cv::Mat& valid_mask, double sigma_px,
                   cv::Mat* weight) {
  cv::Mat w;
  valid_mask.convertTo(w, CV_32F, 1.0 / 255.0);
  cv::Mat vw = values.mul(w);
  cv::GaussianBlur(vw, vw, cv::Size(), sigma_px);
  cv::GaussianBlur(w, *weight, cv::Size(), sigma_px);
  cv::Mat out;
  cv::divide(vw, cv::max(*weight, 1e-3f), out);
  cv::min(*weight * 4.0, 1.0, *weight);  // saturate: a few points around a pixel make it valid
  return out;
}

cv::Mat OrientationField(const cv::Mat& image, double blur_sigma_px) {
  return OrientationField(image, blur_sigma_px, 0.0);
}

cv::Mat OrientationField(const cv::Mat& image, double blur_sigma_px, double floor_fraction) {
  cv::Mat smooth, gx, gy;
  cv::GaussianBlur(image, smooth, cv::Size(), blur_sigma_px);
  cv::Sobel(smooth, gx, CV_32F, 1, 0, 3);
  cv::Sobel(smooth, gy, CV_32F, 0, 1, 3);
  cv::Mat mag;
  cv::magnitude(gx, gy, mag);
  cv::Mat inv_mag;
  cv::divide(1.0, cv::max(mag, 1e-6f), inv_mag);
  cv::Mat c = (gx.mul(gx) - gy.mul(gy)).mul(inv_mag);
  cv::Mat s = 2.0 * gx.mul(gy).mul(inv_mag);
  cv::Mat local;
  cv::GaussianBlur(mag, local, cv::Size(), 8.0);
  const cv::Scalar mean_mag = cv::mean(mag, mag > 1e-6f);
  local += 1e-3f + floor_fraction * mean_mag[0];
  cv::divide(c, local, c);
  cv::divide(s, local, s);
  cv::Mat field;
  cv::merge(std::vector<cv::Mat>{c, s}, field);
  cv::GaussianBlur(field, field, cv::Size(), 1.0);
  return field;
}

void DenseMatcherOptions::Check() const {
  if (cell_px < 4) throw std::invalid_argument("DenseMatcherOptions.cell_px must be >= 4");
  if (coarse_level < 0 || coarse_level > 4)
    throw std::invalid_argument("DenseMatcherOptions.coarse_level must be in [0, 4]");
  if (!(coarse_radius_px >= 1))
    throw std::invalid_argument("DenseMatcherOptions.coarse_radius_px must be >= 1");
  if (coarse_patch_px < 5 || coarse_patch_px % 2 == 0)
    throw std::invalid_argument("DenseMatcherOptions.coarse_patch_px must be odd and >= 5");
  if (fine_patch_px < 5 || fine_patch_px % 2 == 0)
    throw std::invalid_argument("DenseMatcherOptions.fine_patch_px must be odd and >= 5");
  if (fine_search_px < 1)
    throw std::invalid_argument("DenseMatcherOptions.fine_search_px must be >= 1");
  if (!(min_render_coverage >= 0 && min_render_coverage <= 1))
    throw std::invalid_argument("DenseMatcherOptions.min_render_coverage must be in [0, 1]");
  if (!(render_fill_sigma_px > 0))
    throw std::invalid_argument("DenseMatcherOptions.render_fill_sigma_px must be > 0");
  if (max_ring_gap_px < 0)
    throw std::invalid_argument("DenseMatcherOptions.max_ring_gap_px must be >= 0");
  if (!(query_vertical_blur_sigma_px >= 0.0 && std::isfinite(query_vertical_blur_sigma_px)))
    throw std::invalid_argument(
        "DenseMatcherOptions.query_vertical_blur_sigma_px must be >= 0 and finite");
  if (!(ring_blur_sigma_px >= 0))
    throw std::invalid_argument("DenseMatcherOptions.ring_blur_sigma_px must be >= 0");
  if (!(depth_edge_threshold > 0))
    throw std::invalid_argument("DenseMatcherOptions.depth_edge_threshold must be > 0");
  if (!(depth_edge_weight >= 0))
    throw std::invalid_argument("DenseMatcherOptions.depth_edge_weight must be >= 0");
  if (!(min_cornerness >= 0 && min_cornerness <= 1))
    throw std::invalid_argument("DenseMatcherOptions.min_cornerness must be in [0, 1]");
}

DenseMatcher::DenseMatcher(const DenseMatcherOptions& options) : options_(options) {
  options_.Check();
}

std::shared_ptr<const PreparedQuery> DenseMatcher::Prepare(const cv::Mat& query_gray) const {
  auto prepared = std::make_shared<DenseQuery>();
  prepared->gray = query_gray;
  cv::Mat gray = ToFloatGray(query_gray);  // may share the caller's pixels: blurred into a copy
  if (options_.query_vertical_blur_sigma_px > 0.0) {
    cv::Mat blurred;
    cv::GaussianBlur(gray, blurred, cv::Size(1, 0), 0.0, options_.query_vertical_blur_sigma_px);
    gray = blurred;
  }
  cv::Mat field = OrientationField(gray, options_.query_blur_sigma_px, options_.gradient_floor);
  prepared->pyramid.emplace_back(field);
  for (int level = 1; level <= options_.coarse_level; ++level) {
    field = Downsample(field, 1);
    prepared->pyramid.emplace_back(field);
  }
  return prepared;
}

std::vector<Match> DenseMatcher::FindMatches(const RenderedView& view, const cv::Mat& query_gray,
                                             const MatchRequest& request) const {
  return FindMatchesPrepared(view, *Prepare(query_gray), request);
}

std::vector<Match> DenseMatcher::FindMatchesPrepared(const RenderedView& view,
                                                     const PreparedQuery& query,
                                                     const MatchRequest& request) const {
  const auto* prepared = dynamic_cast<const DenseQuery*>(&query);
  if (!prepared)
    throw std::invalid_argument("DenseMatcher: the query was not prepared by a DenseMatcher");
  const cv::Mat& query_field = prepared->pyramid[0].image();
  if (query_field.cols != view.camera.width || query_field.rows != view.camera.height) {
    throw std::invalid_argument(
        "DenseMatcher: query image " + std::to_string(query_field.cols) + "x" +
        std::to_string(query_field.rows) + " differs from the rendered view " +
        std::to_string(view.camera.width) + "x" + std::to_string(view.camera.height));
  }
  if (!(request.scale > 0) || !(request.search_radius_px > 0) ||
      !(request.keypoint_spacing > 0 && std::isfinite(request.keypoint_spacing)))
    throw std::invalid_argument("DenseMatcher: bad MatchRequest");
  const DenseMatcherOptions o = AtScale(options_, request.scale, request.keypoint_spacing);
  const RenderFeatures f = ComputeRenderFeatures(o, view, request.scale);
  const int level = CoarseLevel(o, request.search_radius_px);
  const cv::Mat render_coarse = Downsample(f.field, level);
  const CorrelationImage& query_coarse = prepared->pyramid[level];
  const int radius_coarse =
      std::max(1, static_cast<int>(std::ceil(request.search_radius_px / (1 << level))));
  const std::vector<cv::Point> keypoints =
      SelectKeypoints(o, view, f, o.cell_px, o.fine_patch_px / 2);

  std::vector<Match> found(keypoints.size());
  std::vector<char> ok(keypoints.size(), 0);
#pragma omp parallel for schedule(dynamic, 4)
  for (int i = 0; i < static_cast<int>(keypoints.size()); ++i) {
    ok[i] = MatchKeypoint(o, render_coarse, query_coarse, f.field, prepared->pyramid[0],
                          keypoints[i], level, radius_coarse, &found[i]);
  }
  std::vector<Match> matches;
  for (std::size_t i = 0; i < found.size(); ++i) {
    if (ok[i]) matches.push_back(found[i]);
  }
  return matches;
}

}  // namespace camreloc
