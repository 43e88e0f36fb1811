#include "map/render/frame_view.h"

#include <stdexcept>

namespace camreloc {

Eigen::Isometry3d FrameCamFromMap(const Frame& frame) {
  if (!frame.map_from_lidar) {
    throw std::runtime_error("frame '" + frame.id + "': no map_from_lidar pose");
  }
  return frame.cam_from_lidar * frame.map_from_lidar->inverse();
}

RenderedView RenderFrame(const RenderOptions& options, const Frame& frame, TiledMap* map,
                         const std::optional<Eigen::Isometry3d>& cam_from_map) {
  if (map == nullptr) {
    auto scan = std::make_shared<PointCloud>(ReadScan(frame.scan_path, frame.scan_options));
    return Render(options, frame.camera, cam_from_map.value_or(frame.cam_from_lidar), {scan});
  }
  const Eigen::Isometry3d pose = cam_from_map ? *cam_from_map : FrameCamFromMap(frame);
  const Eigen::Vector3d center_in_map = pose.inverse().translation();
  if (!map->Contains(center_in_map)) {
    throw std::runtime_error("camera centre (" + std::to_string(center_in_map.x()) + ", " +
                             std::to_string(center_in_map.y()) + ") of frame '" + frame.id +
                             "' lies outside the map " + map->dir());
  }
  const std::vector<int> tiles = map->TilesInFrustum(frame.camera, pose, options.max_depth_m);
  const std::vector<TilePtr> clouds = map->Tiles(tiles);
  return Render(options, frame.camera, pose, clouds);
}

}  // namespace camreloc
