#include "map/io/io_common.h"

#include <Eigen/SVD>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <stdexcept>

namespace camreloc {
namespace io_internal {
namespace {

namespace fs = std::filesystem;

// ---------------------------------------------------------------- image headers

std::uint32_t BigEndian(const unsigned char* p, int bytes) {
  std::uint32_t v = 0;
  for (int i = 0; i < bytes; ++i) v = (v << 8) | p[i];
  return v;
}

bool PngSize(const std::vector<unsigned char>& b, int* width, int* height) {
  static const unsigned char kSig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (b.size() < 24 || !std::equal(kSig, kSig + 8, b.begin())) return false;
  if (std::string(b.begin() + 12, b.begin() + 16) != "IHDR") return false;
  *width = static_cast<int>(BigEndian(&b[16], 4));
  *height = static_cast<int>(BigEndian(&b[20], 4));
  return true;
}

// Walks the JPEG marker segments to the first SOFn (baseline, progressive, ...).
bool JpegSize(const std::vector<unsigned char>& b, int* width, int* height) {
  if (b.size() < 4 || b[0] != 0xFF || b[1] != 0xD8) return false;
  std::size_t pos = 2;
  while (pos + 4 <= b.size()) {
    if (b[pos] != 0xFF) return false;
    const unsigned char marker = b[pos + 1];
    if (marker == 0xFF) {
      ++pos;
      continue;
    }  // fill byte
    if (marker == 0xD8 || marker == 0x01 || (marker >= 0xD0 && marker <= 0xD7)) {
      pos += 2;
      continue;
    }
    const std::size_t length = BigEndian(&b[pos + 2], 2);
    const bool sof =
        marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC;
    if (sof && pos + 9 <= b.size()) {
      *height = static_cast<int>(BigEndian(&b[pos + 5], 2));
      *width = static_cast<int>(BigEndian(&b[pos + 7], 2));
      return true;
    }
    pos += 2 + length;
  }
  return false;
}

std::vector<unsigned char> ReadPrefix(const std::string& path, std::size_t max_bytes) {
  std::ifstream in(path, std::ios::binary);
  if (!in) Fail(path, "cannot open file");
  std::vector<unsigned char> b(max_bytes);
  in.read(reinterpret_cast<char*>(b.data()), static_cast<std::streamsize>(max_bytes));
  b.resize(static_cast<std::size_t>(in.gcount()));
  return b;
}

}  // namespace

void Fail(const std::string& path, const std::string& what) {
  throw std::runtime_error(path + ": " + what);
}

// ---------------------------------------------------------------- files

bool EndsWith(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() &&
         s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

bool StartsWith(const std::string& s, const std::string& prefix) { return s.rfind(prefix, 0) == 0; }

void RequireFile(const std::string& path) {
  if (!fs::is_regular_file(path)) Fail(path, "no such file");
}

std::string ReadText(const std::string& path) {
  RequireFile(path);
  std::ifstream in(path, std::ios::binary);
  if (!in) Fail(path, "cannot open file");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

nlohmann::json ReadJson(const std::string& path) {
  try {
    return nlohmann::json::parse(ReadText(path));
  } catch (const nlohmann::json::exception& e) {
    Fail(path, std::string("invalid JSON: ") + e.what());
  }
}

std::vector<fs::path> SortedEntries(const fs::path& dir) {
  std::vector<fs::path> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<fs::path> FilesEndingWith(const fs::path& dir, const std::string& suffix) {
  std::vector<fs::path> out;
  for (const auto& p : SortedEntries(dir)) {
    if (fs::is_regular_file(p) && EndsWith(p.filename().string(), suffix)) out.push_back(p);
  }
  return out;
}

std::string FirstExisting(const std::vector<fs::path>& candidates) {
  for (const auto& c : candidates) {
    if (fs::is_regular_file(c)) return c.string();
  }
  return "";
}

long StemNumber(const fs::path& p) {
  const std::string stem = p.stem().string();
  if (stem.empty() || stem.size() > 18 ||
      !std::all_of(stem.begin(), stem.end(), [](unsigned char c) { return std::isdigit(c); })) {
    return -1;
  }
  return std::stol(stem);
}

// ---------------------------------------------------------------- rigid transforms

Eigen::Matrix3d Orthonormalized(const Eigen::Matrix3d& R, const std::string& path,
                                const std::string& field) {
  if (!R.allFinite()) Fail(path, field + ": non-finite value");
  if ((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-3 ||
      R.determinant() < 0.0) {
    Fail(path, field + ": rotation is not orthonormal (tolerance 1e-3)");
  }
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
  return svd.matrixU() * svd.matrixV().transpose();
}

Eigen::Isometry3d IsometryFrom34(const Matrix34d& M, const std::string& path,
                                 const std::string& field) {
  if (!M.allFinite()) Fail(path, field + ": non-finite value");
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Orthonormalized(M.leftCols<3>(), path, field);
  T.translation() = M.col(3);
  return T;
}

Eigen::Isometry3d IsometryFrom44(const Eigen::Matrix4d& M, const std::string& path,
                                 const std::string& field) {
  if (!M.allFinite()) Fail(path, field + ": non-finite value");
  if ((M.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() > 1e-9) {
    Fail(path, field + ": last row must be 0 0 0 1");
  }
  return IsometryFrom34(M.topRows<3>(), path, field);
}

Eigen::Isometry3d IsometryFromQuaternion(double w, double x, double y, double z,
                                         const Eigen::Vector3d& t, const std::string& path,
                                         const std::string& field) {
  Eigen::Quaterniond q(w, x, y, z);
  if (!q.coeffs().allFinite() || !t.allFinite()) Fail(path, field + ": non-finite value");
  if (std::abs(q.norm() - 1.0) > 1e-3) Fail(path, field + ": quaternion is not unit length");
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = q.normalized().toRotationMatrix();
  T.translation() = t;
  return T;
}

// ---------------------------------------------------------------- cameras and frames

Camera PinholeFromK(const Eigen::Matrix3d& K) {
  return Camera::Pinhole(0, 0, K(0, 0), K(1, 1), K(0, 2), K(1, 2));  // size: from the image
}

void SetRadTan(const std::vector<double>& dist, const std::string& path, const std::string& field,
               Camera* camera) {
  if (std::all_of(dist.begin(), dist.end(), [](double d) { return d == 0.0; })) return;
  if (dist.size() != 4 && dist.size() != 5) {
    Fail(path, field + ": expected 4 or 5 coefficients (k1 k2 p1 p2 [k3]), found " +
                   std::to_string(dist.size()));
  }
  camera->model = CameraModel::kRadTan;
  camera->dist = dist;
}

Camera WithImageSize(Camera camera, const std::string& image_path) {
  ReadImageSize(image_path, &camera.width, &camera.height);
  try {
    camera.Check();
  } catch (const std::invalid_argument& e) {
    Fail(image_path, std::string("camera: ") + e.what());
  }
  return camera;
}

Frame MakeFrame(const std::string& id, const std::string& image, const std::string& scan,
                const Camera& camera, const Eigen::Isometry3d& cam_from_lidar,
                float intensity_scale) {
  Frame f;
  f.id = id;
  f.image_path = image;
  f.scan_path = scan;
  f.scan_options.intensity_scale = intensity_scale;
  f.camera = WithImageSize(camera, image);
  f.cam_from_lidar = cam_from_lidar;
  return f;
}

}  // namespace io_internal

void ReadImageSize(const std::string& path, int* width, int* height) {
  io_internal::RequireFile(path);
  const std::vector<unsigned char> head = io_internal::ReadPrefix(path, 1 << 18);
  if (io_internal::PngSize(head, width, height) || io_internal::JpegSize(head, width, height)) {
    return;
  }
  const cv::Mat image = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (image.empty()) io_internal::Fail(path, "cannot read the image size");
  *width = image.cols;
  *height = image.rows;
}

}  // namespace camreloc
