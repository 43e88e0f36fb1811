#include "map/io/scan_io.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "test_support.h"

namespace camreloc {
namespace {

using test::ExpectError;
using test::WriteText;

namespace fs = std::filesystem;

const std::string kReal = test::RealDataDir();

std::string TempPath(const std::string& name) { return test::TempPath("scan_io", name); }

void WriteFloats(const std::string& path, const std::vector<float>& values) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(values.data()),
            static_cast<std::streamsize>(values.size() * sizeof(float)));
}

PointCloud RandomCloud(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> pos(-50.0f, 50.0f), val(0.0f, 1.0f);
  PointCloud cloud;
  for (int i = 0; i < n; ++i) cloud.Add(Eigen::Vector3f(pos(rng), pos(rng), pos(rng)), val(rng));
  return cloud;
}

// A sensor turning and driving during its clockwise sweep sees each point from where it was at
// that azimuth's time; DeskewScan puts every point back into the sensor's frame at the reference
// time (facing +x).
TEST(ScanIo, DeskewScanUndoesTheSweepsMotion) {
  SweepMotion motion;
  motion.rotation = Eigen::Vector3d(0.001, -0.002, 0.03);  // rad per sweep: mostly a left turn
  motion.translation = Eigen::Vector3d(1.1, 0.05, 0.01);   // 11 m/s at 10 Hz
  const auto sensor_at = [&](double s) {                   // reference_from_sensor(s)
    Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
    const Eigen::Vector3d w = s * motion.rotation;
    t.linear() = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
    t.translation() = s * motion.translation;
    return t;
  };
  PointCloud seen;
  std::vector<Eigen::Vector3d> truth;
  for (int k = 0; k < 360; ++k) {
    const double azimuth = (k - 179.5) * M_PI / 180.0;  // (-pi, pi): +x at the middle
    const double s = azimuth / (2.0 * M_PI);            // clockwise: +y (left) comes first
    const Eigen::Vector3d p =
        (8.0 + 0.05 * (k % 17)) * Eigen::Vector3d(std::cos(azimuth), std::sin(azimuth), -0.1);
    seen.Add(p.cast<float>(), 0.5f);
    truth.push_back(sensor_at(-s) * p);
  }
  PointCloud fixed = seen;
  DeskewScan(motion, &fixed);
  double worst = 0.0, moved = 0.0;
  for (std::size_t i = 0; i < truth.size(); ++i) {
    worst = std::max(worst, (fixed.points[i].cast<double>() - truth[i]).norm());
    moved = std::max(moved, (seen.points[i].cast<double>() - truth[i]).norm());
  }
  EXPECT_LT(worst, 1e-5);
  EXPECT_GT(moved, 0.5);  // the raw points were up to half a sweep's motion off
  SweepMotion still;
  PointCloud same = seen;
  DeskewScan(still, &same);
  EXPECT_EQ(same.points, seen.points);
}

TEST(ScanIo, PcdBinaryRoundTrip) {
  const PointCloud cloud = RandomCloud(1000, 7);
  const std::string path = TempPath("round_trip.pcd");
  WritePcdBinary(path, cloud);
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  const PointCloud back = ReadScan(path);
  ASSERT_EQ(back.size(), cloud.size());
  EXPECT_EQ(back.intensity_scale, 1.0f);
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    EXPECT_EQ(back.points[i], cloud.points[i]) << i;
    EXPECT_EQ(back.intensity[i], cloud.intensity[i]) << i;
  }
}

TEST(ScanIo, KittiBinScaleDetectionAndClamp) {
  const std::string path = TempPath("scale.bin");
  WriteFloats(path, {1, 2, 3, 0.5f, 4, 5, 6, 200.0f, 7, 8, 9, -1.0f});
  PointCloud cloud = ReadScan(path);
  ASSERT_EQ(cloud.size(), 3u);
  EXPECT_EQ(cloud.intensity_scale, 255.0f);
  EXPECT_FLOAT_EQ(cloud.intensity[1], 200.0f / 255.0f);
  EXPECT_EQ(cloud.intensity[2], 0.0f);  // clamped
  EXPECT_EQ(cloud.points[1], Eigen::Vector3f(4, 5, 6));

  WriteFloats(path, {1, 2, 3, 1000.0f});
  EXPECT_EQ(ReadScan(path).intensity_scale, 65535.0f);
  WriteFloats(path, {1, 2, 3, 0.25f});
  EXPECT_EQ(ReadScan(path).intensity_scale, 1.0f);

  ScanReadOptions options;
  options.intensity_scale = 100.0f;
  WriteFloats(path, {1, 2, 3, 50.0f, 1, 2, 3, 150.0f});
  cloud = ReadScan(path, options);
  EXPECT_EQ(cloud.intensity_scale, 100.0f);
  EXPECT_FLOAT_EQ(cloud.intensity[0], 0.5f);
  EXPECT_EQ(cloud.intensity[1], 1.0f);  // clamped
}

TEST(ScanIo, NuscenesBinHasFiveFloats) {
  const std::string path = TempPath("scan.pcd.bin");
  WriteFloats(path, {1, 2, 3, 10, 0, 4, 5, 6, 20, 1});
  const PointCloud cloud = ReadScan(path);
  ASSERT_EQ(cloud.size(), 2u);
  EXPECT_EQ(cloud.points[1], Eigen::Vector3f(4, 5, 6));
  EXPECT_FLOAT_EQ(cloud.intensity[1], 20.0f / 255.0f);
}

TEST(ScanIo, InvalidPointsDroppedOrReported) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const std::string path = TempPath("nan.bin");
  WriteFloats(path, {1, 2, 3, 0.1f, 0, 0, 0, 0.2f, nan, 1, 1, 0.3f, 4, 5, 6, 0.4f});
  const PointCloud cloud = ReadScan(path);
  ASSERT_EQ(cloud.size(), 2u);  // origin and NaN dropped
  EXPECT_EQ(cloud.points[1], Eigen::Vector3f(4, 5, 6));

  ScanReadOptions keep;
  keep.drop_invalid_points = false;
  ExpectError([&] { ReadScan(path, keep); }, {path, "point 2", "non-finite"});
}

TEST(ScanIo, DroppedPointsAreAWarningNamingTheFileAndTheCount) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  const std::string path = TempPath("damaged.bin");
  WriteFloats(path, {1, 2,    3, 0.1f, nan, 1,    1, 0.3f, 4, 5,   6, 0.4f, 1e30f, 0,
                     0, 0.5f, 1, inf,  1,   0.2f, 7, 8,    9, nan, 0, 0,    0,     0.1f});
  std::vector<std::string> warnings;
  ScanReadOptions options;
  options.warn = [&](const std::string& w) { warnings.push_back(w); };
  const PointCloud cloud = ReadScan(path, options);
  ASSERT_EQ(cloud.size(), 2u);  // NaN, 1e30, Inf and NaN intensity dropped; the origin silently
  EXPECT_EQ(cloud.points[1], Eigen::Vector3f(4, 5, 6));
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find(path), std::string::npos) << warnings[0];
  EXPECT_NE(warnings[0].find("dropped 4 of 7 points"), std::string::npos) << warnings[0];

  warnings.clear();
  const std::string clean = TempPath("clean.bin");
  WriteFloats(clean, {1, 2, 3, 0.1f, 0, 0, 0, 0.2f});
  EXPECT_EQ(ReadScan(clean, options).size(), 1u);
  EXPECT_TRUE(warnings.empty());
}

TEST(ScanIo, NothingValidLeftIsAnError) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const std::string path = TempPath("all_nan.bin");
  WriteFloats(path, {nan, 1, 1, 0.3f, 1e30f, 0, 0, 0.5f, 0, 0, 0, 0.1f});
  ExpectError([&] { ReadScan(path); }, {path, "no valid point", "all 3 points"});
}

TEST(ScanIo, EmptyScanIsAnError) {
  const std::string bin = TempPath("empty.bin");
  WriteText(bin, "");
  ExpectError([&] { ReadScan(bin); }, {bin, "empty scan"});
  const std::string pcd = TempPath("empty.pcd");
  WriteText(pcd,
            "VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
            "WIDTH 0\nHEIGHT 1\nPOINTS 0\nDATA binary\n");
  ExpectError([&] { ReadScan(pcd); }, {pcd, "empty scan"});
  const std::string dir = TempPath("a_directory.bin");
  fs::create_directories(dir);
  ExpectError([&] { ReadScan(dir); }, {dir, "is a directory"});
}

// Headers that claim more points than their data can hold fail before allocating them.
TEST(ScanIo, PcdPointCountBeyondTheData) {
  const std::string head =
      "VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
      "WIDTH 2000000000\nHEIGHT 1\nPOINTS 2000000000\nDATA ";
  const std::string ascii = TempPath("huge_ascii.pcd");
  WriteText(ascii, head + "ascii\n1 2 3 4\n");
  ExpectError([&] { ReadScan(ascii); }, {ascii, "POINTS", "do not fit"});
  const std::string binary = TempPath("huge_binary.pcd");
  WriteText(binary, head + "binary\n0123456789abcdef");
  ExpectError([&] { ReadScan(binary); }, {binary, "truncated binary data", "32000000000 B"});
  const std::string zero = TempPath("zero_record.pcd");
  WriteText(zero,
            "FIELDS x y z intensity\nSIZE 0 0 0 0\nTYPE F F F F\nPOINTS 2000000000\nDATA binary\n");
  ExpectError([&] { ReadScan(zero); }, {zero, "0 B"});
  const std::string compressed = TempPath("huge_compressed.pcd");
  std::string text = head + "binary_compressed\n";
  const std::uint32_t sizes[2] = {4, 4000000000u};
  text.append(reinterpret_cast<const char*>(sizes), 8);
  WriteText(compressed, text + "abcd");
  ExpectError([&] { ReadScan(compressed); }, {compressed, "raw size"});
}

TEST(ScanIo, MalformedBinaryScans) {
  const std::string missing = TempPath("does_not_exist.bin");
  ExpectError([&] { ReadScan(missing); }, {missing, "no such file"});

  const std::string truncated = TempPath("truncated.bin");
  WriteFloats(truncated, {1, 2, 3, 0.5f, 4, 5});
  ExpectError([&] { ReadScan(truncated); }, {truncated, "24 B", "16 B records"});

  const std::string nus = TempPath("truncated.pcd.bin");
  WriteFloats(nus, {1, 2, 3, 0.5f});
  ExpectError([&] { ReadScan(nus); }, {nus, "16 B", "20 B records"});

  const std::string unknown = TempPath("scan.xyz");
  WriteText(unknown, "1 2 3\n");
  ExpectError([&] { ReadScan(unknown); }, {unknown, "format"});
}

const char kPaddedHeader[] =
    "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z _ intensity _\nSIZE 4 4 4 1 4 1\nTYPE F F F U F U\n"
    "COUNT 1 1 1 4 1 0\nWIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\n";

TEST(ScanIo, PcdPaddedFieldsBinaryAndAscii) {
  // Record: x y z (12 B), 4 pad bytes, intensity (4 B), a COUNT 0 pad: 20 B.
  std::string binary = std::string(kPaddedHeader) + "DATA binary\n";
  const float rec[2][5] = {{1, 2, 3, 0, 100}, {4, 5, 6, 0, 250}};
  binary.append(reinterpret_cast<const char*>(rec), sizeof(rec));
  const std::string bin_path = TempPath("padded_binary.pcd");
  WriteText(bin_path, binary);
  PointCloud cloud = ReadScan(bin_path);
  ASSERT_EQ(cloud.size(), 2u);
  EXPECT_EQ(cloud.points[1], Eigen::Vector3f(4, 5, 6));
  EXPECT_EQ(cloud.intensity_scale, 255.0f);
  EXPECT_FLOAT_EQ(cloud.intensity[0], 100.0f / 255.0f);

  const std::string ascii_path = TempPath("padded_ascii.pcd");
  WriteText(ascii_path,
            std::string(kPaddedHeader) + "DATA ascii\n1 2 3 9 9 9 9 100\n4 5 6 9 9 9 9 250\n");
  cloud = ReadScan(ascii_path);
  ASSERT_EQ(cloud.size(), 2u);
  EXPECT_EQ(cloud.points[1], Eigen::Vector3f(4, 5, 6));
  EXPECT_FLOAT_EQ(cloud.intensity[1], 250.0f / 255.0f);

  const std::string short_path = TempPath("truncated_binary.pcd");
  WriteText(short_path, binary.substr(0, binary.size() - 7));
  ExpectError([&] { ReadScan(short_path); }, {short_path, "truncated", "40 B"});
}

TEST(ScanIo, PcdWithoutXFieldFails) {
  const std::string path = TempPath("no_x.pcd");
  WriteText(path,
            "VERSION 0.7\nFIELDS a y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
            "WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3 4\n");
  ExpectError([&] { ReadScan(path); }, {path, "field 'x'", "missing"});
}

TEST(ScanIo, FormatNames) {
  EXPECT_EQ(ScanFormatFromString("kitti"), ScanFormat::kKittiBin);
  EXPECT_EQ(ScanFormatFromString("nuscenes"), ScanFormat::kNuscenesBin);
  EXPECT_EQ(ScanFormatFromString(ToString(ScanFormat::kPly)), ScanFormat::kPly);
  EXPECT_THROW(ScanFormatFromString("las"), std::invalid_argument);
}

// ---------------------------------------------------------------- real data

struct RealScan {
  const char* path;  // relative to data/real
  std::size_t min_points, max_points;
  float scale;
};

TEST(ScanIo, RealScansLoad) {
  if (!fs::exists(kReal)) GTEST_SKIP() << "no shared data at " << kReal;
  const RealScan scans[] = {
      {"kitti_object_kuixu3/training/velodyne/000000.bin", 110000, 130000, 1.0f},
      {"kitti_object_pointpillars/val/000134.bin", 15000, 22000, 1.0f},
      {"opencalib/manual_calib/0.pcd", 78000, 78238, 255.0f},            // ascii
      {"opencalib/auto_calib/calib.pcd", 80000, 85546, 255.0f},          // binary_compressed
      {"sustechpoints_example/lidar/000970.pcd", 66000, 68500, 255.0f},  // COUNT 0 pad fields
      {"rslidar_smoke/test.pcd", 160396, 160396, 255.0f},                // organized, NaN slots
      {"rellis3d_example_000104/000104.bin", 77708, 77708, 0.0f},        // zeros = no return
      {"rellis3d_example_000104/frame000104-1581624663_170.ply", 70000, 131072, 0.0f},
      {"dgp_test_scene/test_scene/scene_01/point_cloud/LIDAR/15569195938203752.xyzi.bin", 30000,
       60000, 0.0f},
  };
  for (const RealScan& s : scans) {
    SCOPED_TRACE(s.path);
    const PointCloud cloud = ReadScan(kReal + "/" + s.path);
    EXPECT_GE(cloud.size(), s.min_points);
    EXPECT_LE(cloud.size(), s.max_points);
    if (s.scale > 0.0f) {
      EXPECT_EQ(cloud.intensity_scale, s.scale);
    }
    EXPECT_NO_THROW(cloud.Check());
    double max_range = 0.0;
    for (const auto& p : cloud.points) max_range = std::max(max_range, double(p.norm()));
    EXPECT_GT(max_range, 20.0);
    EXPECT_LT(max_range, 500.0);
  }
}

TEST(ScanIo, RellisPlyMatchesBin) {
  if (!fs::exists(kReal)) GTEST_SKIP() << "no shared data at " << kReal;
  const PointCloud bin = ReadScan(kReal + "/rellis3d_example_000104/000104.bin");
  const PointCloud ply =
      ReadScan(kReal + "/rellis3d_example_000104/frame000104-1581624663_170.ply");
  // The same OS1 sweep: identical points in the same order; the .bin stores intensity already
  // normalized, the PLY the raw 16-bit value.
  ASSERT_EQ(bin.size(), ply.size());
  EXPECT_EQ(bin.intensity_scale, 1.0f);
  EXPECT_EQ(ply.intensity_scale, 65535.0f);
  std::size_t same = 0;
  for (std::size_t i = 0; i < bin.size(); ++i)
    same += (bin.points[i] - ply.points[i]).norm() < 1e-4f;
  EXPECT_EQ(same, bin.size());
}

}  // namespace
}  // namespace camreloc
