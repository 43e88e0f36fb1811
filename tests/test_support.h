// Helpers shared by the gtest binaries (header-only; tests/ is on every test's include path).
#pragma once

#include <gtest/gtest.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "map/camera.h"
#include "map/synthetic/synthetic_dataset.h"

namespace camreloc::test {

// KITTI image_2 intrinsics (1242x375, pinhole).
inline Camera KittiCamera() {
  return Camera::Pinhole(1242, 375, 721.5377, 721.5377, 609.5593, 172.854);
}

// ../shared/data/real: the real frames (tests that read them skip when it is absent).
inline std::string RealDataDir() { return std::string(CAMRELOC_SHARED_DIR) + "/data/real"; }

// Scratch folder <gtest temp dir>/camreloc_<suite>/<name> of one test binary (suite: its name, so
// binaries running in parallel never share one), made when absent; fresh: emptied first.
inline std::string TempDir(const std::string& suite, const std::string& name = "",
                           bool fresh = false) {
  const std::filesystem::path dir =
      std::filesystem::path(::testing::TempDir()) / ("camreloc_" + suite) / name;
  if (fresh) std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir.string();
}

// A file path in TempDir(suite) (the folder exists; the file itself is left as it is).
inline std::string TempPath(const std::string& suite, const std::string& name) {
  return (std::filesystem::path(TempDir(suite)) / name).string();
}

// A straight synthetic street: num_scans 64-beam scans (0.25 deg) 2 m apart, KITTI camera.
inline SyntheticDatasetOptions StraightStreet(std::uint64_t seed, int num_scans) {
  SyntheticDatasetOptions o;
  o.seed = seed;
  o.trajectory.num_scans = num_scans;
  o.trajectory.scan_spacing_m = 2.0;
  o.trajectory.turns = "S";
  o.lidar.num_beams = 64;
  o.lidar.horizontal_resolution_deg = 0.25;
  o.camera = SyntheticDatasetOptions::DefaultCamera();
  return o;
}

// A small, fast straight street: 3 scans of 32 beams, a 480x160 camera, no material ground truth.
inline SyntheticDatasetOptions SmallStreet(std::uint64_t seed) {
  SyntheticDatasetOptions o = StraightStreet(seed, 3);
  o.lidar.num_beams = 32;
  o.camera = Camera::Pinhole(480, 160, 300.0, 300.0, 239.5, 79.5);
  o.write_ground_truth = false;
  return o;
}

inline void WriteText(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
}

// Runs `fn`, expects a std::exception whose message contains every one of `parts`.
template <typename Fn>
void ExpectError(Fn fn, const std::vector<std::string>& parts) {
  try {
    fn();
    ADD_FAILURE() << "no exception thrown";
  } catch (const std::exception& e) {  // runtime_error (files) or invalid_argument (options)
    for (const auto& part : parts) {
      EXPECT_NE(std::string(e.what()).find(part), std::string::npos)
          << "message '" << e.what() << "' lacks '" << part << "'";
    }
  }
}

}  // namespace camreloc::test
