#include "localize/learned/pair_generator.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "localize/localizer.h"
#include "map/io/frames_io.h"
#include "map/io/scan_io.h"
#include "map/synthetic/synthetic_dataset.h"

namespace camreloc {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

double Lerp(double a, double b, double f) { return a + (b - a) * f; }

// A prior for the true pose (see PairGeneratorOptions); returns the sampled errors too.
Eigen::Isometry3d SamplePairPrior(const PairGeneratorOptions& o,
                                  const Eigen::Isometry3d& cam_from_map, std::mt19937_64* rng,
                                  double* rotation_deg, double* translation_m) {
  std::uniform_real_distribution<double> u01(0.0, 1.0), u11(-1.0, 1.0);
  const double f = u01(*rng);
  const double yaw = Lerp(o.min_yaw_deg, o.max_yaw_deg, f) * (u01(*rng) < 0.5 ? -1.0 : 1.0);
  const Eigen::Matrix3d delta = (Eigen::AngleAxisd(yaw * kDegToRad, Eigen::Vector3d::UnitZ()) *
                                 Eigen::AngleAxisd(u11(*rng) * o.max_roll_pitch_deg * f * kDegToRad,
                                                   Eigen::Vector3d::UnitX()) *
                                 Eigen::AngleAxisd(u11(*rng) * o.max_roll_pitch_deg * f * kDegToRad,
                                                   Eigen::Vector3d::UnitY()))
                                    .toRotationMatrix();
  const double heading = u01(*rng) * 2.0 * M_PI;
  const Eigen::Vector3d shift(std::cos(heading) * Lerp(o.min_translation_m, o.max_translation_m, f),
                              std::sin(heading) * Lerp(o.min_translation_m, o.max_translation_m, f),
                              u11(*rng) * o.max_z_m * f);
  const Eigen::Isometry3d map_from_cam = cam_from_map.inverse();
  Eigen::Isometry3d prior = Eigen::Isometry3d::Identity();
  prior.linear() = delta * map_from_cam.linear();
  prior.translation() = map_from_cam.translation() + shift;
  *rotation_deg = Eigen::AngleAxisd(delta).angle() / kDegToRad;
  *translation_m = shift.norm();
  return prior.inverse();
}

// Keeps every `keep_every`-th elevation ring of a scan.
std::shared_ptr<const PointCloud> DropRings(const PointCloud& cloud, int keep_every,
                                            double ring_deg) {
  auto out = std::make_shared<PointCloud>();
  out->intensity_scale = cloud.intensity_scale;
  for (std::size_t k = 0; k < cloud.size(); ++k) {
    const Eigen::Vector3f& p = cloud.points[k];
    const double elevation = std::atan2(p.z(), std::hypot(p.x(), p.y())) / kDegToRad;
    const long ring = std::lround(std::floor(elevation / ring_deg));
    if (((ring % keep_every) + keep_every) % keep_every == 0) out->Add(p, cloud.intensity[k]);
  }
  return out;
}

std::vector<std::uint8_t> ToBytes(const cv::Mat& m8u) {
  cv::Mat c = m8u.isContinuous() ? m8u : m8u.clone();
  return std::vector<std::uint8_t>(c.datastart, c.dataend);
}

cv::Mat ToGray(const cv::Mat& image) {
  if (image.channels() == 1) return image;
  cv::Mat gray;
  cv::cvtColor(image, gray, image.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
  return gray;
}

TrainingPair PackPair(const PairSource& source, const RenderedView& prior_view, const cv::Mat& gray,
                      const CoarseGroundTruth& gt,
                      const IntensityNormalizationOptions& normalization) {
  TrainingPair p;
  p.id = source.id;
  p.source = source.source;
  p.width = prior_view.camera.width;
  p.height = prior_view.camera.height;
  p.cell_px = gt.cell_px;
  cv::Mat intensity8;  // as RenderedView::Intensity8U, of the normalized intensity
  NormalizeViewIntensity(normalization, prior_view.intensity, prior_view.measured_mask)
      .convertTo(intensity8, CV_8U, 255.0);
  p.lidar_intensity = ToBytes(intensity8);
  p.camera_gray = ToBytes(gray);
  p.query_px.reserve(2 * gt.query_px.size());
  for (const auto& q : gt.query_px) {
    p.query_px.push_back(q.x());
    p.query_px.push_back(q.y());
  }
  p.anchor_depth_m = gt.anchor_depth_m;
  p.repeatable = gt.repeatable;
  return p;
}

}  // namespace

void PairGeneratorOptions::Check() const {
  auto need = [](bool ok, const char* field) {
    if (!ok)
      throw std::invalid_argument(std::string("PairGeneratorOptions.") + field + ": out of range");
  };
  need(scale > 0.0 && scale <= 4.0, "scale");
  need(min_yaw_deg >= 0.0 && max_yaw_deg >= min_yaw_deg, "min_yaw_deg/max_yaw_deg");
  need(max_roll_pitch_deg >= 0.0, "max_roll_pitch_deg");
  need(min_translation_m >= 0.0 && max_translation_m >= min_translation_m,
       "min_translation_m/max_translation_m");
  need(max_z_m >= 0.0, "max_z_m");
  need(beams32_probability >= 0.0 && beams16_probability >= 0.0 &&
           beams32_probability + beams16_probability <= 1.0,
       "beams32_probability/beams16_probability");
  need(ring_elevation_deg > 0.0, "ring_elevation_deg");
  need(reference_focal_px >= 0.0 && reference_focal_tolerance >= 0.0,
       "reference_focal_px/reference_focal_tolerance");
  intensity_normalization.Check();
  render.Check();
  ground_truth.Check();
}

TrainingPair MakeTrainingPair(const PairGeneratorOptions& options, const PairSource& source,
                              std::mt19937_64* rng) {
  options.Check();
  if (!source.cloud || source.gray.type() != CV_8UC1 || source.gray.cols != source.camera.width ||
      source.gray.rows != source.camera.height) {
    throw std::invalid_argument("MakeTrainingPair '" + source.id +
                                "': needs a cloud and a CV_8U image of the camera's size");
  }
  const double focal_factor = FocalNormalization(source.camera, options.reference_focal_px,
                                                 options.reference_focal_tolerance);
  const Camera camera = source.camera.Scaled(NormalizedImageScale(options.scale, focal_factor));
  cv::Mat gray;
  cv::resize(source.gray, gray, cv::Size(camera.width, camera.height), 0, 0, cv::INTER_AREA);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const double r = u01(*rng);
  std::shared_ptr<const PointCloud> cloud = source.cloud;
  if (r < options.beams16_probability)
    cloud = DropRings(*cloud, 4, options.ring_elevation_deg);
  else if (r < options.beams16_probability + options.beams32_probability)
    cloud = DropRings(*cloud, 2, options.ring_elevation_deg);
  TrainingPair pair;
  const Eigen::Isometry3d prior = SamplePairPrior(
      options, source.cam_from_lidar, rng, &pair.prior_rotation_deg, &pair.prior_translation_m);
  RenderOptions render = options.render;
  render.fill_holes = true;
  const RenderedView prior_view = Render(render, camera, prior, {cloud});
  const RenderedView true_view = Render(render, camera, source.cam_from_lidar, {cloud});
  const CoarseGroundTruth gt =
      ComputeCoarseGroundTruth(options.ground_truth, prior_view, true_view);
  TrainingPair packed = PackPair(source, prior_view, gray, gt, options.intensity_normalization);
  packed.prior_rotation_deg = pair.prior_rotation_deg;
  packed.prior_translation_m = pair.prior_translation_m;
  return packed;
}

std::vector<PairSource> PairSourcesFromFrames(const std::vector<Frame>& frames) {
  std::vector<PairSource> sources;
  for (const Frame& f : frames) {
    PairSource s;
    s.id = f.id;
    s.source = "real";
    s.cloud = std::make_shared<PointCloud>(ReadScan(f.scan_path, f.scan_options));
    s.gray = cv::imread(f.image_path, cv::IMREAD_GRAYSCALE);
    if (s.gray.empty()) throw std::runtime_error(f.image_path + ": cannot read image");
    s.camera = f.camera;
    if (s.gray.cols != s.camera.width || s.gray.rows != s.camera.height) {
      throw std::runtime_error(f.image_path +
                               ": image size differs from the camera's width/height");
    }
    s.cam_from_lidar = f.cam_from_lidar;
    sources.push_back(std::move(s));
  }
  return sources;
}

std::vector<PairSource> MapModePairSourcesFromFrames(const std::vector<Frame>& frames,
                                                     int neighbours,
                                                     const MapBuildOptions& map_build) {
  if (neighbours < 1)
    throw std::invalid_argument("MapModePairSourcesFromFrames: neighbours must be >= 1");
  const auto sequence_of = [](const std::string& id) {
    const std::size_t slash = id.rfind('/');
    return slash == std::string::npos ? std::string() : id.substr(0, slash);
  };
  std::map<std::string, std::vector<std::size_t>> sequences;
  for (std::size_t k = 0; k < frames.size(); ++k) {
    if (!frames[k].map_from_lidar)
      throw std::invalid_argument("MapModePairSourcesFromFrames: frame " + frames[k].id +
                                  " has no map_from_lidar (map mode needs posed scans)");
    sequences[sequence_of(frames[k].id)].push_back(k);
  }
  // Each frame's own source first (scan read once), then the maps from the neighbours' scans.
  std::vector<PairSource> own = PairSourcesFromFrames(frames);
  std::vector<PairSource> sources;
  for (const auto& [name, members] : sequences) {
    const int n = static_cast<int>(members.size());
    for (int a = 0; a < n; ++a) {
      const Frame& frame = frames[members[a]];
      const Eigen::Isometry3d lidar_from_map = frame.map_from_lidar->inverse();
      std::vector<std::size_t> others;
      for (int b = std::max(0, a - neighbours); b <= std::min(n - 1, a + neighbours); ++b) {
        if (b != a) others.push_back(members[b]);
      }
      if (others.empty()) continue;  // a sequence of one frame
      // The map as `map build` makes it (voxel-merged, moving objects carved), in frame a's
      // LiDAR frame, so the pairs show what map-mode queries see.
      ScanSource source;
      source.size = others.size();
      source.load = [&](std::size_t i, Eigen::Isometry3d* map_from_lidar) {
        *map_from_lidar = lidar_from_map * *frames[others[i]].map_from_lidar;
        return *own[others[i]].cloud;
      };
      auto map = std::make_shared<PointCloud>(MergeScans(map_build, source));
      if (map->size() == 0) continue;
      PairSource s = own[members[a]];
      s.id = frame.id + "@map";
      s.cloud = map;
      sources.push_back(std::move(s));
    }
  }
  return sources;
}

std::vector<PairSource> PairSourcesFromSynthetic(const SyntheticWorld& world) {
  std::vector<PairSource> sources;
  for (int k = 0; k < world.num_frames(); ++k) {
    PairSource s;
    char id[32];
    std::snprintf(id, sizeof(id), "synthetic/%06d", k);
    s.id = id;
    s.source = "synthetic";
    s.cloud = std::make_shared<PointCloud>(world.Scan(k).cloud);
    s.gray = ToGray(world.Image(k).image);
    s.camera = world.options().camera;
    s.cam_from_lidar = world.cam_from_lidar();
    sources.push_back(std::move(s));
  }
  return sources;
}

PairShardSummary WritePairShards(const PairGeneratorOptions& options,
                                 const std::vector<PairSource>& sources, const std::string& out_dir,
                                 int count, std::uint64_t seed, int pairs_per_shard,
                                 const std::function<void(std::size_t, std::size_t)>& progress) {
  options.Check();
  if (sources.empty()) throw std::invalid_argument("WritePairShards: no sources");
  if (count < 1 || pairs_per_shard < 1)
    throw std::invalid_argument("WritePairShards: count and pairs_per_shard must be >= 1");
  std::filesystem::create_directories(out_dir);
  std::mt19937_64 rng(seed);
  std::vector<int> order;
  PairShardSummary summary;
  std::vector<TrainingPair> shard;
  double repeatable_sum = 0.0;
  for (int k = 0; k < count; ++k) {
    if (order.empty()) {  // a fresh random permutation of the sources
      for (int s = 0; s < static_cast<int>(sources.size()); ++s) order.push_back(s);
      std::shuffle(order.begin(), order.end(), rng);
    }
    const PairSource& source = sources[order.back()];
    order.pop_back();
    shard.push_back(MakeTrainingPair(options, source, &rng));
    shard.back().id += "#" + std::to_string(k);
    std::size_t rep = 0;
    for (auto v : shard.back().repeatable) rep += v;
    repeatable_sum += static_cast<double>(rep) / shard.back().num_cells();
    if (static_cast<int>(shard.size()) == pairs_per_shard || k + 1 == count) {
      char name[32];
      std::snprintf(name, sizeof(name), "pairs_%05d.shard", summary.num_shards);
      const std::string path = (std::filesystem::path(out_dir) / name).string();
      WritePairShard(path, shard);
      summary.files.push_back(path);
      ++summary.num_shards;
      shard.clear();
    }
    if (progress) progress(k + 1, count);
  }
  summary.num_pairs = count;
  summary.mean_repeatable_fraction = repeatable_sum / count;
  return summary;
}

}  // namespace camreloc
