// KITTI: the calibration and pose text files, the object layouts (split folders and flat folders)
// and odometry sequences.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <initializer_list>
#include <map>
#include <optional>
#include <sstream>
#include <stdexcept>

#include "map/io/frames_io.h"
#include "map/io/io_common.h"
#include "map/io/layouts.h"

namespace camreloc {
namespace {

namespace fs = std::filesystem;
using io_internal::Fail;
using io_internal::FilesEndingWith;
using io_internal::FirstExisting;
using io_internal::IsometryFrom34;
using io_internal::MakeFrame;
using io_internal::Matrix34d;
using io_internal::SortedEntries;
using io_internal::StartsWith;
using io_internal::StemNumber;

// ---------------------------------------------------------------- text files

// "key: v0 v1 ..." lines; lines without ':' are skipped; a non-numeric value or a key given twice
// is an error.
std::map<std::string, std::vector<double>> ReadKeyedNumbers(const std::string& path) {
  std::istringstream in(io_internal::ReadText(path));
  std::map<std::string, std::vector<double>> out;
  std::map<std::string, int> line_of_key;
  int line_number = 0;
  for (std::string line; std::getline(in, line);) {
    ++line_number;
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
    if (const auto it = line_of_key.find(key); it != line_of_key.end()) {
      Fail(path, key + ": given twice (lines " + std::to_string(it->second) + " and " +
                     std::to_string(line_number) + ")");
    }
    line_of_key[key] = line_number;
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

// ---------------------------------------------------------------- frames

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
    if (p.extension() != ext || StemNumber(p) < 0) continue;
    if (!fs::is_regular_file(p)) Fail(p.string(), "is not a regular file (a directory?)");
    out[StemNumber(p)] = p.string();
  }
  return out;
}

std::string KittiFrameId(const fs::path& scan, int camera_index) {
  const std::string stem = scan.stem().string();
  return camera_index == 2 ? stem : "image_" + std::to_string(camera_index) + "/" + stem;
}

constexpr float kKittiIntensityScale = 1.0f;  // reflectance in [0, 1]

// Directory named `name` at depth <= max_depth below `dir` holding a file ending with `ext` (any
// such directory when `ext` is empty).
std::vector<fs::path> FindDirs(const fs::path& dir, const std::string& name, const std::string& ext,
                               int max_depth) {
  std::vector<fs::path> out;
  if (max_depth < 1) return out;
  for (const auto& p : SortedEntries(dir)) {
    if (!fs::is_directory(p)) continue;
    if (p.filename() == name && (ext.empty() || !FilesEndingWith(p, ext).empty())) {
      out.push_back(p);
    }
    const auto deeper = FindDirs(p, name, ext, max_depth - 1);
    out.insert(out.end(), deeper.begin(), deeper.end());
  }
  return out;
}

// The image and calibration file of flat-folder frame `stem`, or "" each.
std::string FlatImage(const fs::path& dir, const std::string& stem) {
  return FirstExisting({dir / (stem + ".png"), dir / (stem + "_image.png")});
}
std::string FlatCalib(const fs::path& dir, const std::string& stem) {
  return FirstExisting(
      {dir / (stem + "_calib.txt"), dir / (stem + "_calib_from_pkl.txt"), dir / (stem + ".txt")});
}

std::string OdometryCalibPath(const fs::path& dir) {
  return FirstExisting({dir / "calib_with_Tr.txt", dir / "calib.txt"});
}

// ---------------------------------------------------------------- layouts

// calib, velodyne and image_N directories of one KITTI object split.
struct KittiObjectDirs {
  fs::path calib, velodyne;
  std::map<int, fs::path> images;  // camera index -> directory
};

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

// The file `dir`/NNNNNN`ext` that frame `number` needs, named as the other files of `numbered`
// are (same digit count), for an error message.
std::string ExpectedFile(const fs::path& dir, const std::map<long, std::string>& numbered,
                         long number, const std::string& ext) {
  std::size_t digits = 6;
  if (!numbered.empty()) digits = fs::path(numbered.begin()->second).stem().string().size();
  std::string stem = std::to_string(number);
  if (stem.size() < digits) stem.insert(0, digits - stem.size(), '0');
  return (dir / (stem + ext)).string();
}

// Every frame number found in one of the folders of a KITTI layout must be in all of them: a frame
// lacking a file is an error naming the frame and the file.
void RequireCompleteFrames(const std::string& layout,
                           const std::vector<std::pair<fs::path, std::string>>& dirs,
                           const std::vector<std::map<long, std::string>>& files) {
  std::map<long, std::string> any;
  for (const auto& f : files) any.insert(f.begin(), f.end());
  for (const auto& [number, example] : any) {
    for (std::size_t i = 0; i < dirs.size(); ++i) {
      if (files[i].count(number)) continue;
      const std::string frame = fs::path(example).stem().string();
      Fail(ExpectedFile(dirs[i].first, files[i], number, dirs[i].second),
           "no such file: frame " + frame + " of the " + layout + " lacks it (" + example +
               " is there)");
    }
  }
}

std::vector<Frame> LoadKittiObjectDirs(const KittiObjectDirs& dirs) {
  const auto calibs = NumberedFiles(dirs.calib, ".txt");
  const auto scans = NumberedFiles(dirs.velodyne, ".bin");
  std::vector<std::pair<fs::path, std::string>> folders = {{dirs.velodyne, ".bin"},
                                                           {dirs.calib, ".txt"}};
  std::vector<std::map<long, std::string>> files = {scans, calibs};
  for (const auto& [cam_index, image_dir] : dirs.images) {
    folders.emplace_back(image_dir, ".png");
    files.push_back(NumberedFiles(image_dir, ".png"));
  }
  RequireCompleteFrames("KITTI object layout", folders, files);
  std::vector<Frame> frames;
  std::size_t image_files = 2;
  for (const auto& [cam_index, image_dir] : dirs.images) {
    const auto& images = files[image_files++];
    for (const auto& [number, scan] : scans) {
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

// A split folder holds no sub-folder that is a split by itself.
bool IsKittiObjectSplit(const fs::path& dir) {
  if (!FindKittiObjectDirs(dir)) return false;
  for (const auto& child : SortedEntries(dir)) {
    if (fs::is_directory(child) && FindKittiObjectDirs(child)) return false;
  }
  return true;
}

std::vector<Frame> LoadKittiObjectSplit(const fs::path& dir) {
  return LoadKittiObjectDirs(*FindKittiObjectDirs(dir));
}

bool IsKittiObjectFlat(const fs::path& dir) {
  for (const auto& scan : FilesEndingWith(dir, ".bin")) {
    const std::string stem = scan.stem().string();
    if (StemNumber(scan) < 0) continue;
    if (!FlatImage(dir, stem).empty() && !FlatCalib(dir, stem).empty()) return true;
  }
  return false;
}

std::vector<Frame> LoadKittiObjectFlat(const fs::path& dir) {
  std::vector<Frame> frames;
  for (const auto& scan : FilesEndingWith(dir, ".bin")) {
    const std::string stem = scan.stem().string();
    if (StemNumber(scan) < 0) continue;
    const std::string image = FlatImage(dir, stem);
    const std::string calib_path = FlatCalib(dir, stem);
    if (image.empty() || calib_path.empty()) {
      Fail(image.empty() ? (dir / (stem + ".png")).string() : (dir / (stem + ".txt")).string(),
           "no such file: frame " + stem + " of the flat KITTI object folder lacks its " +
               (image.empty() ? "image (" + stem + ".png or " + stem + "_image.png)"
                              : "calibration (" + stem + ".txt or " + stem + "_calib.txt)") +
               " (" + scan.string() + " is there)");
    }
    const KittiObjectCalib calib = ReadKittiObjectCalib(calib_path);
    Eigen::Isometry3d cam_from_rect0;
    const Camera camera = KittiCamera(calib.P, 2, calib_path, &cam_from_rect0);
    frames.push_back(MakeFrame(stem, image, scan.string(), camera,
                               cam_from_rect0 * calib.rect0_from_velo, kKittiIntensityScale));
  }
  return frames;
}

// A poses file, when there is one, holds a pose for every scan (line k for scan k).
void RequirePosesForScans(const std::string& poses_path,
                          const std::vector<Eigen::Isometry3d>& poses,
                          const std::map<long, std::string>& scans) {
  if (poses_path.empty() || scans.empty()) return;
  const auto& [last, last_scan] = *scans.rbegin();
  if (last < static_cast<long>(poses.size())) return;
  Fail(poses_path, std::to_string(poses.size()) + " poses, but scan " + last_scan + " needs line " +
                       std::to_string(last + 1) + " (one pose per scan)");
}

bool IsKittiOdometry(const fs::path& dir) {
  return !OdometryCalibPath(dir).empty() && fs::is_directory(dir / "velodyne") &&
         (fs::is_directory(dir / "image_2") || fs::is_directory(dir / "image_3"));
}

// KITTI's poses.txt has a pose per sweep (10 Hz, line k for scan k): the LiDAR's motion during
// sweep k, as the mean per-sweep motion between its neighbours' poses (k - 1 to k + 1, one side at
// the ends). None without a neighbour.
std::optional<SweepMotion> SweepMotionFromPoses(const std::vector<Eigen::Isometry3d>& poses, long k,
                                                const Eigen::Isometry3d& cam0_from_velo) {
  const long n = static_cast<long>(poses.size());
  if (k >= n || n < 2) return std::nullopt;
  const long i = std::max(0L, k - 1), j = std::min(n - 1, k + 1);
  const Eigen::Isometry3d velo_i_from_velo_j =
      cam0_from_velo.inverse() * poses[i].inverse() * poses[j] * cam0_from_velo;
  const Eigen::AngleAxisd turn(velo_i_from_velo_j.linear());
  SweepMotion motion;
  motion.rotation = turn.angle() * turn.axis() / static_cast<double>(j - i);
  motion.translation = velo_i_from_velo_j.translation() / static_cast<double>(j - i);
  motion.clockwise = true;  // HDL-64E
  return motion;
}

std::vector<Frame> LoadKittiOdometry(const fs::path& dir) {
  const std::string calib_path = OdometryCalibPath(dir);
  const KittiOdometryCalib calib = ReadKittiOdometryCalib(calib_path);
  if (!calib.cam0_from_velo) Fail(calib_path, "Tr: missing (velodyne -> cam0 is needed)");
  std::string poses_path = FirstExisting({dir / "poses.txt"});
  for (const auto& p : FilesEndingWith(dir, ".txt")) {
    if (poses_path.empty() && StartsWith(p.filename().string(), "poses")) poses_path = p.string();
  }
  const std::vector<Eigen::Isometry3d> poses =
      poses_path.empty() ? std::vector<Eigen::Isometry3d>{} : ReadKittiPoses(poses_path);
  const auto scans = NumberedFiles(dir / "velodyne", ".bin");
  RequirePosesForScans(poses_path, poses, scans);
  std::vector<std::pair<fs::path, std::string>> folders = {{dir / "velodyne", ".bin"}};
  std::vector<std::map<long, std::string>> files = {scans};
  for (int cam : {2, 3}) {
    const fs::path image_dir = dir / ("image_" + std::to_string(cam));
    if (!fs::is_directory(image_dir)) continue;
    folders.emplace_back(image_dir, ".png");
    files.push_back(NumberedFiles(image_dir, ".png"));
  }
  RequireCompleteFrames("KITTI odometry sequence", folders, files);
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
      f.scan_options.sweep_motion = SweepMotionFromPoses(poses, number, *calib.cam0_from_velo);
      frames.push_back(f);
    }
  }
  return frames;
}

// ---------------------------------------------------------------- nearest layout

// Numbered entries of `dir` ending with `ext`, files or not (for the diagnosis only).
std::map<long, fs::path> NumberedEntries(const fs::path& dir, const std::string& ext) {
  std::map<long, fs::path> out;
  for (const auto& p : SortedEntries(dir)) {
    if (p.extension() == ext && StemNumber(p) >= 0) out[StemNumber(p)] = p;
  }
  return out;
}

// What a folder with some of calib/, velodyne/, image_2|3/ (each once, at most 3 deep) lacks:
// a folder, or the first frame's file (absent, or not a regular file).
std::string KittiObjectSplitLacks(const fs::path& dir) {
  const std::pair<const char*, const char*> kinds[] = {
      {"velodyne", ".bin"}, {"calib", ".txt"}, {"image_2", ".png"}};
  std::vector<std::pair<fs::path, std::string>> found;
  std::string missing_dir;
  for (const auto& [name, ext] : kinds) {
    const auto dirs = FindDirs(dir, name, "", 3);
    if (dirs.size() == 1) {
      found.emplace_back(dirs[0], ext);
    } else if (missing_dir.empty()) {
      missing_dir = name;
    }
  }
  if (found.size() < 2) return "";
  const std::string layout = "KITTI object layout " + dir.string();
  if (!missing_dir.empty()) return layout + " lacks a single " + missing_dir + "/ folder";
  std::map<long, fs::path> any;
  for (const auto& [d, ext] : found) {
    const auto entries = NumberedEntries(d, ext);
    any.insert(entries.begin(), entries.end());
  }
  for (const auto& [number, example] : any) {
    for (const auto& [d, ext] : found) {
      const auto entries = NumberedEntries(d, ext);
      const auto it = entries.find(number);
      const std::string frame = example.stem().string();
      if (it == entries.end()) {
        std::map<long, std::string> names;
        for (const auto& [n, e] : entries) names[n] = e.string();
        return layout + ": frame " + frame + " lacks " + ExpectedFile(d, names, number, ext) +
               " (" + example.string() + " is there)";
      }
      if (!fs::is_regular_file(it->second)) {
        return layout + ": frame " + frame + ": " + it->second.string() + " is not a regular file";
      }
    }
  }
  return layout + " holds no frame";
}

// What a folder with velodyne/ and image_2|3/ but no calib.txt, or calib.txt and one of the
// folders, lacks as a KITTI odometry sequence.
std::string KittiOdometryLacks(const fs::path& dir) {
  if (fs::is_directory(dir / "calib")) return "";  // a KITTI object layout's folder
  const bool calib = !OdometryCalibPath(dir).empty();
  const bool velodyne = fs::is_directory(dir / "velodyne");
  const bool images = fs::is_directory(dir / "image_2") || fs::is_directory(dir / "image_3");
  if (calib + velodyne + images < 2) return "";
  const std::string lacks = !calib      ? "calib.txt (or calib_with_Tr.txt)"
                            : !velodyne ? "a velodyne/ folder"
                                        : "an image_2/ or image_3/ folder";
  return "KITTI odometry sequence " + dir.string() + " lacks " + lacks;
}

// A flat folder where some numbered frame has two of scan, image and calibration but not all.
std::string KittiObjectFlatLacks(const fs::path& dir) {
  for (const auto& p : SortedEntries(dir)) {
    const std::string name = p.filename().string();
    const auto dot = name.find('.');
    const std::string stem = name.substr(0, dot);
    if (dot == std::string::npos || StemNumber(stem) < 0) continue;
    const bool scan = fs::exists(dir / (stem + ".bin"));
    const std::string image = FlatImage(dir, stem), calib = FlatCalib(dir, stem);
    if (scan + !image.empty() + !calib.empty() != 2) continue;
    const std::string lacks = !scan           ? stem + ".bin (a regular file)"
                              : image.empty() ? stem + ".png or " + stem + "_image.png"
                                              : stem + ".txt or " + stem + "_calib.txt";
    return "flat KITTI object folder " + dir.string() + ": frame " + stem + " lacks " + lacks;
  }
  return "";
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
  rect0_from_cam0.linear() = io_internal::Orthonormalized(calib.R0_rect, path, "R0_rect");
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
  std::istringstream in(io_internal::ReadText(path));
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
  return io_internal::PinholeFromK(K);
}

namespace io_internal {

const DatasetLayout kKittiOdometry = {IsKittiOdometry, LoadKittiOdometry, KittiOdometryLacks};
const DatasetLayout kKittiObjectSplit = {IsKittiObjectSplit, LoadKittiObjectSplit,
                                         KittiObjectSplitLacks};
const DatasetLayout kKittiObjectFlat = {IsKittiObjectFlat, LoadKittiObjectFlat,
                                        KittiObjectFlatLacks};

}  // namespace io_internal
}  // namespace camreloc
