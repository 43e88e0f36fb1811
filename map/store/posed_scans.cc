#include "map/store/posed_scans.h"

#include <algorithm>
#include <stdexcept>
#include <unordered_set>

namespace camreloc {

ScanSource PosedScansFromFrames(const std::vector<Frame>& frames,
                                const std::vector<std::string>& exclude_ids) {
  std::unordered_set<std::string> excluded_scans;
  for (const std::string& id : exclude_ids) {
    const auto it =
        std::find_if(frames.begin(), frames.end(), [&](const Frame& f) { return f.id == id; });
    if (it == frames.end()) throw std::runtime_error("--exclude: no frame with id '" + id + "'");
    excluded_scans.insert(it->scan_path);
  }
  std::vector<Frame> scans;
  std::unordered_set<std::string> seen;
  for (const Frame& f : frames) {
    if (excluded_scans.count(f.scan_path) || !seen.insert(f.scan_path).second) continue;
    if (!f.map_from_lidar) {
      throw std::runtime_error("frame '" + f.id + "' (" + f.scan_path +
                               "): no map_from_lidar pose; a map needs posed scans");
    }
    scans.push_back(f);
  }
  ScanSource source;
  source.size = scans.size();
  source.load = [scans](std::size_t i, Eigen::Isometry3d* map_from_lidar) {
    *map_from_lidar = *scans.at(i).map_from_lidar;
    return ReadScan(scans[i].scan_path, scans[i].scan_options);
  };
  return source;
}

}  // namespace camreloc
