// SUSTechPOINTS: lidar/<stem>.pcd, camera/<name>/<stem>.jpg|png, calib/camera/<name>.json.
#include "map/io/io_common.h"
#include "map/io/json_fields.h"
#include "map/io/layouts.h"

namespace camreloc::io_internal {
namespace {

namespace fs = std::filesystem;

bool IsSustech(const fs::path& dir) {
  return fs::is_directory(dir / "calib" / "camera") && fs::is_directory(dir / "lidar");
}

// calib/camera/<name>.json: intrinsic (3x3), extrinsic = cam_from_lidar (4x4), both row-major.
std::vector<Frame> LoadSustech(const fs::path& dir) {
  std::vector<Frame> frames;
  for (const auto& calib_path : FilesEndingWith(dir / "calib" / "camera", ".json")) {
    const std::string name = calib_path.stem().string();
    const std::string cp = calib_path.string();
    const Json j = ReadJson(cp);
    const Camera camera =
        PinholeFromK(Matrix3FromNumbers(Member(j, "intrinsic", cp, ""), cp, "intrinsic"));
    const Eigen::Isometry3d cam_from_lidar = IsometryFrom44(
        Matrix4FromNumbers(Member(j, "extrinsic", cp, ""), cp, "extrinsic"), cp, "extrinsic");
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

// A folder with calib/camera/ but no lidar/, or lidar/ beside camera/ or calib/ but no
// calib/camera/ (lidar/ alone is too common to name SUSTechPOINTS).
std::string SustechLacks(const fs::path& dir) {
  const bool calib = fs::is_directory(dir / "calib" / "camera");
  const bool lidar = fs::is_directory(dir / "lidar");
  const bool sibling = fs::is_directory(dir / "camera") || fs::is_directory(dir / "calib");
  std::string lacks;
  if (calib && !lidar) lacks = "its lidar/ folder (<frame>.pcd)";
  if (!calib && lidar && sibling) lacks = "its calib/camera/ folder (<camera>.json)";
  return lacks.empty() ? "" : "SUSTechPOINTS scene " + dir.string() + " lacks " + lacks;
}

}  // namespace

const DatasetLayout kSustech = {IsSustech, LoadSustech, SustechLacks};

}  // namespace camreloc::io_internal
