#include "map/store/tiled_map.h"

#include <fcntl.h>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <tuple>

#include "map/io/frames_io.h"
#include "map/io/scan_io.h"
#include "map/store/free_space_carver.h"

namespace camreloc {
namespace fs = std::filesystem;
namespace {

constexpr const char* kMetadataFile = "pointcloud_map_metadata.yaml";
constexpr const char* kProjectorFile = "map_projector_info.yaml";
constexpr const char* kScanPosesFile = "scan_poses.txt";
constexpr const char* kScansDir = "scans";  // one cloud per scan pose (MapBuildOptions::keep_scans)
constexpr const char* kAgreementFile = "scan_agreement.txt";
constexpr std::size_t kTileOverheadBytes = sizeof(PointCloud) + 256;
constexpr int kFrustumSamplesPerAxis = 9;  // image grid sampled for the frustum footprint

// ------------------------------------------------------------------ voxel accumulation

// Voxel index inside a tile: voxels never straddle tiles, so every averaged point stays in the
// square of its tile. z is global.
struct VoxelKey {
  int ix, iy, vx, vy, vz;
  bool operator==(const VoxelKey& o) const {
    return ix == o.ix && iy == o.iy && vx == o.vx && vy == o.vy && vz == o.vz;
  }
  bool operator<(const VoxelKey& o) const {
    return std::tie(ix, iy, vx, vy, vz) < std::tie(o.ix, o.iy, o.vx, o.vy, o.vz);
  }
};

struct VoxelKeyHash {
  std::size_t operator()(const VoxelKey& k) const {
    std::uint64_t h = 1469598103934665603ull;
    for (int v : {k.ix, k.iy, k.vx, k.vy, k.vz})
      h = (h ^ static_cast<std::uint32_t>(v)) * 1099511628211ull;
    return static_cast<std::size_t>(h);
  }
};

struct VoxelSum {
  Eigen::Vector3d sum_xyz = Eigen::Vector3d::Zero();
  double sum_intensity = 0.0;
  std::uint32_t count = 0;
};

using TileGridKey = std::pair<int, int>;
using VoxelMap = std::unordered_map<VoxelKey, VoxelSum, VoxelKeyHash>;
using TileVoxels = std::map<TileGridKey, VoxelMap>;  // ordered: deterministic output

// ix in the high 32 bits, iy in the low (shifted as unsigned: shifting a negative value is UB).
long long PackTileKey(int ix, int iy) {
  const std::uint64_t high = static_cast<std::uint64_t>(static_cast<std::uint32_t>(ix)) << 32;
  return static_cast<long long>(high | static_cast<std::uint32_t>(iy));
}

VoxelKey KeyOf(const Eigen::Vector3d& p, double tile_size_m, double voxel_size_m) {
  const int max_v = static_cast<int>(std::ceil(tile_size_m / voxel_size_m)) - 1;
  VoxelKey k;
  k.ix = static_cast<int>(std::floor(p.x() / tile_size_m));
  k.iy = static_cast<int>(std::floor(p.y() / tile_size_m));
  k.vx = std::clamp(static_cast<int>(std::floor((p.x() - k.ix * tile_size_m) / voxel_size_m)), 0,
                    max_v);
  k.vy = std::clamp(static_cast<int>(std::floor((p.y() - k.iy * tile_size_m) / voxel_size_m)), 0,
                    max_v);
  k.vz = static_cast<int>(std::floor(p.z() / voxel_size_m));
  return k;
}

// Range-filters one scan, maps it into the map frame and merges it into `tiles`. Returns the
// kept points in the map frame when `points_for_carving` is set (including those beyond
// max_range_m, which still prove free space up to it).
void AccumulateScan(const MapBuildOptions& options, const PointCloud& scan,
                    const Eigen::Isometry3d& map_from_lidar, TileVoxels* tiles,
                    std::vector<Eigen::Vector3d>* points_for_carving) {
  for (std::size_t i = 0; i < scan.size(); ++i) {
    const double range_m = scan.points[i].cast<double>().norm();
    if (range_m < options.min_range_m) continue;
    const Eigen::Vector3d p_in_map = map_from_lidar * scan.points[i].cast<double>();
    if (points_for_carving) points_for_carving->push_back(p_in_map);
    if (range_m > options.max_range_m) continue;
    const VoxelKey key = KeyOf(p_in_map, options.tile_size_m, options.voxel_size_m);
    VoxelSum& v = (*tiles)[{key.ix, key.iy}][key];
    v.sum_xyz += p_in_map;
    v.sum_intensity += scan.intensity[i];
    ++v.count;
  }
}

PointCloud LoadScanChecked(const ScanSource& source, std::size_t i,
                           Eigen::Isometry3d* map_from_lidar) {
  *map_from_lidar = Eigen::Isometry3d::Identity();
  PointCloud scan = source.load(i, map_from_lidar);
  if (scan.points.size() != scan.intensity.size()) {
    throw std::runtime_error("BuildTiledMap: scan " + std::to_string(i) +
                             ": points and intensity differ in size");
  }
  return scan;
}

// Every scan of a source merged into voxels, and the carver (when options.carve_dynamic, else
// null) fed each scan's rays.
struct AccumulatedScans {
  TileVoxels tiles;
  std::unique_ptr<FreeSpaceCarver> carver;
  std::vector<Eigen::Isometry3d> map_from_lidar;  // per scan, in the source's order
};

// Counts scans and input points into `stats`.
AccumulatedScans AccumulateScans(const MapBuildOptions& options, const ScanSource& source,
                                 const std::function<void(std::size_t, std::size_t)>& progress,
                                 MapBuildStats* stats) {
  AccumulatedScans out;
  if (options.carve_dynamic) {
    out.carver = std::make_unique<FreeSpaceCarver>(FreeSpaceCarverOptions{
        options.carve_resolution_m, options.max_range_m, options.carve_min_free_hits});
  }
  std::vector<Eigen::Vector3d> carve_points;
  for (std::size_t i = 0; i < source.size; ++i) {
    Eigen::Isometry3d map_from_lidar;
    const PointCloud scan = LoadScanChecked(source, i, &map_from_lidar);
    carve_points.clear();
    AccumulateScan(options, scan, map_from_lidar, &out.tiles, out.carver ? &carve_points : nullptr);
    if (out.carver) out.carver->InsertScan(map_from_lidar.translation(), carve_points);
    out.map_from_lidar.push_back(map_from_lidar);
    ++stats->num_scans;
    stats->num_points_in += scan.size();
    if (progress) progress(i + 1, source.size);
  }
  return out;
}

// Averages each voxel into one point; drops voxels the carver classifies as free.
PointCloud TileCloud(const VoxelMap& voxels, const FreeSpaceCarver* carver,
                     std::size_t* num_carved) {
  std::vector<std::pair<VoxelKey, const VoxelSum*>> sorted;
  sorted.reserve(voxels.size());
  for (const auto& [key, sum] : voxels) sorted.emplace_back(key, &sum);
  std::sort(sorted.begin(), sorted.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  PointCloud cloud;
  cloud.Reserve(sorted.size());
  for (const auto& [key, sum] : sorted) {
    const Eigen::Vector3d p = sum->sum_xyz / sum->count;
    if (carver && carver->IsFree(p)) {
      ++*num_carved;
      continue;
    }
    cloud.Add(p.cast<float>(),
              static_cast<float>(std::clamp(sum->sum_intensity / sum->count, 0.0, 1.0)));
  }
  return cloud;
}

// ------------------------------------------------------------------ files

std::string TileFileName(int ix, int iy) {
  return std::to_string(ix) + "_" + std::to_string(iy) + ".pcd";
}

std::string ScanCloudFileName(std::size_t k) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%06zu.pcd", k);
  return (fs::path(kScansDir) / buf).string();
}

std::string FormatNumber(double v) {
  char buf[64];
  if (v == std::floor(v) && std::abs(v) < 1e15) {
    std::snprintf(buf, sizeof(buf), "%.1f", v);
  } else {
    std::snprintf(buf, sizeof(buf), "%.17g", v);
  }
  return buf;
}

void WriteTextFile(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::trunc);
  out << text;
  out.flush();
  if (!out) throw std::runtime_error(path.string() + ": cannot write");
}

void WriteMetadata(const fs::path& path, double tile_size_m, const std::vector<TileInfo>& tiles) {
  std::ostringstream out;
  out << "x_resolution: " << FormatNumber(tile_size_m) << "\n"
      << "y_resolution: " << FormatNumber(tile_size_m) << "\n";
  for (const TileInfo& t : tiles) {
    out << t.file << ": [" << FormatNumber(t.x_min) << ", " << FormatNumber(t.y_min) << "]\n";
  }
  WriteTextFile(path, out.str());
}

// Best effort durability: flushes a directory's entries (renames) to disk.
void SyncDirectory(const fs::path& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd < 0) return;
  ::fsync(fd);
  ::close(fd);
}

// ------------------------------------------------------------------ staging and swap
//
// Sequence (one builder per DIR at a time):
//   1. Leftovers of crashed builds are removed: DIR.tmp-* (incomplete staging dirs) and, when DIR
//      exists, DIR.old-* (a replaced map); when DIR is missing, DIR.old-* is renamed back to DIR
//      (a crash inside the fallback swap of step 4).
//   2. Every file is written into a fresh sibling DIR.tmp-<pid>-<ns>; metadata last.
//   3. Without an existing DIR: rename(staging, DIR) (atomic).
//   4. With one: renameat2(staging, DIR, RENAME_EXCHANGE) swaps both atomically, then the staging
//      name (now the old map) is removed. Filesystems without RENAME_EXCHANGE fall back to
//      rename(DIR, DIR.old-*), rename(staging, DIR), remove DIR.old-*; step 1 repairs a crash
//      between the two renames.
// A build that throws removes its staging dir; DIR is untouched.

struct SiblingNames {
  fs::path parent;
  std::string name;
};

SiblingNames SiblingsOf(const std::string& dir) {
  fs::path path = fs::path(dir).lexically_normal();
  if (path.has_filename() == false) path = path.parent_path();
  SiblingNames names{path.parent_path(), path.filename().string()};
  if (names.parent.empty()) names.parent = ".";
  if (names.name.empty() || names.name == "." || names.name == "..") {
    throw std::invalid_argument("BuildTiledMap: map directory '" + dir + "' has no usable name");
  }
  return names;
}

bool StartsWith(const std::string& s, const std::string& prefix) {
  return s.compare(0, prefix.size(), prefix) == 0;
}

void CleanLeftovers(const SiblingNames& names) {
  const fs::path dir = names.parent / names.name;
  if (!fs::exists(names.parent)) return;
  for (const fs::directory_entry& entry : fs::directory_iterator(names.parent)) {
    const std::string file = entry.path().filename().string();
    if (StartsWith(file, names.name + ".tmp-")) {
      fs::remove_all(entry.path());
    } else if (StartsWith(file, names.name + ".old-")) {
      if (fs::exists(dir)) {
        fs::remove_all(entry.path());
      } else {
        fs::rename(entry.path(), dir);
      }
    }
  }
}

void CheckReplaceable(const fs::path& dir) {
  if (!fs::exists(dir)) return;
  if (!fs::is_directory(dir)) {
    throw std::runtime_error("BuildTiledMap: " + dir.string() + " exists and is not a directory");
  }
  if (!fs::is_empty(dir) && !fs::exists(dir / kMetadataFile)) {
    throw std::runtime_error("BuildTiledMap: refusing to replace " + dir.string() +
                             ": not empty and no " + kMetadataFile + " (not a map)");
  }
}

std::string UniqueSuffix() {
  const auto ns = std::chrono::steady_clock::now().time_since_epoch().count();
  return std::to_string(::getpid()) + "-" + std::to_string(ns);
}

fs::path MakeStagingDir(const SiblingNames& names) {
  fs::create_directories(names.parent);
  for (int attempt = 0; attempt < 100; ++attempt) {
    const fs::path staging = names.parent / (names.name + ".tmp-" + UniqueSuffix());
    if (fs::create_directory(staging)) return staging;
  }
  throw std::runtime_error("BuildTiledMap: cannot create a staging directory in " +
                           names.parent.string());
}

void SwapIn(const fs::path& staging, const SiblingNames& names) {
  const fs::path dir = names.parent / names.name;
  SyncDirectory(staging);
  if (!fs::exists(dir)) {
    fs::rename(staging, dir);
  } else if (::renameat2(AT_FDCWD, staging.c_str(), AT_FDCWD, dir.c_str(), RENAME_EXCHANGE) == 0) {
    fs::remove_all(staging);  // now holds the previous map
  } else {
    const fs::path old = names.parent / (names.name + ".old-" + UniqueSuffix());
    fs::rename(dir, old);
    fs::rename(staging, dir);
    fs::remove_all(old);
  }
  SyncDirectory(names.parent);
}

void WriteScanPoses(const fs::path& path, const std::vector<Eigen::Isometry3d>& map_from_lidar) {
  std::ostringstream out;
  char buf[64];
  for (const Eigen::Isometry3d& pose : map_from_lidar) {
    const Eigen::Matrix<double, 3, 4> m = pose.matrix().topRows<3>();
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 4; ++c) {
        std::snprintf(buf, sizeof(buf), "%.17g", m(r, c));
        out << (r || c ? " " : "") << buf;
      }
    }
    out << "\n";
  }
  WriteTextFile(path, out.str());
}

// Every tile's voxels averaged (TileCloud) into one cloud, in tile order; counts carved voxels
// into *num_carved and the non-empty tiles into *num_tiles.
PointCloud MergedCloud(const TileVoxels& tiles, const FreeSpaceCarver* carver,
                       std::size_t* num_carved, std::size_t* num_tiles) {
  PointCloud merged;
  for (const auto& [grid, voxels] : tiles) {
    const PointCloud cloud = TileCloud(voxels, carver, num_carved);
    if (cloud.empty()) continue;
    merged.Append(cloud, Eigen::Isometry3d::Identity());
    ++*num_tiles;
  }
  return merged;
}

// One scan's points as the tiles hold them: range-filtered, voxel-merged within the scan alone,
// the voxels the carver (of all scans) classifies as free dropped.
PointCloud OwnPointsOfScan(const MapBuildOptions& options, const PointCloud& scan,
                           const Eigen::Isometry3d& map_from_lidar, const FreeSpaceCarver* carver) {
  TileVoxels voxels;
  AccumulateScan(options, scan, map_from_lidar, &voxels, nullptr);
  std::size_t carved = 0, tiles = 0;  // counted once, for the tiles
  return MergedCloud(voxels, carver, &carved, &tiles);
}

// Writes tiles, metadata, projector info and the scan poses into `staging` (and, with
// options.keep_scans, each scan of `source` read again into staging/scans); fills the output
// stats.
void WriteMap(const MapBuildOptions& options, const AccumulatedScans& merged,
              const ScanSource& source, const fs::path& staging, MapBuildStats* stats) {
  const TileVoxels& tiles = merged.tiles;
  const FreeSpaceCarver* carver = merged.carver.get();
  std::vector<TileInfo> infos;
  for (const auto& [grid, voxels] : tiles) {
    const PointCloud cloud = TileCloud(voxels, carver, &stats->num_points_carved);
    if (cloud.empty()) continue;
    TileInfo info{TileFileName(grid.first, grid.second), grid.first, grid.second,
                  grid.first * options.tile_size_m, grid.second * options.tile_size_m};
    WritePcdBinary((staging / info.file).string(), cloud);
    stats->num_points_out += cloud.size();
    infos.push_back(info);
  }
  stats->num_tiles = infos.size();
  if (options.keep_scans) {
    fs::create_directory(staging / kScansDir);
    for (std::size_t k = 0; k < merged.map_from_lidar.size(); ++k) {
      Eigen::Isometry3d read_again;  // the pose of the first read (merged) is the one in use
      const PointCloud scan = LoadScanChecked(source, k, &read_again);
      WritePcdBinary((staging / ScanCloudFileName(k)).string(),
                     OwnPointsOfScan(options, scan, merged.map_from_lidar[k], carver));
      ++stats->num_scan_clouds;
    }
    SyncDirectory(staging / kScansDir);
  }
  WriteProjectorInfo((staging / kProjectorFile).string(), options.projector);
  WriteMetadata(staging / kMetadataFile, options.tile_size_m, infos);
  WriteScanPoses(staging / kScanPosesFile, merged.map_from_lidar);
}

// ------------------------------------------------------------------ 2D geometry

using Point2 = Eigen::Vector2d;

double Cross(const Point2& o, const Point2& a, const Point2& b) {
  return (a.x() - o.x()) * (b.y() - o.y()) - (a.y() - o.y()) * (b.x() - o.x());
}

// Andrew's monotone chain; counter-clockwise, no repeated points.
std::vector<Point2> ConvexHull(std::vector<Point2> pts) {
  std::sort(pts.begin(), pts.end(), [](const Point2& a, const Point2& b) {
    return a.x() < b.x() || (a.x() == b.x() && a.y() < b.y());
  });
  if (pts.size() < 3) return pts;
  std::vector<Point2> hull(2 * pts.size());
  std::size_t k = 0;
  for (std::size_t i = 0; i < pts.size(); ++i) {
    while (k >= 2 && Cross(hull[k - 2], hull[k - 1], pts[i]) <= 0) --k;
    hull[k++] = pts[i];
  }
  for (std::size_t i = pts.size() - 1, t = k + 1; i > 0; --i) {
    while (k >= t && Cross(hull[k - 2], hull[k - 1], pts[i - 1]) <= 0) --k;
    hull[k++] = pts[i - 1];
  }
  hull.resize(k - 1);
  return hull;
}

// Separating-axis test of an axis-aligned square [x0, x0+s] x [y0, y0+s] against a convex
// polygon (any vertex order, >= 1 vertex). Touching counts as intersecting.
bool SquareIntersectsConvex(double x0, double y0, double s, const std::vector<Point2>& poly) {
  Eigen::Vector2d lo = poly[0], hi = poly[0];
  for (const Point2& p : poly) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  if (hi.x() < x0 || lo.x() > x0 + s || hi.y() < y0 || lo.y() > y0 + s) return false;
  const Point2 corners[4] = {{x0, y0}, {x0 + s, y0}, {x0 + s, y0 + s}, {x0, y0 + s}};
  for (std::size_t i = 0; i < poly.size() && poly.size() >= 2; ++i) {
    const Point2 edge = poly[(i + 1) % poly.size()] - poly[i];
    const Point2 axis(-edge.y(), edge.x());
    double pmin = 1e300, pmax = -1e300, smin = 1e300, smax = -1e300;
    for (const Point2& p : poly) {
      pmin = std::min(pmin, axis.dot(p));
      pmax = std::max(pmax, axis.dot(p));
    }
    for (const Point2& c : corners) {
      smin = std::min(smin, axis.dot(c));
      smax = std::max(smax, axis.dot(c));
    }
    if (pmax < smin || smax < pmin) return false;
  }
  return true;
}

double SquareDistance(double x0, double y0, double s, const Eigen::Vector2d& p) {
  const double dx = std::max({x0 - p.x(), 0.0, p.x() - (x0 + s)});
  const double dy = std::max({y0 - p.y(), 0.0, p.y() - (y0 + s)});
  return std::hypot(dx, dy);
}

// ------------------------------------------------------------------ reading

double ReadPositive(const YAML::Node& root, const std::string& field, const std::string& path) {
  const YAML::Node node = root[field];
  if (!node) throw std::runtime_error(path + ": missing " + field);
  double v = 0.0;
  try {
    v = node.as<double>();
  } catch (const YAML::Exception&) {
    throw std::runtime_error(path + ": " + field + " is not a number");
  }
  if (!(v > 0.0) || !std::isfinite(v))
    throw std::runtime_error(path + ": " + field + " must be positive");
  return v;
}

TileInfo ParseTileEntry(const std::string& file, const YAML::Node& value, double tile_size_m,
                        const std::string& path) {
  if (!value.IsSequence() || value.size() != 2) {
    throw std::runtime_error(path + ": " + file + ": expected [x_min, y_min]");
  }
  TileInfo t;
  t.file = file;
  try {
    t.x_min = value[0].as<double>();
    t.y_min = value[1].as<double>();
  } catch (const YAML::Exception&) {
    throw std::runtime_error(path + ": " + file + ": x_min / y_min are not numbers");
  }
  t.ix = static_cast<int>(std::llround(t.x_min / tile_size_m));
  t.iy = static_cast<int>(std::llround(t.y_min / tile_size_m));
  const double tol = 1e-6 * tile_size_m;
  if (std::abs(t.ix * tile_size_m - t.x_min) > tol ||
      std::abs(t.iy * tile_size_m - t.y_min) > tol) {
    throw std::runtime_error(path + ": " + file + ": [x_min, y_min] is not on the " +
                             "x_resolution grid");
  }
  return t;
}

// Indices of the tiles whose grid cell lies in the x/y box [lo, hi]: through the key table when
// the box covers fewer cells than there are tiles, else by a scan over all tiles.
std::vector<int> CandidateTiles(const Eigen::Vector2d& lo, const Eigen::Vector2d& hi,
                                double tile_size_m, const std::vector<TileInfo>& tiles,
                                const std::unordered_map<long long, int>& tile_by_key) {
  std::vector<int> out;
  const double x0 = std::floor(lo.x() / tile_size_m), x1 = std::floor(hi.x() / tile_size_m);
  const double y0 = std::floor(lo.y() / tile_size_m), y1 = std::floor(hi.y() / tile_size_m);
  if ((x1 - x0 + 1) * (y1 - y0 + 1) >= double(tiles.size())) {
    for (std::size_t i = 0; i < tiles.size(); ++i) out.push_back(int(i));
    return out;
  }
  for (int ix = int(x0); ix <= int(x1); ++ix) {
    for (int iy = int(y0); iy <= int(y1); ++iy) {
      const auto it = tile_by_key.find(PackTileKey(ix, iy));
      if (it != tile_by_key.end()) out.push_back(it->second);
    }
  }
  std::sort(out.begin(), out.end());
  return out;
}

// A cloud file of the map directory (`what` names it in errors: "tile", "scan cloud").
TilePtr LoadMapCloud(const std::string& dir, const std::string& file, const std::string& what,
                     const std::string& listed_in) {
  const std::string path = (fs::path(dir) / file).string();
  if (!fs::exists(path)) {
    throw std::runtime_error(path + ": " + what + " listed in " + listed_in + " is missing");
  }
  ScanReadOptions options;
  options.format = ScanFormat::kPcd;
  options.intensity_scale = 1.0f;
  try {
    return std::make_shared<const PointCloud>(ReadScan(path, options));
  } catch (const std::exception& e) {
    throw std::runtime_error(what + " " + file + " of map " + dir + ": " + e.what());
  }
}

std::size_t TileBytes(const PointCloud& cloud) { return cloud.size() * 16 + kTileOverheadBytes; }

}  // namespace

// ------------------------------------------------------------------ building

void MapBuildOptions::Check() const {
  if (!(tile_size_m > 0.0) || !std::isfinite(tile_size_m)) {
    throw std::invalid_argument("tile_size_m must be positive");
  }
  if (!(voxel_size_m > 0.0) || voxel_size_m > tile_size_m) {
    throw std::invalid_argument("voxel_size_m must be in (0, tile_size_m]");
  }
  if (!(min_range_m >= 0.0)) throw std::invalid_argument("min_range_m must be >= 0");
  if (!(max_range_m > min_range_m))
    throw std::invalid_argument("max_range_m must exceed min_range_m");
  if (!(carve_resolution_m > 0.0))
    throw std::invalid_argument("carve_resolution_m must be positive");
  if (carve_min_free_hits < 1) throw std::invalid_argument("carve_min_free_hits must be >= 1");
  if (keep_scans) agreement.Check();
  projector.Check();
}

MapBuildStats BuildTiledMap(const MapBuildOptions& options, const ScanSource& source,
                            const std::string& dir,
                            const std::function<void(std::size_t, std::size_t)>& progress) {
  options.Check();
  if (!source.load) throw std::invalid_argument("BuildTiledMap: ScanSource.load is empty");
  const SiblingNames names = SiblingsOf(dir);
  CleanLeftovers(names);
  CheckReplaceable(names.parent / names.name);

  MapBuildStats stats;
  const AccumulatedScans merged = AccumulateScans(options, source, progress, &stats);

  const fs::path staging = MakeStagingDir(names);
  try {
    WriteMap(options, merged, source, staging, &stats);
    // Measured on the scan clouds as `map agreement` measures a finished map.
    if (options.keep_scans)
      stats.agreement = TiledMap(staging.string()).MeasureAgreement(options.agreement);
    SwapIn(staging, names);
  } catch (...) {
    std::error_code ec;
    fs::remove_all(staging, ec);
    throw;
  }
  return stats;
}

PointCloud MergeScans(const MapBuildOptions& options, const ScanSource& source,
                      MapBuildStats* stats) {
  options.Check();
  if (!source.load) throw std::invalid_argument("MergeScans: ScanSource.load is empty");
  MapBuildStats local;
  MapBuildStats* out = stats ? stats : &local;
  *out = MapBuildStats{};
  const AccumulatedScans accumulated = AccumulateScans(options, source, {}, out);
  PointCloud merged = MergedCloud(accumulated.tiles, accumulated.carver.get(),
                                  &out->num_points_carved, &out->num_tiles);
  out->num_points_out = merged.size();
  return merged;
}

// ------------------------------------------------------------------ TiledMap

std::vector<Eigen::Vector2d> FrustumFootprint(const Camera& camera,
                                              const Eigen::Isometry3d& cam_from_map,
                                              double max_range_m) {
  camera.Check();
  const int n = kFrustumSamplesPerAxis;
  std::vector<Eigen::Vector3d> rays_in_cam;  // unit rays through an n x n pixel grid, row-major
  for (int r = 0; r < n; ++r) {
    for (int c = 0; c < n; ++c) {
      const Eigen::Vector2d uv(-0.5 + camera.width * c / double(n - 1),
                               -0.5 + camera.height * r / double(n - 1));
      rays_in_cam.push_back(camera.Unproject(uv).normalized());
    }
  }
  // A ray inside a grid cell is a positive combination of the cell's corner rays, so its point at
  // max_range_m lies in the hull of the apex and the corners pushed out to
  // max_range_m / cos(largest angle within a cell).
  double min_cos = 1.0;
  for (int r = 0; r + 1 < n; ++r) {
    for (int c = 0; c + 1 < n; ++c) {
      const Eigen::Vector3d q[4] = {rays_in_cam[r * n + c], rays_in_cam[r * n + c + 1],
                                    rays_in_cam[(r + 1) * n + c], rays_in_cam[(r + 1) * n + c + 1]};
      for (int a = 0; a < 4; ++a) {
        for (int b = a + 1; b < 4; ++b) min_cos = std::min(min_cos, q[a].dot(q[b]));
      }
    }
  }
  const double far_m = max_range_m / std::max(min_cos, 0.1);
  const Eigen::Isometry3d map_from_cam = cam_from_map.inverse();
  const Eigen::Vector3d center = map_from_cam.translation();
  std::vector<Point2> pts{center.head<2>()};
  for (const Eigen::Vector3d& ray : rays_in_cam) {
    pts.push_back((center + map_from_cam.linear() * ray * far_m).head<2>());
  }
  return ConvexHull(pts);
}

TiledMap::TiledMap(const std::string& dir, const TiledMapOptions& options)
    : dir_(dir), options_(options) {
  const std::string meta_path = (fs::path(dir) / kMetadataFile).string();
  YAML::Node root;
  try {
    root = YAML::LoadFile(meta_path);
  } catch (const YAML::BadFile&) {
    throw std::runtime_error(meta_path + ": cannot open map metadata");
  } catch (const YAML::Exception& e) {
    throw std::runtime_error(meta_path + ": malformed YAML: " + e.what());
  }
  if (!root.IsMap()) throw std::runtime_error(meta_path + ": expected a YAML mapping");
  const double x_res = ReadPositive(root, "x_resolution", meta_path);
  const double y_res = ReadPositive(root, "y_resolution", meta_path);
  if (std::abs(x_res - y_res) > 1e-9 * x_res) {
    throw std::runtime_error(meta_path +
                             ": x_resolution and y_resolution differ (square tiles required)");
  }
  tile_size_m_ = x_res;
  for (const auto& kv : root) {
    const std::string key = kv.first.as<std::string>();
    if (key == "x_resolution" || key == "y_resolution") continue;
    tiles_.push_back(ParseTileEntry(key, kv.second, tile_size_m_, meta_path));
  }
  std::sort(tiles_.begin(), tiles_.end(), [](const TileInfo& a, const TileInfo& b) {
    return std::tie(a.ix, a.iy) < std::tie(b.ix, b.iy);
  });
  for (std::size_t i = 0; i < tiles_.size(); ++i) {
    if (!tile_by_key_.emplace(PackTileKey(tiles_[i].ix, tiles_[i].iy), int(i)).second) {
      throw std::runtime_error(meta_path + ": " + tiles_[i].file + ": a second tile at [" +
                               FormatNumber(tiles_[i].x_min) + ", " +
                               FormatNumber(tiles_[i].y_min) + "]");
    }
  }
  const fs::path projector_path = fs::path(dir) / kProjectorFile;
  if (fs::exists(projector_path))
    georef_ = Georeference(ReadProjectorInfo(projector_path.string()));
  const fs::path poses_path = fs::path(dir) / kScanPosesFile;
  if (fs::exists(poses_path)) scan_poses_ = ReadKittiPoses(poses_path.string());  // same layout
  has_scan_clouds_ = !scan_poses_.empty() && fs::is_directory(fs::path(dir) / kScansDir);
  const fs::path agreement_path = fs::path(dir) / kAgreementFile;
  if (has_scan_clouds_ && fs::exists(agreement_path))
    scan_agreement_ = ReadScanAgreement(agreement_path.string(), scan_poses_.size());
}

std::vector<int> TiledMap::TilesInRadius(const Eigen::Vector3d& center_in_map,
                                         double radius_m) const {
  std::vector<int> out;
  const Eigen::Vector2d c = center_in_map.head<2>();
  const Eigen::Vector2d r = Eigen::Vector2d::Constant(radius_m);
  for (int i : CandidateTiles(c - r, c + r, tile_size_m_, tiles_, tile_by_key_)) {
    if (SquareDistance(tiles_[i].x_min, tiles_[i].y_min, tile_size_m_, c) <= radius_m) {
      out.push_back(i);
    }
  }
  return out;
}

std::vector<int> TiledMap::TilesInFrustum(const Camera& camera,
                                          const Eigen::Isometry3d& cam_from_map,
                                          double max_range_m) const {
  const std::vector<Point2> poly = FrustumFootprint(camera, cam_from_map, max_range_m);
  Eigen::Vector2d lo = poly[0], hi = poly[0];
  for (const Point2& p : poly) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  std::vector<int> out;
  for (int i : CandidateTiles(lo, hi, tile_size_m_, tiles_, tile_by_key_)) {
    if (SquareIntersectsConvex(tiles_[i].x_min, tiles_[i].y_min, tile_size_m_, poly)) {
      out.push_back(i);
    }
  }
  return out;
}

TilePtr TiledMap::Cached(long long key, const std::function<TilePtr()>& load) {
  const auto it = cache_.find(key);
  if (it != cache_.end()) {
    lru_.splice(lru_.begin(), lru_, it->second.second);
    return it->second.first;
  }
  TilePtr cloud = load();
  lru_.push_front(key);
  cache_.emplace(key, std::make_pair(cloud, lru_.begin()));
  cached_bytes_ += TileBytes(*cloud);
  while (cached_bytes_ > options_.cache_bytes && lru_.size() > 1) {  // keep the cloud in use
    const long long victim = lru_.back();
    cached_bytes_ -= TileBytes(*cache_.at(victim).first);
    cache_.erase(victim);
    lru_.pop_back();
  }
  return cloud;
}

TilePtr TiledMap::Tile(int i) {
  if (i < 0 || i >= int(tiles_.size())) {
    throw std::out_of_range("TiledMap::Tile: index " + std::to_string(i) + " of " +
                            std::to_string(tiles_.size()));
  }
  return Cached(i, [&] { return LoadMapCloud(dir_, tiles_[i].file, "tile", kMetadataFile); });
}

TilePtr TiledMap::ScanCloud(std::size_t k) {
  if (!has_scan_clouds_ || k >= scan_poses_.size()) {
    throw std::out_of_range("TiledMap::ScanCloud: scan " + std::to_string(k) + " of " +
                            std::to_string(has_scan_clouds_ ? scan_poses_.size() : 0) +
                            " kept in map " + dir_);
  }
  return Cached(-1 - static_cast<long long>(k), [&] {
    return LoadMapCloud(dir_, ScanCloudFileName(k), "scan cloud", kScanPosesFile);
  });
}

std::vector<std::size_t> TiledMap::NearestScans(const Eigen::Vector3d& center_in_map,
                                                std::size_t count) const {
  std::vector<std::pair<double, std::size_t>> by_distance;
  by_distance.reserve(scan_poses_.size());
  for (std::size_t k = 0; k < scan_poses_.size(); ++k)
    by_distance.emplace_back((scan_poses_[k].translation() - center_in_map).squaredNorm(), k);
  count = std::min(count, by_distance.size());
  std::partial_sort(by_distance.begin(), by_distance.begin() + count, by_distance.end());
  std::vector<std::size_t> out;
  for (std::size_t i = 0; i < count; ++i) out.push_back(by_distance[i].second);
  return out;
}

std::vector<std::size_t> TiledMap::AgreeingScans(const Eigen::Vector3d& center_in_map,
                                                 double max_offset_m, bool* all_agree) const {
  if (all_agree) *all_agree = false;
  if (!has_scan_clouds_ || scan_agreement_.empty()) return {};
  const std::vector<std::size_t> by_distance = NearestScans(center_in_map, scan_poses_.size());
  const std::size_t nearest = by_distance.front();
  std::vector<std::size_t> out;
  bool agree = true;
  for (const std::size_t k : by_distance) {
    const double offset = scan_agreement_.offset_m(nearest, k);
    if (std::isnan(offset)) continue;
    if (offset <= max_offset_m)
      out.push_back(k);
    else
      agree = false;
  }
  if (all_agree) *all_agree = agree;
  return out;
}

const ScanAgreement& TiledMap::MeasureAgreement(const ScanAgreementOptions& options) {
  if (!has_scan_clouds_)
    throw std::logic_error("TiledMap::MeasureAgreement: map " + dir_ + " keeps no scan clouds");
  std::vector<Eigen::Vector3d> sensors;
  for (const Eigen::Isometry3d& pose : scan_poses_) sensors.push_back(pose.translation());
  ScanAgreement agreement = MeasureScanAgreement(
      options, sensors, [&](std::size_t k) { return *ScanCloud(k); });  // cached: read once
  WriteScanAgreement((fs::path(dir_) / kAgreementFile).string(), agreement);
  scan_agreement_ = std::move(agreement);
  return scan_agreement_;
}

std::vector<TilePtr> TiledMap::Tiles(const std::vector<int>& indices) {
  std::vector<TilePtr> out;
  out.reserve(indices.size());
  for (int i : indices) out.push_back(Tile(i));
  return out;
}

MapInfo TiledMap::Info() {
  MapInfo info;
  info.num_tiles = tiles_.size();
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
  for (std::size_t i = 0; i < tiles_.size(); ++i) {
    const TilePtr tile = Tile(int(i));
    info.num_points += tile->size();
    for (const Eigen::Vector3f& p : tile->points) {
      lo = lo.cwiseMin(p.cast<double>());
      hi = hi.cwiseMax(p.cast<double>());
    }
  }
  if (info.num_points > 0) {
    info.min_in_map = lo;
    info.max_in_map = hi;
  }
  return info;
}

bool TiledMap::Contains(const Eigen::Vector3d& p_in_map) const {
  const int ix = static_cast<int>(std::floor(p_in_map.x() / tile_size_m_));
  const int iy = static_cast<int>(std::floor(p_in_map.y() / tile_size_m_));
  return tile_by_key_.count(PackTileKey(ix, iy)) > 0;
}

}  // namespace camreloc
