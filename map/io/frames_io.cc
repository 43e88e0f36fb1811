// LoadFrames: which data set layout a path holds (layouts.h), searched through a folder tree.
#include "map/io/frames_io.h"

#include <algorithm>
#include <filesystem>
#include <stdexcept>

#include "map/io/io_common.h"
#include "map/io/layouts.h"

namespace camreloc {
namespace io_internal {
namespace {

namespace fs = std::filesystem;

// The layouts in the order they are tried: a folder is the first one that holds it. A KITTI
// object split is tried last: it is found by searching sub-folders, the others by the folder's
// own entries.
const DatasetLayout* const kLayouts[] = {&kDgpScene,        &kKittiOdometry,   &kOpenCalib,
                                         &kSustech,         &kRellis,          &kNoobCalibration,
                                         &kKittiObjectFlat, &kKittiObjectSplit};

// Loads `dir` when it is one data set's folder; returns false when no layout holds it.
bool LoadKnownLayout(const fs::path& dir, std::vector<Frame>* frames) {
  for (const DatasetLayout* layout : kLayouts) {
    if (layout->holds(dir)) {
      *frames = layout->load(dir);
      return true;
    }
  }
  return false;
}

// The sub-folders a tree search descends into: not hidden, not "_"-prefixed (_tools).
std::vector<fs::path> SearchedSubFolders(const fs::path& dir) {
  std::vector<fs::path> out;
  for (const auto& child : SortedEntries(dir)) {
    const std::string name = child.filename().string();
    if (fs::is_directory(child) && !name.empty() && name[0] != '.' && name[0] != '_') {
      out.push_back(child);
    }
  }
  return out;
}

// Depth-first: a folder that is a data set loads; otherwise its sub-folders are searched and
// their frame ids prefixed with the sub-folder name.
void LoadTree(const fs::path& dir, const std::string& id_prefix, int depth,
              std::vector<Frame>* frames) {
  std::vector<Frame> here;
  if (LoadKnownLayout(dir, &here)) {
    for (auto& f : here) f.id = id_prefix + f.id;
    frames->insert(frames->end(), here.begin(), here.end());
    return;
  }
  if (depth >= 8) return;
  for (const auto& child : SearchedSubFolders(dir)) {
    LoadTree(child, id_prefix + child.filename().string() + "/", depth + 1, frames);
  }
}

// What the first folder of the tree that resembles a layout lacks, as "<layout>: <what>", or "".
std::string NearestLayout(const fs::path& dir, int depth) {
  for (const DatasetLayout* layout : kLayouts) {
    const std::string lacks = layout->lacks ? layout->lacks(dir) : "";
    if (!lacks.empty()) return lacks;
  }
  if (depth >= 8) return "";
  for (const auto& child : SearchedSubFolders(dir)) {
    if (std::string lacks = NearestLayout(child, depth + 1); !lacks.empty()) return lacks;
  }
  return "";
}

// A file: a DGP scene JSON (scene_*.json that is not a frames file) or a frames JSON.
std::vector<Frame> LoadFile(const std::string& path) {
  const std::string name = fs::path(path).filename().string();
  if (EndsWith(name, ".json") && StartsWith(name, "scene_") && !IsFramesJson(path)) {
    return LoadDgpScene(path);
  }
  return ReadFramesJsonFrames(path);
}

}  // namespace

// Hands the frames' warnings to `warn` and makes it their scans' warning sink.
std::vector<Frame> WithWarningSink(std::vector<Frame> frames, const WarningSink& warn) {
  for (Frame& f : frames) {
    f.scan_options.warn = warn;
    if (!warn) continue;
    for (const std::string& w : f.warnings) warn(w);
  }
  return frames;
}

}  // namespace io_internal

std::size_t EnableDeskew(std::vector<Frame>* frames) {
  std::size_t n = 0;
  for (Frame& f : *frames) {
    f.scan_options.deskew = f.scan_options.sweep_motion.has_value();
    n += f.scan_options.deskew;
  }
  return n;
}

std::vector<Frame> LoadFrames(const std::string& path, const WarningSink& warn) {
  namespace fs = std::filesystem;
  std::vector<Frame> frames;
  if (fs::is_regular_file(path)) {
    frames = io_internal::LoadFile(path);
  } else if (fs::is_directory(path)) {
    io_internal::LoadTree(path, "", 0, &frames);
  } else {
    io_internal::Fail(path, "no such file or directory");
  }
  if (frames.empty()) {
    const std::string nearest =
        fs::is_directory(path) ? io_internal::NearestLayout(path, 0) : std::string();
    io_internal::Fail(path, "no frames found (no known data set layout)" +
                                (nearest.empty() ? "" : "; nearest layout: " + nearest));
  }
  return io_internal::WithWarningSink(std::move(frames), warn);
}

std::vector<const Frame*> FramesWithIds(const std::vector<Frame>& frames,
                                        const std::vector<std::string>& ids,
                                        const std::string& source) {
  std::vector<const Frame*> out;
  for (const std::string& id : ids) {
    const auto it =
        std::find_if(frames.begin(), frames.end(), [&](const Frame& f) { return f.id == id; });
    if (it == frames.end())
      throw std::runtime_error((source.empty() ? "" : source + ": ") +
                               "--frames: no frame with id '" + id + "'");
    out.push_back(&*it);
  }
  if (ids.empty())
    for (const Frame& f : frames) out.push_back(&f);
  return out;
}

}  // namespace camreloc
