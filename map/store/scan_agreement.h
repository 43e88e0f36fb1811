// How well the scans of a map agree with each other where they see the same surfaces: for each
// pair of scans, the median distance of one scan's points to the local planes of the other's,
// taken apart over level surfaces (ground) and upright ones (walls, poles) and the larger kept,
// both directions averaged. Scans whose poses are consistent (SLAM or survey poses) agree to
// about the LiDAR's range noise, a few centimetres; poses chained from GNSS/INS or from
// scan-to-scan registration drift apart by decimetres over a drive, and the merged map then holds
// offset copies of each surface. The localizer uses the matrix to draw, around a prior, only the
// scans that agree with the nearest one (LocalizerOptions::map_scans, README "Drawing the scans
// nearest the prior").
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <functional>
#include <string>
#include <vector>

#include "map/point_cloud.h"

namespace camreloc {

struct ScanAgreementOptions {
  int max_samples = 3000;  // points of each scan compared against the others (evenly strided)
  int neighbours = 12;     // nearest points of the other scan that define its local plane
  // The neighbours must lie within this distance of the sample point; larger offsets than this
  // are not measured as disagreement but as no shared surface (the pair then counts as unseen).
  double max_neighbour_m = 0.5;
  // A neighbourhood is a plane when its smallest covariance eigenvalue is below this fraction of
  // the middle one (edges, vegetation and corners are skipped).
  double max_flatness = 0.05;
  // Plane points a surface class (level, upright) needs to count; a pair where neither has them
  // is not measured (NaN).
  int min_surface_points = 100;
  double max_pair_distance_m = 80.0;  // scans whose sensors lie farther apart are not compared
  void Check() const;                 // throws std::invalid_argument naming the bad field
};

// offset_m(i, j) in metres, symmetric, 0 on the diagonal, NaN for pairs not measured.
struct ScanAgreement {
  Eigen::MatrixXd offset_m;
  std::size_t size() const { return static_cast<std::size_t>(offset_m.rows()); }
  bool empty() const { return offset_m.size() == 0; }
  // The measured offsets of the pairs (i < j), ascending.
  std::vector<double> MeasuredOffsets() const;
};

// `load(k)` returns scan k's points in the map frame (k < sensor_positions.size()); it is called
// twice per scan (its samples first, for all scans, then for its own tree: pass a cached
// source). Throws std::invalid_argument on
// bad options, and passes on load's errors.
ScanAgreement MeasureScanAgreement(const ScanAgreementOptions& options,
                                   const std::vector<Eigen::Vector3d>& sensor_positions_in_map,
                                   const std::function<PointCloud(std::size_t k)>& load);

// Text file: one row per scan, the row's offsets in metres separated by spaces, "nan" where not
// measured. Writing is atomic (the file is complete or absent).
void WriteScanAgreement(const std::string& path, const ScanAgreement& agreement);
// Throws std::runtime_error naming the file and line when a row is short, long, non-numeric,
// negative, asymmetric beyond rounding, or when the rows are not `expected_size` (the scans).
ScanAgreement ReadScanAgreement(const std::string& path, std::size_t expected_size);

}  // namespace camreloc
