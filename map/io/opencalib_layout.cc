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

// param.img_dist_w / img_dist_h, the image size the intrinsic file states, against the frame's
// image (CheckStatedImageSize: manual_calib states 1080 rows, its PNG and intrinsics have 1200).
void CheckStatedSize(const Json& intr, const std::string& path, Frame* frame) {
  if (!intr.contains("img_dist_w") || !intr.contains("img_dist_h")) return;
  const Json& w = intr["img_dist_w"];
  const Json& h = intr["img_dist_h"];
  if (!w.is_number() || !h.is_number()) Fail(path, "param.img_dist_w/h: expected numbers");
  const double width = w.get<double>(), height = h.get<double>();
  if (!(width >= 1.0 && width <= 1e6 && height >= 1.0 && height <= 1e6)) {
    Fail(path, "param.img_dist_w/h: expected a positive image size");
  }
  CheckStatedImageSize(*frame, static_cast<int>(width), static_cast<int>(height), path,
                       "param.img_dist_w/h", &frame->warnings);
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
  for (const auto& scan : FilesEndingWith(dir, ".pcd")) {
    const std::string stem = scan.stem().string();
    const std::string image = FirstExisting({dir / (stem + ".png"), dir / (stem + ".jpg")});
    if (image.empty()) {
      Fail((dir / (stem + ".png")).string(), "no such file: the OpenCalib frame " + stem +
                                                 " lacks its image (.png or .jpg beside " +
                                                 scan.string() + ")");
    }
    frames.push_back(MakeFrame(stem, image, scan.string(), camera, cam_from_lidar, 255.0f));
    CheckStatedSize(intr, intrinsic_path, &frames.back());
  }
  return frames;
}

// One of the two calibration files without the other, or both without a scan.
std::string OpenCalibLacks(const fs::path& dir) {
  const bool intr = !FilesEndingWith(dir, "-intrinsic.json").empty();
  const bool extr = !FilesEndingWith(dir, "-extrinsic.json").empty();
  if (!intr && !extr) return "";
  const std::string what = !intr   ? "lacks its <camera>-intrinsic.json"
                           : !extr ? "lacks its <lidar>-to-<camera>-extrinsic.json"
                                   : "holds no .pcd scan";
  return "OpenCalib folder " + dir.string() + " " + what;
}

}  // namespace

const DatasetLayout kOpenCalib = {IsOpenCalib, LoadOpenCalib, OpenCalibLacks};

}  // namespace camreloc::io_internal
