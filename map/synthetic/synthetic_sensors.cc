#include "map/synthetic/synthetic_sensors.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <string>

namespace camreloc {

namespace {

using Eigen::Vector3d;
using Eigen::Vector3f;

constexpr double kDegToRad = M_PI / 180.0;

void Require(bool ok, const std::string& field, const std::string& what) {
  if (!ok) throw std::invalid_argument(field + " " + what);
}

// Random streams of one LiDAR ray / one pixel, derived from its key.
enum Stream : std::uint64_t { kDropout = 1, kRange, kJitter, kIntensity, kPixel };

double Uniform(std::uint64_t key, Stream s) { return HashUniform(HashCombine(key, s)); }
double Gaussian(std::uint64_t key, Stream s) { return HashGaussian(HashCombine(key, s)); }

Vector3d SunDirection(const CameraSimOptions& o) {
  const double az = o.sun_azimuth_deg * kDegToRad, el = o.sun_elevation_deg * kDegToRad;
  return {std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el)};
}

// Sky radiance (linear RGB) seen along world direction d: a horizon-to-zenith gradient with a
// glow around the sun. Below the horizon: a dim, diffuse ground colour.
Vector3f SkyRadiance(const Vector3d& d, const Vector3d& sun) {
  if (d.z() < 0.0) return Vector3f(0.12f, 0.12f, 0.11f);
  const float e = static_cast<float>(std::sqrt(d.z()));
  const Vector3f horizon(0.80f, 0.84f, 0.90f), zenith(0.22f, 0.40f, 0.80f);
  const float glow = static_cast<float>(0.6 * std::pow(std::max(0.0, d.dot(sun)), 48.0));
  return (1.0f - e) * horizon + e * zenith + Vector3f::Constant(glow);
}

// Linear radiance of the surface hit by ray (o, d), Lambertian under sun + sky, plus a mirror
// reflection of the sky for specular materials.
Vector3f SurfaceRadiance(const CameraSimOptions& o, const SyntheticScene& scene,
                         const Vector3d& origin, const Vector3d& d, const RayHit& hit,
                         const SurfaceSample& s, const Vector3d& sun) {
  Vector3d n = hit.normal;
  if (n.dot(d) > 0.0) n = -n;
  const Vector3d p = origin + hit.t * d;
  const double ndl = n.dot(sun);
  double direct = 0.0;
  if (ndl > 0.0 && !(o.shadows && scene.Occluded(p + 1e-4 * n, sun, 1e-4, 1e4))) {
    direct = o.sun_irradiance * ndl;
  }
  const double ambient = o.sky_irradiance * (0.6 + 0.4 * n.z());
  Vector3f L = s.albedo * static_cast<float>(direct + ambient);
  if (s.specular > 0.0f) {
    const Vector3d r = d - 2.0 * d.dot(n) * n;
    L = (1.0f - s.specular) * L + s.specular * SkyRadiance(r, sun);
  }
  return L;
}

// Unit ray directions in the camera frame for every pixel centre (row-major).
std::vector<Vector3d> PixelRays(const Camera& camera, int num_threads) {
  std::vector<Vector3d> rays(static_cast<std::size_t>(camera.width) * camera.height);
#pragma omp parallel for num_threads(num_threads) schedule(static)
  for (int v = 0; v < camera.height; ++v) {
    for (int u = 0; u < camera.width; ++u) {
      const Vector3d r = camera.Unproject(Eigen::Vector2d(u, v));
      rays[static_cast<std::size_t>(v) * camera.width + u] = r.normalized();
    }
  }
  return rays;
}

// Sensor response: vignetting, exposure, noise, gamma, 8 bits. radiance is CV_32FC3 (BGR).
cv::Mat Develop(const CameraSimOptions& o, const cv::Mat& radiance, std::uint64_t seed,
                int num_threads) {
  const int w = radiance.cols, h = radiance.rows, channels = o.color ? 3 : 1;
  cv::Mat out(h, w, o.color ? CV_8UC3 : CV_8UC1);
  const double cx = 0.5 * (w - 1), cy = 0.5 * (h - 1), r_corner2 = cx * cx + cy * cy;
#pragma omp parallel for num_threads(num_threads) schedule(static)
  for (int v = 0; v < h; ++v) {
    const cv::Vec3f* in = radiance.ptr<cv::Vec3f>(v);
    std::uint8_t* row = out.ptr<std::uint8_t>(v);
    for (int u = 0; u < w; ++u) {
      const double r2 = ((u - cx) * (u - cx) + (v - cy) * (v - cy)) / std::max(r_corner2, 1.0);
      const double gain = o.exposure * (1.0 - o.vignetting * r2);
      const std::uint64_t key = HashCombine(seed, static_cast<std::uint64_t>(v) * w + u);
      for (int c = 0; c < channels; ++c) {
        double lin = o.color ? in[u][c] : 0.0722 * in[u][0] + 0.7152 * in[u][1] + 0.2126 * in[u][2];
        lin *= gain;
        const double sigma =
            std::sqrt(o.read_noise * o.read_noise + o.shot_noise * std::max(lin, 0.0));
        lin += sigma * Gaussian(HashCombine(key, static_cast<std::uint64_t>(c)), kPixel);
        const double encoded = std::pow(std::clamp(lin, 0.0, 1.0), 1.0 / o.gamma);
        row[u * channels + c] = static_cast<std::uint8_t>(std::lround(255.0 * encoded));
      }
    }
  }
  return out;
}

}  // namespace

void LidarSimOptions::Check() const {
  Require(num_beams == 16 || num_beams == 32 || num_beams == 64 || num_beams == 128,
          "lidar.num_beams", "must be 16, 32, 64 or 128");
  Require(fov_up_deg > fov_down_deg && fov_up_deg <= 90.0 && fov_down_deg >= -90.0,
          "lidar.fov_up_deg/fov_down_deg", "must satisfy -90 <= fov_down_deg < fov_up_deg <= 90");
  Require(horizontal_resolution_deg >= 0.01 && horizontal_resolution_deg <= 10.0,
          "lidar.horizontal_resolution_deg", "must be in [0.01, 10]");
  Require(min_range_m >= 0.0 && max_range_m > min_range_m, "lidar.min_range_m/max_range_m",
          "must satisfy 0 <= min_range_m < max_range_m");
  Require(range_noise_m >= 0.0 && range_noise_m < 1.0, "lidar.range_noise_m", "must be in [0, 1)");
  Require(dropout_probability >= 0.0 && dropout_probability <= 1.0, "lidar.dropout_probability",
          "must be in [0, 1]");
  Require(incidence_exponent >= 0.0, "lidar.incidence_exponent", "must be >= 0");
  Require(range_falloff >= 0.0 && range_falloff <= 1.0, "lidar.range_falloff", "must be in [0, 1]");
  Require(intensity_noise >= 0.0, "lidar.intensity_noise", "must be >= 0");
}

void CameraSimOptions::Check() const {
  Require(sun_elevation_deg > 0.0 && sun_elevation_deg <= 90.0, "camera.sun_elevation_deg",
          "must be in (0, 90]");
  Require(std::isfinite(sun_azimuth_deg), "camera.sun_azimuth_deg", "must be finite");
  Require(sun_irradiance >= 0.0 && sky_irradiance >= 0.0, "camera.sun_irradiance/sky_irradiance",
          "must be >= 0");
  Require(exposure > 0.0, "camera.exposure", "must be positive");
  Require(gamma > 0.0, "camera.gamma", "must be positive");
  Require(read_noise >= 0.0 && shot_noise >= 0.0, "camera.read_noise/shot_noise", "must be >= 0");
  Require(vignetting >= 0.0 && vignetting < 1.0, "camera.vignetting", "must be in [0, 1)");
  Require(blur_sigma_px >= 0.0 && blur_sigma_px <= 10.0, "camera.blur_sigma_px",
          "must be in [0, 10]");
}

SimulatedScan SimulateLidarScan(const LidarSimOptions& o, const SyntheticScene& scene,
                                const Eigen::Isometry3d& world_from_lidar, std::uint64_t seed,
                                int num_threads) {
  o.Check();
  const int cols = static_cast<int>(std::lround(360.0 / o.horizontal_resolution_deg));
  const int beams = o.num_beams;
  const std::size_t slots = static_cast<std::size_t>(cols) * beams;
  std::vector<Eigen::Vector3f> points(slots);
  std::vector<float> intensity(slots, -1.0f);  // < 0: no return
  std::vector<std::uint8_t> material(slots, 0);
  const Eigen::Matrix3d R = world_from_lidar.linear();
  const Vector3d origin = world_from_lidar.translation();
#pragma omp parallel for num_threads(num_threads) schedule(dynamic, 16)
  for (int c = 0; c < cols; ++c) {
    const double az = M_PI - c * o.horizontal_resolution_deg * kDegToRad;
    for (int b = 0; b < beams; ++b) {
      const double el =
          (o.fov_up_deg - b * (o.fov_up_deg - o.fov_down_deg) / (beams - 1)) * kDegToRad;
      const Vector3d d_lidar(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az),
                             std::sin(el));
      const Vector3d d = R * d_lidar;
      const std::size_t slot = static_cast<std::size_t>(c) * beams + b;
      const std::uint64_t key = HashCombine(seed, slot);
      RayHit hit;
      if (!scene.Intersect(origin, d, 1e-6, o.max_range_m, &hit)) continue;
      const SurfaceSample s = scene.Shade(origin + hit.t * d, hit);
      const double p_drop = o.dropout_probability + (1.0 - o.dropout_probability) * s.lidar_dropout;
      if (Uniform(key, kDropout) < p_drop) continue;
      const double r = hit.t + o.range_noise_m * Gaussian(key, kRange) +
                       s.range_jitter_m * Gaussian(key, kJitter);
      if (r < o.min_range_m || r > o.max_range_m) continue;
      const double cos_inc = std::min(1.0, std::abs(hit.normal.dot(d)));
      const double angular = (1.0 - s.retroreflectivity) * std::pow(cos_inc, o.incidence_exponent) +
                             s.retroreflectivity;
      double value = s.nir_reflectivity * angular * (1.0 - o.range_falloff * r / o.max_range_m) +
                     o.intensity_noise * Gaussian(key, kIntensity);
      value = std::round(std::clamp(value, 0.0, 1.0) * 255.0) / 255.0;
      points[slot] = (r * d_lidar).cast<float>();
      intensity[slot] = static_cast<float>(value);
      material[slot] = static_cast<std::uint8_t>(s.material);
    }
  }
  SimulatedScan scan;
  scan.cloud.Reserve(slots);
  for (std::size_t k = 0; k < slots; ++k) {
    if (intensity[k] < 0.0f) continue;
    scan.cloud.Add(points[k], intensity[k]);
    scan.material.push_back(material[k]);
    scan.beam.push_back(static_cast<std::uint16_t>(k % beams));
  }
  return scan;
}

SimulatedImage RenderCameraImage(const CameraSimOptions& o, const Camera& camera,
                                 const SyntheticScene& scene,
                                 const Eigen::Isometry3d& world_from_cam, std::uint64_t seed,
                                 int num_threads) {
  o.Check();
  camera.Check();
  if (camera.model == CameraModel::kFisheye) {
    throw std::invalid_argument("RenderCameraImage: fisheye cameras are not supported");
  }
  const int w = camera.width, h = camera.height;
  const std::vector<Vector3d> rays = camera.model == CameraModel::kPinhole
                                         ? std::vector<Vector3d>()
                                         : PixelRays(camera, num_threads);
  const Eigen::Matrix3d R = world_from_cam.linear();
  const Vector3d origin = world_from_cam.translation();
  const Vector3d sun = SunDirection(o);
  SimulatedImage out;
  cv::Mat radiance(h, w, CV_32FC3);
  out.material = cv::Mat::zeros(h, w, CV_8U);
  out.depth = cv::Mat::zeros(h, w, CV_32F);
#pragma omp parallel for num_threads(num_threads) schedule(dynamic, 2)
  for (int v = 0; v < h; ++v) {
    cv::Vec3f* rad = radiance.ptr<cv::Vec3f>(v);
    for (int u = 0; u < w; ++u) {
      const Vector3d d_cam =
          rays.empty()
              ? Vector3d((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0).normalized()
              : rays[static_cast<std::size_t>(v) * w + u];
      const Vector3d d = R * d_cam;
      RayHit hit;
      Vector3f L;
      if (scene.Intersect(origin, d, 1e-3, 1e4, &hit)) {
        const SurfaceSample s = scene.Shade(origin + hit.t * d, hit);
        L = SurfaceRadiance(o, scene, origin, d, hit, s, sun);
        out.material.at<std::uint8_t>(v, u) = static_cast<std::uint8_t>(s.material);
        out.depth.at<float>(v, u) = static_cast<float>(hit.t * d_cam.z());
      } else {
        L = SkyRadiance(d, sun);
      }
      rad[u] = cv::Vec3f(L.z(), L.y(), L.x());  // BGR
    }
  }
  if (o.blur_sigma_px > 0.0) cv::GaussianBlur(radiance, radiance, cv::Size(0, 0), o.blur_sigma_px);
  out.image = Develop(o, radiance, seed, num_threads);
  return out;
}

}  // namespace camreloc
