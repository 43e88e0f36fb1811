// Readers for LiDAR scans. Every reader validates its input and throws std::runtime_error whose
// message names the file and the field (or byte offset) that is wrong.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <optional>
#include <string>

#include "map/point_cloud.h"

namespace camreloc {

enum class ScanFormat {
  kAuto,         // from the file name: .pcd.bin -> nuScenes, .bin -> KITTI, .pcd, .ply
  kKittiBin,     // float32 x, y, z, intensity (16 B per point)
  kNuscenesBin,  // float32 x, y, z, intensity, ring (20 B per point)
  kPcd,          // PCD ascii / binary / binary_compressed (through PCL), padded fields allowed
  kPly,          // PLY ascii / binary (through PCL), needs x y z and intensity (or a known alias)
};

ScanFormat ScanFormatFromString(
    const std::string& name);             // "auto", "kitti", "nuscenes", "pcd", "ply"
std::string ToString(ScanFormat format);  // inverse of ScanFormatFromString

// Receives one warning: one line, naming the file, about input that was accepted although it is
// damaged or surprising (dropped points, a converted image). Readers never print; the application
// decides where warnings go. An empty sink drops them.
using WarningSink = std::function<void(const std::string&)>;

// A spinning LiDAR's own motion during one sweep, for motion compensation ("deskewing"): where the
// sensor is one sweep after the reference time, relative to itself then (rotation vector, rad,
// and translation, m, in the lidar frame). The reference time is when the sensor faces +x (KITTI
// triggers its cameras then); a point at azimuth phi was captured phi / (2 pi) sweeps before it
// (clockwise spin, KITTI's HDL-64E; counter-clockwise: after).
struct SweepMotion {
  Eigen::Vector3d rotation = Eigen::Vector3d::Zero();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  bool clockwise = true;
};

// Moves each point of `cloud` from the sensor's pose when it was captured to its pose at the
// reference time (first order in the sweep's motion: rotation exp(s w), translation s t at
// sweep fraction s).
void DeskewScan(const SweepMotion& motion, PointCloud* cloud);

struct ScanReadOptions {
  ScanFormat format = ScanFormat::kAuto;
  // Sensor units per normalized unit. <= 0: detect from the data (max <= 1 -> 1, <= 255 -> 255,
  // else 65535). The result's intensity_scale records what was used.
  float intensity_scale = 0.0f;
  // Points at the origin (|p| < 1e-6, "no return" slots of organized scans) are dropped silently;
  // points with a non-finite value or a coordinate beyond max_abs_coordinate_m are dropped with a
  // warning naming the file and the count. They are an error when false.
  bool drop_invalid_points = true;
  float max_abs_coordinate_m = 1e6f;
  WarningSink warn;  // where the dropped-points warning goes (not part of a frames file)
  // The sensor's motion during this scan where the dataset knows it (KITTI odometry layouts with
  // a pose per sweep), and whether ReadScan compensates it (DeskewScan; `--deskew`). Neither is
  // part of a frames file.
  std::optional<SweepMotion> sweep_motion;
  bool deskew = false;
};

// Reads a scan in its sensor frame. Intensity is normalized to [0, 1] (values above the scale are
// clamped). Throws std::runtime_error naming the file on a missing file, an empty scan (no
// records), a byte size that is not a whole number of records, a missing field, a header whose
// point count the data cannot hold, invalid values (when not dropped), or when no valid point is
// left.
PointCloud ReadScan(const std::string& path, const ScanReadOptions& options = {});

// Writes x, y, z, intensity (float32, normalized intensity) as a binary PCD, atomically
// (temporary file + rename). Throws std::runtime_error on failure.
void WritePcdBinary(const std::string& path, const PointCloud& cloud);

}  // namespace camreloc
