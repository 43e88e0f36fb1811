// DGP (TRI): scene_*.json with calibration/<key>.json beside it; one frame per sample and camera.
#include <map>

#include "map/io/io_common.h"
#include "map/io/json_fields.h"
#include "map/io/layouts.h"

namespace camreloc::io_internal {
namespace {

namespace fs = std::filesystem;

// {rotation: {qw, qx, qy, qz}, translation: {x, y, z}} at `field`.
Eigen::Isometry3d DgpPose(const Json& pose, const std::string& path, const std::string& field) {
  const Json& q = Member(pose, "rotation", path, field);
  const Json& t = Member(pose, "translation", path, field);
  auto num = [&](const Json& o, const char* k, const std::string& at) {
    return Number(Member(o, k, path, at), path, FieldName(at, k));
  };
  const std::string qf = field + ".rotation", tf = field + ".translation";
  return IsometryFromQuaternion(
      num(q, "qw", qf), num(q, "qx", qf), num(q, "qy", qf), num(q, "qz", qf),
      Eigen::Vector3d(num(t, "x", tf), num(t, "y", tf), num(t, "z", tf)), path, field);
}

struct DgpCalibration {
  std::map<std::string, Eigen::Isometry3d> vehicle_from_sensor;
  std::map<std::string, Camera> cameras;
};

DgpCalibration ReadDgpCalibration(const std::string& path) {
  const Json j = ReadJson(path);
  const Json& names = Member(j, "names", path, "");
  const Json& extr = Member(j, "extrinsics", path, "");
  const Json& intr = Member(j, "intrinsics", path, "");
  if (!names.is_array() || extr.size() != names.size() || intr.size() != names.size()) {
    Fail(path, "names/extrinsics/intrinsics: expected arrays of equal length");
  }
  DgpCalibration calib;
  for (std::size_t i = 0; i < names.size(); ++i) {
    const std::string name = names[i].get<std::string>();
    const std::string f = "intrinsics[" + std::to_string(i) + "]";
    calib.vehicle_from_sensor[name] =
        DgpPose(extr[i], path, "extrinsics[" + std::to_string(i) + "]");
    Camera c;  // skew is ignored (0 in the published data)
    c.fx = Number(Member(intr[i], "fx", path, f), path, f + ".fx");
    c.fy = Number(Member(intr[i], "fy", path, f), path, f + ".fy");
    c.cx = Number(Member(intr[i], "cx", path, f), path, f + ".cx");
    c.cy = Number(Member(intr[i], "cy", path, f), path, f + ".cy");
    if (c.fx > 0.0) calib.cameras[name] = c;
  }
  return calib;
}

// The sample's LiDAR datum (its point_cloud object and sensor name).
struct DgpLidar {
  const Json* point_cloud = nullptr;
  std::string name;
};

// The scene JSON of a scene folder (scene_*.json beside calibration/), or "".
std::string DgpSceneJson(const fs::path& dir) {
  if (!fs::is_directory(dir / "calibration")) return "";
  for (const auto& p : FilesEndingWith(dir, ".json")) {
    if (StartsWith(p.filename().string(), "scene_")) return p.string();
  }
  return "";
}

bool IsDgpSceneDir(const fs::path& dir) { return !DgpSceneJson(dir).empty(); }

// A folder with a scene_*.json but no calibration/ folder, or calibration/ holding DGP
// calibration JSONs but no scene_*.json beside it.
std::string DgpSceneLacks(const fs::path& dir) {
  bool scene = false;
  for (const auto& p : FilesEndingWith(dir, ".json"))
    scene = scene || StartsWith(p.filename().string(), "scene_");
  const bool calibration = fs::is_directory(dir / "calibration") &&
                           !FilesEndingWith(dir / "calibration", ".json").empty();
  if (scene == calibration) return "";
  return "DGP scene folder " + dir.string() + " lacks " +
         (scene ? "its calibration/ folder" : "its scene_*.json (beside calibration/)");
}

std::vector<Frame> LoadDgpSceneDir(const fs::path& dir) { return LoadDgpScene(DgpSceneJson(dir)); }

}  // namespace

// Scans are the derived *.xyzi.bin next to each .npz.
std::vector<Frame> LoadDgpScene(const std::string& scene_path) {
  const Json scene = ReadJson(scene_path);
  const fs::path dir = fs::path(scene_path).parent_path();
  std::map<std::string, const Json*> data;
  for (const auto& d : Member(scene, "data", scene_path, ""))
    data[d.at("key").get<std::string>()] = &d;
  std::vector<Frame> frames;
  const Json& samples = Member(scene, "samples", scene_path, "");
  for (std::size_t s = 0; s < samples.size(); ++s) {
    const std::string field = "samples[" + std::to_string(s) + "]";
    const std::string calib_path =
        (dir / "calibration" /
         (Member(samples[s], "calibration_key", scene_path, field).get<std::string>() + ".json"))
            .string();
    const DgpCalibration calib = ReadDgpCalibration(calib_path);
    DgpLidar lidar;
    std::vector<const Json*> images;
    for (const auto& key : Member(samples[s], "datum_keys", scene_path, field)) {
      if (!data.count(key.get<std::string>())) Fail(scene_path, field + ".datum_keys: unknown key");
      const Json& d = *data[key.get<std::string>()];
      const Json& datum = d.at("datum");
      if (datum.contains("point_cloud")) lidar = {&datum.at("point_cloud"), d.at("id").at("name")};
      if (datum.contains("image")) images.push_back(&d);
    }
    if (!lidar.point_cloud) Fail(scene_path, field + ".datum_keys: no point_cloud datum");
    std::string scan = (dir / lidar.point_cloud->at("filename").get<std::string>()).string();
    if (EndsWith(scan, ".npz")) scan = scan.substr(0, scan.size() - 4) + ".xyzi.bin";
    RequireFile(scan);
    const Eigen::Isometry3d map_from_lidar =
        DgpPose(Member(*lidar.point_cloud, "pose", scene_path, field), scene_path, field + ".pose");
    const Eigen::Isometry3d& vehicle_from_lidar = calib.vehicle_from_sensor.at(lidar.name);
    for (const Json* d : images) {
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

const DatasetLayout kDgpScene = {IsDgpSceneDir, LoadDgpSceneDir, DgpSceneLacks};

}  // namespace camreloc::io_internal
