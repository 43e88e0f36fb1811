// Training pairs for the learned matcher from frames with a known camera pose: a LiDAR intensity
// view rendered at a perturbed (prior) pose against the camera image, with the geometric ground
// truth of localize/learned_ground_truth.h, written into shards (localize/learned/pair_shard.h).
// Torch-free.
//
// Frames: each source is a scan in its own LiDAR frame, used as the map (map = lidar), so the true
// camera pose is cam_from_map = cam_from_lidar.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <functional>
#include <memory>
#include <opencv2/core.hpp>
#include <random>
#include <string>
#include <vector>

#include "localize/learned/learned_ground_truth.h"
#include "localize/learned/pair_shard.h"
#include "map/camera.h"
#include "map/point_cloud.h"
#include "map/render/intensity_normalization.h"
#include "map/render/renderer.h"
#include "map/store/tiled_map.h"

namespace camreloc {

struct Frame;
class SyntheticWorld;

struct PairSource {
  std::string id;
  std::string source = "real";              // "real" or "synthetic"
  std::shared_ptr<const PointCloud> cloud;  // lidar frame
  cv::Mat gray;                             // CV_8U, camera.width x camera.height
  Camera camera;
  Eigen::Isometry3d cam_from_lidar = Eigen::Isometry3d::Identity();
};

struct PairGeneratorOptions {
  double scale = 0.5;  // images and camera resized by this factor (KITTI 1241 x 376 -> 620 x 188)
  // As the localizer (LocalizerOptions::reference_focal_px): a camera whose focal length is more
  // than the tolerance away from the reference is resized by scale / (focal / reference) instead
  // (never enlarged), so pairs keep KITTI's pixels per degree. 0 = off.
  double reference_focal_px = 720.0;
  double reference_focal_tolerance = 0.25;
  // The render's intensity mapped onto KITTI's distribution when far from it, as the learned
  // matcher does at run time (LearnedMatcherOptions::intensity_normalization).
  IntensityNormalizationOptions intensity_normalization;
  // Prior perturbation of each pair: a magnitude fraction f ~ U(0, 1), then yaw about the lidar up
  // axis |yaw| = lerp(min_yaw_deg, max_yaw_deg, f) with a random sign, roll and pitch
  // U(-max_roll_pitch_deg, max_roll_pitch_deg) * f, a camera-centre shift of length
  // lerp(min_translation_m, max_translation_m, f) in a random ground-plane direction and
  // U(-max_z_m, max_z_m) * f vertically. Defaults span the paper's ranges (10 deg, 1 m) and
  // smaller; the trainer's curriculum selects by the recorded prior error.
  double min_yaw_deg = 0.5;
  double max_yaw_deg = 10.0;
  double max_roll_pitch_deg = 2.0;
  double min_translation_m = 0.1;
  double max_translation_m = 1.0;
  double max_z_m = 0.2;
  // Point dropout emulating sparser LiDARs: with these probabilities keep every 2nd (32-beam) or
  // every 4th (16-beam) ring, rings binned by elevation in ring_elevation_deg steps.
  double beams32_probability = 0.15;
  double beams16_probability = 0.15;
  double ring_elevation_deg = 0.42;  // HDL-64E spacing
  RenderOptions render;
  CoarseGroundTruthOptions ground_truth;
  void Check() const;  // throws std::invalid_argument naming the field
};

// One pair from `source` with a prior drawn from `rng`. Throws std::invalid_argument on bad input.
TrainingPair MakeTrainingPair(const PairGeneratorOptions& options, const PairSource& source,
                              std::mt19937_64* rng);

// Sources from dataset frames (reads scans and images; frames without a readable image or scan
// throw std::runtime_error naming the file).
std::vector<PairSource> PairSourcesFromFrames(const std::vector<Frame>& frames);
// Map-mode sources (the localizer's map mode): each frame's image against a map made of the scans
// of up to `neighbours` frames before and after it in its sequence, never its own scan (the map
// was taken at other times, as in use), expressed in the frame's LiDAR frame. A sequence is the
// frames whose ids share the part before the last '/', in the given order; frames need
// map_from_lidar (std::invalid_argument naming the frame otherwise). Source ids end in "@map".
// The map is merged as `map build` merges it (`map_build`: voxel merge, moving objects carved).
std::vector<PairSource> MapModePairSourcesFromFrames(const std::vector<Frame>& frames,
                                                     int neighbours,
                                                     const MapBuildOptions& map_build = {});
// Sources from the frames of a synthetic world (scan + camera image of each trajectory sample).
std::vector<PairSource> PairSourcesFromSynthetic(const SyntheticWorld& world);

struct PairShardSummary {
  int num_pairs = 0;
  int num_shards = 0;
  double mean_repeatable_fraction = 0.0;
  std::vector<std::string> files;
};

// Writes `count` pairs (sources visited in a seeded random order, each a different prior) into
// out_dir/pairs_NNNNN.shard, pairs_per_shard each. Same seed, same files.
PairShardSummary WritePairShards(
    const PairGeneratorOptions& options, const std::vector<PairSource>& sources,
    const std::string& out_dir, int count, std::uint64_t seed, int pairs_per_shard = 32,
    const std::function<void(std::size_t, std::size_t)>& progress = {});

}  // namespace camreloc
