#include "localize/dense_matcher.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "map/renderer.h"

namespace camreloc {
namespace {

cv::Mat ToFloatGray(const cv::Mat& image) {
  if (image.channels() != 1) throw std::invalid_argument("DenseMatcher: query image must be single-channel");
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

// The render's descriptor field: intensity edges plus depth discontinuities (log depth), both
// doubled-angle fields, weighted by the render's validity.
cv::Mat RenderField(const RenderedView& view, double fill_sigma, cv::Mat* weight) {
  const cv::Mat valid = view.index >= 0;
  const cv::Mat intensity = FillSparse(view.intensity, valid, fill_sigma, weight);
  cv::Mat log_depth;
  cv::Mat depth_safe = cv::max(view.depth, 0.1f);
  cv::log(depth_safe, log_depth);
  cv::Mat unused;
  const cv::Mat depth_filled = FillSparse(log_depth, valid, fill_sigma, &unused);
  cv::Mat field = OrientationField(intensity, 1.0) + 0.5 * OrientationField(depth_filled, 1.0);
  std::vector<cv::Mat> ch;
  cv::split(field, ch);
  for (auto& c : ch) c = c.mul(*weight);
  cv::merge(ch, field);
  return field;
}

struct Peak {
  cv::Point2d location;  // template top-left in the search image, sub-pixel
  double score = -1.0;
  double second = -1.0;  // best score outside the peak's neighbourhood
};

// Best placement of `templ` in `image` (CV_32FC2), with a quadratic sub-pixel fit.
Peak BestPlacement(const cv::Mat& image, const cv::Mat& templ) {
  cv::Mat result;
  cv::matchTemplate(image, templ, result, cv::TM_CCOEFF_NORMED);
  cv::patchNaNs(result, -1.0);
  Peak peak;
  cv::Point best;
  double max_val;
  cv::minMaxLoc(result, nullptr, &max_val, nullptr, &best);
  peak.score = max_val;
  double dx = 0.0, dy = 0.0;
  if (best.x > 0 && best.x < result.cols - 1) {
    const float l = result.at<float>(best.y, best.x - 1), c = result.at<float>(best), r = result.at<float>(best.y, best.x + 1);
    const double den = l - 2 * c + r;
    if (den < 0) dx = std::clamp(0.5 * (l - r) / den, -0.5, 0.5);
  }
  if (best.y > 0 && best.y < result.rows - 1) {
    const float u = result.at<float>(best.y - 1, best.x), c = result.at<float>(best), d = result.at<float>(best.y + 1, best.x);
    const double den = u - 2 * c + d;
    if (den < 0) dy = std::clamp(0.5 * (u - d) / den, -0.5, 0.5);
  }
  peak.location = {best.x + dx, best.y + dy};
  const int excl = std::max(2, templ.cols / 4);
  cv::Mat masked = result.clone();
  cv::rectangle(masked, cv::Rect(best.x - excl, best.y - excl, 2 * excl + 1, 2 * excl + 1), cv::Scalar(-1.0), cv::FILLED);
  double second;
  cv::minMaxLoc(masked, nullptr, &second);
  peak.second = second;
  return peak;
}

// Search for the patch of `from` centred at `center` (half size h) inside `to` within radius r
// around `guess`. Returns false when the windows leave the images.
bool Search(const cv::Mat& from, const cv::Mat& to, cv::Point center, int h, cv::Point guess, int r, Peak* peak,
            cv::Point2d* matched_center) {
  const cv::Rect templ_rect(center.x - h, center.y - h, 2 * h + 1, 2 * h + 1);
  if ((templ_rect & cv::Rect(0, 0, from.cols, from.rows)) != templ_rect) return false;
  cv::Rect search_rect(guess.x - h - r, guess.y - h - r, 2 * (h + r) + 1, 2 * (h + r) + 1);
  search_rect &= cv::Rect(0, 0, to.cols, to.rows);
  if (search_rect.width < templ_rect.width + 2 || search_rect.height < templ_rect.height + 2) return false;
  *peak = BestPlacement(to(search_rect), from(templ_rect));
  *matched_center = {search_rect.x + peak->location.x + h, search_rect.y + peak->location.y + h};
  return true;
}

cv::Mat Downsample(const cv::Mat& m, int levels) {
  cv::Mat out = m;
  for (int i = 0; i < levels; ++i) cv::pyrDown(out, out);
  return out;
}

}  // namespace

cv::Mat FillSparse(const cv::Mat& values, const cv::Mat& valid_mask, double sigma_px, cv::Mat* weight) {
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
  local += 1e-3f;
  cv::divide(c, local, c);
  cv::divide(s, local, s);
  cv::Mat field;
  cv::merge(std::vector<cv::Mat>{c, s}, field);
  cv::GaussianBlur(field, field, cv::Size(), 1.0);
  return field;
}

void DenseMatcherOptions::Check() const {
  if (cell_px < 4) throw std::invalid_argument("DenseMatcherOptions.cell_px must be >= 4");
  if (coarse_level < 0 || coarse_level > 4) throw std::invalid_argument("DenseMatcherOptions.coarse_level must be in [0, 4]");
  if (coarse_patch_px < 5 || coarse_patch_px % 2 == 0) throw std::invalid_argument("DenseMatcherOptions.coarse_patch_px must be odd and >= 5");
  if (fine_patch_px < 5 || fine_patch_px % 2 == 0) throw std::invalid_argument("DenseMatcherOptions.fine_patch_px must be odd and >= 5");
  if (fine_search_px < 1) throw std::invalid_argument("DenseMatcherOptions.fine_search_px must be >= 1");
  if (!(min_render_coverage >= 0 && min_render_coverage <= 1)) throw std::invalid_argument("DenseMatcherOptions.min_render_coverage must be in [0, 1]");
  if (!(render_fill_sigma_px > 0)) throw std::invalid_argument("DenseMatcherOptions.render_fill_sigma_px must be > 0");
}

DenseMatcher::DenseMatcher(const DenseMatcherOptions& options) : options_(options) { options_.Check(); }

std::vector<Match> DenseMatcher::FindMatches(const RenderedView& view, const cv::Mat& query_gray,
                                       const MatchRequest& request) const {
  if (query_gray.cols != view.camera.width || query_gray.rows != view.camera.height) {
    throw std::invalid_argument("DenseMatcher: query image " + std::to_string(query_gray.cols) + "x" +
                                std::to_string(query_gray.rows) + " differs from the rendered view " +
                                std::to_string(view.camera.width) + "x" + std::to_string(view.camera.height));
  }
  cv::Mat weight;
  const cv::Mat render_field = RenderField(view, options_.render_fill_sigma_px, &weight);
  const cv::Mat query_field = OrientationField(ToFloatGray(query_gray), 1.0);
  const int L = options_.coarse_level, scale = 1 << L;
  const cv::Mat render_coarse = Downsample(render_field, L), query_coarse = Downsample(query_field, L);
  const int hc = options_.coarse_patch_px / 2, hf = options_.fine_patch_px / 2;
  const int rc = std::max(1, static_cast<int>(std::ceil(request.search_radius_px / scale)));

  // Keypoints: per cell, the rendered pixel with the strongest structure.
  cv::Mat strength;
  {
    std::vector<cv::Mat> ch;
    cv::split(render_field, ch);
    cv::magnitude(ch[0], ch[1], strength);
  }
  std::vector<cv::Point> keypoints;
  const int cell = options_.cell_px;
  for (int y0 = 0; y0 + cell <= view.index.rows; y0 += cell) {
    for (int x0 = 0; x0 + cell <= view.index.cols; x0 += cell) {
      const cv::Rect r(x0, y0, cell, cell);
      double best;
      cv::Point loc;
      cv::minMaxLoc(strength(r), nullptr, &best, nullptr, &loc);
      if (best <= 0.2) continue;
      const cv::Point kp(x0 + loc.x, y0 + loc.y);
      const cv::Rect patch(kp.x - hf, kp.y - hf, 2 * hf + 1, 2 * hf + 1);
      if ((patch & cv::Rect(0, 0, weight.cols, weight.rows)) != patch) continue;
      if (cv::mean(weight(patch))[0] < options_.min_render_coverage) continue;
      if (view.index.at<int32_t>(kp) < 0) continue;  // lift exact points only
      keypoints.push_back(kp);
    }
  }

  std::vector<camreloc::Match> found(keypoints.size());
  std::vector<char> ok(keypoints.size(), 0);
#pragma omp parallel for schedule(dynamic, 4)
  for (int i = 0; i < static_cast<int>(keypoints.size()); ++i) {
    const cv::Point kp = keypoints[i];
    const cv::Point kc(kp.x / scale, kp.y / scale);
    Peak coarse;
    cv::Point2d qc;
    if (!Search(render_coarse, query_coarse, kc, hc, kc, rc, &coarse, &qc)) continue;
    if (coarse.score < options_.min_score || coarse.score < options_.min_peak_ratio * coarse.second) continue;
    // Mutual check at the coarse level: the query patch must find its way back.
    Peak back;
    cv::Point2d rc_back;
    const cv::Point qci(static_cast<int>(std::lround(qc.x)), static_cast<int>(std::lround(qc.y)));
    if (!Search(query_coarse, render_coarse, qci, hc, kc, rc, &back, &rc_back)) continue;
    if (std::hypot(rc_back.x - kc.x, rc_back.y - kc.y) > options_.mutual_tolerance_px) continue;
    // Fine: full resolution around the coarse estimate (pixel centres scale by (x + 0.5) * s - 0.5).
    const cv::Point guess(static_cast<int>(std::lround((qc.x + 0.5) * scale - 0.5)),
                          static_cast<int>(std::lround((qc.y + 0.5) * scale - 0.5)));
    Peak fine;
    cv::Point2d qf;
    if (!Search(render_field, query_field, kp, hf, guess, options_.fine_search_px + scale, &fine, &qf)) continue;
    if (fine.score < options_.min_score) continue;
    found[i].render_px = Eigen::Vector2d(kp.x, kp.y);
    found[i].query_px = Eigen::Vector2d(qf.x, qf.y);
    found[i].confidence = std::clamp(fine.score, 0.0, 1.0);
    ok[i] = 1;
  }
  std::vector<camreloc::Match> matches;
  for (std::size_t i = 0; i < found.size(); ++i) {
    if (ok[i]) matches.push_back(found[i]);
  }
  return matches;
}

}  // namespace camreloc
