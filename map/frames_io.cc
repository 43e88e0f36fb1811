#include "map/frames_io.h"

#include <yaml-cpp/yaml.h>

#include <Eigen/SVD>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "map/atomic_file.h"

namespace camreloc {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Matrix34d = Eigen::Matrix<double, 3, 4>;

[[noreturn]] void Fail(const std::string& path, const std::string& what) {
  throw std::runtime_error(path + ": " + what);
}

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

json ReadJson(const std::string& path) {
  try {
    return json::parse(ReadText(path));
  } catch (const json::exception& e) {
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

// Files in `dir` whose name ends with `suffix`, sorted.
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

// Integer value of an all-digit file stem ("0000000001" -> 1), or -1.
long StemNumber(const fs::path& p) {
  const std::string stem = p.stem().string();
  if (stem.empty() || stem.size() > 18 ||
      !std::all_of(stem.begin(), stem.end(), [](unsigned char c) { return std::isdigit(c); })) {
    return -1;
  }
  return std::stol(stem);
}

// ---------------------------------------------------------------- rigid transforms

// Validates a rotation (finite, orthonormal within 1e-3, det +1) and returns its nearest
// rotation (SVD), so slightly non-orthonormal calibrations (KITTI Tr) become exact isometries.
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

// ---------------------------------------------------------------- KITTI text files

// "key: v0 v1 ..." lines; lines without ':' or with non-numeric values are skipped.
std::map<std::string, std::vector<double>> ReadKeyedNumbers(const std::string& path) {
  std::istringstream in(ReadText(path));
  std::map<std::string, std::vector<double>> out;
  for (std::string line; std::getline(in, line);) {
    const auto colon = line.find(':');
    if (colon == std::string::npos) continue;
    std::string key = line.substr(0, colon);
    key.erase(
        std::remove_if(key.begin(), key.end(), [](unsigned char c) { return std::isspace(c); }),
        key.end());
    std::istringstream values(line.substr(colon + 1));
    std::vector<double> v;
    for (std::string tok; values >> tok;) {
      char* end = nullptr;
      v.push_back(std::strtod(tok.c_str(), &end));
      if (*end != '\0') Fail(path, key + ": bad number '" + tok + "'");
    }
    out[key] = v;
  }
  return out;
}

template <int Rows, int Cols>
Eigen::Matrix<double, Rows, Cols> RowMajor(const std::vector<double>& v, const std::string& path,
                                           const std::string& key) {
  if (v.size() != static_cast<std::size_t>(Rows * Cols)) {
    Fail(path, key + ": expected " + std::to_string(Rows * Cols) + " numbers, found " +
                   std::to_string(v.size()));
  }
  Eigen::Matrix<double, Rows, Cols> M;
  for (int r = 0; r < Rows; ++r) {
    for (int c = 0; c < Cols; ++c) M(r, c) = v[r * Cols + c];
  }
  if (!M.allFinite()) Fail(path, key + ": non-finite value");
  return M;
}

// The first of `keys` present in `values`, or nullptr.
const std::vector<double>* FindKey(const std::map<std::string, std::vector<double>>& values,
                                   std::initializer_list<const char*> keys) {
  for (const char* k : keys) {
    const auto it = values.find(k);
    if (it != values.end()) return &it->second;
  }
  return nullptr;
}

// P0..P3: P2 is required, a missing other one stays zero (checked where it is used).
void ReadProjections(const std::map<std::string, std::vector<double>>& values,
                     const std::string& path, Matrix34d P[4]) {
  for (int i = 0; i < 4; ++i) {
    const std::string key = "P" + std::to_string(i);
    const auto* v = FindKey(values, {key.c_str()});
    if (!v && i == 2) Fail(path, "P2: missing");
    P[i] = v ? RowMajor<3, 4>(*v, path, key) : Matrix34d::Zero();
  }
}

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

// ---------------------------------------------------------------- frame assembly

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

// Camera and cam_from_rect0 of KITTI projection P_index, which must be present.
Camera KittiCamera(const Matrix34d P[4], int index, const std::string& calib_path,
                   Eigen::Isometry3d* cam_from_rect0) {
  const std::string key = "P" + std::to_string(index);
  if (P[index].isZero()) Fail(calib_path, key + ": missing");
  try {
    return CameraFromProjection(P[index], cam_from_rect0);
  } catch (const std::invalid_argument& e) {
    Fail(calib_path, key + ": " + e.what());
  }
}

// Image files of camera `index` (image_2 / image_3 directories) keyed by stem number.
std::map<long, std::string> NumberedFiles(const fs::path& dir, const std::string& ext) {
  std::map<long, std::string> out;
  if (!fs::is_directory(dir)) return out;
  for (const auto& p : SortedEntries(dir)) {
    if (p.extension() == ext && StemNumber(p) >= 0) out[StemNumber(p)] = p.string();
  }
  return out;
}

std::string KittiFrameId(const fs::path& scan, int camera_index) {
  const std::string stem = scan.stem().string();
  return camera_index == 2 ? stem : "image_" + std::to_string(camera_index) + "/" + stem;
}

constexpr float kKittiIntensityScale = 1.0f;  // reflectance in [0, 1]

// ---------------------------------------------------------------- KITTI object

// calib, velodyne and image_N directories of one KITTI object split.
struct KittiObjectDirs {
  fs::path calib, velodyne;
  std::map<int, fs::path> images;  // camera index -> directory
};

std::vector<Frame> LoadKittiObject(const KittiObjectDirs& dirs) {
  const auto calibs = NumberedFiles(dirs.calib, ".txt");
  const auto scans = NumberedFiles(dirs.velodyne, ".bin");
  std::vector<Frame> frames;
  for (const auto& [cam_index, image_dir] : dirs.images) {
    const auto images = NumberedFiles(image_dir, ".png");
    for (const auto& [number, scan] : scans) {
      if (!calibs.count(number) || !images.count(number)) continue;
      const std::string& calib_path = calibs.at(number);
      const KittiObjectCalib calib = ReadKittiObjectCalib(calib_path);
      Eigen::Isometry3d cam_from_rect0;
      const Camera camera = KittiCamera(calib.P, cam_index, calib_path, &cam_from_rect0);
      frames.push_back(MakeFrame(KittiFrameId(scan, cam_index), images.at(number), scan, camera,
                                 cam_from_rect0 * calib.rect0_from_velo, kKittiIntensityScale));
    }
  }
  return frames;
}

// Directory named `name` at depth <= max_depth below `dir` holding a file ending with `ext`.
std::vector<fs::path> FindDirs(const fs::path& dir, const std::string& name, const std::string& ext,
                               int max_depth) {
  std::vector<fs::path> out;
  if (max_depth < 1) return out;
  for (const auto& p : SortedEntries(dir)) {
    if (!fs::is_directory(p)) continue;
    if (p.filename() == name && !FilesEndingWith(p, ext).empty()) out.push_back(p);
    const auto deeper = FindDirs(p, name, ext, max_depth - 1);
    out.insert(out.end(), deeper.begin(), deeper.end());
  }
  return out;
}

// A KITTI object split at `dir`: calib/ (depth <= 2), velodyne/ and image_2|3/ (depth <= 3),
// each found exactly once (the testing000007 layout scatters them over sibling trees).
std::optional<KittiObjectDirs> FindKittiObjectDirs(const fs::path& dir) {
  const auto calib = FindDirs(dir, "calib", ".txt", 2);
  const auto velodyne = FindDirs(dir, "velodyne", ".bin", 3);
  if (calib.size() != 1 || velodyne.size() != 1) return std::nullopt;
  KittiObjectDirs dirs{calib[0], velodyne[0], {}};
  for (int cam : {2, 3}) {
    const auto images = FindDirs(dir, "image_" + std::to_string(cam), ".png", 3);
    if (images.size() == 1) dirs.images[cam] = images[0];
  }
  if (dirs.images.empty()) return std::nullopt;
  return dirs;
}

// Flat KITTI object folders: NNNNNN.bin + NNNNNN(.png|_image.png) + a calib text file.
std::vector<Frame> LoadKittiObjectFlat(const fs::path& dir) {
  std::vector<Frame> frames;
  for (const auto& scan : FilesEndingWith(dir, ".bin")) {
    const std::string stem = scan.stem().string();
    if (StemNumber(scan) < 0) continue;
    const std::string image = FirstExisting({dir / (stem + ".png"), dir / (stem + "_image.png")});
    const std::string calib_path = FirstExisting(
        {dir / (stem + "_calib.txt"), dir / (stem + "_calib_from_pkl.txt"), dir / (stem + ".txt")});
    if (image.empty() || calib_path.empty()) continue;
    const KittiObjectCalib calib = ReadKittiObjectCalib(calib_path);
    Eigen::Isometry3d cam_from_rect0;
    const Camera camera = KittiCamera(calib.P, 2, calib_path, &cam_from_rect0);
    frames.push_back(MakeFrame(stem, image, scan.string(), camera,
                               cam_from_rect0 * calib.rect0_from_velo, kKittiIntensityScale));
  }
  return frames;
}

// ---------------------------------------------------------------- KITTI odometry

std::vector<Frame> LoadKittiOdometry(const fs::path& dir) {
  const std::string calib_path = FirstExisting({dir / "calib_with_Tr.txt", dir / "calib.txt"});
  const KittiOdometryCalib calib = ReadKittiOdometryCalib(calib_path);
  if (!calib.cam0_from_velo) Fail(calib_path, "Tr: missing (velodyne -> cam0 is needed)");
  std::string poses_path = FirstExisting({dir / "poses.txt"});
  for (const auto& p : FilesEndingWith(dir, ".txt")) {
    if (poses_path.empty() && StartsWith(p.filename().string(), "poses")) poses_path = p.string();
  }
  const std::vector<Eigen::Isometry3d> poses =
      poses_path.empty() ? std::vector<Eigen::Isometry3d>{} : ReadKittiPoses(poses_path);
  const auto scans = NumberedFiles(dir / "velodyne", ".bin");
  std::vector<Frame> frames;
  for (int cam : {2, 3}) {
    const auto images = NumberedFiles(dir / ("image_" + std::to_string(cam)), ".png");
    for (const auto& [number, scan] : scans) {
      if (!images.count(number)) continue;
      Eigen::Isometry3d cam_from_rect0;
      const Camera camera = KittiCamera(calib.P, cam, calib_path, &cam_from_rect0);
      Frame f = MakeFrame(KittiFrameId(scan, cam), images.at(number), scan, camera,
                          cam_from_rect0 * *calib.cam0_from_velo, kKittiIntensityScale);
      // pose_k = cam0(0)_from_cam0(k) (KITTI). The map frame is the LiDAR frame of frame 0, so
      // that map z is up and map tiles lie on the ground: map_from_lidar = Tr^-1 * pose_k * Tr.
      if (number < static_cast<long>(poses.size()))
        f.map_from_lidar = calib.cam0_from_velo->inverse() * poses[number] * *calib.cam0_from_velo;
      frames.push_back(f);
    }
  }
  return frames;
}

// ---------------------------------------------------------------- JSON helpers

const json& Member(const json& j, const std::string& key, const std::string& path,
                   const std::string& context) {
  if (!j.is_object() || !j.contains(key)) Fail(path, context + key + ": missing");
  return j.at(key);
}

double Number(const json& j, const std::string& path, const std::string& field) {
  if (!j.is_number()) Fail(path, field + ": expected a number");
  const double v = j.get<double>();
  if (!std::isfinite(v)) Fail(path, field + ": non-finite value");
  return v;
}

// Numbers of a flat array, or of a nested array of rows (flattened row-major).
std::vector<double> Numbers(const json& j, const std::string& path, const std::string& field) {
  std::vector<double> out;
  if (!j.is_array()) Fail(path, field + ": expected an array");
  for (std::size_t i = 0; i < j.size(); ++i) {
    if (j[i].is_array()) {
      const auto row = Numbers(j[i], path, field + "[" + std::to_string(i) + "]");
      out.insert(out.end(), row.begin(), row.end());
    } else {
      out.push_back(Number(j[i], path, field + "[" + std::to_string(i) + "]"));
    }
  }
  return out;
}

// A value stored as JSON null (NaN written by other tools) reads as NaN, so that it is reported
// as non-finite rather than as a type error.
double NumberOrNan(const json& j, const std::string& path, const std::string& field) {
  if (j.is_null()) Fail(path, field + ": non-finite value (null)");
  return Number(j, path, field);
}

// A 4x4 matrix written as 4 rows of 4 numbers.
Eigen::Matrix4d Matrix4FromRows(const json& j, const std::string& path, const std::string& field) {
  const std::string shape_error = "expected 4x4 matrix (4 rows of 4 numbers)";
  if (!j.is_array() || j.size() != 4) Fail(path, field + ": " + shape_error);
  Eigen::Matrix4d M;
  for (int r = 0; r < 4; ++r) {
    if (!j[r].is_array() || j[r].size() != 4) Fail(path, field + ": " + shape_error);
    for (int c = 0; c < 4; ++c) M(r, c) = NumberOrNan(j[r][c], path, field);
  }
  return M;
}

Eigen::Matrix4d Matrix4FromFlat(const std::vector<double>& v, const std::string& path,
                                const std::string& field) {
  if (v.size() != 16) Fail(path, field + ": expected 4x4 matrix (16 numbers)");
  return Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>>(v.data());
}

Eigen::Matrix3d Matrix3FromFlat(const std::vector<double>& v, const std::string& path,
                                const std::string& field) {
  if (v.size() != 9) Fail(path, field + ": expected 3x3 matrix (9 numbers)");
  return Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(v.data());
}

Camera PinholeFromK(const Eigen::Matrix3d& K) {
  Camera c;
  c.fx = K(0, 0);
  c.fy = K(1, 1);
  c.cx = K(0, 2);
  c.cy = K(1, 2);
  return c;
}

// OpenCV distortion vector: 4 or 5 radial-tangential coefficients; none or all zero: pinhole.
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

// ---------------------------------------------------------------- OpenCalib

// The object under the single top-level key ("center_camera-intrinsic": {...}) -> "param".
const json& OpenCalibParam(const json& j, const std::string& path) {
  if (!j.is_object() || j.size() != 1) Fail(path, "expected one top-level sensor entry");
  return Member(j.begin().value(), "param", path, j.begin().key() + ".");
}

std::vector<Frame> LoadOpenCalib(const fs::path& dir) {
  const std::string intrinsic_path = FilesEndingWith(dir, "-intrinsic.json").front().string();
  const std::string extrinsic_path = FilesEndingWith(dir, "-extrinsic.json").front().string();
  const json intr_file = ReadJson(intrinsic_path), extr_file = ReadJson(extrinsic_path);
  const json& intr = OpenCalibParam(intr_file, intrinsic_path);
  const json& extr = OpenCalibParam(extr_file, extrinsic_path);
  const auto& K_data = Member(Member(intr, "cam_K", intrinsic_path, "param."), "data",
                              intrinsic_path, "param.cam_K.");
  Camera camera = PinholeFromK(Matrix3FromFlat(Numbers(K_data, intrinsic_path, "param.cam_K.data"),
                                               intrinsic_path, "param.cam_K.data"));
  if (intr.contains("cam_dist")) {
    const auto& d = Member(intr["cam_dist"], "data", intrinsic_path, "param.cam_dist.");
    SetRadTan(Numbers(d, intrinsic_path, "param.cam_dist.data"), intrinsic_path,
              "param.cam_dist.data", &camera);
  }
  const auto& T_data = Member(Member(extr, "sensor_calib", extrinsic_path, "param."), "data",
                              extrinsic_path, "param.sensor_calib.");
  const Eigen::Isometry3d cam_from_lidar =
      IsometryFrom44(Matrix4FromFlat(Numbers(T_data, extrinsic_path, "param.sensor_calib.data"),
                                     extrinsic_path, "param.sensor_calib.data"),
                     extrinsic_path, "param.sensor_calib.data");
  std::vector<Frame> frames;
  // Image size: the image's own (the manual_calib JSON's img_dist_h is wrong).
  for (const auto& scan : FilesEndingWith(dir, ".pcd")) {
    const std::string stem = scan.stem().string();
    const std::string image = FirstExisting({dir / (stem + ".png"), dir / (stem + ".jpg")});
    if (!image.empty()) {
      frames.push_back(MakeFrame(stem, image, scan.string(), camera, cam_from_lidar, 255.0f));
    }
  }
  return frames;
}

// ---------------------------------------------------------------- DGP

Eigen::Isometry3d DgpPose(const json& pose, const std::string& path, const std::string& field) {
  const json& q = Member(pose, "rotation", path, field + ".");
  const json& t = Member(pose, "translation", path, field + ".");
  auto num = [&](const json& o, const char* k, const std::string& f) {
    return Number(Member(o, k, path, f), path, f + k);
  };
  const std::string qf = field + ".rotation.", tf = field + ".translation.";
  return IsometryFromQuaternion(
      num(q, "qw", qf), num(q, "qx", qf), num(q, "qy", qf), num(q, "qz", qf),
      Eigen::Vector3d(num(t, "x", tf), num(t, "y", tf), num(t, "z", tf)), path, field);
}

struct DgpCalibration {
  std::map<std::string, Eigen::Isometry3d> vehicle_from_sensor;
  std::map<std::string, Camera> cameras;
};

DgpCalibration ReadDgpCalibration(const std::string& path) {
  const json j = ReadJson(path);
  const json& names = Member(j, "names", path, "");
  const json& extr = Member(j, "extrinsics", path, "");
  const json& intr = Member(j, "intrinsics", path, "");
  if (!names.is_array() || extr.size() != names.size() || intr.size() != names.size()) {
    Fail(path, "names/extrinsics/intrinsics: expected arrays of equal length");
  }
  DgpCalibration calib;
  for (std::size_t i = 0; i < names.size(); ++i) {
    const std::string name = names[i].get<std::string>();
    const std::string f = "intrinsics[" + std::to_string(i) + "].";
    calib.vehicle_from_sensor[name] =
        DgpPose(extr[i], path, "extrinsics[" + std::to_string(i) + "]");
    Camera c;  // skew is ignored (0 in the published data)
    c.fx = Number(Member(intr[i], "fx", path, f), path, f + "fx");
    c.fy = Number(Member(intr[i], "fy", path, f), path, f + "fy");
    c.cx = Number(Member(intr[i], "cx", path, f), path, f + "cx");
    c.cy = Number(Member(intr[i], "cy", path, f), path, f + "cy");
    if (c.fx > 0.0) calib.cameras[name] = c;
  }
  return calib;
}

// The sample's LiDAR datum (its point_cloud object and sensor name).
struct DgpLidar {
  const json* point_cloud = nullptr;
  std::string name;
};

// One frame per sample and camera; scans are the derived *.xyzi.bin next to each .npz.
std::vector<Frame> LoadDgpScene(const std::string& scene_path) {
  const json scene = ReadJson(scene_path);
  const fs::path dir = fs::path(scene_path).parent_path();
  std::map<std::string, const json*> data;
  for (const auto& d : Member(scene, "data", scene_path, ""))
    data[d.at("key").get<std::string>()] = &d;
  std::vector<Frame> frames;
  const json& samples = Member(scene, "samples", scene_path, "");
  for (std::size_t s = 0; s < samples.size(); ++s) {
    const std::string field = "samples[" + std::to_string(s) + "].";
    const std::string calib_path =
        (dir / "calibration" /
         (Member(samples[s], "calibration_key", scene_path, field).get<std::string>() + ".json"))
            .string();
    const DgpCalibration calib = ReadDgpCalibration(calib_path);
    DgpLidar lidar;
    std::vector<const json*> images;
    for (const auto& key : Member(samples[s], "datum_keys", scene_path, field)) {
      if (!data.count(key.get<std::string>())) Fail(scene_path, field + "datum_keys: unknown key");
      const json& d = *data[key.get<std::string>()];
      const json& datum = d.at("datum");
      if (datum.contains("point_cloud")) lidar = {&datum.at("point_cloud"), d.at("id").at("name")};
      if (datum.contains("image")) images.push_back(&d);
    }
    if (!lidar.point_cloud) Fail(scene_path, field + "datum_keys: no point_cloud datum");
    std::string scan = (dir / lidar.point_cloud->at("filename").get<std::string>()).string();
    if (EndsWith(scan, ".npz")) scan = scan.substr(0, scan.size() - 4) + ".xyzi.bin";
    RequireFile(scan);
    const Eigen::Isometry3d map_from_lidar =
        DgpPose(Member(*lidar.point_cloud, "pose", scene_path, field), scene_path, field + "pose");
    const Eigen::Isometry3d& vehicle_from_lidar = calib.vehicle_from_sensor.at(lidar.name);
    for (const json* d : images) {
      const std::string name = d->at("id").at("name");
      if (!calib.cameras.count(name)) Fail(calib_path, "intrinsics: no camera '" + name + "'");
      const std::string image =
          (dir / d->at("datum").at("image").at("filename").get<std::string>()).string();
      const Eigen::Isometry3d cam_from_lidar =
          calib.vehicle_from_sensor.at(name).inverse() * vehicle_from_lidar;
      Frame f = MakeFrame(name + "/" + std::to_string(s), image, scan, calib.cameras.at(name),
                          cam_from_lidar, 1.0f);
      f.map_from_lidar = map_from_lidar;
      frames.push_back(f);
    }
  }
  return frames;
}

// ---------------------------------------------------------------- SUSTechPOINTS

std::vector<Frame> LoadSustech(const fs::path& dir) {
  std::vector<Frame> frames;
  for (const auto& calib_path : FilesEndingWith(dir / "calib" / "camera", ".json")) {
    const std::string name = calib_path.stem().string();
    const std::string cp = calib_path.string();
    const json j = ReadJson(cp);
    const Camera camera = PinholeFromK(
        Matrix3FromFlat(Numbers(Member(j, "intrinsic", cp, ""), cp, "intrinsic"), cp, "intrinsic"));
    const Eigen::Isometry3d cam_from_lidar = IsometryFrom44(
        Matrix4FromFlat(Numbers(Member(j, "extrinsic", cp, ""), cp, "extrinsic"), cp, "extrinsic"),
        cp, "extrinsic");
    for (const auto& scan : FilesEndingWith(dir / "lidar", ".pcd")) {
      const std::string stem = scan.stem().string();
      const fs::path cam_dir = dir / "camera" / name;
      const std::string image =
          FirstExisting({cam_dir / (stem + ".jpg"), cam_dir / (stem + ".png")});
      if (!image.empty()) {
        frames.push_back(
            MakeFrame(name + "/" + stem, image, scan.string(), camera, cam_from_lidar, 255.0f));
      }
    }
  }
  return frames;
}

// ---------------------------------------------------------------- RELLIS-3D

// transforms.yaml: the single entry "<lidar>-<camera>": {q: {w,x,y,z}, t: {x,y,z}} is the camera
// pose in the lidar frame (lidar_from_cam).
Eigen::Isometry3d ReadRellisLidarFromCam(const std::string& path) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::Exception& e) {
    Fail(path, std::string("invalid YAML: ") + e.what());
  }
  if (!root.IsMap() || root.size() != 1) Fail(path, "expected one transform entry");
  const std::string key = root.begin()->first.as<std::string>();
  const YAML::Node tf = root.begin()->second;
  auto num = [&](const char* group, const char* k) {
    const YAML::Node n = tf[group][k];
    if (!n) Fail(path, key + "." + group + "." + k + ": missing");
    return n.as<double>();
  };
  return IsometryFromQuaternion(num("q", "w"), num("q", "x"), num("q", "y"), num("q", "z"),
                                Eigen::Vector3d(num("t", "x"), num("t", "y"), num("t", "z")), path,
                                key);
}

Camera ReadRellisCameraInfo(const std::string& path) {
  std::istringstream in(ReadText(path));
  Camera c;
  if (!(in >> c.fx >> c.fy >> c.cx >> c.cy)) Fail(path, "expected fx fy cx cy");
  return c;
}

// frameNNNNNN-<stamp>.jpg + NNNNNN.bin (OS1, SemanticKITTI layout).
std::vector<Frame> LoadRellis(const fs::path& dir) {
  const Camera camera = ReadRellisCameraInfo((dir / "camera_info.txt").string());
  const Eigen::Isometry3d cam_from_lidar =
      ReadRellisLidarFromCam((dir / "transforms.yaml").string()).inverse();
  std::vector<Frame> frames;
  for (const auto& image : FilesEndingWith(dir, ".jpg")) {
    const std::string name = image.stem().string();
    if (!StartsWith(name, "frame")) continue;
    const std::string number = name.substr(5, name.find('-') - 5);
    const fs::path scan = dir / (number + ".bin");
    if (fs::is_regular_file(scan)) {
      frames.push_back(
          MakeFrame(number, image.string(), scan.string(), camera, cam_from_lidar, 0.0f));
    }
  }
  return frames;
}

// ---------------------------------------------------------------- NoobCalibration (rslidar)

bool IsNoobCalibrationJson(const fs::path& p) {
  try {
    const json j = json::parse(ReadText(p.string()));
    return j.is_object() && j.contains("intrinsic") && j.contains("rotation") &&
           j.contains("translation") && j.contains("distortion");
  } catch (const json::exception&) {
    return false;
  }
}

// JSON with intrinsic (3x3), distortion (OpenCV k1 k2 p1 p2 k3), rotation / translation giving
// lidar_from_cam (X_lidar = R X_cam + t). The scan is <stem>.pcd or the folder's only PCD.
Frame LoadNoobCalibration(const fs::path& json_path) {
  const std::string jp = json_path.string();
  const json j = ReadJson(jp);
  Camera camera = PinholeFromK(
      Matrix3FromFlat(Numbers(Member(j, "intrinsic", jp, ""), jp, "intrinsic"), jp, "intrinsic"));
  SetRadTan(Numbers(Member(j, "distortion", jp, ""), jp, "distortion"), jp, "distortion", &camera);
  const auto t = Numbers(Member(j, "translation", jp, ""), jp, "translation");
  if (t.size() != 3) Fail(jp, "translation: expected 3 numbers");
  Matrix34d lidar_from_cam;
  lidar_from_cam << Matrix3FromFlat(Numbers(Member(j, "rotation", jp, ""), jp, "rotation"), jp,
                                    "rotation"),
      Eigen::Vector3d(t[0], t[1], t[2]);
  const fs::path dir = json_path.parent_path();
  const std::string stem = json_path.stem().string();
  const auto pcds = FilesEndingWith(dir, ".pcd");
  std::string scan = FirstExisting({dir / (stem + ".pcd")});
  if (scan.empty() && pcds.size() == 1) scan = pcds[0].string();
  if (scan.empty()) Fail(jp, "no matching .pcd scan beside it");
  const fs::path scan_stem = dir / fs::path(scan).stem();
  const std::string image =
      FirstExisting({dir / (stem + ".png"), dir / (stem + ".jpg"), scan_stem.string() + ".png",
                     scan_stem.string() + ".jpg"});
  if (image.empty()) Fail(jp, "no matching image beside it");
  return MakeFrame(stem, image, scan, camera,
                   IsometryFrom34(lidar_from_cam, jp, "rotation").inverse(), 255.0f);
}

std::vector<Frame> LoadNoobCalibrationDir(const fs::path& dir) {
  std::vector<Frame> frames;
  for (const auto& p : FilesEndingWith(dir, ".json")) {
    if (IsNoobCalibrationJson(p)) frames.push_back(LoadNoobCalibration(p));
  }
  return frames;
}

// ---------------------------------------------------------------- layout detection

bool HasNumberedCalibFlat(const fs::path& dir) {
  for (const auto& scan : FilesEndingWith(dir, ".bin")) {
    const std::string stem = scan.stem().string();
    if (StemNumber(scan) < 0) continue;
    if (!FirstExisting({dir / (stem + ".png"), dir / (stem + "_image.png")}).empty() &&
        !FirstExisting({dir / (stem + "_calib.txt"), dir / (stem + "_calib_from_pkl.txt"),
                        dir / (stem + ".txt")})
             .empty()) {
      return true;
    }
  }
  return false;
}

bool IsKittiOdometry(const fs::path& dir) {
  return !FirstExisting({dir / "calib_with_Tr.txt", dir / "calib.txt"}).empty() &&
         fs::is_directory(dir / "velodyne") &&
         (fs::is_directory(dir / "image_2") || fs::is_directory(dir / "image_3"));
}

bool HasNoobCalibrationJson(const fs::path& dir) {
  if (FilesEndingWith(dir, ".pcd").empty()) return false;
  for (const auto& p : FilesEndingWith(dir, ".json")) {
    if (IsNoobCalibrationJson(p)) return true;
  }
  return false;
}

std::string DgpSceneJson(const fs::path& dir) {
  if (!fs::is_directory(dir / "calibration")) return "";
  for (const auto& p : FilesEndingWith(dir, ".json")) {
    if (StartsWith(p.filename().string(), "scene_")) return p.string();
  }
  return "";
}

// Loads `dir` when it is one data set's folder; returns false when no layout matches it.
// KITTI object splits match only when no sub-folder is a split by itself.
bool LoadKnownLayout(const fs::path& dir, std::vector<Frame>* frames) {
  auto take = [&](std::vector<Frame> f) {
    *frames = std::move(f);
    return true;
  };
  if (!DgpSceneJson(dir).empty()) return take(LoadDgpScene(DgpSceneJson(dir)));
  if (IsKittiOdometry(dir)) return take(LoadKittiOdometry(dir));
  if (!FilesEndingWith(dir, "-intrinsic.json").empty() &&
      !FilesEndingWith(dir, "-extrinsic.json").empty()) {
    return take(LoadOpenCalib(dir));
  }
  if (fs::is_directory(dir / "calib" / "camera") && fs::is_directory(dir / "lidar")) {
    return take(LoadSustech(dir));
  }
  if (fs::is_regular_file(dir / "camera_info.txt") &&
      fs::is_regular_file(dir / "transforms.yaml")) {
    return take(LoadRellis(dir));
  }
  if (HasNoobCalibrationJson(dir)) return take(LoadNoobCalibrationDir(dir));
  if (HasNumberedCalibFlat(dir)) return take(LoadKittiObjectFlat(dir));
  const auto kitti = FindKittiObjectDirs(dir);
  if (!kitti) return false;
  for (const auto& child : SortedEntries(dir)) {
    if (fs::is_directory(child) && FindKittiObjectDirs(child)) return false;
  }
  return take(LoadKittiObject(*kitti));
}

// Depth-first: a folder that is a data set loads; otherwise its sub-folders are searched and
// their frame ids prefixed with the sub-folder name.
void LoadTree(const fs::path& dir, const std::string& id_prefix, int depth,
              std::vector<Frame>* frames) {
  std::vector<Frame> here;
  if (LoadKnownLayout(dir, &here)) {
    for (auto& f : here) f.id = id_prefix + f.id;
    frames->insert(frames->end(), here.begin(), here.end());
    return;
  }
  if (depth >= 8) return;
  for (const auto& child : SortedEntries(dir)) {
    const std::string name = child.filename().string();
    if (!fs::is_directory(child) || name.empty() || name[0] == '.' || name[0] == '_') continue;
    LoadTree(child, id_prefix + name + "/", depth + 1, frames);
  }
}

// ---------------------------------------------------------------- frames JSON

constexpr const char* kFramesFormat = "camreloc_frames";
constexpr int kFramesVersion = 1;

json MatrixJson(const Eigen::Isometry3d& T) {
  json rows = json::array();
  for (int r = 0; r < 4; ++r) {
    rows.push_back({T.matrix()(r, 0), T.matrix()(r, 1), T.matrix()(r, 2), T.matrix()(r, 3)});
  }
  return rows;
}

json CameraJson(const Camera& c) {
  return {{"model", ToString(c.model)},
          {"width", c.width},
          {"height", c.height},
          {"fx", c.fx},
          {"fy", c.fy},
          {"cx", c.cx},
          {"cy", c.cy},
          {"dist", c.dist}};
}

// Path as written: relative to the JSON's folder when it lies below it, else absolute.
std::string PathForJson(const std::string& p, const fs::path& json_dir) {
  const fs::path abs = fs::absolute(p).lexically_normal();
  const fs::path rel = abs.lexically_relative(json_dir);
  if (!rel.empty() && *rel.begin() != "..") return rel.generic_string();
  return abs.generic_string();
}

json FrameJson(const Frame& f, const fs::path& json_dir) {
  json j = {{"id", f.id},
            {"image", PathForJson(f.image_path, json_dir)},
            {"scan", PathForJson(f.scan_path, json_dir)},
            {"scan_format", ToString(f.scan_options.format)},
            {"intensity_scale", f.scan_options.intensity_scale},
            {"drop_invalid_points", f.scan_options.drop_invalid_points},
            {"camera", CameraJson(f.camera)},
            {"cam_from_lidar", MatrixJson(f.cam_from_lidar)}};
  if (f.map_from_lidar) j["map_from_lidar"] = MatrixJson(*f.map_from_lidar);
  return j;
}

std::string String(const json& j, const std::string& path, const std::string& field) {
  if (!j.is_string()) Fail(path, field + ": expected a string");
  return j.get<std::string>();
}

int Integer(const json& j, const std::string& path, const std::string& field) {
  if (!j.is_number_integer()) Fail(path, field + ": expected an integer");
  return j.get<int>();
}

Camera CameraFromJson(const json& j, const std::string& path, const std::string& field) {
  const std::string f = field + ".";
  Camera c;
  try {
    c.model = CameraModelFromString(String(Member(j, "model", path, f), path, f + "model"));
  } catch (const std::invalid_argument& e) {
    Fail(path, f + "model: " + e.what());
  }
  c.width = Integer(Member(j, "width", path, f), path, f + "width");
  c.height = Integer(Member(j, "height", path, f), path, f + "height");
  c.fx = NumberOrNan(Member(j, "fx", path, f), path, f + "fx");
  c.fy = NumberOrNan(Member(j, "fy", path, f), path, f + "fy");
  c.cx = NumberOrNan(Member(j, "cx", path, f), path, f + "cx");
  c.cy = NumberOrNan(Member(j, "cy", path, f), path, f + "cy");
  if (j.contains("dist")) c.dist = Numbers(j["dist"], path, f + "dist");
  try {
    c.Check();
  } catch (const std::invalid_argument& e) {
    Fail(path, field + ": " + e.what());
  }
  return c;
}

std::string ResolvePath(const std::string& p, const fs::path& json_dir) {
  const fs::path path(p);
  return (path.is_absolute() ? path : json_dir / path).lexically_normal().string();
}

Frame FrameFromJson(const json& j, const std::string& path, const std::string& field,
                    const fs::path& json_dir) {
  const std::string f = field + ".";
  Frame frame;
  frame.id = String(Member(j, "id", path, f), path, f + "id");
  frame.image_path = ResolvePath(String(Member(j, "image", path, f), path, f + "image"), json_dir);
  frame.scan_path = ResolvePath(String(Member(j, "scan", path, f), path, f + "scan"), json_dir);
  if (j.contains("scan_format")) {
    try {
      frame.scan_options.format =
          ScanFormatFromString(String(j["scan_format"], path, f + "scan_format"));
    } catch (const std::invalid_argument& e) {
      Fail(path, f + "scan_format: " + e.what());
    }
  }
  if (j.contains("intensity_scale")) {
    frame.scan_options.intensity_scale =
        static_cast<float>(NumberOrNan(j["intensity_scale"], path, f + "intensity_scale"));
  }
  if (j.contains("drop_invalid_points")) {
    if (!j["drop_invalid_points"].is_boolean())
      Fail(path, f + "drop_invalid_points: expected a boolean");
    frame.scan_options.drop_invalid_points = j["drop_invalid_points"].get<bool>();
  }
  frame.camera = CameraFromJson(Member(j, "camera", path, f), path, f + "camera");
  frame.cam_from_lidar = IsometryFrom44(
      Matrix4FromRows(Member(j, "cam_from_lidar", path, f), path, f + "cam_from_lidar"), path,
      f + "cam_from_lidar");
  if (j.contains("map_from_lidar") && !j["map_from_lidar"].is_null()) {
    frame.map_from_lidar =
        IsometryFrom44(Matrix4FromRows(j["map_from_lidar"], path, f + "map_from_lidar"), path,
                       f + "map_from_lidar");
  }
  return frame;
}

bool IsFramesJson(const std::string& path) {
  try {
    const json j = json::parse(ReadText(path));
    return j.is_object() && j.contains("frames");
  } catch (const json::exception&) {
    return false;
  }
}

}  // namespace

// ---------------------------------------------------------------- public readers

KittiObjectCalib ReadKittiObjectCalib(const std::string& path) {
  const auto values = ReadKeyedNumbers(path);
  KittiObjectCalib calib;
  ReadProjections(values, path, calib.P);
  const auto* r0 = FindKey(values, {"R0_rect", "R_rect"});
  if (!r0) Fail(path, "R0_rect: missing");
  calib.R0_rect = RowMajor<3, 3>(*r0, path, "R0_rect");
  const auto* tr = FindKey(values, {"Tr_velo_to_cam", "Tr_velo_cam"});
  if (!tr) Fail(path, "Tr_velo_to_cam: missing");
  const Eigen::Isometry3d cam0_from_velo =
      IsometryFrom34(RowMajor<3, 4>(*tr, path, "Tr_velo_to_cam"), path, "Tr_velo_to_cam");
  Eigen::Isometry3d rect0_from_cam0 = Eigen::Isometry3d::Identity();
  rect0_from_cam0.linear() = Orthonormalized(calib.R0_rect, path, "R0_rect");
  calib.rect0_from_velo = rect0_from_cam0 * cam0_from_velo;
  return calib;
}

KittiOdometryCalib ReadKittiOdometryCalib(const std::string& path) {
  const auto values = ReadKeyedNumbers(path);
  KittiOdometryCalib calib;
  ReadProjections(values, path, calib.P);
  if (const auto* tr = FindKey(values, {"Tr"})) {
    calib.cam0_from_velo = IsometryFrom34(RowMajor<3, 4>(*tr, path, "Tr"), path, "Tr");
  }
  return calib;
}

std::vector<Eigen::Isometry3d> ReadKittiPoses(const std::string& path) {
  std::istringstream in(ReadText(path));
  std::vector<Eigen::Isometry3d> poses;
  int line_number = 0;
  for (std::string line; std::getline(in, line);) {
    ++line_number;
    std::istringstream values(line);
    std::vector<double> v;
    for (double x; values >> x;) v.push_back(x);
    if (v.empty() && values.eof()) continue;  // blank line
    const std::string field = "line " + std::to_string(line_number);
    if (!values.eof()) Fail(path, field + ": bad number");
    poses.push_back(IsometryFrom34(RowMajor<3, 4>(v, path, field), path, field));
  }
  return poses;
}

Camera CameraFromProjection(const Eigen::Matrix<double, 3, 4>& P,
                            Eigen::Isometry3d* cam_from_rect0) {
  const Eigen::Matrix3d K = P.leftCols<3>();
  if (!P.allFinite() || !(K(0, 0) > 0.0) || !(K(1, 1) > 0.0) ||
      (K.row(2) - Eigen::RowVector3d(0, 0, 1)).cwiseAbs().maxCoeff() > 1e-9 ||
      std::abs(K(1, 0)) > 1e-9) {
    throw std::invalid_argument(
        "projection matrix: expected P = K [I | t] with K upper triangular");
  }
  if (cam_from_rect0) {
    *cam_from_rect0 = Eigen::Isometry3d::Identity();
    cam_from_rect0->translation() = K.inverse() * P.col(3);
  }
  return PinholeFromK(K);
}

void ReadImageSize(const std::string& path, int* width, int* height) {
  RequireFile(path);
  const std::vector<unsigned char> head = ReadPrefix(path, 1 << 18);
  if (PngSize(head, width, height) || JpegSize(head, width, height)) return;
  const cv::Mat image = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (image.empty()) Fail(path, "cannot read the image size");
  *width = image.cols;
  *height = image.rows;
}

std::vector<Frame> LoadFrames(const std::string& path) {
  const fs::path p(path);
  std::vector<Frame> frames;
  if (fs::is_regular_file(p)) {
    const std::string name = p.filename().string();
    if (EndsWith(name, ".json") && StartsWith(name, "scene_") && !IsFramesJson(path)) {
      frames = LoadDgpScene(path);
    } else {
      frames = ReadFramesJson(path);
    }
  } else if (fs::is_directory(p)) {
    LoadTree(p, "", 0, &frames);
  } else {
    Fail(path, "no such file or directory");
  }
  if (frames.empty()) Fail(path, "no frames found (no known data set layout)");
  return frames;
}

std::vector<Frame> ReadFramesJson(const std::string& path) {
  const json j = ReadJson(path);
  if (j.contains("format") && j["format"] != kFramesFormat) {
    Fail(path, std::string("format: expected \"") + kFramesFormat + "\"");
  }
  if (j.contains("version") && j["version"] != kFramesVersion) {
    Fail(path, "version: unsupported (expected " + std::to_string(kFramesVersion) + ")");
  }
  const json& list = Member(j, "frames", path, "");
  if (!list.is_array()) Fail(path, "frames: expected an array");
  const fs::path dir = fs::absolute(path).parent_path();
  std::vector<Frame> frames;
  for (std::size_t i = 0; i < list.size(); ++i) {
    frames.push_back(FrameFromJson(list[i], path, "frames[" + std::to_string(i) + "]", dir));
  }
  return frames;
}

void WriteFramesJson(const std::string& path, const std::vector<Frame>& frames) {
  const fs::path dir = fs::absolute(path).parent_path().lexically_normal();
  json list = json::array();
  for (const Frame& f : frames) {
    if (!f.cam_from_lidar.matrix().allFinite())
      Fail(path, "frame " + f.id + ": non-finite cam_from_lidar");
    list.push_back(FrameJson(f, dir));
  }
  const json j = {{"format", kFramesFormat}, {"version", kFramesVersion}, {"frames", list}};
  WriteFileAtomic(path, j.dump(2) + "\n");
}

}  // namespace camreloc
