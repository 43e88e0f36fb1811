#include "localize/result_pictures.h"

#include <opencv2/imgproc.hpp>

namespace camreloc {
namespace {

cv::Mat ToBgr(const cv::Mat& image) {
  cv::Mat out;
  if (image.channels() == 1)
    cv::cvtColor(image, out, cv::COLOR_GRAY2BGR);
  else
    out = image.clone();
  return out;
}

// The query at the final round's scale (the pixels of r.matches).
cv::Mat AtScale(const cv::Mat& image, const Camera& scaled) {
  if (image.cols == scaled.width && image.rows == scaled.height) return image;
  cv::Mat out;
  cv::resize(image, out, cv::Size(scaled.width, scaled.height), 0, 0, cv::INTER_AREA);
  return out;
}

cv::Scalar MatchColour(const LocalizationResult& r, std::size_t i) {
  return i < r.inlier_mask.size() && r.inlier_mask[i] ? cv::Scalar(0, 220, 0)
                                                      : cv::Scalar(0, 0, 220);
}

}  // namespace

cv::Mat DrawMatchPairs(const cv::Mat& render8, const cv::Mat& query, const LocalizationResult& r) {
  cv::Mat out;
  cv::vconcat(ToBgr(render8), ToBgr(query), out);
  for (std::size_t i = 0; i < r.matches.size(); ++i) {
    const cv::Point2d a(r.matches[i].render_px.x(), r.matches[i].render_px.y());
    const cv::Point2d b(r.matches[i].query_px.x(), r.matches[i].query_px.y() + render8.rows);
    cv::line(out, a, b, MatchColour(r, i), 1, cv::LINE_AA);
  }
  return out;
}

cv::Mat DrawMatchDisplacements(const cv::Mat& gray, const LocalizationResult& r) {
  cv::Mat out = ToBgr(gray);
  for (std::size_t i = 0; i < r.matches.size(); ++i) {
    const cv::Point2d a(r.matches[i].render_px.x(), r.matches[i].render_px.y());
    const cv::Point2d b(r.matches[i].query_px.x(), r.matches[i].query_px.y());
    cv::circle(out, a, 2, MatchColour(r, i), cv::FILLED, cv::LINE_AA);
    cv::line(out, a, b, MatchColour(r, i), 1, cv::LINE_AA);
  }
  return out;
}

ResultPictures DrawResultPictures(const RenderOptions& render, const MapSource& source,
                                  const Camera& camera, const cv::Mat& query,
                                  const Eigen::Isometry3d& prior, const LocalizationResult& r,
                                  const std::optional<Eigen::Isometry3d>& cam_from_map_gt,
                                  double overlay_max_depth_m) {
  RenderOptions options = render;
  options.fill_holes = false;
  // What the localizer drew.
  const MapSource drawn =
      r.drawn_scans.empty() || !source.only_scans ? source : source.only_scans(r.drawn_scans);
  const auto view_at = [&](const Camera& cam, const Eigen::Isometry3d& pose) {
    return Render(options, cam, pose, drawn.clouds(cam, pose, options.max_depth_m));
  };
  const cv::Mat bgr = ToBgr(query);
  ResultPictures p;
  p.overlay_prior = DrawOverlay(view_at(camera, prior), bgr, overlay_max_depth_m);
  const RenderedView estimate = view_at(camera, r.cam_from_map);
  p.overlay_estimate = DrawOverlay(estimate, bgr, overlay_max_depth_m);
  if (cam_from_map_gt)
    p.overlay_truth = DrawOverlay(view_at(camera, *cam_from_map_gt), bgr, overlay_max_depth_m);
  p.intensity = ToBgr(estimate.Intensity8U());
  const Camera round_camera = r.match_scale == 1.0 ? camera : camera.Scaled(r.match_scale);
  const cv::Mat round_query = AtScale(bgr, round_camera);
  const cv::Mat round_render = r.match_scale == 1.0
                                   ? estimate.Intensity8U()
                                   : view_at(round_camera, r.cam_from_map).Intensity8U();
  p.matches = DrawMatchPairs(round_render, round_query, r);
  p.displacements = DrawMatchDisplacements(round_query, r);
  return p;
}

}  // namespace camreloc
