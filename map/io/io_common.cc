#include "map/io/io_common.h"

#include <Eigen/SVD>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <iomanip>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <set>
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

// IHDR of a PNG: size, bit depth, colour type.
bool PngInfo(const std::vector<unsigned char>& b, ImageInfo* info) {
  static const unsigned char kSig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (b.size() < 26 || !std::equal(kSig, kSig + 8, b.begin())) return false;
  if (std::string(b.begin() + 12, b.begin() + 16) != "IHDR") return false;
  info->format = "PNG";
  info->width = static_cast<int>(std::min<std::uint32_t>(BigEndian(&b[16], 4), 1u << 30));
  info->height = static_cast<int>(std::min<std::uint32_t>(BigEndian(&b[20], 4), 1u << 30));
  info->bit_depth = b[24];
  info->png_color_type = b[25];
  return true;
}

// Walks the JPEG marker segments to the first SOFn (baseline, progressive, ...).
bool JpegInfo(const std::vector<unsigned char>& b, ImageInfo* info) {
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
      info->format = "JPEG";
      info->height = static_cast<int>(BigEndian(&b[pos + 5], 2));
      info->width = static_cast<int>(BigEndian(&b[pos + 7], 2));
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

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

// "PNG", "JPEG" or "" from the file name.
std::string FormatOfExtension(const std::string& path) {
  const std::string ext = Lower(fs::path(path).extension().string());
  if (ext == ".png") return "PNG";
  if (ext == ".jpg" || ext == ".jpeg") return "JPEG";
  return "";
}

// Warnings for a file that is read although its format surprises: another format than its name
// says, or more than 8 bits per channel (the image readers convert it to 8 bits).
void WarnSurprisingFormat(const std::string& path, const ImageInfo& info,
                          std::vector<std::string>* warnings) {
  const std::string named = FormatOfExtension(path);
  if (!named.empty() && !info.format.empty() && named != info.format) {
    warnings->push_back(path + ": a " + info.format + " file named ." +
                        Lower(fs::path(path).extension().string().substr(1)) + ": read as " +
                        info.format + " (by its content)");
  }
  if (info.format == "PNG" && info.bit_depth == 16) {
    warnings->push_back(path + ": a 16-bit PNG: converted to 8 bits per channel (value / 256)");
  }
}

// A principal point (cx, cy) that lies near the centre of an image s times the size of this one
// (s consistent in x and y, and not about 1): the image was scaled against its calibration.
// Returns s, or 0 when the image fits the intrinsics.
double ScaleAgainstIntrinsics(const Camera& camera) {
  const double sx = 2.0 * camera.cx / camera.width, sy = 2.0 * camera.cy / camera.height;
  const double s = 0.5 * (sx + sy);
  if (!(std::abs(sx - sy) <= 0.15 * s)) return 0.0;
  return s < 0.7 || s > 1.4 ? s : 0.0;
}

std::string Size(int width, int height) {
  return std::to_string(width) + "x" + std::to_string(height);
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
  if (fs::is_directory(path)) Fail(path, "is a directory, not a file");
  if (!fs::is_regular_file(path)) Fail(path, "no such file");
}

void RequireReadableFile(const std::string& path) {
  RequireFile(path);
  if (!std::ifstream(path, std::ios::binary)) Fail(path, "cannot open file (not readable)");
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
  using Json = nlohmann::json;
  std::vector<std::set<std::string>> keys;  // of each object being parsed
  std::string duplicate;
  const Json::parser_callback_t reject_duplicates = [&](int, Json::parse_event_t event,
                                                        Json& parsed) {
    if (event == Json::parse_event_t::object_start) keys.emplace_back();
    if (event == Json::parse_event_t::object_end && !keys.empty()) keys.pop_back();
    if (event == Json::parse_event_t::key && !keys.empty() &&
        !keys.back().insert(parsed.get<std::string>()).second && duplicate.empty()) {
      duplicate = parsed.get<std::string>();
    }
    return true;
  };
  Json j;
  try {
    j = Json::parse(ReadText(path), reject_duplicates);
  } catch (const Json::exception& e) {
    Fail(path, std::string("invalid JSON: ") + e.what());
  }
  if (!duplicate.empty()) Fail(path, "key \"" + duplicate + "\" given twice in one object");
  return j;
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

void CheckImageFitsIntrinsics(const Camera& camera, const std::string& image_path) {
  std::ostringstream what;
  what.precision(6);
  what << "image is " << Size(camera.width, camera.height)
       << ", but the intrinsics' principal point (" << camera.cx << ", " << camera.cy << ")";
  if (const double s = ScaleAgainstIntrinsics(camera); s > 0.0) {
    what << " belongs to an image about " << std::setprecision(3) << s << " times that size ("
         << Size(static_cast<int>(std::lround(s * camera.width)),
                 static_cast<int>(std::lround(s * camera.height)))
         << "): the image is scaled against its calibration";
    Fail(image_path, what.str());
  }
  if (!(camera.cx >= 0.0 && camera.cx <= camera.width && camera.cy >= 0.0 &&
        camera.cy <= camera.height)) {
    what << " lies outside it: the image does not belong to this calibration";
    Fail(image_path, what.str());
  }
}

Camera WithImageSize(Camera camera, const std::string& image_path,
                     std::vector<std::string>* warnings) {
  const ImageInfo info = ReadImageInfo(image_path);
  WarnSurprisingFormat(image_path, info, warnings);
  camera.width = info.width;
  camera.height = info.height;
  try {
    camera.Check();
  } catch (const std::invalid_argument& e) {
    Fail(image_path, std::string("camera: ") + e.what());
  }
  CheckImageFitsIntrinsics(camera, image_path);
  return camera;
}

void CheckStatedImageSize(const Frame& frame, int stated_width, int stated_height,
                          const std::string& path, const std::string& field,
                          std::vector<std::string>* warnings) {
  const Camera& c = frame.camera;
  if (stated_width == c.width && stated_height == c.height) return;
  const std::string what = field + ": states an image of " + Size(stated_width, stated_height) +
                           ", but " + frame.image_path + " is " + Size(c.width, c.height);
  const double sx = static_cast<double>(c.width) / stated_width;
  const double sy = static_cast<double>(c.height) / stated_height;
  if (stated_width <= 0 || stated_height <= 0 || std::abs(sx - sy) < 0.02) {
    Fail(path, what + " (an image scaled against its calibration)");
  }
  warnings->push_back(path + ": " + what + "; the intrinsics fit the image: using its size");
}

Frame MakeFrame(const std::string& id, const std::string& image, const std::string& scan,
                const Camera& camera, const Eigen::Isometry3d& cam_from_lidar,
                float intensity_scale) {
  Frame f;
  f.id = id;
  f.image_path = image;
  f.scan_path = scan;
  f.scan_options.intensity_scale = intensity_scale;
  f.camera = WithImageSize(camera, image, &f.warnings);
  RequireReadableFile(scan);
  f.cam_from_lidar = cam_from_lidar;
  return f;
}

ImageInfo ReadImageInfo(const std::string& path) {
  RequireFile(path);
  const std::vector<unsigned char> head = ReadPrefix(path, 1 << 18);
  ImageInfo info;
  if (PngInfo(head, &info) || JpegInfo(head, &info)) return info;
  const cv::Mat image = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (image.empty()) Fail(path, "cannot read the image size");
  info.width = image.cols;
  info.height = image.rows;
  return info;
}

}  // namespace io_internal

void ReadImageSize(const std::string& path, int* width, int* height) {
  const io_internal::ImageInfo info = io_internal::ReadImageInfo(path);
  *width = info.width;
  *height = info.height;
}

}  // namespace camreloc
