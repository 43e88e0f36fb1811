// OpenCalib: <sensor>-intrinsic.json and <lidar>-to-<sensor>-extrinsic.json beside one image and
// one PCD per frame.
#include "map/io/io_common.h"
#include "map/io/json_fields.h"
#include "map/io/layouts.h"

namespace camreloc::io_internal {
namespace {

namespace fs = std::filesystem;

// The object under the single top-level key ("center_camera-intrinsic": {...}) -> "param".
const Json& OpenCalibParam(const Json& j, const std::string& path) {
  if (!j.is_object() || j.size() != 1) Fail(path, "expected one top-level sensor entry");
  return Member(j.begin().value(), "param", path, j.begin().key());
}

// param.cam_K (3x3) and, when present, param.cam_dist (OpenCV radial-tangential).
Camera IntrinsicFromParam(const Json& intr, const std::string& path) {
  const Json& K = Member(Member(intr, "cam_K", path, "param"), "data", path, "param.cam_K");
  Camera camera = PinholeFromK(Matrix3FromNumbers(K, path, "param.cam_K.data"));
  if (intr.contains("cam_dist")) {
    const Json& d = Member(intr["cam_dist"], "data", path, "param.cam_dist");
    SetRadTan(Numbers(d, path, "param.cam_dist.data"), path, "param.cam_dist.data", &camera);
  }
  return camera;
}

// param.sensor_calib: cam_from_lidar (4x4).
Eigen::Isometry3d ExtrinsicFromParam(const Json& extr, const std::string& path) {
  const Json& T =
      Member(Member(extr, "sensor_calib", path, "param"), "data", path, "param.sensor_calib");
  return IsometryFrom44(Matrix4FromNumbers(T, path, "param.sensor_calib.data"), path,
                        "param.sensor_calib.data");
}

bool IsOpenCalib(const fs::path& dir) {
  return !FilesEndingWith(dir, "-intrinsic.json").empty() &&
         !FilesEndingWith(dir, "-extrinsic.json").empty();
}

std::vector<Frame> LoadOpenCalib(const fs::path& dir) {
  const std::string intrinsic_path = FilesEndingWith(dir, "-intrinsic.json").front().string();
  const std::string extrinsic_path = FilesEndingWith(dir, "-extrinsic.json").front().string();
  const Json intr_file = ReadJson(intrinsic_path), extr_file = ReadJson(extrinsic_path);
  const Json& intr = OpenCalibParam(intr_file, intrinsic_path);
  const Json& extr = OpenCalibParam(extr_file, extrinsic_path);
  const Camera camera = IntrinsicFromParam(intr, intrinsic_path);
  const Eigen::Isometry3d cam_from_lidar = ExtrinsicFromParam(extr, extrinsic_path);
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

}  // namespace

const DatasetLayout kOpenCalib = {IsOpenCalib, LoadOpenCalib};

}  // namespace camreloc::io_internal
