// Calibration, pose and dataset-layout readers. A dataset loads into a list of Frame records, so
// the rest of the project never sees a file format. Readers throw std::runtime_error whose message
// names the file and the field.
#pragma once

#include <Eigen/Geometry>
#include <optional>
#include <string>
#include <vector>

#include "map/camera.h"
#include "map/io/scan_io.h"

namespace camreloc {

// One camera image with the scan taken with it.
struct Frame {
  std::string id;          // unique within its dataset, e.g. "05/000009" or "scene_02/CAMERA_01/1"
  std::string image_path;  // absolute or relative to the working directory
  std::string scan_path;
  ScanReadOptions scan_options;
  Camera camera;  // intrinsics of image_path, width/height of the actual image
  Eigen::Isometry3d cam_from_lidar = Eigen::Isometry3d::Identity();
  std::optional<Eigen::Isometry3d> map_from_lidar;  // scan pose in the dataset's map frame
  // What loading found surprising but accepted about this frame's files (a converted image, a
  // stated size that differs from the image's): one line each, naming the file.
  std::vector<std::string> warnings;
};

// KITTI object calibration (calib/NNNNNN.txt): P0..P3 (3x4), R0_rect (3x3), Tr_velo_to_cam (3x4).
struct KittiObjectCalib {
  Eigen::Matrix<double, 3, 4> P[4];
  Eigen::Matrix3d R0_rect = Eigen::Matrix3d::Identity();
  Eigen::Isometry3d rect0_from_velo = Eigen::Isometry3d::Identity();  // from R0_rect and Tr
};
KittiObjectCalib ReadKittiObjectCalib(const std::string& path);

// KITTI odometry calibration (calib.txt): P0..P3 and Tr (velodyne -> rectified cam0).
struct KittiOdometryCalib {
  Eigen::Matrix<double, 3, 4> P[4];
  std::optional<Eigen::Isometry3d> cam0_from_velo;  // the "Tr" line; absent in the original files
};
KittiOdometryCalib ReadKittiOdometryCalib(const std::string& path);
// poses.txt: line k = 3x4 row-major pose of cam0 at frame k in the cam0-of-frame-0 frame.
std::vector<Eigen::Isometry3d> ReadKittiPoses(const std::string& path);

// Pinhole camera and the transform from its rectified frame from a 3x4 rectified projection
// P = K [I | K^-1 p4] (KITTI): returns K as a Camera (width/height left 0) and cam_from_rect0.
Camera CameraFromProjection(const Eigen::Matrix<double, 3, 4>& P,
                            Eigen::Isometry3d* cam_from_rect0);

// Image width/height from the file header (PNG, JPEG; other formats through OpenCV).
void ReadImageSize(const std::string& path, int* width, int* height);

// Loads every frame of a dataset. `path` may be
//  - a frames JSON file (the generic format, see README "Frames file"),
//  - a KITTI object layout (a folder with calib/, image_2/, velodyne/, or a folder whose files are
//    NNNNNN.bin + NNNNNN(.png|_image.png) + NNNNNN(.txt|_calib.txt)),
//  - a KITTI odometry sequence folder (calib.txt or calib_with_Tr.txt, poses*.txt, image_2/,
//  velodyne/);
//    its map frame is the LiDAR frame of frame 0 (z up): map_from_lidar_k = Tr^-1 * pose_k * Tr,
//  - an OpenCalib folder (*-intrinsic.json, *-extrinsic.json, one image, one PCD),
//  - a DGP scene JSON (scene_*.json with calibration/ beside it),
//  - a SUSTechPOINTS example folder (lidar/, camera/<name>/, calib/camera/<name>.json),
//  - a RELLIS-3D example folder (camera_info.txt, transforms.yaml),
//  - a folder holding several of the above (searched recursively, ids prefixed by the sub-path).
// Each reader checks that the parts of a frame agree (the image against the intrinsics and the
// size its format states, poses against scans, no duplicate keys) and that no frame of a layout
// lacks a file. Throws std::runtime_error naming the file and field on malformed input; when
// nothing loads, the error names the nearest layout and what it lacks.
// `warn` receives every frame's warnings, and becomes each frame's scan_options.warn (so that
// reading the scan later reports dropped points there).
std::vector<Frame> LoadFrames(const std::string& path, const WarningSink& warn = {});

// Turns on motion compensation (ScanReadOptions::deskew) for every frame whose sweep motion the
// dataset knows (KITTI odometry layouts with a pose per sweep); returns how many.
std::size_t EnableDeskew(std::vector<Frame>* frames);

// The frames with these ids, in this order; all of them, in theirs, when `ids` is empty. Throws
// std::runtime_error "<source>: --frames: no frame with id '<id>'" for an id none has.
std::vector<const Frame*> FramesWithIds(const std::vector<Frame>& frames,
                                        const std::vector<std::string>& ids,
                                        const std::string& source);

// The generic frames file: reads / writes (atomically) the JSON documented in the README. An image
// that exists must have the camera's size and fit its intrinsics; `warn` as for LoadFrames.
std::vector<Frame> ReadFramesJson(const std::string& path, const WarningSink& warn = {});
void WriteFramesJson(const std::string& path, const std::vector<Frame>& frames);

}  // namespace camreloc
