// Posed scans of a dataset as a source for BuildTiledMap.
#pragma once

#include <vector>

#include "map/io/frames_io.h"
#include "map/store/tiled_map.h"

namespace camreloc {

// One entry per distinct scan file among `frames` (several cameras may share a scan), in order of
// first appearance, loaded lazily. Throws std::runtime_error naming the frame id when a frame has
// no map_from_lidar, or when `exclude_ids` names a frame that is not there.
ScanSource PosedScansFromFrames(const std::vector<Frame>& frames,
                                const std::vector<std::string>& exclude_ids = {});

}  // namespace camreloc
