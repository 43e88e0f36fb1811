// Rendering the map (or a frame's own scan) as the camera of a dataset frame would see it.
#pragma once

#include <optional>

#include "map/io/frames_io.h"
#include "map/render/renderer.h"
#include "map/store/tiled_map.h"

namespace camreloc {

// Camera pose of `frame` in the map frame: cam_from_lidar * map_from_lidar^-1. Throws naming the
// frame when it has no map_from_lidar.
Eigen::Isometry3d FrameCamFromMap(const Frame& frame);

// Renders what frame.camera sees at `cam_from_map`:
//  - map != nullptr: the tiles of `map` inside the camera's frustum (cut at options.max_depth_m);
//    throws std::runtime_error when the camera centre lies outside every tile of the map;
//  - map == nullptr: the frame's own scan, with the lidar frame as the map frame.
// Without `cam_from_map` the frame's true pose is used (FrameCamFromMap, or cam_from_lidar for the
// frame's own scan).
RenderedView RenderFrame(const RenderOptions& options, const Frame& frame, TiledMap* map,
                         const std::optional<Eigen::Isometry3d>& cam_from_map = std::nullopt);

}  // namespace camreloc
