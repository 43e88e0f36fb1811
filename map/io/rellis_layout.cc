// RELLIS-3D example folders: camera_info.txt, transforms.yaml, frameNNNNNN-<stamp>.jpg +
// NNNNNN.bin.
#include <yaml-cpp/yaml.h>

#include <sstream>

#include "map/io/io_common.h"
#include "map/io/layouts.h"

namespace camreloc::io_internal {
namespace {

namespace fs = std::filesystem;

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

// camera_info.txt: "fx fy cx cy".
Camera ReadRellisCameraInfo(const std::string& path) {
  std::istringstream in(ReadText(path));
  Camera c;
  if (!(in >> c.fx >> c.fy >> c.cx >> c.cy)) Fail(path, "expected fx fy cx cy");
  return c;
}

bool IsRellis(const fs::path& dir) {
  return fs::is_regular_file(dir / "camera_info.txt") &&
         fs::is_regular_file(dir / "transforms.yaml");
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

// A folder with one of camera_info.txt and transforms.yaml.
std::string RellisLacks(const fs::path& dir) {
  const bool info = fs::exists(dir / "camera_info.txt");
  const bool transforms = fs::exists(dir / "transforms.yaml");
  if (info == transforms) {
    if (!info || IsRellis(dir)) return "";
    return "RELLIS-3D folder " + dir.string() +
           ": camera_info.txt and transforms.yaml must be regular files";
  }
  return "RELLIS-3D folder " + dir.string() + " lacks " +
         (info ? "transforms.yaml (lidar_from_cam)" : "camera_info.txt (the intrinsics)");
}

}  // namespace

const DatasetLayout kRellis = {IsRellis, LoadRellis, RellisLacks};

}  // namespace camreloc::io_internal
