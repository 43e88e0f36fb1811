// A whole synthetic sequence: scene, vehicle trajectory, LiDAR scans, camera images and off-track
// query cameras, with exact ground truth, written in the KITTI odometry layout (data/README.md).
//
// Frames: world (scene) frame as in synthetic_scene.h; lidar x fwd / y left / z up; cam0 x right /
// y down / z fwd; the map frame is the lidar frame of frame 0 (z up), the frame LoadFrames gives a
// KITTI odometry sequence: map_from_lidar_k = Tr^-1 * pose_k * Tr with pose_k the poses.txt line
// (cam0 of frame k in cam0 of frame 0) and Tr = cam0_from_lidar.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "map/camera.h"
#include "map/synthetic/synthetic_scene.h"
#include "map/synthetic/synthetic_sensors.h"

namespace camreloc {

// Vehicle path on the street grid: starts on the street y = 0 heading +x (east), in the right lane,
// and takes the listed turns at successive intersections (then drives straight on).
struct TrajectoryOptions {
  int num_scans = 100;
  double scan_spacing_m = 1.0;                // path length between scans (10 Hz at 36 km/h)
  double start_before_intersection_m = 30.0;  // first intersection is at world (0, 0)
  std::string turns = "L";                    // one of L (left), R (right), S (straight) each
  double turn_radius_m = 8.0;
  double lane_offset_m = 1.75;  // right of the street centre line
  double lidar_height_m = 1.73;
  double wobble_deg = 0.3;  // amplitude of the smooth pitch / roll of the vehicle body
  void Check() const;       // throws std::invalid_argument ("trajectory.<field>")
};

// An extra camera off the mapping trajectory, e.g. a lateral offset or a pole-mounted camera.
struct QueryCameraSpec {
  std::string name;               // file name stem: letters, digits, '_' and '-'
  int frame = 0;                  // trajectory sample it is placed beside
  double lateral_offset_m = 0.0;  // left of the vehicle path (negative: right)
  double height_m = 1.65;         // above the ground
  double yaw_deg = 0.0;           // left of the driving direction
  double pitch_deg = 0.0;         // downwards
  std::optional<Camera> camera;   // intrinsics (pinhole or radtan); default: the sequence camera
};

struct SyntheticDatasetOptions {
  std::uint64_t seed = 1;
  SyntheticSceneOptions scene;
  TrajectoryOptions trajectory;
  LidarSimOptions lidar;
  Camera camera = DefaultCamera();  // cam0 == cam2, rectified pinhole (KITTI image_2 size)
  CameraSimOptions photometry;
  Eigen::Vector3d cam_in_lidar_m = Eigen::Vector3d(0.27, 0.0, -0.08);  // camera centre
  double cam_pitch_deg = 0.0;  // camera tilted down about the lidar y axis
  std::vector<QueryCameraSpec> queries;
  bool write_ground_truth = true;  // velodyne_material/, image_2_material/
  bool write_depth = false;        // image_2_depth/ (uint16 PNG, depth_m * 256, KITTI style)
  int num_threads = 1;             // OpenMP threads; results do not depend on it

  static Camera DefaultCamera();
  void Check() const;  // throws std::invalid_argument naming the bad field
};

// Parses a config (JSON text; every key optional, unknown keys are errors). `source` names the
// text in error messages (a file name). Throws std::invalid_argument "source: field: problem".
SyntheticDatasetOptions ParseSyntheticDatasetOptions(const std::string& json_text,
                                                     const std::string& source);
// The full config as JSON text (ParseSyntheticDatasetOptions reads it back unchanged).
std::string SyntheticDatasetOptionsToJson(const SyntheticDatasetOptions& options);

// Scene, trajectory and sensors of one configuration, in memory.
class SyntheticWorld {
 public:
  explicit SyntheticWorld(const SyntheticDatasetOptions& options);  // calls options.Check()

  const SyntheticDatasetOptions& options() const { return options_; }
  const SyntheticScene& scene() const { return scene_; }
  int num_frames() const { return static_cast<int>(world_from_lidar_.size()); }
  double path_length_m() const;

  Eigen::Isometry3d world_from_lidar(int frame) const { return world_from_lidar_.at(frame); }
  Eigen::Isometry3d cam_from_lidar() const { return cam_from_lidar_; }  // KITTI Tr
  Eigen::Isometry3d world_from_map() const { return world_from_map_; }  // map = lidar of frame 0
  Eigen::Isometry3d map_from_lidar(int frame) const;
  Eigen::Isometry3d map_from_cam(int frame) const;
  Eigen::Isometry3d kitti_pose(int frame) const;  // poses.txt line: cam0(0)_from_cam0(frame)
  Eigen::Isometry3d query_cam_from_map(int query) const;
  const Camera& query_camera(int query) const;

  SimulatedScan Scan(int frame) const;
  SimulatedImage Image(int frame) const;
  SimulatedImage QueryImage(int query) const;

 private:
  SyntheticDatasetOptions options_;
  std::vector<Eigen::Isometry3d> world_from_lidar_;
  std::vector<Eigen::Isometry3d> world_from_query_cam_;
  Eigen::Isometry3d cam_from_lidar_ = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d world_from_map_ = Eigen::Isometry3d::Identity();
  SyntheticScene scene_;
};

struct SyntheticDatasetSummary {
  std::string out_dir;
  int num_frames = 0;
  int num_queries = 0;
  std::size_t num_points = 0;  // over all scans
  std::size_t num_primitives = 0;
  std::size_t bytes_written = 0;
  double path_length_m = 0.0;
  double scene_s = 0.0, lidar_s = 0.0, camera_s = 0.0, write_s = 0.0, total_s = 0.0;
};

using SyntheticProgress = std::function<void(std::size_t done, std::size_t total)>;

// Generates the sequence into out_dir (created if missing) in the KITTI odometry layout:
//   calib.txt, poses.txt, times.txt, velodyne/NNNNNN.bin, image_2/NNNNNN.png, queries.json,
//   queries/<name>.png, materials.json, synth_config.json, and with write_ground_truth
//   velodyne_material/NNNNNN.u8 (MaterialId per point, same order as the .bin) and
//   image_2_material/NNNNNN.png (MaterialId per pixel) (+ queries/<name>_material.png).
// An existing out_dir must be empty or an earlier synth output (it has synth_config.json); the
// folders above are then replaced. Same options give byte-identical files for any num_threads.
// Throws std::invalid_argument on bad options, std::runtime_error naming the file on IO errors.
SyntheticDatasetSummary WriteSyntheticDataset(const SyntheticDatasetOptions& options,
                                              const std::string& out_dir,
                                              const SyntheticProgress& progress = {});

}  // namespace camreloc
