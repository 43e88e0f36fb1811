#include "localize/calib/edge_alignment.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "localize/pnp.h"
#include "localize/pose_metrics.h"

namespace camreloc {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

void Require(bool ok, const std::string& field, const std::string& problem) {
  if (!ok) throw std::invalid_argument("EdgeAlignmentOptions." + field + ": " + problem);
}

// The image as one float channel (scale irrelevant: the edge map is contrast-normalized).
cv::Mat GrayFloat(const cv::Mat& image) {
  cv::Mat gray = image;
  if (image.channels() == 3) cv::cvtColor(image, gray, cv::COLOR_BGR2GRAY);
  if (image.channels() == 4) cv::cvtColor(image, gray, cv::COLOR_BGRA2GRAY);
  cv::Mat out;
  gray.convertTo(out, CV_32F);
  return out;
}

// Gradient magnitude divided by its local mean (a 41 px box), clipped at 4: edges of any contrast
// count alike, and no single strong edge dominates.
cv::Mat NormalizedEdges(const cv::Mat& gray) {
  cv::Mat smooth, gx, gy, mag, local;
  cv::GaussianBlur(gray, smooth, cv::Size(0, 0), 1.0);
  cv::Sobel(smooth, gx, CV_32F, 1, 0, 3);
  cv::Sobel(smooth, gy, CV_32F, 0, 1, 3);
  cv::magnitude(gx, gy, mag);
  cv::boxFilter(mag, local, CV_32F, cv::Size(41, 41));
  const double eps = std::max(1e-6, 0.05 * cv::mean(mag)[0]);
  cv::Mat normalized = mag / (local + eps);
  cv::min(normalized, 4.0, normalized);
  return normalized;
}

float Bilinear(const cv::Mat& m, const Eigen::Vector2d& uv) {
  const double x = uv.x(), y = uv.y();
  if (!(x >= 0.0 && y >= 0.0 && x < m.cols - 1 && y < m.rows - 1)) return 0.0f;
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  const float ax = static_cast<float>(x - x0), ay = static_cast<float>(y - y0);
  const float* r0 = m.ptr<float>(y0) + x0;
  const float* r1 = m.ptr<float>(y0 + 1) + x0;
  return (1 - ay) * ((1 - ax) * r0[0] + ax * r0[1]) + ay * ((1 - ax) * r1[0] + ax * r1[1]);
}

}  // namespace

void EdgeAlignmentOptions::Check() const {
  Require(!blur_px.empty(), "blur_px", "must not be empty");
  for (double b : blur_px) Require(std::isfinite(b) && b > 0.0, "blur_px", "must be > 0");
  for (const auto& [v, name] : {std::pair{neighbour_deg, "neighbour_deg"},
                                {depth_jump_m, "depth_jump_m"},
                                {across_deg, "across_deg"},
                                {depth_jump_ratio, "depth_jump_ratio"},
                                {intensity_step, "intensity_step"},
                                {intensity_weight, "intensity_weight"},
                                {min_range_m, "min_range_m"},
                                {max_move_deg, "max_move_deg"},
                                {max_move_m, "max_move_m"}})
    Require(std::isfinite(v) && v >= 0.0, name, "must be finite and >= 0");
  Require(neighbour_deg > 0.0, "neighbour_deg", "must be > 0");
  Require(max_edge_points >= 1, "max_edge_points", "must be >= 1");
  Require(min_edge_points >= 1, "min_edge_points", "must be >= 1");
  Require(max_evaluations >= 1, "max_evaluations", "must be >= 1");
  Require(min_frames >= 1, "min_frames", "must be >= 1");
}

EdgeTarget MakeEdgeTarget(const EdgeAlignmentOptions& options, const Camera& camera,
                          const cv::Mat& image, const PointCloud& scan,
                          const Eigen::Isometry3d& cam_from_lidar_guess, const std::string& id,
                          const std::vector<int>& scales) {
  options.Check();
  for (const int k : scales)
    if (k < 0 || k >= static_cast<int>(options.blur_px.size()))
      throw std::invalid_argument("edge alignment '" + id + "': scale " + std::to_string(k) +
                                  " outside blur_px");
  if (image.cols != camera.width || image.rows != camera.height)
    throw std::invalid_argument("edge alignment '" + id + "': the image is " +
                                std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                                ", the camera " + std::to_string(camera.width) + "x" +
                                std::to_string(camera.height));
  EdgeTarget t;
  t.id = id;
  t.camera = camera;
  // Less the local mean: a scan edge scores by lying on an image edge rather than among many
  // (unnormalized, the score rises where edges are dense, and the search drifts there: on the
  // synthetic street, 0.2-0.6 m along the view from 5 cm off).
  const cv::Mat edges = NormalizedEdges(GrayFloat(image));
  cv::Mat local_mean;
  cv::boxFilter(edges, local_mean, CV_32F, cv::Size(41, 41));
  t.maps.resize(options.blur_px.size());
  for (std::size_t k = 0; k < options.blur_px.size(); ++k) {
    if (!scales.empty() &&
        std::find(scales.begin(), scales.end(), static_cast<int>(k)) == scales.end())
      continue;
    cv::Mat m;
    cv::GaussianBlur(edges, m, cv::Size(0, 0), options.blur_px[k]);
    t.maps[k] = m - local_mean;
  }
  // Scan edges along the scan's order.
  const std::size_t n = scan.size();
  const double cos_neighbour = std::cos(options.neighbour_deg * kDegToRad);
  std::vector<double> range(n);
  std::vector<Eigen::Vector3d> dir(n);
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d p = scan.points[i].cast<double>();
    range[i] = p.norm();
    dir[i] = range[i] > 0.0 ? Eigen::Vector3d(p / range[i]) : Eigen::Vector3d::Zero();
  }
  // Each return in the image at the guess, once (the neighbours across the order and the depth
  // buffer of hidden points both use it).
  std::vector<Eigen::Vector2d> uv(n);
  std::vector<double> depth(n, 0.0);
  std::vector<char> in_view(n, 0);
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d pc = cam_from_lidar_guess * scan.points[i].cast<double>();
    depth[i] = pc.z();
    in_view[i] =
        pc.z() >= options.min_range_m && camera.Project(pc, &uv[i]) && camera.InImage(uv[i]);
  }
  const auto adjacent = [&](std::size_t a, std::size_t b) {
    return range[a] > 0.0 && range[b] > 0.0 && dir[a].dot(dir[b]) >= cos_neighbour;
  };
  // Each edge is placed where it lies between its two returns: a depth edge on the foreground
  // return's range, half-way towards the background return's direction; an intensity step at the
  // midpoint of the two returns. (At a return itself, the edge is off by half the spacing: half a
  // ring on a scan stored by firing, 2-3 px on KITTI, enough to bias the score.)
  std::vector<Eigen::Vector3d> candidates;
  std::vector<double> weights;
  const auto add_pair = [&](std::size_t i, std::size_t j) {
    if (std::min(range[i], range[j]) < options.min_range_m) return;
    const std::size_t near = range[i] <= range[j] ? i : j, far = near == i ? j : i;
    const double jump = range[far] - range[near];
    if (jump > options.depth_jump_m && jump > options.depth_jump_ratio * range[near]) {
      candidates.push_back(options.between_returns
                               ? Eigen::Vector3d(range[near] * (dir[near] + dir[far]).normalized())
                               : scan.points[near].cast<double>());
      weights.push_back(std::sqrt(std::min(jump / 2.0, 1.0)));
      return;
    }
    const double step = std::abs(scan.intensity[j] - scan.intensity[i]);
    if (options.intensity_weight > 0.0 && step > options.intensity_step) {
      candidates.push_back(0.5 * (scan.points[i] + scan.points[j]).cast<double>());
      weights.push_back(options.intensity_weight *
                        std::min(step / (3.0 * options.intensity_step), 1.0));
    }
  };
  for (std::size_t i = 0; i + 1 < n; ++i)
    if (adjacent(i, i + 1)) add_pair(i, i + 1);
  if (options.across_deg > 0.0) {
    // Neighbours across the scan's order: in the image at the guess (nearest return per pixel),
    // the first return below each one (within a pixel to either side and across_deg): the next
    // ring of a ring-ordered scan, whose depth and intensity steps are the horizontal edges
    // (roofs, kerbs, the feet of walls) that the steps along a ring do not see.
    const int w = camera.width, h = camera.height;
    std::vector<int> at(static_cast<std::size_t>(w) * h, -1);
    std::vector<float> z(static_cast<std::size_t>(w) * h, INFINITY);
    for (std::size_t i = 0; i < n; ++i) {
      if (!in_view[i]) continue;
      const int x = std::clamp(static_cast<int>(std::lround(uv[i].x())), 0, w - 1);
      const int y = std::clamp(static_cast<int>(std::lround(uv[i].y())), 0, h - 1);
      const std::size_t k = static_cast<std::size_t>(y) * w + x;
      if (depth[i] < z[k]) {
        z[k] = static_cast<float>(depth[i]);
        at[k] = static_cast<int>(i);
      }
    }
    const double cos_across = std::cos(options.across_deg * kDegToRad);
    const int max_gap = std::max(1, static_cast<int>(std::ceil(options.across_deg * kDegToRad *
                                                               std::max(camera.fx, camera.fy))));
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        const int a = at[static_cast<std::size_t>(y) * w + x];
        if (a < 0) continue;
        int b = -1;
        for (int dy = 1; dy <= max_gap && y + dy < h && b < 0; ++dy)
          for (const int dx : {0, -1, 1}) {
            if (x + dx < 0 || x + dx >= w) continue;
            const int c = at[static_cast<std::size_t>(y + dy) * w + x + dx];
            if (c >= 0) {
              b = c;
              break;
            }
          }
        if (b < 0 || std::abs(a - b) == 1) continue;  // none, or already a pair along the order
        const std::size_t i = static_cast<std::size_t>(a), j = static_cast<std::size_t>(b);
        if (dir[i].dot(dir[j]) >= cos_across) add_pair(i, j);
      }
  }
  // In view at the guess, and not hidden behind nearer returns there (a depth buffer at 1/4 of
  // the image over every return of the scan).
  const double margin = 2.0 * options.blur_px.front();
  const int bw = std::max(1, camera.width / 4), bh = std::max(1, camera.height / 4);
  std::vector<float> nearest(static_cast<std::size_t>(bw) * bh, INFINITY);
  const auto cell = [&](const Eigen::Vector2d& uv, int* cx, int* cy) {
    *cx = std::clamp(static_cast<int>(uv.x() / 4.0), 0, bw - 1);
    *cy = std::clamp(static_cast<int>(uv.y() / 4.0), 0, bh - 1);
  };
  for (std::size_t i = 0; i < n; ++i) {
    if (!in_view[i]) continue;
    int cx, cy;
    cell(uv[i], &cx, &cy);
    float& d = nearest[static_cast<std::size_t>(cy) * bw + cx];
    d = std::min(d, static_cast<float>(depth[i]));
  }
  std::vector<std::size_t> kept;
  for (std::size_t k = 0; k < candidates.size(); ++k) {
    const Eigen::Vector3d pc = cam_from_lidar_guess * candidates[k];
    Eigen::Vector2d uv;
    if (pc.z() < options.min_range_m || !camera.Project(pc, &uv)) continue;
    if (uv.x() < -margin || uv.y() < -margin || uv.x() > camera.width - 1 + margin ||
        uv.y() > camera.height - 1 + margin)
      continue;
    if (camera.InImage(uv)) {
      int cx, cy;
      cell(uv, &cx, &cy);
      float front = INFINITY;
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const int x = cx + dx, y = cy + dy;
          if (x >= 0 && y >= 0 && x < bw && y < bh)
            front = std::min(front, nearest[static_cast<std::size_t>(y) * bw + x]);
        }
      if (pc.z() > 1.05 * front + 0.3) continue;
    }
    kept.push_back(k);
  }
  const std::size_t stride = std::max<std::size_t>(
      1, (kept.size() + options.max_edge_points - 1) / options.max_edge_points);
  for (std::size_t j = 0; j < kept.size(); j += stride) {
    t.points_in_lidar.push_back(candidates[kept[j]]);
    t.weights.push_back(weights[kept[j]]);
    t.total_weight += weights[kept[j]];
  }
  t.usable = static_cast<int>(t.points_in_lidar.size()) >= options.min_edge_points;
  if (!t.usable)
    t.reason = "too few scan edges in view (" + std::to_string(t.points_in_lidar.size()) + " < " +
               std::to_string(options.min_edge_points) + ")";
  return t;
}

double EdgeScore(const EdgeTarget& target, int scale, const Eigen::Isometry3d& cam_from_lidar) {
  if (scale < 0 || scale >= static_cast<int>(target.maps.size()) ||
      target.maps[static_cast<std::size_t>(scale)].empty())
    throw std::invalid_argument("EdgeScore '" + target.id + "': no map of scale " +
                                std::to_string(scale));
  if (target.total_weight <= 0.0) return 0.0;
  const cv::Mat& m = target.maps[static_cast<std::size_t>(scale)];
  const Eigen::Matrix3d r = cam_from_lidar.linear();
  const Eigen::Vector3d t = cam_from_lidar.translation();
  double sum = 0.0;
  Eigen::Vector2d uv;
  for (std::size_t i = 0; i < target.points_in_lidar.size(); ++i) {
    if (!target.camera.Project(r * target.points_in_lidar[i] + t, &uv)) continue;
    sum += target.weights[i] * Bilinear(m, uv);
  }
  return sum / target.total_weight;
}

EdgeAlignmentResult AlignEdges(const EdgeAlignmentOptions& options,
                               const std::vector<EdgeTargetPtr>& targets,
                               const std::vector<Eigen::Isometry3d>& inits,
                               const Eigen::Isometry3d& start) {
  options.Check();
  if (targets.size() != inits.size())
    throw std::invalid_argument("AlignEdges: " + std::to_string(targets.size()) + " targets, " +
                                std::to_string(inits.size()) + " initial extrinsics");
  const auto t0 = std::chrono::steady_clock::now();
  EdgeAlignmentResult out;
  out.correction = start;
  std::vector<std::size_t> use;
  for (std::size_t k = 0; k < targets.size(); ++k) {
    if (!targets[k] || !targets[k]->usable) continue;
    if (targets[k]->maps.size() != options.blur_px.size())
      throw std::invalid_argument("AlignEdges: target '" + targets[k]->id + "' has " +
                                  std::to_string(targets[k]->maps.size()) +
                                  " scales, the options " + std::to_string(options.blur_px.size()));
    use.push_back(k);
    out.edge_points += static_cast<int>(targets[k]->points_in_lidar.size());
  }
  out.frames = static_cast<int>(use.size());
  auto elapsed = [&] {
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  };
  if (use.empty()) {
    out.reason = targets.empty() ? "no frames" : "no frame has enough scan edges in view";
    out.time_ms = elapsed();
    return out;
  }
  const int finest = static_cast<int>(options.blur_px.size()) - 1;
  auto score = [&](int scale, const Eigen::Isometry3d& c) {
    double s = 0.0;
    for (std::size_t k : use) s += EdgeScore(*targets[k], scale, c * inits[k]);
    ++out.evaluations;
    return s / static_cast<double>(use.size());
  };
  out.score_start = score(finest, start);
  // A mean focal length and a typical range turn the blur into step sizes: a rotation step moves
  // the image by half a blur, a translation step moves a point 10 m away by as much.
  double focal = 0.0;
  for (std::size_t k : use) focal += 0.5 * (targets[k]->camera.fx + targets[k]->camera.fy);
  focal /= static_cast<double>(use.size());
  Eigen::Isometry3d current = start;
  for (int scale = 0; scale <= finest; ++scale) {
    const double blur = options.blur_px[static_cast<std::size_t>(scale)];
    double rot_step = 0.5 * blur / focal;
    const double rot_min = rot_step / 8.0;
    double best = score(scale, current);
    int evaluations = 0;
    while (rot_step >= rot_min && evaluations < options.max_evaluations) {
      const double trans_step = 10.0 * rot_step;
      Eigen::Isometry3d best_pose = current;
      bool moved = false;
      for (int axis = 0; axis < 6; ++axis) {
        for (const double sign : {1.0, -1.0}) {
          Eigen::Matrix<double, 6, 1> x = Eigen::Matrix<double, 6, 1>::Zero();
          x[axis] = sign * (axis < 3 ? trans_step : rot_step);
          const Eigen::Isometry3d candidate = ExpSE3(x) * current;
          const double s = score(scale, candidate);
          ++evaluations;
          if (s > best) {
            best = s;
            best_pose = candidate;
            moved = true;
          }
        }
      }
      if (moved)
        current = best_pose;
      else
        rot_step *= 0.5;
    }
  }
  out.score_end = score(finest, current);
  const PoseError move = ComputePoseError(current, start);
  out.moved_deg = move.rotation_deg;
  out.moved_m = move.center_m;
  out.time_ms = elapsed();
  if (!(out.score_end > out.score_start)) {
    out.reason = "the edges agree no better away from the start";
    return out;
  }
  if (out.moved_deg > options.max_move_deg || out.moved_m > options.max_move_m) {
    out.reason = "the edges pull " + std::to_string(out.moved_deg) + " deg, " +
                 std::to_string(out.moved_m) + " m away (limit " +
                 std::to_string(options.max_move_deg) + " deg, " +
                 std::to_string(options.max_move_m) + " m): not applied";
    return out;
  }
  out.applied = true;
  out.correction = current;
  out.reason = "applied";
  return out;
}

}  // namespace camreloc
