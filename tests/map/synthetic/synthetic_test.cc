// Synthetic world: config parsing, the ray-casting index against a brute-force oracle, LiDAR points
// on the analytic surfaces, camera/LiDAR material agreement through the written calibration,
// pose chaining through poses.txt, determinism and the camera/LiDAR modality gap.
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <sstream>
#include <unordered_map>

#include "map/io/frames_io.h"
#include "map/synthetic/synthetic_dataset.h"
#include "test_support.h"

namespace camreloc {
namespace {

namespace fs = std::filesystem;
using Eigen::Isometry3d;
using Eigen::Vector3d;

// A small world that exercises a left turn: 6 scans 3 m apart, 32 beams, the KITTI-size camera
// (a third-size camera puts thin paint lines and window frames below a pixel: ~95 % agreement).
SyntheticDatasetOptions SmallOptions() {
  SyntheticDatasetOptions o;
  o.seed = 42;
  o.trajectory.num_scans = 6;
  o.trajectory.scan_spacing_m = 3.0;
  o.trajectory.start_before_intersection_m = 8.0;
  o.trajectory.turns = "L";
  o.lidar.num_beams = 32;
  o.lidar.fov_up_deg = 10.0;
  o.lidar.fov_down_deg = -30.0;
  o.lidar.horizontal_resolution_deg = 0.4;
  o.lidar.max_range_m = 60.0;
  o.scene.patch_probability = 0.6;
  o.write_depth = true;
  QueryCameraSpec pole;
  pole.name = "pole_6m";
  pole.frame = 2;
  pole.lateral_offset_m = -6.5;
  pole.height_m = 6.0;
  pole.pitch_deg = 20.0;
  o.queries.push_back(pole);
  return o;
}

fs::path TempDir(const std::string& name) {
  return test::TempDir("synthetic", name, /*fresh=*/true);
}

// Rounded pixel of camera point p (at least 1 m ahead) through the 3x4 projection P, inside an
// image of `size`; false otherwise.
template <typename Projection>
bool PixelOf(const Projection& P, const Vector3d& p, const cv::Size& size, int* u, int* v) {
  if (p.z() < 1.0) return false;
  const Eigen::Vector3d uvw = P * p.homogeneous();
  *u = static_cast<int>(std::lround(uvw.x() / uvw.z()));
  *v = static_cast<int>(std::lround(uvw.y() / uvw.z()));
  return *u >= 0 && *v >= 0 && *u < size.width && *v < size.height;
}

std::string ReadFile(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// calib.txt / poses.txt lines "NAME: 12 numbers" / "12 numbers" as 3x4 -> 4x4 transforms.
Eigen::Matrix<double, 3, 4> ParseRow34(std::istream& in) {
  Eigen::Matrix<double, 3, 4> m;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) in >> m(r, c);
  }
  return m;
}

std::map<std::string, Eigen::Matrix<double, 3, 4>> ReadCalib(const fs::path& path) {
  std::ifstream in(path);
  std::map<std::string, Eigen::Matrix<double, 3, 4>> out;
  std::string key;
  while (in >> key) out[key.substr(0, key.size() - 1)] = ParseRow34(in);
  return out;
}

Isometry3d ToIsometry(const Eigen::Matrix<double, 3, 4>& m) {
  Isometry3d T = Isometry3d::Identity();
  T.matrix().topRows<3>() = m;
  return T;
}

std::vector<Isometry3d> ReadPoses(const fs::path& path) {
  std::ifstream in(path);
  std::vector<Isometry3d> poses;
  while (in >> std::ws && !in.eof()) poses.push_back(ToIsometry(ParseRow34(in)));
  return poses;
}

struct Scan {
  std::vector<Eigen::Vector3f> points;
  std::vector<float> intensity;
  std::vector<std::uint8_t> material;
};

Scan ReadScanFiles(const fs::path& dir, const std::string& name) {
  const std::string bin = ReadFile(dir / "velodyne" / (name + ".bin"));
  const std::string mat = ReadFile(dir / "velodyne_material" / (name + ".u8"));
  Scan s;
  const std::size_t n = bin.size() / 16;
  EXPECT_EQ(bin.size(), n * 16);
  EXPECT_EQ(mat.size(), n);
  std::vector<float> raw(n * 4);
  std::memcpy(raw.data(), bin.data(), n * 16);
  for (std::size_t i = 0; i < n; ++i) {
    s.points.emplace_back(raw[4 * i], raw[4 * i + 1], raw[4 * i + 2]);
    s.intensity.push_back(raw[4 * i + 3]);
    s.material.push_back(static_cast<std::uint8_t>(mat[i]));
  }
  return s;
}

// Writes SmallOptions() once per test binary run.
const fs::path& SmallDataset() {
  static const fs::path dir = [] {
    const fs::path d = TempDir("small");
    SyntheticDatasetOptions o = SmallOptions();
    o.num_threads = 2;
    WriteSyntheticDataset(o, d.string());
    return d;
  }();
  return dir;
}

// Removes the shared dataset after the last test.
class RemoveSmallDataset : public ::testing::Environment {
 public:
  void TearDown() override { fs::remove_all(TempDir("small")); }
};
const auto* const kCleanup = ::testing::AddGlobalTestEnvironment(new RemoveSmallDataset);

TEST(SyntheticConfig, DefaultSceneParsesAndRoundTrips) {
  const std::string path = std::string(CAMRELOC_SOURCE_DIR) + "/data/default_scene.json";
  const SyntheticDatasetOptions o = ParseSyntheticDatasetOptions(ReadFile(path), path);
  EXPECT_GE(o.trajectory.num_scans, 10);
  EXPECT_FALSE(o.queries.empty());
  const std::string text = SyntheticDatasetOptionsToJson(o);
  EXPECT_EQ(SyntheticDatasetOptionsToJson(ParseSyntheticDatasetOptions(text, "roundtrip")), text);
}

TEST(SyntheticConfig, ErrorsNameTheField) {
  auto message = [](const std::string& text) {
    try {
      ParseSyntheticDatasetOptions(text, "cfg.json");
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message(R"({"lidar": {"num_beam": 64}})").find("cfg.json: lidar.num_beam: unknown key"),
            std::string::npos);
  EXPECT_NE(message(R"({"lidar": {"num_beams": 20}})").find("lidar.num_beams"), std::string::npos);
  EXPECT_NE(message(R"({"trajectory": {"turns": "LX"}})").find("trajectory.turns"),
            std::string::npos);
  EXPECT_NE(message(R"({"camera": {"fx": "a"}})").find("camera.fx: wrong type"), std::string::npos);
  EXPECT_NE(message(R"({"queries": [{"name": "a", "frame": 1000}]})").find("queries[0].frame"),
            std::string::npos);
  EXPECT_NE(message("{").find("not valid JSON"), std::string::npos);
}

// The grid traversal must return exactly what testing every primitive returns (one huge cell).
TEST(SyntheticScene, GridMatchesBruteForce) {
  SyntheticSceneOptions options;
  const Eigen::AlignedBox2d region(Eigen::Vector2d(-20, -20), Eigen::Vector2d(20, 20));
  const SyntheticScene scene = SyntheticScene::Generate(options, 3, region);
  options.grid_cell_m = 1000.0;
  const SyntheticScene oracle = SyntheticScene::Generate(options, 3, region);
  ASSERT_GT(scene.primitives().size(), 100u);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int hits = 0, above_on_objects = 0;
  for (int i = 0; i < 3000; ++i) {
    const bool from_above = i % 4 == 0;  // above the tallest building, looking down
    const Vector3d o(40 * u(rng), 40 * u(rng), from_above ? 40.0 : 1.0 + 5.0 * (u(rng) + 1.0));
    const Vector3d d = Vector3d(u(rng), u(rng), from_above ? -1.0 : 0.4 * u(rng)).normalized();
    RayHit a, b;
    const bool ha = scene.Intersect(o, d, 1e-6, 200.0, &a);
    const bool hb = oracle.Intersect(o, d, 1e-6, 200.0, &b);
    ASSERT_EQ(ha, hb) << "ray " << i;
    if (!ha) continue;
    ++hits;
    above_on_objects += from_above && a.primitive >= 0;
    EXPECT_NEAR(a.t, b.t, 1e-9) << "ray " << i;
    // The hit point lies on a surface (an independent analytic check of the intersection).
    EXPECT_LT(scene.DistanceToSurface(o + a.t * d), 1e-6) << "ray " << i;
    EXPECT_EQ(a.primitive, b.primitive) << "ray " << i;
  }
  EXPECT_GT(hits, 1000);
  EXPECT_GT(above_on_objects, 100);  // roofs, plinths, trees seen from above
}

TEST(SyntheticLidar, PointsLieOnSurfaces) {
  SyntheticDatasetOptions o = SmallOptions();
  o.lidar.range_noise_m = 0.0;
  const SyntheticWorld exact(o);
  const Isometry3d world_from_lidar = exact.world_from_lidar(1);
  const SimulatedScan scan = exact.Scan(1);
  ASSERT_GT(scan.cloud.size(), 10000u);
  double worst = 0.0;
  for (std::size_t i = 0; i < scan.cloud.size(); ++i) {
    const MaterialId m = static_cast<MaterialId>(scan.material[i]);
    if (GetMaterialInfo(m).range_jitter_m > 0) continue;  // porous: jitter by design
    const Vector3d p = world_from_lidar * scan.cloud.points[i].cast<double>();
    worst = std::max(worst, exact.scene().DistanceToSurface(p));
  }
  EXPECT_LT(worst, 1e-3);  // float storage of the point

  o.lidar.range_noise_m = 0.03;
  const SyntheticWorld noisy(o);
  const SimulatedScan noisy_scan = noisy.Scan(1);
  std::size_t n = 0, within_3sigma = 0, beyond_tenth_sigma = 0;
  for (std::size_t i = 0; i < noisy_scan.cloud.size(); ++i) {
    const MaterialId m = static_cast<MaterialId>(noisy_scan.material[i]);
    if (GetMaterialInfo(m).range_jitter_m > 0) continue;
    const double d = noisy.scene().DistanceToSurface(world_from_lidar *
                                                     noisy_scan.cloud.points[i].cast<double>());
    ++n;
    within_3sigma += d <= 3 * o.lidar.range_noise_m;
    beyond_tenth_sigma += d > 0.1 * o.lidar.range_noise_m;
  }
  EXPECT_GT(static_cast<double>(within_3sigma) / n, 0.99);
  EXPECT_GT(static_cast<double>(beyond_tenth_sigma) / n, 0.5);  // the noise is really there
}

TEST(SyntheticDataset, KittiLayout) {
  const fs::path& dir = SmallDataset();
  for (const char* f :
       {"calib.txt", "poses.txt", "times.txt", "queries.json", "materials.json",
        "synth_config.json", "velodyne/000005.bin", "image_2/000005.png",
        "velodyne_material/000005.u8", "image_2_material/000005.png", "queries/pole_6m.png"}) {
    EXPECT_TRUE(fs::exists(dir / f)) << f;
  }
  const auto calib = ReadCalib(dir / "calib.txt");
  for (const char* k : {"P0", "P1", "P2", "P3", "Tr"}) EXPECT_EQ(calib.count(k), 1u) << k;
  const std::vector<Isometry3d> poses = ReadPoses(dir / "poses.txt");
  ASSERT_EQ(poses.size(), 6u);
  EXPECT_TRUE(poses[0].isApprox(Isometry3d::Identity(), 1e-9));
  const Scan scan = ReadScanFiles(dir, "000002");
  for (float i : scan.intensity) ASSERT_TRUE(i >= 0.0f && i <= 1.0f);
  const cv::Mat image = cv::imread((dir / "image_2/000002.png").string(), cv::IMREAD_UNCHANGED);
  EXPECT_EQ(image.cols, 1242);
  EXPECT_EQ(image.rows, 375);
  EXPECT_EQ(image.channels(), 3);
}

// The project's KITTI odometry reader sees the exact ground truth: map_from_lidar = Tr^-1 pose Tr.
TEST(SyntheticDataset, LoadFramesReadsGroundTruth) {
  const fs::path& dir = SmallDataset();
  const std::vector<Frame> frames = LoadFrames(dir.string());
  ASSERT_EQ(frames.size(), 6u);
  const SyntheticWorld world(SmallOptions());
  for (int k = 0; k < 6; ++k) {
    ASSERT_TRUE(frames[k].map_from_lidar.has_value()) << k;
    EXPECT_TRUE(frames[k].map_from_lidar->isApprox(world.map_from_lidar(k), 1e-9)) << k;
    EXPECT_TRUE(frames[k].cam_from_lidar.isApprox(world.cam_from_lidar(), 1e-9)) << k;
    EXPECT_EQ(frames[k].camera.width, 1242);
    EXPECT_NEAR(frames[k].camera.fx, world.options().camera.fx, 1e-6);
  }
}

// Projecting a scan with the written Tr and P2 lands on the same material in the camera.
TEST(SyntheticDataset, ProjectedScanMatchesCameraMaterial) {
  const fs::path& dir = SmallDataset();
  const auto calib = ReadCalib(dir / "calib.txt");
  const Isometry3d cam_from_lidar = ToIsometry(calib.at("Tr"));
  for (const char* name : {"000000", "000003"}) {
    const Scan scan = ReadScanFiles(dir, name);
    const cv::Mat material = cv::imread(
        (dir / "image_2_material" / (std::string(name) + ".png")).string(), cv::IMREAD_UNCHANGED);
    const cv::Mat depth = cv::imread(
        (dir / "image_2_depth" / (std::string(name) + ".png")).string(), cv::IMREAD_UNCHANGED);
    ASSERT_EQ(material.type(), CV_8U);
    ASSERT_EQ(depth.type(), CV_16U);
    std::size_t visible = 0, agree = 0;
    for (std::size_t i = 0; i < scan.points.size(); ++i) {
      const Vector3d p = cam_from_lidar * scan.points[i].cast<double>();
      int u, v;
      if (!PixelOf(calib.at("P2"), p, material.size(), &u, &v)) continue;
      const double z_img = depth.at<std::uint16_t>(v, u) / 256.0;
      if (std::abs(z_img - p.z()) > 0.1 + 0.03 * p.z()) continue;  // occluded for the camera
      ++visible;
      agree += material.at<std::uint8_t>(v, u) == scan.material[i];
    }
    EXPECT_GT(visible, 2000u) << name;
    EXPECT_GE(static_cast<double>(agree) / visible, 0.95) << name;
    RecordProperty(std::string("agreement_") + name,
                   std::to_string(static_cast<double>(agree) / visible));
  }
}

// Point-to-plane residuals of scan k against scan 0 in the map frame (map_from_lidar = Tr^-1 pose
// Tr) on planar materials: median and 90th percentile (m).
std::pair<double, double> PlaneResiduals(const Scan& ref, const Isometry3d& map_from_ref,
                                         const Scan& scan, const Isometry3d& map_from_scan) {
  auto key = [](const Vector3d& p) {
    const Eigen::Vector3i c = (p / 0.4).array().floor().template cast<int>();
    return (static_cast<std::int64_t>(c.x()) * 73856093) ^
           (static_cast<std::int64_t>(c.y()) * 19349663) ^
           (static_cast<std::int64_t>(c.z()) * 83492791);
  };
  std::unordered_map<std::int64_t, std::vector<Vector3d>> grid;
  for (const auto& p : ref.points) {
    const Vector3d q = map_from_ref * p.cast<double>();
    grid[key(q)].push_back(q);
  }
  std::vector<double> residuals;
  for (std::size_t i = 0; i < scan.points.size(); i += 3) {
    const auto m = static_cast<MaterialId>(scan.material[i]);
    if (m != MaterialId::kAsphalt && m != MaterialId::kSidewalk && m != MaterialId::kBrickFacade &&
        m != MaterialId::kPlasterFacade && m != MaterialId::kConcreteFacade &&
        m != MaterialId::kDarkCladding) {
      continue;
    }
    if (scan.points[i].norm() > 25.0f) continue;
    const Vector3d q = map_from_scan * scan.points[i].cast<double>();
    const auto it = grid.find(key(q));
    if (it == grid.end() || it->second.size() < 8) continue;
    Vector3d mean = Vector3d::Zero();
    for (const auto& p : it->second) mean += p;
    mean /= it->second.size();
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    for (const auto& p : it->second) cov += (p - mean) * (p - mean).transpose();
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
    if (eig.eigenvalues()(0) > 0.05 * eig.eigenvalues()(1)) continue;  // not planar
    residuals.push_back(std::abs(eig.eigenvectors().col(0).dot(q - mean)));
  }
  if (residuals.size() < 500) return {1e9, 1e9};
  std::sort(residuals.begin(), residuals.end());
  return {residuals[residuals.size() / 2], residuals[residuals.size() * 9 / 10]};
}

TEST(SyntheticDataset, PosesChainInTheMapFrame) {
  const fs::path& dir = SmallDataset();
  const Isometry3d tr = ToIsometry(ReadCalib(dir / "calib.txt").at("Tr"));
  const std::vector<Isometry3d> poses = ReadPoses(dir / "poses.txt");
  const Scan ref = ReadScanFiles(dir, "000000");
  for (int k : {2, 4}) {  // in and after the left turn
    const Scan scan = ReadScanFiles(dir, "00000" + std::to_string(k));
    const auto [median, p90] = PlaneResiduals(ref, poses[0] * tr, scan, poses[k] * tr);
    EXPECT_LT(median, 0.03) << "frame " << k;
    EXPECT_LT(p90, 0.1) << "frame " << k;  // the map voxel size
    // Negative control: a 0.3 m error in the pose must show.
    Isometry3d wrong = poses[k];
    wrong.translation() += Vector3d(0.3, 0.3, 0.0);  // cam0 frame: right, down
    EXPECT_GT(PlaneResiduals(ref, poses[0] * tr, scan, wrong * tr).first, 0.08) << "frame " << k;
  }
}

TEST(SyntheticDataset, DeterministicForAnyThreadCount) {
  SyntheticDatasetOptions o = SmallOptions();
  o.trajectory.num_scans = 2;
  o.queries[0].frame = 1;
  o.camera = o.camera.Scaled(1.0 / 3.0);
  const fs::path a = TempDir("det_a"), b = TempDir("det_b");
  o.num_threads = 1;
  WriteSyntheticDataset(o, a.string());
  o.num_threads = 2;
  WriteSyntheticDataset(o, b.string());
  std::size_t files = 0;
  for (const auto& entry : fs::recursive_directory_iterator(a)) {
    if (!entry.is_regular_file()) continue;
    const fs::path rel = fs::relative(entry.path(), a);
    ASSERT_TRUE(fs::exists(b / rel)) << rel;
    EXPECT_EQ(ReadFile(entry.path()), ReadFile(b / rel)) << rel;
    ++files;
  }
  EXPECT_GE(files, 14u);
  // A different seed gives a different world.
  o.seed = 43;
  const fs::path c = TempDir("det_c");
  WriteSyntheticDataset(o, c.string());
  EXPECT_NE(ReadFile(a / "velodyne/000000.bin"), ReadFile(c / "velodyne/000000.bin"));
  // A folder that is not a synth output is never overwritten.
  const fs::path foreign = TempDir("foreign");
  fs::create_directories(foreign);
  std::ofstream(foreign / "precious.txt") << "x";
  EXPECT_THROW(WriteSyntheticDataset(o, foreign.string()), std::runtime_error);
  for (const auto& d : {a, b, c, foreign}) fs::remove_all(d);
}

// Camera brightness and LiDAR intensity are not one function of each other: some material pair is
// ordered one way by the camera and the other way by the LiDAR.
TEST(SyntheticDataset, ModalityGap) {
  const fs::path& dir = SmallDataset();
  const auto calib = ReadCalib(dir / "calib.txt");
  const Isometry3d cam_from_lidar = ToIsometry(calib.at("Tr"));
  std::map<int, std::pair<double, double>> sums;  // material -> (camera, lidar)
  std::map<int, int> counts;
  for (const char* name : {"000000", "000001", "000002"}) {
    const Scan scan = ReadScanFiles(dir, name);
    const cv::Mat image =
        cv::imread((dir / "image_2" / (std::string(name) + ".png")).string(), cv::IMREAD_GRAYSCALE);
    const cv::Mat material = cv::imread(
        (dir / "image_2_material" / (std::string(name) + ".png")).string(), cv::IMREAD_UNCHANGED);
    for (std::size_t i = 0; i < scan.points.size(); ++i) {
      const Vector3d p = cam_from_lidar * scan.points[i].cast<double>();
      int u, v;
      if (!PixelOf(calib.at("P2"), p, image.size(), &u, &v)) continue;
      if (material.at<std::uint8_t>(v, u) != scan.material[i]) continue;
      auto& s = sums[scan.material[i]];
      s.first += image.at<std::uint8_t>(v, u) / 255.0;
      s.second += scan.intensity[i];
      ++counts[scan.material[i]];
    }
  }
  std::vector<std::pair<double, double>> means;
  for (const auto& [m, s] : sums) {
    if (counts[m] >= 30) means.emplace_back(s.first / counts[m], s.second / counts[m]);
  }
  ASSERT_GE(means.size(), 4u);
  int inversions = 0;
  for (const auto& a : means) {
    for (const auto& b : means) {
      inversions += a.first > b.first + 0.05 && a.second + 0.05 < b.second;
    }
  }
  EXPECT_GE(inversions, 2);
}

}  // namespace
}  // namespace camreloc
