// Sensor simulation in the synthetic world: a spinning LiDAR (intensity from near-infrared
// reflectivity) and a camera (image from visible albedo under sun and sky), both ray cast against
// a SyntheticScene. Every random draw is a hash of (seed, ray), so results do not depend on the
// number of threads.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

#include "map/camera.h"
#include "map/point_cloud.h"
#include "map/synthetic/synthetic_scene.h"

namespace camreloc {

// Spinning multi-beam LiDAR. Lidar frame: x forward, y left, z up (Velodyne / KITTI).
struct LidarSimOptions {
  int num_beams = 64;           // 16, 32, 64 or 128
  double fov_up_deg = 2.0;      // elevation of the top beam
  double fov_down_deg = -24.8;  // elevation of the bottom beam (beams evenly spaced)
  double horizontal_resolution_deg = 0.2;
  double min_range_m = 1.0;
  double max_range_m = 100.0;
  double range_noise_m = 0.02;        // std. dev. along the ray
  double dropout_probability = 0.01;  // per ray, on top of the material's dropout
  // Intensity = clamp(nir * [(1 - retro) cos(theta)^incidence_exponent + retro] *
  //                   (1 - range_falloff * r / max_range_m) + N(0, intensity_noise), 0, 1),
  // quantized to 1/255 (theta: incidence angle, r: range).
  double incidence_exponent = 0.35;
  double range_falloff = 0.3;
  double intensity_noise = 0.015;
  void Check() const;  // throws std::invalid_argument naming the bad field ("lidar.<field>")
};

// One simulated scan. Points are ordered by column (azimuth, clockwise from behind), then beam.
struct SimulatedScan {
  PointCloud cloud;                    // lidar frame, intensity in [0, 1], intensity_scale 1
  std::vector<std::uint8_t> material;  // MaterialId per point
  std::vector<std::uint16_t> beam;     // beam (ring) index per point, 0 = top
};

// Casts every beam from lidar pose world_from_lidar. `seed` keys the noise of this scan.
SimulatedScan SimulateLidarScan(const LidarSimOptions& options, const SyntheticScene& scene,
                                const Eigen::Isometry3d& world_from_lidar, std::uint64_t seed,
                                int num_threads = 1);

// Photometry of the synthetic camera. Linear radiance L = albedo * (sun * max(0, n.s) * lit +
// sky * (0.6 + 0.4 n_z)) + specular * sky_radiance(reflected ray); then optics blur, vignetting
// (1 - vignetting * r^2, r = 1 at the image corner), exposure, sensor noise
// N(0, read_noise^2 + shot_noise * L), gamma encoding and 8-bit quantization.
struct CameraSimOptions {
  double sun_azimuth_deg = 135.0;  // direction towards the sun, counter-clockwise from world +x
  double sun_elevation_deg = 40.0;
  double sun_irradiance = 1.0;
  double sky_irradiance = 0.35;
  bool shadows = true;  // shadow rays towards the sun
  double exposure = 1.0;
  double gamma = 2.2;
  double read_noise = 0.004;   // linear units
  double shot_noise = 0.0006;  // variance per unit linear signal
  double vignetting = 0.3;
  double blur_sigma_px = 0.5;  // 0 = none
  bool color = true;           // BGR (true) or grayscale (false) output
  void Check() const;          // throws std::invalid_argument ("camera.<field>")
};

// A rendered image and its per-pixel ground truth.
struct SimulatedImage {
  cv::Mat image;     // CV_8UC3 (BGR) or CV_8UC1
  cv::Mat material;  // CV_8U MaterialId of the surface seen at the pixel centre, 0 = sky
  cv::Mat depth;     // CV_32F z in the camera frame (m), 0 = sky
};

// Renders `camera` (pinhole or radtan; camera frame x right, y down, z forward) at world_from_cam.
SimulatedImage RenderCameraImage(const CameraSimOptions& options, const Camera& camera,
                                 const SyntheticScene& scene,
                                 const Eigen::Isometry3d& world_from_cam, std::uint64_t seed,
                                 int num_threads = 1);

}  // namespace camreloc
