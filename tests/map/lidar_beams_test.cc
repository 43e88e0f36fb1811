#include "map/lidar_beams.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <random>
#include <set>

#include "map/io/scan_io.h"
#include "map/synthetic/synthetic_dataset.h"
#include "test_support.h"

namespace camreloc {
namespace {

TEST(LidarBeams, RingsOfASimulatedScanAndBeamDropout) {
  const SyntheticWorld world(test::StraightStreet(7, 1));
  const SimulatedScan scan = world.Scan(0);
  ASSERT_EQ(scan.beam.size(), scan.cloud.size());
  // The simulator stores points column by column: the elevation path assigns the rings.
  const std::vector<int> rings = EstimateRings(scan.cloud, 64);
  std::set<std::pair<int, int>> pairs;
  for (std::size_t i = 0; i < rings.size(); ++i) pairs.insert({scan.beam[i], rings[i]});
  std::set<int> beams(scan.beam.begin(), scan.beam.end());
  EXPECT_EQ(pairs.size(), beams.size());  // one ring per beam: a bijection
  // Stored ring by ring (KITTI's order): the scan-order path gives the same rings.
  std::vector<std::size_t> order(scan.cloud.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return scan.beam[a] < scan.beam[b]; });
  PointCloud by_ring;
  std::vector<int> beam_of;
  for (std::size_t i : order) {
    by_ring.Add(scan.cloud.points[i], scan.cloud.intensity[i]);
    beam_of.push_back(scan.beam[i]);
  }
  const std::vector<int> ordered = EstimateRings(by_ring, 64);
  std::set<std::pair<int, int>> ordered_pairs;
  for (std::size_t i = 0; i < ordered.size(); ++i) ordered_pairs.insert({beam_of[i], ordered[i]});
  EXPECT_EQ(ordered_pairs.size(), beams.size());
  const PointCloud sparse = KeepBeams(scan.cloud, 64, 16);
  EXPECT_NEAR(static_cast<double>(sparse.size()) / scan.cloud.size(), 0.25, 0.08);
  EXPECT_EQ(KeepBeams(scan.cloud, 64, 64).size(), scan.cloud.size());
}

TEST(LidarBeams, RealKittiScanKeepsEverySecondRing) {
  const std::string path =
      test::RealDataDir() + "/kitti_object_kuixu3/training/velodyne/000000.bin";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "no shared data at " << path;
  const PointCloud scan = ReadScan(path);
  // KITTI stores the HDL-64E's points ring by ring: the scan-order path finds its 64 rings.
  const std::vector<int> rings = EstimateRings(scan, 64);
  const int count = *std::max_element(rings.begin(), rings.end()) + 1;
  EXPECT_GE(count, 60);
  EXPECT_LE(count, 68);
  const PointCloud b32 = KeepBeams(scan, 64, 32), b16 = KeepBeams(scan, 64, 16);
  EXPECT_NEAR(static_cast<double>(b32.size()) / scan.size(), 0.5, 0.06);
  EXPECT_NEAR(static_cast<double>(b16.size()) / scan.size(), 0.25, 0.05);
  EXPECT_EQ(b32.intensity.size(), b32.size());
  EXPECT_EQ(b32.intensity_scale, scan.intensity_scale);
  // Every kept point is one of the scan's, in the scan's order.
  std::size_t j = 0;
  for (std::size_t i = 0; i < scan.size() && j < b16.size(); ++i) {
    if (scan.points[i] == b16.points[j]) ++j;
  }
  EXPECT_EQ(j, b16.size());
  // Its rings about 0.4 deg apart; every second ring of it 0.8, every fourth 1.6.
  EXPECT_NEAR(EstimateRingSpacingDeg(scan), 0.4, 0.06);
  EXPECT_NEAR(EstimateRingSpacingDeg(b32), 0.8, 0.12);
  EXPECT_NEAR(EstimateRingSpacingDeg(b16), 1.6, 0.25);
}

TEST(LidarBeams, RingSpacingOfSimulatedScansAndOfCloudsWithoutRings) {
  // 64 beams evenly from -24.8 to +2 deg: 0.425 deg apart; stored column by column (the
  // simulator's order, as sensors that store by firing): the elevation clusters find them.
  const SyntheticWorld world(test::StraightStreet(7, 1));
  const SimulatedScan scan = world.Scan(0);
  const double step = (2.0 + 24.8) / 63.0;
  EXPECT_NEAR(EstimateRingSpacingDeg(scan.cloud), step, 0.03);
  EXPECT_NEAR(EstimateRingSpacingDeg(KeepBeams(scan.cloud, 64, 32)), 2 * step, 0.06);
  EXPECT_NEAR(EstimateRingSpacingDeg(KeepBeams(scan.cloud, 64, 16)), 4 * step, 0.12);
  // Stored ring by ring: the scan order separates the rings.
  std::vector<std::size_t> order(scan.cloud.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return scan.beam[a] < scan.beam[b]; });
  PointCloud by_ring;
  for (std::size_t i : order) by_ring.Add(scan.cloud.points[i], scan.cloud.intensity[i]);
  EXPECT_NEAR(EstimateRingSpacingDeg(by_ring), step, 0.03);
  // A nuScenes-class HDL-32E (+10.67 to -30.67 deg, 1.33 deg apart), stored by firing.
  SyntheticDatasetOptions hdl32 = test::StraightStreet(7, 1);
  hdl32.lidar.num_beams = 32;
  hdl32.lidar.fov_up_deg = 10.67;
  hdl32.lidar.fov_down_deg = -30.67;
  EXPECT_NEAR(EstimateRingSpacingDeg(SyntheticWorld(hdl32).Scan(0).cloud), 41.34 / 31, 0.06);
  // No ring structure: points at random elevations (a merged map, a non-repetitive scanner).
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> azimuth(-3.14f, 3.14f), elevation(-0.4f, 0.05f),
      range(10.f, 60.f);
  PointCloud cloud;
  for (int i = 0; i < 50000; ++i) {
    const float a = azimuth(rng), e = elevation(rng), r = range(rng);
    cloud.Add(Eigen::Vector3f(r * std::cos(a), r * std::sin(a), r * std::tan(e)), 0.5f);
  }
  EXPECT_TRUE(std::isnan(EstimateRingSpacingDeg(cloud)));
  EXPECT_TRUE(std::isnan(EstimateRingSpacingDeg(PointCloud{})));
}

TEST(LidarBeams, BadBeamCountsAreRefused) {
  PointCloud scan;
  scan.Add(Eigen::Vector3f(1, 0, 0), 0.5f);
  test::ExpectError([&] { KeepBeams(scan, 64, 0); }, {"keep_beams"});
  test::ExpectError([&] { KeepBeams(scan, 0, 16); }, {"source_beams"});
  test::ExpectError([&] { EstimateRings(scan, 0); }, {"source_beams"});
  EXPECT_EQ(KeepBeams(PointCloud{}, 64, 16).size(), 0u);
}

}  // namespace
}  // namespace camreloc
