// Private to map/io: the data set layouts LoadFrames recognizes (frames_io.h lists them), one
// reader each. A reader throws std::runtime_error naming the file and field on malformed input.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "map/io/frames_io.h"

namespace camreloc::io_internal {

// One layout: holds(dir) tells whether the folder `dir` is one data set of it, load(dir) reads
// that data set's frames (ids unique within it). lacks(dir), for a folder that resembles the
// layout without holding it (null where not known), says what it lacks ("" when it does not
// resemble it): the error LoadFrames gives when no layout holds a folder names the nearest one.
struct DatasetLayout {
  bool (*holds)(const std::filesystem::path& dir);
  std::vector<Frame> (*load)(const std::filesystem::path& dir);
  std::string (*lacks)(const std::filesystem::path& dir) = nullptr;
};

// kitti_layouts.cc: a KITTI odometry sequence; KITTI object split folders (calib/, velodyne/,
// image_2|3/ below the folder); flat KITTI object folders (NNNNNN.bin + NNNNNN(.png|_image.png)
// + a calib text file).
extern const DatasetLayout kKittiOdometry;
extern const DatasetLayout kKittiObjectSplit;
extern const DatasetLayout kKittiObjectFlat;
// opencalib_layout.cc, dgp_layout.cc (a scene folder), sustech_layout.cc, rellis_layout.cc,
// noob_calibration_layout.cc (rslidar).
extern const DatasetLayout kOpenCalib;
extern const DatasetLayout kDgpScene;
extern const DatasetLayout kSustech;
extern const DatasetLayout kRellis;
extern const DatasetLayout kNoobCalibration;

// A DGP scene given by its scene_*.json (dgp_layout.cc).
std::vector<Frame> LoadDgpScene(const std::string& scene_path);
// Whether `path` is a generic frames file: a JSON object with "frames" (frames_json.cc).
bool IsFramesJson(const std::string& path);
// Reads the frames file; the warnings go into each Frame::warnings (frames_json.cc).
std::vector<Frame> ReadFramesJsonFrames(const std::string& path);
// Hands the frames' warnings to `warn` and sets it as their scan_options.warn (frames_io.cc).
std::vector<Frame> WithWarningSink(std::vector<Frame> frames, const WarningSink& warn);

}  // namespace camreloc::io_internal
