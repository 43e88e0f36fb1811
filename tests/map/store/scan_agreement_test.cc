// Scan agreement on hand-made planar scenes: copies of one street agree to their noise, a copy
// moved by 0.15 m along every surface normal disagrees by that much, scans that share no surface
// are not measured; the file round-trips and malformed files are refused with file and line.
#include "map/store/scan_agreement.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <random>

#include "test_support.h"

namespace camreloc {
namespace {

// A street: ground z = 0, walls y = +-5 and an end wall x = 20, sampled on a grid of `step_m`
// starting at `phase_m` (two scans sample different points), with Gaussian noise, moved by
// `offset` and by `x0` along the street.
PointCloud Street(double step_m, double phase_m, double noise_m, const Eigen::Vector3d& offset,
                  unsigned seed, double x0 = 0.0) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, noise_m);
  PointCloud cloud;
  const auto add = [&](const Eigen::Vector3d& p) {
    const Eigen::Vector3d n(noise(rng), noise(rng), noise(rng));
    cloud.points.push_back((p + n + offset + Eigen::Vector3d(x0, 0, 0)).cast<float>());
    cloud.intensity.push_back(0.5f);
  };
  for (double a = phase_m; a < 20.0; a += step_m) {
    for (double b = -5.0 + phase_m; b < 5.0; b += step_m) add({a, b, 0.0});  // ground
    for (double z = phase_m; z < 4.0; z += step_m) {
      add({a, -5.0, z});  // walls
      add({a, 5.0, z});
    }
  }
  for (double b = -5.0 + phase_m; b < 5.0; b += step_m)
    for (double z = phase_m; z < 4.0; z += step_m) add({20.0, b, z});
  return cloud;
}

ScanAgreement Measure(const std::vector<PointCloud>& scans,
                      const std::vector<Eigen::Vector3d>& sensors,
                      const ScanAgreementOptions& options = {}) {
  return MeasureScanAgreement(options, sensors, [&](std::size_t k) { return scans.at(k); });
}

TEST(ScanAgreement, ConsistentScansAgreeToTheirNoiseAndAnOffsetOneDisagreesByItsOffset) {
  const Eigen::Vector3d zero = Eigen::Vector3d::Zero();
  const Eigen::Vector3d moved(0.15, 0.15, 0.15);  // 0.15 m along every surface's normal
  const std::vector<PointCloud> scans = {Street(0.1, 0.0, 0.01, zero, 1),
                                         Street(0.1, 0.05, 0.01, zero, 2),
                                         Street(0.1, 0.03, 0.01, moved, 3)};
  const std::vector<Eigen::Vector3d> sensors = {zero, {1, 0, 0}, {2, 0, 0}};
  const ScanAgreement a = Measure(scans, sensors);
  ASSERT_EQ(a.size(), 3u);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(a.offset_m(i, i), 0.0);
    for (int j = 0; j < 3; ++j) EXPECT_EQ(a.offset_m(i, j), a.offset_m(j, i));
  }
  RecordProperty("consistent_m", std::to_string(a.offset_m(0, 1)));
  RecordProperty("moved_m", std::to_string(a.offset_m(0, 2)));
  EXPECT_LT(a.offset_m(0, 1), 0.02);  // about the noise (0.01 m per axis)
  EXPECT_NEAR(a.offset_m(0, 2), 0.15, 0.02);
  EXPECT_NEAR(a.offset_m(1, 2), 0.15, 0.02);
}

TEST(ScanAgreement, ASidewaysOffsetShowsOnTheWallsHoweverMuchGroundTheScansShare) {
  const Eigen::Vector3d zero = Eigen::Vector3d::Zero();
  // 0.2 m sideways: the ground (most of the points) does not move along its normal, the walls
  // y = +-5 do.
  const std::vector<PointCloud> scans = {Street(0.1, 0.0, 0.01, zero, 1),
                                         Street(0.1, 0.05, 0.01, {0.0, 0.2, 0.0}, 2)};
  const ScanAgreement a = Measure(scans, {zero, {0, 0.2, 0}});
  EXPECT_NEAR(a.offset_m(0, 1), 0.2, 0.03);
}

TEST(ScanAgreement, ScansSharingNoSurfaceOrTooFarApartAreNotMeasured) {
  const Eigen::Vector3d zero = Eigen::Vector3d::Zero();
  // The second street lies 100 m on: no shared surface.
  const std::vector<PointCloud> scans = {Street(0.1, 0.0, 0.01, zero, 1),
                                         Street(0.1, 0.05, 0.01, zero, 2, 100.0),
                                         Street(0.1, 0.05, 0.01, zero, 3)};
  const ScanAgreement apart = Measure(scans, {zero, {100, 0, 0}, {1, 0, 0}});
  EXPECT_TRUE(std::isnan(apart.offset_m(0, 1)));
  EXPECT_TRUE(std::isnan(apart.offset_m(1, 2)));
  EXPECT_FALSE(std::isnan(apart.offset_m(0, 2)));
  // The same surfaces, but sensors farther apart than max_pair_distance_m: not compared.
  ScanAgreementOptions options;
  options.max_pair_distance_m = 50.0;
  const ScanAgreement far = Measure(scans, {zero, {100, 0, 0}, {60, 0, 0}}, options);
  EXPECT_TRUE(std::isnan(far.offset_m(0, 2)));
  // An empty scan has no planes: its pairs are not measured.
  const ScanAgreement empty = Measure({scans[0], PointCloud{}}, {zero, zero});
  EXPECT_TRUE(std::isnan(empty.offset_m(0, 1)));
  EXPECT_EQ(empty.offset_m(1, 1), 0.0);
}

TEST(ScanAgreement, BadOptionsAreRefusedNamingTheField) {
  ScanAgreementOptions options;
  options.neighbours = 2;
  try {
    Measure({}, {}, options);
    FAIL() << "neighbours = 2 accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("neighbours"), std::string::npos) << e.what();
  }
  options = {};
  options.max_neighbour_m = std::nan("");
  EXPECT_THROW(Measure({}, {}, options), std::invalid_argument);
}

void WriteText(const std::string& path, const std::string& text) { std::ofstream(path) << text; }

std::string ReadError(const std::string& path, std::size_t size) {
  try {
    ReadScanAgreement(path, size);
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

TEST(ScanAgreement, FileRoundTripsAndMalformedFilesNameFileAndLine) {
  const std::string dir = test::TempDir("scan_agreement", "file", /*fresh=*/true);
  ScanAgreement a;
  a.offset_m.resize(3, 3);
  const double nan = std::nan("");
  a.offset_m << 0.0, 0.0123, nan, 0.0123, 0.0, 0.25, nan, 0.25, 0.0;
  const std::string path = dir + "/scan_agreement.txt";
  WriteScanAgreement(path, a);
  const ScanAgreement b = ReadScanAgreement(path, 3);
  ASSERT_EQ(b.size(), 3u);
  EXPECT_DOUBLE_EQ(b.offset_m(0, 1), 0.0123);
  EXPECT_DOUBLE_EQ(b.offset_m(2, 1), 0.25);
  EXPECT_TRUE(std::isnan(b.offset_m(0, 2)));
  // One row per scan of the map.
  EXPECT_NE(ReadError(path, 4).find("line 1: 3 offsets, 4 expected"), std::string::npos);
  WriteText(dir + "/rows.txt", "0 0 0\n0 0 0\n");
  EXPECT_NE(ReadError(dir + "/rows.txt", 3).find("2 rows, 3 expected"), std::string::npos);
  WriteText(dir + "/short.txt", "0 0.1\n0.1 0\n");
  EXPECT_NE(ReadError(dir + "/short.txt", 3).find("line 1: 2 offsets, 3 expected"),
            std::string::npos);
  EXPECT_NE(ReadError(path, 2).find("line 1: more than 2 offsets"), std::string::npos);
  WriteText(dir + "/long.txt", "0 0\n0 0\n0 0\n");
  EXPECT_NE(ReadError(dir + "/long.txt", 2).find("line 3: more rows"), std::string::npos);
  const std::string bad = dir + "/bad.txt";
  WriteText(bad, "0 0.1\n0.1\n");
  EXPECT_NE(ReadError(bad, 2).find(bad + ": line 2: 1 offsets, 2 expected"), std::string::npos)
      << ReadError(bad, 2);
  WriteText(bad, "0 0.1\n0.1 x\n");
  EXPECT_NE(ReadError(bad, 2).find("line 2: offset 2"), std::string::npos) << ReadError(bad, 2);
  WriteText(bad, "0 -0.1\n-0.1 0\n");
  EXPECT_NE(ReadError(bad, 2).find("line 1: offset 2"), std::string::npos) << ReadError(bad, 2);
  WriteText(bad, "0 0.1\n0.3 0\n");
  EXPECT_NE(ReadError(bad, 2).find("symmetric"), std::string::npos) << ReadError(bad, 2);
  WriteText(bad, "0 nan\n0.1 0\n");
  EXPECT_NE(ReadError(bad, 2).find("symmetric"), std::string::npos) << ReadError(bad, 2);
  EXPECT_NE(ReadError(dir + "/missing.txt", 2).find("missing.txt: cannot open"), std::string::npos);
}

}  // namespace
}  // namespace camreloc
