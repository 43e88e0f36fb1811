// NoobCalibration (rslidar) folders: <stem>.json calibrations beside their image and PCD scan.
#include "map/io/io_common.h"
#include "map/io/json_fields.h"
#include "map/io/layouts.h"

namespace camreloc::io_internal {
namespace {

namespace fs = std::filesystem;

bool IsNoobCalibrationJson(const fs::path& p) {
  try {
    const Json j = Json::parse(ReadText(p.string()));
    return j.is_object() && j.contains("intrinsic") && j.contains("rotation") &&
           j.contains("translation") && j.contains("distortion");
  } catch (const Json::exception&) {
    return false;
  }
}

// [R | t] with X_lidar = R X_cam + t: rotation (3x3) and translation (3), R not yet checked.
Matrix34d LidarFromCamMatrix(const Json& j, const std::string& jp) {
  const auto t = Numbers(Member(j, "translation", jp, ""), jp, "translation");
  if (t.size() != 3) Fail(jp, "translation: expected 3 numbers");
  Matrix34d lidar_from_cam;
  lidar_from_cam << Matrix3FromNumbers(Member(j, "rotation", jp, ""), jp, "rotation"),
      Eigen::Vector3d(t[0], t[1], t[2]);
  return lidar_from_cam;
}

// JSON with intrinsic (3x3), distortion (OpenCV k1 k2 p1 p2 k3), rotation / translation giving
// lidar_from_cam. The scan is <stem>.pcd or the folder's only PCD.
Frame LoadNoobCalibration(const fs::path& json_path) {
  const std::string jp = json_path.string();
  const Json j = ReadJson(jp);
  Camera camera = PinholeFromK(Matrix3FromNumbers(Member(j, "intrinsic", jp, ""), jp, "intrinsic"));
  SetRadTan(Numbers(Member(j, "distortion", jp, ""), jp, "distortion"), jp, "distortion", &camera);
  const Matrix34d lidar_from_cam = LidarFromCamMatrix(j, jp);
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

bool IsNoobCalibrationDir(const fs::path& dir) {
  if (FilesEndingWith(dir, ".pcd").empty()) return false;
  for (const auto& p : FilesEndingWith(dir, ".json")) {
    if (IsNoobCalibrationJson(p)) return true;
  }
  return false;
}

std::vector<Frame> LoadNoobCalibrationDir(const fs::path& dir) {
  std::vector<Frame> frames;
  for (const auto& p : FilesEndingWith(dir, ".json")) {
    if (IsNoobCalibrationJson(p)) frames.push_back(LoadNoobCalibration(p));
  }
  return frames;
}

}  // namespace

const DatasetLayout kNoobCalibration = {IsNoobCalibrationDir, LoadNoobCalibrationDir};

}  // namespace camreloc::io_internal
