#include "map/store/scan_agreement.h"

#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "map/io/atomic_file.h"

namespace camreloc {
namespace {

using Cloud = pcl::PointCloud<pcl::PointXYZ>;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Up to max_samples finite points of the scan, evenly strided (deterministic).
std::vector<Eigen::Vector3f> Samples(const PointCloud& scan, int max_samples) {
  std::vector<Eigen::Vector3f> finite;
  finite.reserve(scan.size());
  for (const Eigen::Vector3f& p : scan.points)
    if (p.allFinite()) finite.push_back(p);
  if (finite.size() <= static_cast<std::size_t>(max_samples)) return finite;
  std::vector<Eigen::Vector3f> out;
  out.reserve(max_samples);
  const double stride = static_cast<double>(finite.size()) / max_samples;
  for (int s = 0; s < max_samples; ++s) out.push_back(finite[static_cast<std::size_t>(s * stride)]);
  return out;
}

double Median(std::vector<double>* v) {
  const auto mid = v->begin() + v->size() / 2;
  std::nth_element(v->begin(), mid, v->end());
  return *mid;
}

// Distance of `samples` to the local planes of `cloud`: the median over the level surfaces
// (ground, roofs: normal within 45 deg of z) and the median over the upright ones (walls, poles)
// taken apart, and the larger of the two, so that a horizontal offset shows on the walls however
// much ground the scans share. A class with fewer than min_surface_points planes is not used;
// NaN when neither has them.
double PlaneDistance(const ScanAgreementOptions& o, const Cloud::ConstPtr& cloud,
                     const pcl::KdTreeFLANN<pcl::PointXYZ>& tree,
                     const std::vector<Eigen::Vector3f>& samples) {
  std::vector<double> level, upright;
  std::vector<int> index(o.neighbours);
  std::vector<float> sq(o.neighbours);
  const float max_sq = static_cast<float>(o.max_neighbour_m * o.max_neighbour_m);
  for (const Eigen::Vector3f& p : samples) {
    const pcl::PointXYZ q(p.x(), p.y(), p.z());
    if (tree.nearestKSearch(q, o.neighbours, index, sq) < o.neighbours) continue;
    if (sq.back() > max_sq) continue;  // sparse there, or no shared surface
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (const int i : index) mean += (*cloud)[i].getVector3fMap().cast<double>();
    mean /= o.neighbours;
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    for (const int i : index) {
      const Eigen::Vector3d d = (*cloud)[i].getVector3fMap().cast<double>() - mean;
      cov += d * d.transpose();
    }
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
    const Eigen::Vector3d ev = eig.eigenvalues();  // ascending
    if (!(ev(1) > 0.0) || ev(0) > o.max_flatness * ev(1)) continue;
    const Eigen::Vector3d normal = eig.eigenvectors().col(0);
    const double distance = std::abs(normal.dot(p.cast<double>() - mean));
    (std::abs(normal.z()) > std::sqrt(0.5) ? level : upright).push_back(distance);
  }
  const std::size_t min_points = static_cast<std::size_t>(o.min_surface_points);
  double out = kNaN;
  for (std::vector<double>* v : {&level, &upright}) {
    if (v->size() < min_points) continue;
    const double m = Median(v);
    out = std::isnan(out) ? m : std::max(out, m);
  }
  return out;
}

std::string Where(const std::string& path, std::size_t line) {
  return path + ": line " + std::to_string(line + 1);
}

}  // namespace

void ScanAgreementOptions::Check() const {
  const auto positive = [](double v, const char* name) {
    if (!(v > 0.0) || !std::isfinite(v))
      throw std::invalid_argument(std::string("ScanAgreementOptions.") + name + " must be > 0");
  };
  positive(max_neighbour_m, "max_neighbour_m");
  positive(max_flatness, "max_flatness");
  positive(max_pair_distance_m, "max_pair_distance_m");
  if (max_samples < 1) throw std::invalid_argument("ScanAgreementOptions.max_samples must be >= 1");
  if (neighbours < 3) throw std::invalid_argument("ScanAgreementOptions.neighbours must be >= 3");
  if (min_surface_points < 1)
    throw std::invalid_argument("ScanAgreementOptions.min_surface_points must be >= 1");
}

ScanAgreement MeasureScanAgreement(const ScanAgreementOptions& options,
                                   const std::vector<Eigen::Vector3d>& sensor_positions_in_map,
                                   const std::function<PointCloud(std::size_t k)>& load) {
  options.Check();
  const std::size_t n = sensor_positions_in_map.size();
  std::vector<std::vector<Eigen::Vector3f>> samples(n);
  // directed(i, j): scan j's samples against scan i's planes.
  Eigen::MatrixXd directed = Eigen::MatrixXd::Constant(n, n, kNaN);
  const auto near = [&](std::size_t i, std::size_t j) {
    return (sensor_positions_in_map[i] - sensor_positions_in_map[j]).norm() <=
           options.max_pair_distance_m;
  };
  // The samples of every scan first (small: max_samples points per scan), then each scan's tree
  // against the samples of the scans near it.
  for (std::size_t i = 0; i < n; ++i) samples[i] = Samples(load(i), options.max_samples);
  for (std::size_t i = 0; i < n; ++i) {
    Cloud::Ptr cloud(new Cloud);
    for (const Eigen::Vector3f& p : load(i).points)
      if (p.allFinite()) cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
    if (cloud->size() < static_cast<std::size_t>(options.neighbours)) continue;
    pcl::KdTreeFLANN<pcl::PointXYZ> tree;
    tree.setInputCloud(cloud);
#pragma omp parallel for schedule(dynamic)
    for (long long j = 0; j < static_cast<long long>(n); ++j) {
      if (static_cast<std::size_t>(j) == i || !near(i, j)) continue;
      directed(i, j) = PlaneDistance(options, cloud, tree, samples[j]);
    }
  }
  ScanAgreement out;
  out.offset_m = Eigen::MatrixXd::Constant(n, n, kNaN);
  for (std::size_t i = 0; i < n; ++i) {
    out.offset_m(i, i) = 0.0;
    for (std::size_t j = i + 1; j < n; ++j) {
      const double v = 0.5 * (directed(i, j) + directed(j, i));  // NaN unless both measured
      out.offset_m(i, j) = out.offset_m(j, i) = v;
    }
  }
  return out;
}

std::vector<double> ScanAgreement::MeasuredOffsets() const {
  std::vector<double> out;
  for (Eigen::Index i = 0; i < offset_m.rows(); ++i)
    for (Eigen::Index j = i + 1; j < offset_m.cols(); ++j)
      if (!std::isnan(offset_m(i, j))) out.push_back(offset_m(i, j));
  std::sort(out.begin(), out.end());
  return out;
}

void WriteScanAgreement(const std::string& path, const ScanAgreement& agreement) {
  std::ostringstream text;
  for (Eigen::Index i = 0; i < agreement.offset_m.rows(); ++i) {
    for (Eigen::Index j = 0; j < agreement.offset_m.cols(); ++j) {
      const double v = agreement.offset_m(i, j);
      if (j > 0) text << ' ';
      if (std::isnan(v)) {
        text << "nan";
      } else {
        char buf[32];
        std::snprintf(buf, sizeof(buf), "%.4f", v);
        text << buf;
      }
    }
    text << '\n';
  }
  WriteFileAtomic(path, text.str());
}

ScanAgreement ReadScanAgreement(const std::string& path, std::size_t expected_size) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open the scan agreement file");
  ScanAgreement out;
  out.offset_m = Eigen::MatrixXd::Constant(expected_size, expected_size, kNaN);
  std::string line;
  std::size_t row = 0;
  for (; std::getline(in, line); ++row) {
    if (row >= expected_size)
      throw std::runtime_error(Where(path, row) + ": more rows than the map's " +
                               std::to_string(expected_size) + " scans");
    std::istringstream fields(line);
    std::string field;
    std::size_t col = 0;
    for (; fields >> field; ++col) {
      if (col >= expected_size)
        throw std::runtime_error(Where(path, row) + ": more than " + std::to_string(expected_size) +
                                 " offsets");
      double v = kNaN;
      if (field != "nan") {
        std::size_t used = 0;
        try {
          v = std::stod(field, &used);
        } catch (const std::exception&) {
          used = 0;
        }
        if (used != field.size() || !std::isfinite(v) || v < 0.0)
          throw std::runtime_error(Where(path, row) + ": offset " + std::to_string(col + 1) +
                                   " is not a non-negative number or nan: '" + field + "'");
      }
      out.offset_m(row, col) = v;
    }
    if (col != expected_size)
      throw std::runtime_error(Where(path, row) + ": " + std::to_string(col) + " offsets, " +
                               std::to_string(expected_size) + " expected");
  }
  if (row != expected_size)
    throw std::runtime_error(path + ": " + std::to_string(row) + " rows, " +
                             std::to_string(expected_size) + " expected (one per scan)");
  for (std::size_t i = 0; i < expected_size; ++i) {
    for (std::size_t j = 0; j < expected_size; ++j) {
      const double a = out.offset_m(i, j), b = out.offset_m(j, i);
      if (std::isnan(a) != std::isnan(b) || (!std::isnan(a) && std::abs(a - b) > 1e-3))
        throw std::runtime_error(Where(path, i) + ": offset " + std::to_string(j + 1) +
                                 " differs from row " + std::to_string(j + 1) + "'s offset " +
                                 std::to_string(i + 1) + " (the matrix must be symmetric)");
    }
  }
  return out;
}

}  // namespace camreloc
