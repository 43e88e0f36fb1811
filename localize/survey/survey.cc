#include "localize/survey/survey.h"

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <stdexcept>
#include <unordered_set>

#include "map/camera_pose_ypr.h"
#include "map/render/renderer.h"

namespace camreloc {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

double MsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
      .count();
}

std::string Vec3Text(const Eigen::Vector3d& v) {
  std::ostringstream s;
  s.precision(3);
  s << std::fixed << "(" << v.x() << ", " << v.y() << ", " << v.z() << ")";
  return s.str();
}

// cam_from_map of a camera at `position_level` (level frame) with yaw and pitch about the level
// frame's axes (map/camera_pose_ypr.h convention), roll 0.
Eigen::Isometry3d CamFromLevelPose(const Eigen::Matrix3d& level_from_map,
                                   const Eigen::Vector3d& position_level, double yaw_deg,
                                   double pitch_deg) {
  Eigen::Isometry3d cam_from_map =
      CamFromMap(CameraPoseYpr{position_level, yaw_deg, pitch_deg, 0.0});
  cam_from_map.linear() = cam_from_map.linear() * level_from_map;
  return cam_from_map;
}

// The map's points near the prior, in the level frame (x, y on the ground plane, z up).
struct LevelPoints {
  std::vector<Eigen::Vector3f> xyz;
  std::vector<float> intensity;
};

LevelPoints GatherPoints(const MapSource& map, const Eigen::Matrix3d& level_from_map,
                         const Eigen::Vector3d& center_in_map, double range_m) {
  // Tiles seen by a wide camera looking each way from the prior (the map source only answers
  // frustum queries): four 90-degree views around and one straight down.
  const Camera wide = Camera::Pinhole(64, 64, 31.0, 31.0, 31.5, 31.5);
  const Eigen::Vector3d center_level = level_from_map * center_in_map;
  std::vector<TilePtr> clouds;
  std::unordered_set<const PointCloud*> seen;
  auto add_view = [&](double yaw_deg, double pitch_deg) {
    const Eigen::Isometry3d cam_from_map =
        CamFromLevelPose(level_from_map, center_level, yaw_deg, pitch_deg);
    for (const TilePtr& t : map.clouds(wide, cam_from_map, range_m)) {
      if (t && seen.insert(t.get()).second) clouds.push_back(t);
    }
  };
  for (double yaw : {0.0, 90.0, 180.0, -90.0}) add_view(yaw, 0.0);
  add_view(0.0, -90.0);
  LevelPoints out;
  const Eigen::Matrix3f r = level_from_map.cast<float>();
  const Eigen::Vector3f c = center_level.cast<float>();
  const float range2 = static_cast<float>(range_m * range_m);
  for (const TilePtr& cloud : clouds) {
    for (std::size_t i = 0; i < cloud->points.size(); ++i) {
      const Eigen::Vector3f p = r * cloud->points[i];
      if (!p.allFinite() || (p - c).head<2>().squaredNorm() > range2) continue;
      out.xyz.push_back(p);
      out.intensity.push_back(i < cloud->intensity.size() ? cloud->intensity[i] : 0.0f);
    }
  }
  return out;
}

// Ground height (level z) below (x, y): a low percentile of the points within radius on the
// ground plane; nullopt when too few points lie there.
std::optional<double> GroundHeight(const LevelPoints& points, double x, double y, double radius) {
  std::vector<float> z;
  const float r2 = static_cast<float>(radius * radius);
  for (const Eigen::Vector3f& p : points.xyz) {
    const float dx = p.x() - static_cast<float>(x), dy = p.y() - static_cast<float>(y);
    if (dx * dx + dy * dy <= r2) z.push_back(p.z());
  }
  if (z.size() < 10) return std::nullopt;
  const std::size_t k = z.size() / 20;
  std::nth_element(z.begin(), z.begin() + static_cast<std::ptrdiff_t>(k), z.end());
  return z[k];
}

// An equirectangular panorama of range and intensity around one centre: column u covers azimuth
// (u + 0.5) * res - pi (counter-clockwise from level +x), row v elevation pi/2 - (v + 0.5) * res.
struct Panorama {
  int width = 0, height = 0;
  double res_rad = 0.0;
  std::vector<float> range;      // 0 = no point
  std::vector<float> intensity;  // of the nearest point
};

void DrawPanorama(const LevelPoints& points, const Eigen::Vector3f& center, double max_range_m,
                  double surface_spacing_m, Panorama* pano) {
  const int w = pano->width, h = pano->height;
  std::fill(pano->range.begin(), pano->range.end(), 0.0f);
  std::fill(pano->intensity.begin(), pano->intensity.end(), 0.0f);
  const float inv_res = static_cast<float>(1.0 / pano->res_rad);
  const float max_r = static_cast<float>(max_range_m);
  const float half_size_at_1m = static_cast<float>(0.5 * surface_spacing_m / pano->res_rad);
  for (std::size_t i = 0; i < points.xyz.size(); ++i) {
    const Eigen::Vector3f d = points.xyz[i] - center;
    const float r = d.norm();
    if (r < 0.5f || r > max_r) continue;
    const float az = std::atan2(d.y(), d.x());
    const float el = std::asin(std::clamp(d.z() / r, -1.0f, 1.0f));
    const int u = static_cast<int>((az + static_cast<float>(M_PI)) * inv_res);
    const int v = static_cast<int>((static_cast<float>(M_PI / 2) - el) * inv_res);
    const int s = std::min(3, static_cast<int>(half_size_at_1m / r + 0.5f));
    for (int dv = -s; dv <= s; ++dv) {
      const int vv = v + dv;
      if (vv < 0 || vv >= h) continue;
      for (int du = -s; du <= s; ++du) {
        const int uu = ((u + du) % w + w) % w;
        const std::size_t k = static_cast<std::size_t>(vv) * w + uu;
        if (pano->range[k] == 0.0f || r < pano->range[k]) {
          pano->range[k] = r;
          pano->intensity[k] = points.intensity[i];
        }
      }
    }
  }
  // Close single-pixel holes between points: an empty pixel takes its nearest 3x3 neighbour.
  for (int pass = 0; pass < 2; ++pass) {
    const std::vector<float> range = pano->range, intensity = pano->intensity;
    for (int v = 1; v + 1 < h; ++v) {
      for (int u = 0; u < w; ++u) {
        const std::size_t k = static_cast<std::size_t>(v) * w + u;
        if (range[k] != 0.0f) continue;
        float best = 0.0f;
        std::size_t best_k = k;
        for (int dv = -1; dv <= 1; ++dv) {
          for (int du = -1; du <= 1; ++du) {
            const std::size_t n = static_cast<std::size_t>(v + dv) * w + (u + du + w) % w;
            if (range[n] != 0.0f && (best == 0.0f || range[n] < best)) {
              best = range[n];
              best_k = n;
            }
          }
        }
        if (best != 0.0f) {
          pano->range[k] = best;
          pano->intensity[k] = intensity[best_k];
        }
      }
    }
  }
}

// Where each pixel of the ranking camera falls in the panorama at yaw 0 and one pitch: a
// fractional column (add the yaw's column shift) and a row (-1: outside the panorama).
struct ViewLookup {
  std::vector<float> column;
  std::vector<int> row;
};

ViewLookup MakeLookup(const Camera& camera, double pitch_deg, const Panorama& pano) {
  const Eigen::Matrix3d level_from_cam =
      CamFromMap(CameraPoseYpr{Eigen::Vector3d::Zero(), 0.0, pitch_deg, 0.0}).linear().transpose();
  ViewLookup lookup;
  lookup.column.resize(static_cast<std::size_t>(camera.width) * camera.height);
  lookup.row.resize(lookup.column.size());
  for (int y = 0; y < camera.height; ++y) {
    for (int x = 0; x < camera.width; ++x) {
      const Eigen::Vector3d d =
          level_from_cam * camera.Unproject(Eigen::Vector2d(x, y)).normalized();
      const double az = std::atan2(d.y(), d.x());
      const double el = std::asin(std::clamp(d.z(), -1.0, 1.0));
      const std::size_t k = static_cast<std::size_t>(y) * camera.width + x;
      lookup.column[k] = static_cast<float>((az + M_PI) / pano.res_rad);
      const int v = static_cast<int>((M_PI / 2 - el) / pano.res_rad);
      lookup.row[k] = v >= 0 && v < pano.height ? v : -1;
    }
  }
  return lookup;
}

// Ranking features: the gradient field in the doubled-angle form (gx^2 - gy^2, 2 gx gy) / |g|,
// which keeps the edge orientation and magnitude but not the contrast polarity (a dark-to-bright
// edge in the camera may be bright-to-dark in LiDAR intensity), scaled to unit norm.
cv::Mat OrientationFeature(const cv::Mat& image, double blur_sigma) {
  cv::Mat smooth, gx, gy;
  cv::GaussianBlur(image, smooth, cv::Size(0, 0), blur_sigma);
  cv::Sobel(smooth, gx, CV_32F, 1, 0, 3);
  cv::Sobel(smooth, gy, CV_32F, 0, 1, 3);
  cv::Mat f(image.rows, image.cols, CV_32FC2);
  double norm2 = 0.0;
  for (int y = 0; y < image.rows; ++y) {
    const float* px = gx.ptr<float>(y);
    const float* py = gy.ptr<float>(y);
    cv::Vec2f* out = f.ptr<cv::Vec2f>(y);
    for (int x = 0; x < image.cols; ++x) {
      const float m = std::sqrt(px[x] * px[x] + py[x] * py[x]);
      if (m < 1e-12f) {
        out[x] = {0.0f, 0.0f};
        continue;
      }
      out[x] = {(px[x] * px[x] - py[x] * py[x]) / m, 2.0f * px[x] * py[x] / m};
      norm2 += static_cast<double>(m) * m;
    }
  }
  if (norm2 > 1e-18) f /= std::sqrt(norm2);
  return f;
}

// The query's ranking feature at the ranking size.
cv::Mat QueryFeature(const cv::Mat& gray8, const Camera& rank_camera) {
  cv::Mat small, f;
  cv::resize(gray8, small, cv::Size(rank_camera.width, rank_camera.height), 0, 0, cv::INTER_AREA);
  small.convertTo(f, CV_32F, 1.0 / 255.0);
  return OrientationFeature(f, 1.0);
}

// The view's ranking feature: intensity edges plus depth edges (log range; empty = far), each of
// unit norm, so that neither dominates; unit norm in all.
cv::Mat ViewFeature(const cv::Mat& intensity, const cv::Mat& log_range) {
  cv::Mat f = OrientationFeature(intensity, 1.0) + OrientationFeature(log_range, 1.0);
  const double norm = cv::norm(f);
  if (norm > 1e-12) f /= norm;
  return f;
}

// Score of a view: the correlation of the features over the pixels the map covers (away from its
// border, whose edges are artefacts), times the square root of the covered fraction (a view that
// sees little of the map proves little). -1 when less than min_fraction is covered.
float MaskedScore(const cv::Mat& view, const cv::Mat& query, const cv::Mat& covered,
                  double min_fraction) {
  double dot = 0.0, nq = 0.0, nv = 0.0;
  int count = 0;
  for (int y = 0; y < view.rows; ++y) {
    const cv::Vec2f* v = view.ptr<cv::Vec2f>(y);
    const cv::Vec2f* q = query.ptr<cv::Vec2f>(y);
    const uchar* m = covered.ptr<uchar>(y);
    for (int x = 0; x < view.cols; ++x) {
      if (!m[x]) continue;
      dot += v[x].dot(q[x]);
      nq += q[x].dot(q[x]);
      nv += v[x].dot(v[x]);
      ++count;
    }
  }
  const double fraction = static_cast<double>(count) / (static_cast<double>(view.rows) * view.cols);
  if (fraction < min_fraction || nq <= 0.0 || nv <= 0.0) return -1.0f;
  return static_cast<float>(dot / std::sqrt(nq * nv) * std::sqrt(fraction));
}

// The stage-2 score of a rendered view: intensity with single-pixel holes closed, log depth
// (empty = far), covered = measured pixels closed and eroded away from the border.
float RenderedViewScore(const RenderedView& view, const cv::Mat& query_feature, float log_far,
                        double min_fraction) {
  const cv::Mat k3 = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(3, 3));
  cv::Mat intensity = view.intensity.clone(), depth = view.depth.clone(), grown_i, grown_d;
  // Close holes: an empty pixel takes the largest intensity / depth of its 3x3 neighbours (twice).
  for (int pass = 0; pass < 2; ++pass) {
    cv::dilate(intensity, grown_i, k3);
    cv::Mat safe = depth.clone();
    safe.setTo(1e6f, depth <= 0.0f);
    cv::erode(safe, grown_d, k3);  // nearest (smallest) depth around
    const cv::Mat empty = depth <= 0.0f;
    grown_i.copyTo(intensity, empty);
    grown_d.setTo(0.0f, grown_d >= 1e6f);
    grown_d.copyTo(depth, empty);
  }
  cv::Mat covered = depth > 0.0f, covered_inner;
  cv::Mat log_range(depth.size(), CV_32F);
  for (int y = 0; y < depth.rows; ++y) {
    const float* d = depth.ptr<float>(y);
    float* l = log_range.ptr<float>(y);
    for (int x = 0; x < depth.cols; ++x)
      l[x] = d[x] > 0.0f ? std::log(std::max(d[x], 0.5f)) : log_far;
  }
  cv::erode(covered, covered_inner, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(9, 9)));
  return MaskedScore(ViewFeature(intensity, log_range), query_feature, covered_inner, min_fraction);
}

struct Scored {
  float score;
  int position, yaw, pitch;
};

}  // namespace

Eigen::Matrix3d LevelFromMap(const Eigen::Vector3d& up_in_map) {
  const Eigen::Vector3d up = up_in_map.normalized();
  Eigen::Vector3d e1 = Eigen::Vector3d::UnitX() - up.x() * up;
  if (e1.norm() < 1e-6) e1 = Eigen::Vector3d::UnitY() - up.y() * up;
  e1.normalize();
  Eigen::Matrix3d r;
  r.row(0) = e1.transpose();
  r.row(1) = up.cross(e1).transpose();
  r.row(2) = up.transpose();
  return r;
}

void SurveyPrior::Check() const {
  if (!position_in_map.allFinite())
    throw std::invalid_argument("SurveyPrior.position_in_map must be finite");
  if (!(radius_m >= 0.0 && radius_m <= 100.0))
    throw std::invalid_argument("SurveyPrior.radius_m must be in [0, 100]");
  if (height_above_ground_m && !(std::abs(*height_above_ground_m) <= 500.0))
    throw std::invalid_argument("SurveyPrior.height_above_ground_m must be finite, |h| <= 500");
  if (!(yaw_min_deg >= -360.0 && yaw_max_deg <= 360.0 && yaw_min_deg <= yaw_max_deg))
    throw std::invalid_argument(
        "SurveyPrior.yaw_min_deg/yaw_max_deg must satisfy -360 <= min <= max <= 360");
}

void SurveyOptions::Check() const {
  localizer.Check();
  if (!(up_in_map.allFinite() && up_in_map.norm() > 0.5))
    throw std::invalid_argument("SurveyOptions.up_in_map must be a finite non-zero vector");
  if (!(position_step_m > 0.05))
    throw std::invalid_argument("SurveyOptions.position_step_m must be > 0.05");
  if (!(panorama_resolution_deg >= 0.05 && panorama_resolution_deg <= 5.0))
    throw std::invalid_argument("SurveyOptions.panorama_resolution_deg must be in [0.05, 5]");
  if (!(yaw_step_deg >= panorama_resolution_deg && yaw_step_deg <= 90.0))
    throw std::invalid_argument(
        "SurveyOptions.yaw_step_deg must be in [panorama_resolution_deg, 90]");
  if (!(pitch_step_deg > 0.0 && pitch_min_deg >= -89.0 && pitch_max_deg <= 89.0 &&
        pitch_min_deg <= pitch_max_deg))
    throw std::invalid_argument(
        "SurveyOptions.pitch_*: need step > 0 and -89 <= pitch_min_deg <= pitch_max_deg <= 89");
  if (!(rank_scale > 0.01 && rank_scale <= 1.0))
    throw std::invalid_argument("SurveyOptions.rank_scale must be in (0.01, 1]");
  if (!(max_range_m > 1.0)) throw std::invalid_argument("SurveyOptions.max_range_m must be > 1");
  if (!(surface_spacing_m >= 0.0))
    throw std::invalid_argument("SurveyOptions.surface_spacing_m must be >= 0");
  if (!(ground_search_radius_m > 0.0))
    throw std::invalid_argument("SurveyOptions.ground_search_radius_m must be > 0");
  if (refined_hypotheses < 1)
    throw std::invalid_argument("SurveyOptions.refined_hypotheses must be >= 1");
  if (!(min_covered_fraction >= 0.0 && min_covered_fraction <= 1.0))
    throw std::invalid_argument("SurveyOptions.min_covered_fraction must be in [0, 1]");
  if (reranked_hypotheses < 1)
    throw std::invalid_argument("SurveyOptions.reranked_hypotheses must be >= 1");
  if (!(rerank_scale >= 0.0 && rerank_scale <= 1.0))
    throw std::invalid_argument("SurveyOptions.rerank_scale must be in [0, 1]");
  if (!(distinct_yaw_deg >= 0.0 && distinct_distance_m >= 0.0))
    throw std::invalid_argument("SurveyOptions.distinct_* must be >= 0");
  if (num_threads < 0) throw std::invalid_argument("SurveyOptions.num_threads must be >= 0");
}

cv::Mat TemporalMedian(const std::vector<cv::Mat>& images) {
  if (images.empty()) throw std::invalid_argument("TemporalMedian: no images");
  std::vector<cv::Mat> gray(images.size());
  for (std::size_t i = 0; i < images.size(); ++i) {
    const cv::Mat& im = images[i];
    if (im.empty())
      throw std::invalid_argument("TemporalMedian: image " + std::to_string(i) + " is empty");
    if (im.size() != images[0].size())
      throw std::invalid_argument("TemporalMedian: image " + std::to_string(i) + " is " +
                                  std::to_string(im.cols) + "x" + std::to_string(im.rows) +
                                  ", image 0 is " + std::to_string(images[0].cols) + "x" +
                                  std::to_string(images[0].rows));
    cv::Mat g = im;
    if (g.channels() == 3)
      cv::cvtColor(g, g, cv::COLOR_BGR2GRAY);
    else if (g.channels() == 4)
      cv::cvtColor(g, g, cv::COLOR_BGRA2GRAY);
    if (g.depth() != CV_8U) {
      double lo = 0, hi = 0;
      cv::minMaxLoc(g, &lo, &hi);
      g.convertTo(g, CV_8U, g.depth() == CV_16U ? 1.0 / 257.0 : 255.0 / std::max(hi, 1e-9));
    }
    gray[i] = g;
  }
  if (gray.size() == 1) return gray[0].clone();
  cv::Mat out(gray[0].size(), CV_8U);
  std::vector<uchar> values(gray.size());
  const std::size_t mid = gray.size() / 2;
  for (int y = 0; y < out.rows; ++y) {
    for (int x = 0; x < out.cols; ++x) {
      for (std::size_t i = 0; i < gray.size(); ++i) values[i] = gray[i].at<uchar>(y, x);
      std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(mid),
                       values.end());
      out.at<uchar>(y, x) = values[mid];
    }
  }
  return out;
}

SurveyResult Survey(const SurveyOptions& options, const MapSource& map, const Camera& camera,
                    const std::vector<cv::Mat>& images, const SurveyPrior& prior) {
  const auto start = std::chrono::steady_clock::now();
  options.Check();
  prior.Check();
  camera.Check();
  if (images.empty()) throw std::invalid_argument("survey: no query images");
  for (std::size_t i = 0; i < images.size(); ++i) {
    if (images[i].cols != camera.width || images[i].rows != camera.height)
      throw std::invalid_argument(
          "survey: image " + std::to_string(i) + " is " + std::to_string(images[i].cols) + "x" +
          std::to_string(images[i].rows) + ", the camera is " + std::to_string(camera.width) + "x" +
          std::to_string(camera.height));
  }
  if (!map.contains(prior.position_in_map))
    throw std::invalid_argument("survey: the prior position " + Vec3Text(prior.position_in_map) +
                                " lies outside the map");
  SurveyResult result;
  result.query = TemporalMedian(images);
  result.timings.fuse_ms = MsSince(start);

  // Positions: a square grid on the ground plane inside the radius.
  const auto t_pano = std::chrono::steady_clock::now();
  const Eigen::Matrix3d level_from_map = LevelFromMap(options.up_in_map);
  const Eigen::Vector3d c0 = level_from_map * prior.position_in_map;
  const LevelPoints points = GatherPoints(map, level_from_map, prior.position_in_map,
                                          options.max_range_m + prior.radius_m);
  std::vector<Eigen::Vector3d> positions;  // level frame
  const int n = static_cast<int>(std::floor(prior.radius_m / options.position_step_m));
  for (int i = -n; i <= n; ++i) {
    for (int j = -n; j <= n; ++j) {
      const Eigen::Vector2d xy = c0.head<2>() + options.position_step_m * Eigen::Vector2d(i, j);
      if ((xy - c0.head<2>()).norm() > prior.radius_m + 1e-9) continue;
      double z = c0.z();
      if (prior.height_above_ground_m) {
        const std::optional<double> ground =
            GroundHeight(points, xy.x(), xy.y(), options.ground_search_radius_m);
        if (!ground) continue;
        z = *ground + *prior.height_above_ground_m;
      }
      positions.emplace_back(xy.x(), xy.y(), z);
    }
  }
  if (positions.empty())
    throw std::runtime_error("survey: no map points within " +
                             std::to_string(options.ground_search_radius_m) +
                             " m (on the ground plane) of any position within the prior's " +
                             std::to_string(prior.radius_m) + " m of " +
                             Vec3Text(prior.position_in_map) + ": the ground height is unknown");
  result.num_positions = static_cast<int>(positions.size());

  // Hypothesis grids.
  std::vector<double> yaws, pitches;
  const double full = prior.yaw_max_deg - prior.yaw_min_deg;
  const int num_yaws = std::max(1, static_cast<int>(std::ceil(full / options.yaw_step_deg - 1e-9)) +
                                       (full >= 360.0 - 1e-9 ? 0 : 1));
  for (int k = 0; k < num_yaws; ++k) yaws.push_back(prior.yaw_min_deg + k * options.yaw_step_deg);
  for (double p = options.pitch_min_deg; p <= options.pitch_max_deg + 1e-9;
       p += options.pitch_step_deg)
    pitches.push_back(p);
  result.num_hypotheses = static_cast<int>(positions.size() * yaws.size() * pitches.size());

  Panorama shape;
  shape.res_rad = options.panorama_resolution_deg * kDegToRad;
  shape.width = static_cast<int>(std::lround(360.0 / options.panorama_resolution_deg));
  shape.height = static_cast<int>(std::lround(180.0 / options.panorama_resolution_deg));
  const Camera rank_camera = camera.Scaled(options.rank_scale);
  std::vector<ViewLookup> lookups;
  for (double p : pitches) lookups.push_back(MakeLookup(rank_camera, p, shape));
  const cv::Mat query_feature = QueryFeature(result.query, rank_camera);
  const float log_far = static_cast<float>(std::log(options.max_range_m));

  std::vector<Scored> scored(static_cast<std::size_t>(result.num_hypotheses));
  double pano_ms = 0.0, rank_ms = 0.0;
  const int threads = options.num_threads > 0 ? options.num_threads : omp_get_max_threads();
#pragma omp parallel num_threads(threads) reduction(+ : pano_ms, rank_ms)
  {
    Panorama pano = shape;
    pano.range.assign(static_cast<std::size_t>(shape.width) * shape.height, 0.0f);
    pano.intensity.assign(pano.range.size(), 0.0f);
    cv::Mat intensity(rank_camera.height, rank_camera.width, CV_32F);
    cv::Mat log_range(rank_camera.height, rank_camera.width, CV_32F);
    cv::Mat covered(rank_camera.height, rank_camera.width, CV_8U), covered_inner;
    const cv::Mat border = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(7, 7));
#pragma omp for schedule(dynamic)
    for (int pi = 0; pi < static_cast<int>(positions.size()); ++pi) {
      const auto t0 = std::chrono::steady_clock::now();
      DrawPanorama(points, positions[pi].cast<float>(), options.max_range_m,
                   options.surface_spacing_m, &pano);
      const auto t1 = std::chrono::steady_clock::now();
      pano_ms += std::chrono::duration<double, std::milli>(t1 - t0).count();
      for (std::size_t yi = 0; yi < yaws.size(); ++yi) {
        const float shift = static_cast<float>(yaws[yi] * kDegToRad / shape.res_rad);
        for (std::size_t ki = 0; ki < pitches.size(); ++ki) {
          const ViewLookup& lookup = lookups[ki];
          float* ip = intensity.ptr<float>();
          float* rp = log_range.ptr<float>();
          uchar* cp = covered.ptr<uchar>();
          for (std::size_t k = 0; k < lookup.row.size(); ++k) {
            const int v = lookup.row[k];
            if (v < 0) {
              ip[k] = 0.0f;
              rp[k] = log_far;
              cp[k] = 0;
              continue;
            }
            int u = static_cast<int>(std::floor(lookup.column[k] + shift));
            u = ((u % shape.width) + shape.width) % shape.width;
            const std::size_t q = static_cast<std::size_t>(v) * shape.width + u;
            const float r = pano.range[q];
            ip[k] = r > 0.0f ? pano.intensity[q] : 0.0f;
            rp[k] = r > 0.0f ? std::log(std::max(r, 0.5f)) : log_far;
            cp[k] = r > 0.0f ? 255 : 0;
          }
          const cv::Mat f = ViewFeature(intensity, log_range);
          cv::erode(covered, covered_inner, border);
          const std::size_t index =
              (static_cast<std::size_t>(pi) * yaws.size() + yi) * pitches.size() + ki;
          const float score =
              MaskedScore(f, query_feature, covered_inner, options.min_covered_fraction);
          scored[index] = {score, pi, static_cast<int>(yi), static_cast<int>(ki)};
        }
      }
      rank_ms += MsSince(t1);
    }
  }
  const double wall_rank = MsSince(t_pano);
  // Wall time split in proportion to the threads' summed stage times.
  const double total_stage = std::max(pano_ms + rank_ms, 1e-9);
  result.timings.panorama_ms = wall_rank * pano_ms / total_stage;
  result.timings.rank_ms = wall_rank * rank_ms / total_stage;

  // The best distinct hypotheses.
  std::sort(scored.begin(), scored.end(), [](const Scored& a, const Scored& b) {
    if (a.score != b.score) return a.score > b.score;
    return std::tie(a.position, a.yaw, a.pitch) < std::tie(b.position, b.yaw, b.pitch);
  });
  const Eigen::Matrix3d map_from_level = level_from_map.transpose();
  // Stage 2: the best of stage 1 rendered properly (perspective, splats, hole fill) at a finer
  // scale and scored again with the same feature.
  const auto t_rerank = std::chrono::steady_clock::now();
  std::vector<SurveyHypothesis> candidates;
  const std::size_t num_rerank =
      std::min(scored.size(), static_cast<std::size_t>(options.reranked_hypotheses));
  for (std::size_t i = 0; i < num_rerank; ++i) {
    const Scored& s = scored[i];
    SurveyHypothesis h;
    h.position_in_map = map_from_level * positions[s.position];
    h.yaw_deg = yaws[s.yaw];
    h.pitch_deg = pitches[s.pitch];
    h.score = s.score;
    h.cam_from_map =
        CamFromLevelPose(level_from_map, positions[s.position], h.yaw_deg, h.pitch_deg);
    candidates.push_back(h);
  }
  if (options.rerank_scale > 0.0) {
    const Camera fine_camera = camera.Scaled(options.rerank_scale);
    const cv::Mat fine_query = QueryFeature(result.query, fine_camera);
    RenderOptions render = options.localizer.render;
    render.fill_holes = false;
    render.max_depth_m = options.max_range_m;
    // The map source need not be thread-safe (TiledMap is not): its clouds are fetched here.
    std::vector<std::vector<TilePtr>> clouds;
    for (const SurveyHypothesis& h : candidates)
      clouds.push_back(map.clouds(fine_camera, h.cam_from_map, options.max_range_m));
#pragma omp parallel for num_threads(threads) schedule(dynamic)
    for (int i = 0; i < static_cast<int>(candidates.size()); ++i) {
      SurveyHypothesis& h = candidates[i];
      const RenderedView view = Render(render, fine_camera, h.cam_from_map, clouds[i]);
      h.score = RenderedViewScore(view, fine_query, log_far, options.min_covered_fraction);
    }
    std::stable_sort(
        candidates.begin(), candidates.end(),
        [](const SurveyHypothesis& a, const SurveyHypothesis& b) { return a.score > b.score; });
  }
  result.timings.rerank_ms = MsSince(t_rerank);
  for (const SurveyHypothesis& h : candidates) {
    if (static_cast<int>(result.refined.size()) >= options.refined_hypotheses) break;
    const bool distinct =
        std::all_of(result.refined.begin(), result.refined.end(), [&](const SurveyHypothesis& r) {
          const double dyaw = std::abs(std::remainder(r.yaw_deg - h.yaw_deg, 360.0));
          return dyaw > options.distinct_yaw_deg ||
                 (r.position_in_map - h.position_in_map).norm() > options.distinct_distance_m;
        });
    if (distinct) result.refined.push_back(h);
  }

  // Refinement: the localizer from each; the accepted one with the most inliers wins.
  const auto t_refine = std::chrono::steady_clock::now();
  LocalizerOptions lo = options.localizer;
  lo.up_in_map = options.up_in_map.normalized();
  const Localizer localizer(lo);
  for (std::size_t i = 0; i < result.refined.size(); ++i) {
    result.refined_results.push_back(
        localizer.Localize(map, camera, result.query, result.refined[i].cam_from_map));
    const LocalizationResult& r = result.refined_results.back();
    if (r.success &&
        (result.winner < 0 || r.num_inliers > result.refined_results[result.winner].num_inliers))
      result.winner = static_cast<int>(i);
  }
  result.timings.refine_ms = MsSince(t_refine);
  if (result.winner >= 0) {
    result.localization = result.refined_results[result.winner];
  } else {
    result.localization = result.refined_results.front();
    result.localization.success = false;
    result.localization.failure_reason =
        "no hypothesis verified: " + std::to_string(result.refined.size()) + " of " +
        std::to_string(result.num_hypotheses) +
        " refined; the best-ranked one failed: " + result.refined_results.front().failure_reason;
  }
  result.timings.total_ms = MsSince(start);
  return result;
}

}  // namespace camreloc
