// The generic frames file (README "Frames file"): {"format", "version", "frames": [...]}.
#include <filesystem>
#include <stdexcept>

#include "map/io/atomic_file.h"
#include "map/io/frames_io.h"
#include "map/io/io_common.h"
#include "map/io/json_fields.h"
#include "map/io/layouts.h"

namespace camreloc {
namespace {

namespace fs = std::filesystem;
using io_internal::Fail;
using io_internal::Json;
using io_internal::JsonFields;

constexpr const char* kFramesFormat = "camreloc_frames";
constexpr int kFramesVersion = 1;

// Path as written: relative to the JSON's folder when it lies below it, else absolute.
std::string PathForJson(const std::string& p, const fs::path& json_dir) {
  const fs::path abs = fs::absolute(p).lexically_normal();
  const fs::path rel = abs.lexically_relative(json_dir);
  if (!rel.empty() && *rel.begin() != "..") return rel.generic_string();
  return abs.generic_string();
}

// Path as read: relative ones are relative to the JSON's folder.
std::string ResolvePath(const std::string& p, const fs::path& json_dir) {
  const fs::path path(p);
  return (path.is_absolute() ? path : json_dir / path).lexically_normal().string();
}

Json FrameJson(const Frame& f, const fs::path& json_dir) {
  Json j = {{"id", f.id},
            {"image", PathForJson(f.image_path, json_dir)},
            {"scan", PathForJson(f.scan_path, json_dir)},
            {"scan_format", ToString(f.scan_options.format)},
            {"intensity_scale", f.scan_options.intensity_scale},
            {"drop_invalid_points", f.scan_options.drop_invalid_points},
            {"camera", io_internal::CameraJson(f.camera)},
            {"cam_from_lidar", io_internal::Matrix4RowsJson(f.cam_from_lidar)}};
  if (f.map_from_lidar) j["map_from_lidar"] = io_internal::Matrix4RowsJson(*f.map_from_lidar);
  return j;
}

// Every key CameraJson writes (dist may be absent), then the camera checked as a whole.
Camera CameraFromJson(const Json& j, const std::string& path, const std::string& field) {
  JsonFields fields(j, field, path);
  Camera c;
  io_internal::ReadCameraIntrinsics(fields, io_internal::CameraKeys::kRequired, &c);
  try {
    c.Check();
  } catch (const std::invalid_argument& e) {
    Fail(path, field + ": " + e.what());
  }
  return c;
}

// A 4x4 transform written as rows.
Eigen::Isometry3d TransformFromJson(const Json& j, const std::string& path,
                                    const std::string& field) {
  return io_internal::IsometryFrom44(io_internal::Matrix4FromRows(j, path, field), path, field);
}

// An image that exists must fit the camera: the intrinsics against the image (a scaled image is
// an error naming the image), and exactly the size the camera states (the frames file is exact).
// A missing image is left to whoever reads it (building a map needs only the scans).
void CheckCameraAgainstImage(const std::string& path, const std::string& field, Frame* frame) {
  if (!fs::is_regular_file(frame->image_path)) return;
  const Camera stated = frame->camera;
  frame->camera = io_internal::WithImageSize(stated, frame->image_path, &frame->warnings);
  if (frame->camera.width != stated.width || frame->camera.height != stated.height) {
    Fail(path, field + ".width/height: " + std::to_string(stated.width) + "x" +
                   std::to_string(stated.height) + ", but " + frame->image_path + " is " +
                   std::to_string(frame->camera.width) + "x" +
                   std::to_string(frame->camera.height));
  }
}

Frame FrameFromJson(const Json& j, const std::string& path, const std::string& field,
                    const fs::path& json_dir) {
  JsonFields f(j, field, path);
  Frame frame;
  f.Require("id", &frame.id);
  f.Require("image", &frame.image_path);
  frame.image_path = ResolvePath(frame.image_path, json_dir);
  f.Require("scan", &frame.scan_path);
  frame.scan_path = ResolvePath(frame.scan_path, json_dir);
  std::string scan_format;
  if (f.ReadIfPresent("scan_format", &scan_format)) {
    try {
      frame.scan_options.format = ScanFormatFromString(scan_format);
    } catch (const std::invalid_argument& e) {
      f.Fail(f.Name("scan_format"), e.what());
    }
  }
  f.ReadIfPresent("intensity_scale", &frame.scan_options.intensity_scale);
  f.ReadIfPresent("drop_invalid_points", &frame.scan_options.drop_invalid_points);
  frame.camera = CameraFromJson(f.Member("camera"), path, f.Name("camera"));
  frame.cam_from_lidar =
      TransformFromJson(f.Member("cam_from_lidar"), path, f.Name("cam_from_lidar"));
  const Json* map_from_lidar = f.Sub("map_from_lidar");
  if (map_from_lidar && !map_from_lidar->is_null()) {
    frame.map_from_lidar = TransformFromJson(*map_from_lidar, path, f.Name("map_from_lidar"));
  }
  CheckCameraAgainstImage(path, f.Name("camera"), &frame);
  return frame;
}

}  // namespace

namespace io_internal {

bool IsFramesJson(const std::string& path) {
  try {
    const Json j = Json::parse(ReadText(path));
    return j.is_object() && j.contains("frames");
  } catch (const Json::exception&) {
    return false;
  }
}

}  // namespace io_internal

std::vector<Frame> ReadFramesJson(const std::string& path, const WarningSink& warn) {
  return io_internal::WithWarningSink(io_internal::ReadFramesJsonFrames(path), warn);
}

std::vector<Frame> io_internal::ReadFramesJsonFrames(const std::string& path) {
  const Json j = io_internal::ReadJson(path);
  if (j.contains("format") && j["format"] != kFramesFormat) {
    Fail(path, std::string("format: expected \"") + kFramesFormat + "\"");
  }
  if (j.contains("version") && j["version"] != kFramesVersion) {
    Fail(path, "version: unsupported (expected " + std::to_string(kFramesVersion) + ")");
  }
  const Json& list = io_internal::Member(j, "frames", path, "");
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
  Json list = Json::array();
  for (const Frame& f : frames) {
    if (!f.cam_from_lidar.matrix().allFinite())
      Fail(path, "frame " + f.id + ": non-finite cam_from_lidar");
    list.push_back(FrameJson(f, dir));
  }
  const Json j = {{"format", kFramesFormat}, {"version", kFramesVersion}, {"frames", list}};
  WriteFileAtomic(path, j.dump(2) + "\n");
}

}  // namespace camreloc
