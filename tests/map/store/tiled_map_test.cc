#include "map/store/tiled_map.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <set>
#include <sstream>
#include <thread>
#include <tuple>
#include <unordered_set>

#include "map/io/scan_io.h"
#include "test_support.h"

namespace camreloc {
namespace {

namespace fs = std::filesystem;

// Fresh, empty directory for one test.
std::string TestDir(const std::string& name) {
  const std::string dir = test::TempDir("tiled_map", name, /*fresh=*/true);
  fs::remove(dir);  // the map writers create it
  return dir;
}

struct PosedScan {
  PointCloud cloud;
  Eigen::Isometry3d map_from_lidar = Eigen::Isometry3d::Identity();
};

ScanSource SourceOf(const std::vector<PosedScan>& scans, int throw_at = -1) {
  ScanSource source;
  source.size = scans.size();
  source.load = [&scans, throw_at](std::size_t i, Eigen::Isometry3d* map_from_lidar) {
    if (int(i) == throw_at) throw std::runtime_error("scan reader failed");
    *map_from_lidar = scans[i].map_from_lidar;
    return scans[i].cloud;
  };
  return source;
}

// Random points in a ball shell around each sensor, some inside min range / beyond max range.
std::vector<PosedScan> RandomScans(unsigned seed, int num_scans, int points_per_scan) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0), range(0.3, 45.0), unit(0.0, 1.0);
  std::vector<PosedScan> scans(num_scans);
  for (PosedScan& s : scans) {
    s.map_from_lidar = Eigen::Translation3d(30 * u(rng), 30 * u(rng), 2 * u(rng)) *
                       Eigen::AngleAxisd(3.14 * u(rng), Eigen::Vector3d::UnitZ()) *
                       Eigen::AngleAxisd(0.1 * u(rng), Eigen::Vector3d::UnitX());
    for (int i = 0; i < points_per_scan; ++i) {
      const Eigen::Vector3d dir = Eigen::Vector3d(u(rng), u(rng), 0.3 * u(rng)).normalized();
      s.cloud.Add((dir * range(rng)).cast<float>(), static_cast<float>(unit(rng)));
    }
  }
  return scans;
}

// Input points that the build keeps, in the map frame (double precision, as the build does).
std::vector<Eigen::Vector3d> KeptPointsInMap(const std::vector<PosedScan>& scans,
                                             const MapBuildOptions& options) {
  std::vector<Eigen::Vector3d> out;
  for (const PosedScan& s : scans) {
    for (const Eigen::Vector3f& p : s.cloud.points) {
      const double r = p.cast<double>().norm();
      if (r >= options.min_range_m && r <= options.max_range_m) {
        out.push_back(s.map_from_lidar * p.cast<double>());
      }
    }
  }
  return out;
}

std::vector<Eigen::Vector3f> AllPoints(TiledMap& map) {
  std::vector<Eigen::Vector3f> out;
  for (int i = 0; i < int(map.tiles().size()); ++i) {
    const TilePtr tile = map.Tile(i);
    out.insert(out.end(), tile->points.begin(), tile->points.end());
  }
  return out;
}

// Points in lexicographic order (clouds compared as sets).
std::vector<Eigen::Vector3f> Sorted(std::vector<Eigen::Vector3f> v) {
  std::sort(v.begin(), v.end(), [](const Eigen::Vector3f& a, const Eigen::Vector3f& b) {
    return std::lexicographical_compare(a.data(), a.data() + 3, b.data(), b.data() + 3);
  });
  return v;
}

// Hash grid over map points for "is there a map point within r" queries (r <= cell).
class PointGrid {
 public:
  PointGrid(const std::vector<Eigen::Vector3f>& pts, double cell) : cell_(cell) {
    for (const Eigen::Vector3f& p : pts) cells_[Key(p.cast<double>())].push_back(p);
  }
  bool AnyWithin(const Eigen::Vector3d& q, double r) const {
    const auto k = Key(q);
    for (long long dx = -1; dx <= 1; ++dx)
      for (long long dy = -1; dy <= 1; ++dy)
        for (long long dz = -1; dz <= 1; ++dz) {
          const auto it =
              cells_.find({std::get<0>(k) + dx, std::get<1>(k) + dy, std::get<2>(k) + dz});
          if (it == cells_.end()) continue;
          for (const Eigen::Vector3f& p : it->second) {
            if ((p.cast<double>() - q).norm() <= r) return true;
          }
        }
    return false;
  }

 private:
  using CellKey = std::tuple<long long, long long, long long>;
  CellKey Key(const Eigen::Vector3d& p) const {
    return {(long long)std::floor(p.x() / cell_), (long long)std::floor(p.y() / cell_),
            (long long)std::floor(p.z() / cell_)};
  }
  double cell_;
  std::map<CellKey, std::vector<Eigen::Vector3f>> cells_;
};

std::map<std::string, std::string> ReadAllFiles(const std::string& dir) {
  std::map<std::string, std::string> files;
  for (const auto& e : fs::directory_iterator(dir)) {
    std::ifstream in(e.path(), std::ios::binary);
    std::ostringstream ss;
    ss << in.rdbuf();
    files[e.path().filename().string()] = ss.str();
  }
  return files;
}

std::vector<std::string> Siblings(const std::string& dir, const std::string& infix) {
  std::vector<std::string> out;
  const std::string prefix = fs::path(dir).filename().string() + infix;
  for (const auto& e : fs::directory_iterator(fs::path(dir).parent_path())) {
    if (e.path().filename().string().rfind(prefix, 0) == 0) out.push_back(e.path().string());
  }
  return out;
}

MapBuildOptions SmallOptions() {
  MapBuildOptions options;
  options.tile_size_m = 20.0;
  options.voxel_size_m = 0.5;
  options.min_range_m = 1.0;
  options.max_range_m = 40.0;
  // Random points in a volume see through each other: the voxel-merge oracles need them all.
  options.carve_dynamic = false;
  return options;
}

// ------------------------------------------------------------------ build -> query round trip

TEST(BuildTiledMap, RoundTripAgainstOracles) {
  const std::vector<PosedScan> scans = RandomScans(3, 5, 3000);
  const MapBuildOptions options = SmallOptions();
  const std::string dir = TestDir("roundtrip");
  std::vector<std::pair<std::size_t, std::size_t>> progress;
  const MapBuildStats stats =
      BuildTiledMap(options, SourceOf(scans), dir,
                    [&](std::size_t d, std::size_t t) { progress.emplace_back(d, t); });
  ASSERT_EQ(progress.size(), scans.size());
  for (std::size_t i = 0; i < progress.size(); ++i) {
    EXPECT_EQ(progress[i], std::make_pair(i + 1, scans.size()));
  }
  EXPECT_EQ(stats.num_scans, scans.size());
  EXPECT_EQ(stats.num_points_in, scans.size() * 3000);

  // Oracle: distinct occupied voxels of the global grid (tile size is a multiple of the voxel).
  const std::vector<Eigen::Vector3d> kept = KeptPointsInMap(scans, options);
  std::set<std::tuple<long long, long long, long long>> voxels;
  for (const Eigen::Vector3d& p : kept) {
    voxels.emplace(std::floor(p.x() / 0.5), std::floor(p.y() / 0.5), std::floor(p.z() / 0.5));
  }

  TiledMap map(dir);
  EXPECT_EQ(map.tile_size_m(), 20.0);
  EXPECT_EQ(stats.num_points_out, voxels.size());
  const MapInfo info = map.Info();
  EXPECT_EQ(info.num_points, voxels.size());
  EXPECT_EQ(info.num_tiles, map.tiles().size());
  EXPECT_EQ(stats.num_tiles, map.tiles().size());

  // Metadata lists exactly the tile files on disk; names follow the tile indices.
  std::set<std::string> on_disk, listed;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (e.path().extension() == ".pcd") on_disk.insert(e.path().filename().string());
  }
  bool has_negative = false;
  for (const TileInfo& t : map.tiles()) {
    listed.insert(t.file);
    EXPECT_EQ(t.file, std::to_string(t.ix) + "_" + std::to_string(t.iy) + ".pcd");
    EXPECT_DOUBLE_EQ(t.x_min, t.ix * 20.0);
    EXPECT_DOUBLE_EQ(t.y_min, t.iy * 20.0);
    has_negative |= t.ix < 0 || t.iy < 0;
  }
  EXPECT_EQ(on_disk, listed);
  EXPECT_TRUE(has_negative);
  EXPECT_TRUE(fs::exists(fs::path(dir) / "map_projector_info.yaml"));

  // Every output point lies in its tile square; intensities are averages of [0, 1] values.
  for (int i = 0; i < int(map.tiles().size()); ++i) {
    const TileInfo& t = map.tiles()[i];
    const TilePtr tile = map.Tile(i);
    for (std::size_t k = 0; k < tile->size(); ++k) {
      const Eigen::Vector3f& p = tile->points[k];
      ASSERT_GE(p.x(), t.x_min - 1e-4);
      ASSERT_LE(p.x(), t.x_min + 20.0 + 1e-4);
      ASSERT_GE(p.y(), t.y_min - 1e-4);
      ASSERT_LE(p.y(), t.y_min + 20.0 + 1e-4);
      ASSERT_TRUE(map.Contains(p.cast<double>()));
      ASSERT_GE(tile->intensity[k], 0.0f);
      ASSERT_LE(tile->intensity[k], 1.0f);
    }
  }

  // Every kept input point has a map point within one voxel diagonal (brute force).
  const std::vector<Eigen::Vector3f> map_points = AllPoints(map);
  const double r = 0.5 * std::sqrt(3.0) + 1e-5;
  for (std::size_t i = 0; i < kept.size(); i += 7) {
    bool found = false;
    for (const Eigen::Vector3f& m : map_points) {
      if ((m.cast<double>() - kept[i]).norm() <= r) {
        found = true;
        break;
      }
    }
    ASSERT_TRUE(found) << "input point " << kept[i].transpose();
  }
}

TEST(BuildTiledMap, VoxelAveragesPositionAndIntensity) {
  PosedScan scan;
  scan.cloud.Add({5.1f, 0.1f, 0.1f}, 0.2f);
  scan.cloud.Add({5.3f, 0.3f, 0.3f}, 0.6f);    // same 0.5 m voxel
  scan.cloud.Add({-5.2f, -0.2f, 0.2f}, 1.0f);  // tile (-1, -1)
  scan.cloud.Add({0.5f, 0.0f, 0.0f}, 1.0f);    // inside min range: dropped
  MapBuildOptions options = SmallOptions();
  options.projector.type = ProjectorType::kLocalCartesian;
  options.projector.origin_latitude_deg = 48.1;
  options.projector.origin_longitude_deg = 11.5;
  const std::string dir = TestDir("average");
  const std::vector<PosedScan> scans{scan};
  BuildTiledMap(options, SourceOf(scans), dir);
  TiledMap map(dir);
  ASSERT_EQ(map.tiles().size(), 2u);
  EXPECT_EQ(map.tiles()[0].file, "-1_-1.pcd");
  EXPECT_EQ(map.tiles()[1].file, "0_0.pcd");
  const TilePtr tile = map.Tile(1);
  ASSERT_EQ(tile->size(), 1u);
  EXPECT_NEAR((tile->points[0] - Eigen::Vector3f(5.2f, 0.2f, 0.2f)).norm(), 0.0f, 1e-5f);
  EXPECT_NEAR(tile->intensity[0], 0.4f, 1e-6f);
  EXPECT_TRUE(map.georeference().georeferenced());
  EXPECT_DOUBLE_EQ(map.georeference().info().origin_latitude_deg, 48.1);
  std::ifstream meta(fs::path(dir) / "pointcloud_map_metadata.yaml");
  std::string text((std::istreambuf_iterator<char>(meta)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("x_resolution: 20.0\n"), std::string::npos) << text;
  EXPECT_NE(text.find("-1_-1.pcd: [-20.0, -20.0]\n"), std::string::npos) << text;
}

// ------------------------------------------------------------------ spatial queries

// Metadata-only map on a 30 x 30 tile grid with holes (queries never load tiles).
std::string GridMap(const std::string& name, double tile, std::set<std::pair<int, int>>* cells) {
  const std::string dir = TestDir(name);
  fs::create_directories(dir);
  std::mt19937 rng(5);
  std::ofstream out(fs::path(dir) / "pointcloud_map_metadata.yaml");
  out << "x_resolution: " << tile << "\ny_resolution: " << tile << "\n";
  for (int ix = -15; ix < 15; ++ix) {
    for (int iy = -15; iy < 15; ++iy) {
      if (rng() % 5 == 0) continue;
      cells->emplace(ix, iy);
      out << "t" << ix << "x" << iy << ".pcd: [" << ix * tile << ", " << iy * tile << "]\n";
    }
  }
  return dir;
}

double SegmentPointDistance(const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                            const Eigen::Vector2d& p) {
  const Eigen::Vector2d ab = b - a;
  const double t = std::clamp((p - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
  return (a + t * ab - p).norm();
}

bool SegmentsIntersect(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& c,
                       const Eigen::Vector2d& d) {
  const auto orient = [](const Eigen::Vector2d& p, const Eigen::Vector2d& q,
                         const Eigen::Vector2d& r) {
    const double v = (q - p).x() * (r - p).y() - (q - p).y() * (r - p).x();
    return (v > 0) - (v < 0);
  };
  return orient(a, b, c) * orient(a, b, d) <= 0 && orient(c, d, a) * orient(c, d, b) <= 0;
}

bool InConvexCcw(const std::vector<Eigen::Vector2d>& poly, const Eigen::Vector2d& p,
                 double eps = 0) {
  for (std::size_t i = 0; i < poly.size(); ++i) {
    const Eigen::Vector2d e = poly[(i + 1) % poly.size()] - poly[i], q = p - poly[i];
    if (e.x() * q.y() - e.y() * q.x() < -eps * e.norm()) return false;
  }
  return true;
}

TEST(TiledMap, TilesInRadiusMatchesOracle) {
  std::set<std::pair<int, int>> cells;
  const double tile = 10.0;
  TiledMap map(GridMap("radius", tile, &cells));
  ASSERT_EQ(map.tiles().size(), cells.size());
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> pos(-180.0, 180.0), rad(0.0, 120.0);
  for (int q = 0; q < 300; ++q) {
    const Eigen::Vector2d c(pos(rng), pos(rng));
    const double r = q % 3 == 0 ? rad(rng) : rad(rng) / 8;
    const std::vector<int> got = map.TilesInRadius({c.x(), c.y(), 3.0}, r);
    std::vector<int> want;
    for (int i = 0; i < int(map.tiles().size()); ++i) {
      const TileInfo& t = map.tiles()[i];
      const Eigen::Vector2d p0(t.x_min, t.y_min), p1(t.x_min + tile, t.y_min),
          p2(t.x_min + tile, t.y_min + tile), p3(t.x_min, t.y_min + tile);
      const bool inside = c.x() >= p0.x() && c.x() <= p2.x() && c.y() >= p0.y() && c.y() <= p2.y();
      const double d = std::min({SegmentPointDistance(p0, p1, c), SegmentPointDistance(p1, p2, c),
                                 SegmentPointDistance(p2, p3, c), SegmentPointDistance(p3, p0, c)});
      if (inside || d <= r) want.push_back(i);
    }
    ASSERT_EQ(got, want) << "query " << q;
  }
}

TEST(TiledMap, TilesInFrustumMatchesOracle) {
  std::set<std::pair<int, int>> cells;
  const double tile = 10.0;
  TiledMap map(GridMap("frustum", tile, &cells));
  const Camera camera = Camera::Pinhole(640, 480, 400.0, 400.0, 319.5, 239.5);
  std::mt19937 rng(23);
  std::uniform_real_distribution<double> pos(-120.0, 120.0), u(-1.0, 1.0), unit(0.0, 1.0);
  std::size_t returned_total = 0;
  for (int q = 0; q < 200; ++q) {
    // Camera looking roughly horizontally (OpenCV axes: z forward) with random yaw and tilt.
    const Eigen::Matrix3d map_from_cam_rot =
        (Eigen::AngleAxisd(3.14159 * u(rng), Eigen::Vector3d::UnitZ()) *
         Eigen::AngleAxisd(0.5 * u(rng), Eigen::Vector3d::UnitY()) *
         Eigen::AngleAxisd(-1.5708 + 0.6 * u(rng), Eigen::Vector3d::UnitX()))
            .toRotationMatrix();
    Eigen::Isometry3d map_from_cam = Eigen::Isometry3d::Identity();
    map_from_cam.linear() = map_from_cam_rot;
    map_from_cam.translation() = Eigen::Vector3d(pos(rng), pos(rng), 1.5);
    const Eigen::Isometry3d cam_from_map = map_from_cam.inverse();
    const double range = q % 2 ? 100.0 : 15.0 + 30 * unit(rng);
    const std::vector<int> got = map.TilesInFrustum(camera, cam_from_map, range);
    const std::vector<Eigen::Vector2d> poly = FrustumFootprint(camera, cam_from_map, range);
    ASSERT_GE(poly.size(), 3u);

    // Exact oracle: polygon vertex in square, square corner in polygon, or crossing edges.
    std::vector<int> want;
    for (int i = 0; i < int(map.tiles().size()); ++i) {
      const TileInfo& t = map.tiles()[i];
      const std::vector<Eigen::Vector2d> sq{{t.x_min, t.y_min},
                                            {t.x_min + tile, t.y_min},
                                            {t.x_min + tile, t.y_min + tile},
                                            {t.x_min, t.y_min + tile}};
      bool hit = false;
      for (const Eigen::Vector2d& v : poly) {
        hit |= v.x() >= sq[0].x() && v.x() <= sq[2].x() && v.y() >= sq[0].y() && v.y() <= sq[2].y();
      }
      for (const Eigen::Vector2d& c : sq) hit |= InConvexCcw(poly, c);
      for (std::size_t a = 0; a < poly.size() && !hit; ++a) {
        for (int b = 0; b < 4; ++b) {
          hit |= SegmentsIntersect(poly[a], poly[(a + 1) % poly.size()], sq[b], sq[(b + 1) % 4]);
        }
      }
      if (hit) want.push_back(i);
    }
    ASSERT_EQ(got, want) << "query " << q;
    ASSERT_LT(got.size(), map.tiles().size() / 2);  // a view sees a part of the map
    returned_total += got.size();

    // Points seen by the camera (random pixel, depth within range) lie in the footprint and in a
    // returned tile when their cell is mapped.
    for (int s = 0; s < 50; ++s) {
      const Eigen::Vector2d uv(-0.5 + camera.width * unit(rng), -0.5 + camera.height * unit(rng));
      const Eigen::Vector3d p =
          map_from_cam * (camera.Unproject(uv).normalized() * range * unit(rng));
      ASSERT_TRUE(InConvexCcw(poly, p.head<2>(), 1e-6));
      const std::pair<int, int> cell(int(std::floor(p.x() / tile)), int(std::floor(p.y() / tile)));
      if (!cells.count(cell)) continue;
      bool returned = false;
      for (int i : got)
        returned |= map.tiles()[i].ix == cell.first && map.tiles()[i].iy == cell.second;
      ASSERT_TRUE(returned);
    }
  }
  EXPECT_GT(returned_total, 200u * 5);
}

// ------------------------------------------------------------------ LRU cache

TEST(TiledMap, LruCacheStaysBoundedAndReloadsEqualTiles) {
  const std::vector<PosedScan> scans = RandomScans(9, 4, 2000);
  const std::string dir = TestDir("lru");
  BuildTiledMap(SmallOptions(), SourceOf(scans), dir);
  TiledMap reference(dir);  // default (large) cache
  std::vector<TilePtr> originals;
  std::size_t total_bytes = 0;
  for (int i = 0; i < int(reference.tiles().size()); ++i) {
    originals.push_back(reference.Tile(i));
    total_bytes += originals.back()->size() * 16;
  }
  ASSERT_GE(originals.size(), 6u);

  TiledMapOptions options;
  options.cache_bytes = total_bytes / 4;
  TiledMap map(dir, options);
  std::mt19937 rng(31);
  int evictions_seen = 0;
  std::size_t prev = 0;
  for (int step = 0; step < 300; ++step) {
    const int i = int(rng() % originals.size());
    const TilePtr tile = map.Tile(i);
    const std::size_t in_use = tile->size() * 16 + 1024;
    ASSERT_TRUE(map.cached_bytes() <= options.cache_bytes ||
                map.cached_bytes() <= tile->size() * 16 + sizeof(PointCloud) + 256)
        << map.cached_bytes() << " in use " << in_use;
    evictions_seen += map.cached_bytes() < prev;
    prev = map.cached_bytes();
    ASSERT_EQ(tile->points, originals[i]->points) << "tile " << i;
    ASSERT_EQ(tile->intensity, originals[i]->intensity) << "tile " << i;
  }
  EXPECT_GT(evictions_seen, 0);
  EXPECT_EQ(reference.cached_bytes() > options.cache_bytes, true);
}

// Many concurrent readers of one map directory (shards on shared storage): each reader its own
// TiledMap (a TiledMap is not thread-safe), all reading every tile at once, each equal to a
// serial read.
TEST(TiledMap, ConcurrentReadersSeeEqualTiles) {
  const std::vector<PosedScan> scans = RandomScans(10, 4, 2000);
  const std::string dir = TestDir("concurrent");
  BuildTiledMap(SmallOptions(), SourceOf(scans), dir);
  TiledMap reference(dir);
  std::vector<TilePtr> originals;
  for (int i = 0; i < int(reference.tiles().size()); ++i) originals.push_back(reference.Tile(i));
  ASSERT_GE(originals.size(), 4u);
  constexpr int kReaders = 8;
  std::vector<int> mismatches(kReaders, 0), loaded(kReaders, 0);
  std::vector<std::thread> readers;
  for (int r = 0; r < kReaders; ++r) {
    readers.emplace_back([&, r] {
      TiledMapOptions small;
      small.cache_bytes = 1;  // every access reads the file again
      TiledMap map(dir, small);
      for (int pass = 0; pass < 5; ++pass) {
        for (int k = 0; k < int(originals.size()); ++k) {
          const int i = (k + r + pass) % int(originals.size());
          const TilePtr t = map.Tile(i);
          ++loaded[r];
          mismatches[r] +=
              t->points != originals[i]->points || t->intensity != originals[i]->intensity;
        }
      }
    });
  }
  for (std::thread& t : readers) t.join();
  for (int r = 0; r < kReaders; ++r) {
    EXPECT_EQ(loaded[r], 5 * int(originals.size()));
    EXPECT_EQ(mismatches[r], 0) << "reader " << r;
  }
}

// ------------------------------------------------------------------ crash safety

TEST(BuildTiledMap, FailedBuildLeavesPreviousMapUnchanged) {
  const std::string dir = TestDir("interrupted");
  const std::vector<PosedScan> first = RandomScans(41, 3, 1500);
  const MapBuildStats stats = BuildTiledMap(SmallOptions(), SourceOf(first), dir);
  const auto before = ReadAllFiles(dir);

  const std::vector<PosedScan> second = RandomScans(42, 5, 1500);
  std::size_t last_progress = 0;
  EXPECT_THROW(BuildTiledMap(SmallOptions(), SourceOf(second, /*throw_at=*/3), dir,
                             [&](std::size_t d, std::size_t) { last_progress = d; }),
               std::runtime_error);
  EXPECT_EQ(last_progress, 3u);
  EXPECT_EQ(ReadAllFiles(dir), before);
  EXPECT_TRUE(Siblings(dir, ".tmp-").empty());
  TiledMap map(dir);
  EXPECT_EQ(map.Info().num_points, stats.num_points_out);

  // A staging dir left by a crashed build (and a stale replaced map) does not disturb the next.
  fs::create_directories(dir + ".tmp-12345-678");
  std::ofstream(dir + ".tmp-12345-678/pointcloud_map_metadata.yaml") << "x_resolution: 20.0\n";
  std::ofstream(dir + ".tmp-12345-678/0_0.pcd") << "garbage";
  fs::create_directories(dir + ".old-1-2");
  const MapBuildStats stats2 = BuildTiledMap(SmallOptions(), SourceOf(second), dir);
  EXPECT_TRUE(Siblings(dir, ".tmp-").empty());
  EXPECT_TRUE(Siblings(dir, ".old-").empty());
  TiledMap rebuilt(dir);
  EXPECT_EQ(rebuilt.Info().num_points, stats2.num_points_out);
  EXPECT_NE(ReadAllFiles(dir), before);
}

TEST(BuildTiledMap, RefusesToReplaceANonMapDirectory) {
  const std::string dir = TestDir("not_a_map");
  fs::create_directories(dir);
  std::ofstream(fs::path(dir) / "thesis.tex") << "precious";
  const std::vector<PosedScan> scans = RandomScans(1, 1, 100);
  test::ExpectError([&] { BuildTiledMap(SmallOptions(), SourceOf(scans), dir); },
                    {dir, "not a map"});
  EXPECT_TRUE(fs::exists(fs::path(dir) / "thesis.tex"));
}

TEST(MapBuildOptions, CheckNamesField) {
  MapBuildOptions o;
  o.voxel_size_m = 0.0;
  test::ExpectError([&] { o.Check(); }, {"voxel_size_m"});
  o = MapBuildOptions{};
  o.max_range_m = 0.5;
  test::ExpectError([&] { o.Check(); }, {"max_range_m"});
  o = MapBuildOptions{};
  o.carve_min_free_hits = 0;
  test::ExpectError([&] { o.Check(); }, {"carve_min_free_hits"});
}

TEST(MapBuildOptions, CarvesDynamicObjectsByDefault) {
  // Maps of real streets hold moving cars; without carving they leave ghosts in every render.
  EXPECT_TRUE(MapBuildOptions{}.carve_dynamic);
}

// ------------------------------------------------------------------ malformed input

void WriteText(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream(path) << text;
}

TEST(TiledMap, MalformedMetadataNamesFileAndField) {
  const std::string dir = TestDir("malformed");
  const fs::path meta = fs::path(dir) / "pointcloud_map_metadata.yaml";
  WriteText(meta, "y_resolution: 20.0\n0_0.pcd: [0, 0]\n");
  test::ExpectError([&] { TiledMap m(dir); }, {meta.string(), "x_resolution"});
  WriteText(meta, "x_resolution: 20.0\ny_resolution: 10.0\n");
  test::ExpectError([&] { TiledMap m(dir); }, {meta.string(), "y_resolution"});
  WriteText(meta, "x_resolution: 20.0\ny_resolution: 20.0\na.pcd: [0]\n");
  test::ExpectError([&] { TiledMap m(dir); }, {meta.string(), "a.pcd"});
  WriteText(meta, "x_resolution: 20.0\ny_resolution: 20.0\na.pcd: [5, 0]\n");
  test::ExpectError([&] { TiledMap m(dir); }, {meta.string(), "a.pcd", "grid"});
  WriteText(meta, "x_resolution: 20.0\ny_resolution: 20.0\na.pcd: [0, 0]\nb.pcd: [0, 0]\n");
  test::ExpectError([&] { TiledMap m(dir); }, {meta.string(), "b.pcd"});
  WriteText(meta, "x_resolution: [20.0\n");
  test::ExpectError([&] { TiledMap m(dir); }, {meta.string()});
  test::ExpectError([&] { TiledMap m(TestDir("absent")); }, {"pointcloud_map_metadata.yaml"});
  WriteText(meta, "x_resolution: 20.0\ny_resolution: 20.0\n");
  WriteText(fs::path(dir) / "map_projector_info.yaml", "projector_type: Mercator\n");
  test::ExpectError([&] { TiledMap m(dir); }, {"map_projector_info.yaml", "projector_type"});
}

TEST(TiledMap, ScanPosesRoundTripAndBadLinesNameFileAndLine) {
  const std::vector<PosedScan> scans = RandomScans(12, 3, 500);
  const std::string dir = TestDir("scan_poses");
  BuildTiledMap(SmallOptions(), SourceOf(scans), dir);
  {
    const TiledMap map(dir);
    ASSERT_EQ(map.scan_poses().size(), scans.size());
    for (std::size_t i = 0; i < scans.size(); ++i) {
      EXPECT_TRUE(map.scan_poses()[i].isApprox(scans[i].map_from_lidar, 1e-12)) << "scan " << i;
    }
  }
  const fs::path poses = fs::path(dir) / "scan_poses.txt";
  WriteText(poses, "1 0 0 0 0 1 0 0 0 0 1\n");
  test::ExpectError([&] { TiledMap m(dir); }, {poses.string(), "line 1", "12"});
  WriteText(poses, "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1 nan\n");
  test::ExpectError([&] { TiledMap m(dir); }, {poses.string(), "line 2"});
  WriteText(poses, "1 0 0 0 0 1 0 0 0 0 1 0 7\n");
  test::ExpectError([&] { TiledMap m(dir); },
                    {poses.string(), "line 1", "expected 12 numbers, found 13"});
  WriteText(poses, "2 0 0 0 0 1 0 0 0 0 1 0\n");
  test::ExpectError([&] { TiledMap m(dir); }, {poses.string(), "line 1"});
  fs::remove(poses);  // optional: maps from elsewhere have none
  EXPECT_TRUE(TiledMap(dir).scan_poses().empty());
}

TEST(TiledMap, MissingAndCorruptTilesNameTheFile) {
  const std::string dir = TestDir("bad_tiles");
  WriteText(fs::path(dir) / "pointcloud_map_metadata.yaml",
            "x_resolution: 20.0\ny_resolution: 20.0\nmissing_tile.pcd: [0, 0]\ncorrupt_tile.pcd: "
            "[20, 0]\n");
  WriteText(fs::path(dir) / "corrupt_tile.pcd", "# .PCD v0.7\nFIELDS x y\nthis is not a pcd\n");
  TiledMap map(dir);  // tiles load lazily
  ASSERT_EQ(map.tiles().size(), 2u);
  EXPECT_FALSE(map.georeference().georeferenced());  // no projector info: Local
  test::ExpectError([&] { map.Tile(0); }, {"missing_tile.pcd"});
  test::ExpectError([&] { map.Tile(1); }, {"corrupt_tile.pcd"});
  EXPECT_THROW(map.Tile(2), std::out_of_range);
  EXPECT_EQ(map.cached_bytes(), 0u);
}

TEST(TiledMap, ReadsForeignAutowareMap) {
  const std::string dir = TestDir("autoware");
  WriteText(fs::path(dir) / "pointcloud_map_metadata.yaml",
            "x_resolution: 50\ny_resolution: 50\npointcloud_map_A.pcd: [100, -50]\n"
            "pointcloud_map_B.pcd: [150, -50]\n");
  PointCloud a, b;
  a.Add({120.0f, -20.0f, 1.0f}, 0.5f);
  b.Add({160.0f, -30.0f, 2.0f}, 0.25f);
  b.Add({170.0f, -10.0f, 3.0f}, 0.75f);
  WritePcdBinary((fs::path(dir) / "pointcloud_map_A.pcd").string(), a);
  WritePcdBinary((fs::path(dir) / "pointcloud_map_B.pcd").string(), b);
  TiledMap map(dir);
  EXPECT_EQ(map.tile_size_m(), 50.0);
  ASSERT_EQ(map.tiles().size(), 2u);
  EXPECT_EQ(map.tiles()[0].ix, 2);
  EXPECT_EQ(map.tiles()[0].iy, -1);
  EXPECT_TRUE(map.Contains({199.0, -1.0, 0.0}));
  EXPECT_FALSE(map.Contains({201.0, -1.0, 0.0}));
  const MapInfo info = map.Info();
  EXPECT_EQ(info.num_points, 3u);
  EXPECT_NEAR(info.min_in_map.x(), 120.0, 1e-5);
  EXPECT_NEAR(info.max_in_map.z(), 3.0, 1e-5);
  EXPECT_EQ(map.TilesInRadius({140.0, -25.0, 0.0}, 5.0), std::vector<int>{0});
  EXPECT_EQ(map.TilesInRadius({140.0, -25.0, 0.0}, 10.5), (std::vector<int>{0, 1}));
}

// ------------------------------------------------------------------ dynamic-object carving

enum class Label { kGround, kWall, kCar };

struct Box {
  Eigen::Vector3d lo, hi;
};

// Slab test: distance along a unit ray to an axis-aligned box, or +inf.
double RayBox(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const Box& b) {
  double t0 = 0.0, t1 = 1e30;
  for (int k = 0; k < 3; ++k) {
    if (std::abs(d[k]) < 1e-12) {
      if (o[k] < b.lo[k] || o[k] > b.hi[k]) return 1e30;
      continue;
    }
    double a = (b.lo[k] - o[k]) / d[k], c = (b.hi[k] - o[k]) / d[k];
    if (a > c) std::swap(a, c);
    t0 = std::max(t0, a);
    t1 = std::min(t1, c);
  }
  return t0 <= t1 ? t0 : 1e30;
}

// Spinning LiDAR (32 beams, -24..+4 deg, 1 deg azimuth) at height 1.8 m driving along +x past a
// wall (y = 12, 4 m high); a parked car (its body 0.4..1.7 m above the ground) is present only
// in the first three scans. Labels follow the surface each ray hit.
std::vector<PosedScan> CarScene(std::vector<std::vector<Label>>* labels) {
  const Box wall{{-60.0, 12.0, 0.0}, {90.0, 12.3, 4.0}};
  const Box car{{8.0, 3.5, 0.4}, {12.5, 5.3, 1.7}};
  std::mt19937 rng(77);
  std::normal_distribution<double> noise(0.0, 0.01);
  std::vector<PosedScan> scans;
  for (int s = 0; s < 12; ++s) {
    PosedScan scan;
    const Eigen::Vector3d sensor(2.0 * s, 0.0, 1.8);
    scan.map_from_lidar = Eigen::Translation3d(sensor) * Eigen::Isometry3d::Identity();
    std::vector<Label> scan_labels;
    for (int beam = 0; beam < 32; ++beam) {
      const double el = (-24.0 + 28.0 * beam / 31.0) * M_PI / 180.0;
      for (int az = 0; az < 360; ++az) {
        const double a = az * M_PI / 180.0;
        const Eigen::Vector3d d(std::cos(el) * std::cos(a), std::cos(el) * std::sin(a),
                                std::sin(el));
        double t = d.z() < 0 ? -sensor.z() / d.z() : 1e30;
        Label label = Label::kGround;
        const double t_wall = RayBox(sensor, d, wall);
        if (t_wall < t) t = t_wall, label = Label::kWall;
        const double t_car = s < 3 ? RayBox(sensor, d, car) : 1e30;
        if (t_car < t) t = t_car, label = Label::kCar;
        if (t > 40.0) continue;
        const Eigen::Vector3d p = d * (t + noise(rng));
        scan.cloud.Add(p.cast<float>(), label == Label::kWall ? 0.8f : 0.3f);
        scan_labels.push_back(label);
      }
    }
    scans.push_back(std::move(scan));
    labels->push_back(std::move(scan_labels));
  }
  return scans;
}

struct CarveResult {
  double car_removed = 0.0;  // fraction of car input points without a map point nearby
  double static_kept = 0.0;  // fraction of wall/ground input points with one
  MapBuildStats stats;
};

// The car scene's build: 0.1 m voxels, 40 m range, carving on.
MapBuildOptions CarSceneOptions() {
  MapBuildOptions options;
  options.voxel_size_m = 0.1;
  options.max_range_m = 40.0;
  return options;
}

CarveResult BuildCarScene(bool carve) {
  std::vector<std::vector<Label>> labels;
  const std::vector<PosedScan> scans = CarScene(&labels);
  MapBuildOptions options = CarSceneOptions();
  options.carve_dynamic = carve;
  const std::string dir = TestDir(carve ? "carve_on" : "carve_off");
  CarveResult result;
  result.stats = BuildTiledMap(options, SourceOf(scans), dir);
  TiledMap map(dir);
  const PointGrid grid(AllPoints(map), 0.2);
  const double r = 0.1 * std::sqrt(3.0) + 1e-4;
  std::size_t car = 0, car_removed = 0, stat = 0, stat_kept = 0;
  for (std::size_t s = 0; s < scans.size(); ++s) {
    for (std::size_t i = 0; i < scans[s].cloud.size(); i += 3) {
      if (scans[s].cloud.points[i].norm() < options.min_range_m) continue;
      const bool near =
          grid.AnyWithin(scans[s].map_from_lidar * scans[s].cloud.points[i].cast<double>(), r);
      if (labels[s][i] == Label::kCar) {
        ++car;
        car_removed += !near;
      } else {
        ++stat;
        stat_kept += near;
      }
    }
  }
  EXPECT_GT(car, 200u);
  result.car_removed = double(car_removed) / car;
  result.static_kept = double(stat_kept) / stat;
  return result;
}

TEST(BuildTiledMap, CarvingRemovesTheParkedCarAndKeepsStaticSurfaces) {
  const CarveResult carved = BuildCarScene(true);
  RecordProperty("car_removed", std::to_string(carved.car_removed));
  RecordProperty("static_kept", std::to_string(carved.static_kept));
  EXPECT_GE(carved.car_removed, 0.90);
  EXPECT_GE(carved.static_kept, 0.95);
  EXPECT_GT(carved.stats.num_points_carved, 0u);
  EXPECT_EQ(carved.stats.num_points_out + carved.stats.num_points_carved,
            BuildCarScene(false).stats.num_points_out);
}

TEST(MergeScans, HoldsThePointsBuildTiledMapWrites) {
  std::vector<std::vector<Label>> labels;
  const std::vector<PosedScan> scans = CarScene(&labels);
  const MapBuildOptions options = CarSceneOptions();
  const std::string dir = TestDir("merge_scans");
  const MapBuildStats built = BuildTiledMap(options, SourceOf(scans), dir);
  TiledMap map(dir);
  MapBuildStats merged_stats;
  const PointCloud merged = MergeScans(options, SourceOf(scans), &merged_stats);
  EXPECT_GT(merged_stats.num_points_carved, 0u);  // the car
  EXPECT_EQ(merged_stats.num_points_carved, built.num_points_carved);
  EXPECT_EQ(merged_stats.num_points_out, built.num_points_out);
  EXPECT_EQ(merged_stats.num_tiles, built.num_tiles);
  EXPECT_EQ(merged_stats.num_points_in, built.num_points_in);
  const std::vector<Eigen::Vector3f> a = Sorted(AllPoints(map));
  const std::vector<Eigen::Vector3f> b = Sorted(merged.points);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) ASSERT_EQ(a[i], b[i]) << i;
  EXPECT_EQ(merged.intensity.size(), merged.points.size());
}

// ------------------------------------------------------------------ each scan's own points

TEST(BuildTiledMap, KeepsEachScansOwnPointsAsAOneScanMapHoldsThem) {
  const std::vector<PosedScan> scans = RandomScans(5, 4, 2000);
  const MapBuildOptions options = SmallOptions();  // voxels of 0.5 m: some merge within a scan
  ASSERT_TRUE(options.keep_scans);                 // the default
  const std::string dir = TestDir("keep_scans");
  const MapBuildStats stats = BuildTiledMap(options, SourceOf(scans), dir);
  EXPECT_EQ(stats.num_scan_clouds, 4u);
  TiledMap map(dir);
  ASSERT_TRUE(map.has_scan_clouds());
  ASSERT_EQ(map.scan_poses().size(), 4u);
  std::size_t total = 0;
  for (std::size_t k = 0; k < scans.size(); ++k) {
    // Oracle: the map built from scan k alone.
    const std::string one_dir = TestDir("keep_scans_one_" + std::to_string(k));
    BuildTiledMap(options, SourceOf({scans[k]}), one_dir);
    TiledMap one(one_dir);
    const std::vector<Eigen::Vector3f> expected = Sorted(AllPoints(one));
    const TilePtr cloud = map.ScanCloud(k);
    const std::vector<Eigen::Vector3f> got = Sorted(cloud->points);
    ASSERT_EQ(got.size(), expected.size()) << "scan " << k;
    for (std::size_t i = 0; i < got.size(); ++i) ASSERT_EQ(got[i], expected[i]) << k << " " << i;
    EXPECT_EQ(cloud->intensity.size(), cloud->points.size());
    total += got.size();
  }
  // Voxels shared by two scans are one point in the tiles, one per scan in the scan clouds.
  EXPECT_GE(total, stats.num_points_out);
  EXPECT_THROW(map.ScanCloud(4), std::out_of_range);
}

TEST(TiledMap, NearestScansAreTheClosestSensorsInOrder) {
  const std::vector<PosedScan> scans = RandomScans(6, 7, 50);
  const std::string dir = TestDir("nearest_scans");
  BuildTiledMap(SmallOptions(), SourceOf(scans), dir);
  TiledMap map(dir);
  std::mt19937 rng(8);
  std::uniform_real_distribution<double> u(-40.0, 40.0);
  for (int trial = 0; trial < 20; ++trial) {
    const Eigen::Vector3d c(u(rng), u(rng), 0.1 * u(rng));
    std::vector<std::pair<double, std::size_t>> oracle;
    for (std::size_t k = 0; k < scans.size(); ++k)
      oracle.emplace_back((scans[k].map_from_lidar.translation() - c).norm(), k);
    std::sort(oracle.begin(), oracle.end());
    const std::vector<std::size_t> nearest = map.NearestScans(c, 3);
    ASSERT_EQ(nearest.size(), 3u);
    for (std::size_t i = 0; i < 3; ++i) EXPECT_EQ(nearest[i], oracle[i].second) << trial;
  }
  EXPECT_EQ(map.NearestScans(Eigen::Vector3d::Zero(), 20).size(), scans.size());
  EXPECT_TRUE(map.NearestScans(Eigen::Vector3d::Zero(), 0).empty());
}

TEST(BuildTiledMap, ScanCloudsAreCarvedAsTheTiles) {
  std::vector<std::vector<Label>> labels;
  const std::vector<PosedScan> scans = CarScene(&labels);
  const MapBuildOptions options = CarSceneOptions();
  const std::string dir = TestDir("scan_clouds_carved");
  BuildTiledMap(options, SourceOf(scans), dir);
  TiledMap map(dir);
  const PointGrid tiles(AllPoints(map), 0.2);
  // The car is in the first three scans only: the carver of all scans removes it from theirs.
  const double r = 0.1 * std::sqrt(3.0) + 1e-4;
  for (std::size_t s = 0; s < 3; ++s) {
    const PointGrid own(map.ScanCloud(s)->points, 0.2);
    std::size_t car = 0, car_kept = 0, stat = 0, stat_kept = 0;
    for (std::size_t i = 0; i < scans[s].cloud.size(); i += 3) {
      if (scans[s].cloud.points[i].norm() < options.min_range_m) continue;
      const Eigen::Vector3d p = scans[s].map_from_lidar * scans[s].cloud.points[i].cast<double>();
      const bool kept = own.AnyWithin(p, r);
      if (labels[s][i] == Label::kCar) {
        ++car;
        car_kept += kept;
      } else {
        ++stat;
        stat_kept += kept;
      }
    }
    ASSERT_GT(car, 50u) << s;
    EXPECT_LE(double(car_kept) / car, 0.10) << s;
    EXPECT_GE(double(stat_kept) / stat, 0.95) << s;
  }
  // Every scan-cloud point lies where the tiles have one (the tiles average shared voxels).
  for (std::size_t s = 0; s < scans.size(); s += 5) {
    for (const Eigen::Vector3f& p : map.ScanCloud(s)->points)
      ASSERT_TRUE(tiles.AnyWithin(p.cast<double>(), 2 * r)) << s;
  }
}

TEST(BuildTiledMap, WithoutKeepScansTheMapHasNoScanClouds) {
  MapBuildOptions options = SmallOptions();
  options.keep_scans = false;
  const std::vector<PosedScan> scans = RandomScans(7, 2, 200);
  const std::string dir = TestDir("no_scan_clouds");
  EXPECT_EQ(BuildTiledMap(options, SourceOf(scans), dir).num_scan_clouds, 0u);
  TiledMap map(dir);
  EXPECT_EQ(map.scan_poses().size(), 2u);
  EXPECT_FALSE(map.has_scan_clouds());
  EXPECT_FALSE(fs::exists(fs::path(dir) / "scans"));
  EXPECT_THROW(map.ScanCloud(0), std::out_of_range);
}

TEST(TiledMap, MissingAndCorruptScanCloudsNameTheFile) {
  const std::vector<PosedScan> scans = RandomScans(9, 2, 200);
  const std::string dir = TestDir("bad_scan_clouds");
  BuildTiledMap(SmallOptions(), SourceOf(scans), dir);
  fs::remove(fs::path(dir) / "scans" / "000000.pcd");
  WriteText(fs::path(dir) / "scans" / "000001.pcd", "# .PCD v0.7\nFIELDS x y\nnot a pcd\n");
  TiledMap map(dir);
  ASSERT_TRUE(map.has_scan_clouds());
  test::ExpectError([&] { map.ScanCloud(0); }, {"000000.pcd", "missing"});
  test::ExpectError([&] { map.ScanCloud(1); }, {"000001.pcd"});
}

TEST(BuildTiledMap, WithoutCarvingTheCarStays) {
  const CarveResult plain = BuildCarScene(false);
  EXPECT_EQ(plain.car_removed, 0.0);
  EXPECT_EQ(plain.static_kept, 1.0);
  EXPECT_EQ(plain.stats.num_points_carved, 0u);
}

}  // namespace
}  // namespace camreloc
