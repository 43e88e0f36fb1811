// Tiled, georeferenced intensity map on disk, in Autoware's divided point-cloud-map layout:
//   DIR/pointcloud_map_metadata.yaml   x_resolution, y_resolution, "<file>.pcd: [x_min, y_min]"
//   DIR/map_projector_info.yaml        see georeference.h
//   DIR/<ix>_<iy>.pcd                  binary PCD, x y z intensity in the map frame (m, [0,1])
//   DIR/scan_poses.txt                 map_from_lidar of each scan the map was built from, one
//                                      3x4 row-major matrix per line (KITTI's poses.txt layout);
//                                      optional (Autoware maps have none), our builds write it
//   DIR/scans/<k>.pcd                  scan k (line k of scan_poses.txt, 6 digits) alone: its
//                                      points of the tiles, voxel-merged within that scan only,
//                                      in the map frame; optional (MapBuildOptions::keep_scans)
//   DIR/scan_agreement.txt             how far apart the scans see their shared surfaces, one
//                                      row of offsets (m) per scan (scan_agreement.h); written
//                                      with the scan clouds, optional
// Building writes the whole map into a fresh sibling staging directory DIR.tmp-* and swaps it in
// with renames (atomic RENAME_EXCHANGE where the filesystem supports it), so DIR always holds the
// complete old or the complete new map; an interrupted build leaves the previous map intact and
// its leftovers are removed by the next build (sequence in tiled_map.cc).
#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <functional>
#include <list>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "map/camera.h"
#include "map/point_cloud.h"
#include "map/store/georeference.h"
#include "map/store/scan_agreement.h"

namespace camreloc {

using TilePtr = std::shared_ptr<const PointCloud>;

struct MapBuildOptions {
  double tile_size_m = 20.0;  // square tiles in the map x/y plane
  // Voxel merge: one point per voxel, position and intensity averaged. 0.05 m keeps the edges of
  // lane markings that the dense finish matches (README "Map directory"; 0.1 m blurred them).
  double voxel_size_m = 0.05;
  double min_range_m = 1.0;  // scan points closer than this to the sensor are dropped (ego vehicle)
  double max_range_m = 120.0;  // and farther than this
  // OctoMap free-space carving of points that the rays of other scans pass through: moving cars
  // and people leave no ghosts. On by default: on two real KITTI sequences it took the map-mode
  // estimates within 2 deg / 0.5 m from 3 to 12 and from 6 to 9 of 26 (README "Map directory").
  bool carve_dynamic = true;
  double carve_resolution_m = 0.2;
  int carve_min_free_hits = 2;  // a voxel is carved once this many later rays passed through it
  // Also write each scan's own points (DIR/scans/): renders from the scans nearest a camera
  // (LocalizerOptions::map_scans) then avoid the ghosts of scans whose poses disagree, as GNSS/INS
  // poses do by decimetres over a drive (README "Map directory"). Costs a second read of every
  // scan and about the tiles' size again on disk.
  bool keep_scans = true;
  // With keep_scans, the scans' agreement with each other is measured on their own points and
  // written too (DIR/scan_agreement.txt): LocalizerOptions::map_scans's default draws the scans
  // that agree with the one nearest the prior.
  ScanAgreementOptions agreement;
  ProjectorInfo projector;
  void Check() const;  // throws std::invalid_argument naming the bad field
};

struct MapBuildStats {
  std::size_t num_scans = 0;
  std::size_t num_points_in = 0;      // scan points read
  std::size_t num_points_out = 0;     // points written after voxel merge and carving
  std::size_t num_points_carved = 0;  // voxels removed by --carve-dynamic
  std::size_t num_tiles = 0;
  std::size_t num_scan_clouds = 0;  // files in DIR/scans (MapBuildOptions::keep_scans)
  ScanAgreement agreement;          // written to DIR/scan_agreement.txt (empty: not measured)
};

// Source of posed scans: count, and the i-th scan with its pose (lidar frame -> map frame).
struct ScanSource {
  std::size_t size = 0;
  std::function<PointCloud(std::size_t i, Eigen::Isometry3d* map_from_lidar)> load;
};

// Builds a map in `dir` (created if missing; an existing map there is replaced only when the build
// completes). `progress(done, total)` is called after each scan when set. Throws on IO errors and
// when `dir` is a non-empty directory without map metadata (never replaces foreign data).
MapBuildStats BuildTiledMap(const MapBuildOptions& options, const ScanSource& source,
                            const std::string& dir,
                            const std::function<void(std::size_t, std::size_t)>& progress = {});

// The points BuildTiledMap would write, in memory and in one cloud (the source's map frame): the
// scans voxel-merged and, with options.carve_dynamic, carved the same way. For maps that live
// only as long as a computation (map-mode training pairs). `stats` (optional) as BuildTiledMap's,
// num_tiles counting the tiles the points would fill.
PointCloud MergeScans(const MapBuildOptions& options, const ScanSource& source,
                      MapBuildStats* stats = nullptr);

struct TileInfo {
  std::string file;    // file name inside the map directory
  int ix = 0, iy = 0;  // tile indices: x_min = ix * tile_size_m
  double x_min = 0.0, y_min = 0.0;
};

struct MapInfo {
  std::size_t num_tiles = 0;
  std::size_t num_points = 0;
  Eigen::Vector3d min_in_map = Eigen::Vector3d::Zero(), max_in_map = Eigen::Vector3d::Zero();
};

struct TiledMapOptions {
  std::size_t cache_bytes = std::size_t(2) << 30;  // LRU bound on loaded tiles (2 GiB)
};

// Ground footprint of a camera's view cut at max_range_m: convex hull (counter-clockwise, x/y in
// the map frame) of the camera centre and the far ends of rays through a 9 x 9 pixel grid
// spanning the whole image (corners and edges included), pushed out just enough (by
// 1 / cos(angle across a grid cell)) that every point the camera sees within max_range_m
// projects inside: a slightly conservative superset (guaranteed for pinhole cameras; with
// distortion the grid cells' curved edges are approximated).
std::vector<Eigen::Vector2d> FrustumFootprint(const Camera& camera,
                                              const Eigen::Isometry3d& cam_from_map,
                                              double max_range_m);

// Read access with an LRU tile cache. Not thread-safe.
class TiledMap {
 public:
  // Reads metadata and projector info; tiles load lazily. Throws naming the file and field.
  explicit TiledMap(const std::string& dir, const TiledMapOptions& options = {});

  const std::string& dir() const { return dir_; }
  double tile_size_m() const { return tile_size_m_; }
  const std::vector<TileInfo>& tiles() const { return tiles_; }
  const Georeference& georeference() const { return georef_; }

  // Indices into tiles() of the tiles whose square intersects the disc / the camera's view
  // frustum cut at max_range_m (projected onto the ground plane).
  std::vector<int> TilesInRadius(const Eigen::Vector3d& center_in_map, double radius_m) const;
  std::vector<int> TilesInFrustum(const Camera& camera, const Eigen::Isometry3d& cam_from_map,
                                  double max_range_m) const;

  // Loads (or takes from the cache) tile i. Throws naming the file on corrupt data.
  TilePtr Tile(int i);
  std::vector<TilePtr> Tiles(const std::vector<int>& indices);
  // Loads every tile once (not cached beyond the LRU bound) to count points and bounds.
  MapInfo Info();
  // True when the point lies inside a tile of this map (x/y only).
  bool Contains(const Eigen::Vector3d& p_in_map) const;
  // The poses of the scans the map was built from (scan_poses.txt), in build order; empty when
  // the map has none.
  const std::vector<Eigen::Isometry3d>& scan_poses() const { return scan_poses_; }
  // Whether the map keeps each scan's points (DIR/scans/, one file per scan pose).
  bool has_scan_clouds() const { return has_scan_clouds_; }
  // Scan k's own points in the map frame (cached with the tiles). Throws std::out_of_range
  // without scan clouds or for k beyond scan_poses(), and naming the file on corrupt data.
  TilePtr ScanCloud(std::size_t k);
  // The indices of the `count` scans whose sensor positions lie nearest `center_in_map`, nearest
  // first (fewer when the map has fewer).
  std::vector<std::size_t> NearestScans(const Eigen::Vector3d& center_in_map,
                                        std::size_t count) const;
  // The scans' agreement (DIR/scan_agreement.txt; empty when the map has none or no scan
  // clouds). Read with the metadata: a malformed file throws from the constructor.
  const ScanAgreement& scan_agreement() const { return scan_agreement_; }
  // The scan nearest `center_in_map` and, after it, the others that agree with it within
  // max_offset_m (measured: unmeasured pairs are left out), nearest first; *all_agree (optional)
  // is set when no measured pair with the nearest scan exceeds max_offset_m. Empty without
  // scan clouds or agreement.
  std::vector<std::size_t> AgreeingScans(const Eigen::Vector3d& center_in_map, double max_offset_m,
                                         bool* all_agree = nullptr) const;
  // Writes DIR/scan_agreement.txt of this map (measured on its scan clouds), replacing any, and
  // uses it from then on. Throws std::logic_error without scan clouds.
  const ScanAgreement& MeasureAgreement(const ScanAgreementOptions& options);

  std::size_t cached_bytes() const { return cached_bytes_; }

 private:
  std::string dir_;
  TiledMapOptions options_;
  double tile_size_m_ = 0.0;
  std::vector<TileInfo> tiles_;
  std::unordered_map<long long, int> tile_by_key_;
  Georeference georef_{ProjectorInfo{}};
  std::vector<Eigen::Isometry3d> scan_poses_;
  bool has_scan_clouds_ = false;
  ScanAgreement scan_agreement_;
  // The cache holds tiles (key i >= 0) and scan clouds (key -1 - k).
  TilePtr Cached(long long key, const std::function<TilePtr()>& load);
  std::list<long long> lru_;  // front = most recent
  std::unordered_map<long long, std::pair<TilePtr, std::list<long long>::iterator>> cache_;
  std::size_t cached_bytes_ = 0;
};

}  // namespace camreloc
