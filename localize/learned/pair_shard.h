// Training pairs of the learned matcher and the shard files that hold them. Needs neither
// LibTorch, OpenCV, PCL nor Eigen, so the trainer reads shards wherever LibTorch runs.
//
// Shard file format (version 1), all integers little-endian:
//   8 bytes   ASCII magic "CRPAIRS1"
//   then records until the end of the file, each:
//     uint64  H: length of the record header
//     H bytes UTF-8 JSON object:
//       {"id": "05/000000#3", "source": "real" | "synthetic", "width": W, "height": H,
//        "cell_px": c, "prior_rotation_deg": r, "prior_translation_m": t,
//        "arrays": [{"name": n, "dtype": "u8" | "f32", "shape": [...], "offset": o, "bytes": b}]}
//     payload: the arrays, row-major, at "offset" bytes from the payload start; the payload
//       length is the largest offset + bytes.
//   arrays (G = (H / c) x (W / c) LiDAR cells, row-major):
//     lidar_intensity u8  [H, W]    render at the prior pose, intensity * 255 (0: no point)
//     camera_gray     u8  [H, W]    the camera image (true pose), same camera and size
//     query_px        f32 [G, 2]    true camera pixel (u, v) of each cell's 3D point, NaN if none
//     anchor_depth_m  f32 [G]       depth of that point in the prior camera, 0 if none
//     repeatable      u8  [G]       1: visible in the camera image (depth-consistent), else 0
// Cells are anchored at their top-left pixel (see localize/learned_ground_truth.h).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace camreloc {

struct TrainingPair {
  std::string id;
  std::string source = "synthetic";  // "synthetic" or "real"
  int width = 0, height = 0, cell_px = 8;
  double prior_rotation_deg = 0.0;   // rotation error of the prior the LiDAR view was rendered at
  double prior_translation_m = 0.0;  // camera-centre error of that prior
  std::vector<std::uint8_t> lidar_intensity;
  std::vector<std::uint8_t> camera_gray;
  std::vector<float> query_px;
  std::vector<float> anchor_depth_m;
  std::vector<std::uint8_t> repeatable;

  int grid_w() const { return width / cell_px; }
  int grid_h() const { return height / cell_px; }
  std::size_t num_cells() const { return static_cast<std::size_t>(grid_w()) * grid_h(); }
  void Check() const;  // throws std::invalid_argument naming the pair and the bad array
};

// Writes the pairs into one shard (atomically: temporary file + rename).
void WritePairShard(const std::string& path, const std::vector<TrainingPair>& pairs);
// Reads every pair of a shard. Throws std::runtime_error naming the file, the record and the field.
std::vector<TrainingPair> ReadPairShard(const std::string& path);
// The shard files (*.shard) in a folder, sorted by name.
std::vector<std::string> ListPairShards(const std::string& dir);

// The camera cell of a query pixel: the grid point nearest to it (cells are anchored at their
// top-left pixel), or -1 when that grid point lies outside a grid_w x grid_h grid or (u, v) is NaN.
int QueryCellOf(float u, float v, int cell_px, int grid_w, int grid_h);

}  // namespace camreloc
