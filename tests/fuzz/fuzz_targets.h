// The fuzz targets, shared by the libFuzzer harnesses (one per target) and the regression test
// that replays the inputs they found (tests/map/io/fuzz_regressions_test.cc). Each writes the
// fuzzer's bytes as the file a path-taking reader opens, and checks the one rule every reader
// must keep: bad input is a std::runtime_error or std::invalid_argument whose message names the
// file; anything else (another exception, a crash, a sanitizer report) is a bug.
#pragma once

#include <unistd.h>

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <map>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <stdexcept>
#include <string>

#include "map/io/frames_io.h"
#include "map/io/scan_io.h"

namespace camreloc::fuzz {

// A per-process scratch folder below the system temporary folder.
inline const std::filesystem::path& ScratchDir() {
  static const std::filesystem::path dir = [] {
    const auto d = std::filesystem::temp_directory_path() /
                   ("camreloc_fuzz_" + std::to_string(static_cast<long>(getpid())));
    std::filesystem::create_directories(d);
    return d;
  }();
  return dir;
}

// Writes `size` bytes to ScratchDir()/name and returns the path.
inline std::string WriteInput(const std::string& name, const std::uint8_t* data, std::size_t size) {
  const std::string path = (ScratchDir() / name).string();
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  return path;
}

// Runs `read`; the errors a reader may throw on bad input are expected, and must name `path`.
template <typename Read>
void ExpectCleanFailure(const std::string& path, Read read) {
  try {
    read();
  } catch (const std::runtime_error& e) {
    if (std::string(e.what()).find(path) == std::string::npos) throw;  // error without the file
  } catch (const std::invalid_argument& e) {
    if (std::string(e.what()).find(path) == std::string::npos) throw;
  }
}

using Bytes = const std::uint8_t*;

// A KITTI .bin scan (float32 x y z intensity records) through ReadScan.
inline void KittiBin(Bytes data, std::size_t size) {
  const std::string path = WriteInput("scan.bin", data, size);
  ExpectCleanFailure(path, [&] { ReadScan(path); });
}

// A PCD scan (ascii, binary, binary_compressed) through ReadScan.
inline void Pcd(Bytes data, std::size_t size) {
  const std::string path = WriteInput("scan.pcd", data, size);
  ExpectCleanFailure(path, [&] { ReadScan(path); });
}

// KITTI object calib (calib/NNNNNN.txt) and odometry calib.txt.
inline void KittiCalib(Bytes data, std::size_t size) {
  const std::string path = WriteInput("calib.txt", data, size);
  ExpectCleanFailure(path, [&] { ReadKittiObjectCalib(path); });
  ExpectCleanFailure(path, [&] { ReadKittiOdometryCalib(path); });
}

// KITTI poses.txt.
inline void Poses(Bytes data, std::size_t size) {
  const std::string path = WriteInput("poses.txt", data, size);
  ExpectCleanFailure(path, [&] { ReadKittiPoses(path); });
}

// The generic frames JSON. Its image may name image.png beside it (16x8), so that the checks
// against the image run too.
inline void FramesJson(Bytes data, std::size_t size) {
  static const bool written = cv::imwrite((ScratchDir() / "image.png").string(),
                                          cv::Mat(8, 16, CV_8UC3, cv::Scalar(10, 20, 30)));
  (void)written;
  const std::string path = WriteInput("frames.json", data, size);
  ExpectCleanFailure(path, [&] { ReadFramesJson(path); });
}

// An OpenCalib folder through LoadFrames: center_camera-intrinsic.json is the input up to its first
// NUL byte, lidar-to-center_camera-extrinsic.json the rest (a valid one when there is no NUL),
// beside a 16x12 image and a 2-point PCD.
inline void OpenCalibJson(Bytes data, std::size_t size) {
  static const char kExtrinsic[] =
      R"({"lidar-to-center_camera-extrinsic": {"param": {"sensor_calib": {"data": )"
      R"([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]]}}}})";
  static const std::string dir = [] {
    const auto d = ScratchDir() / "opencalib";
    std::filesystem::create_directories(d);
    cv::imwrite((d / "0001.png").string(), cv::Mat(12, 16, CV_8UC3, cv::Scalar(10, 20, 30)));
    std::ofstream((d / "0001.pcd").string())
        << "VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
           "WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n5 0 0 10\n6 1 0 20\n";
    return d.string();
  }();
  const Bytes nul = std::find(data, data + size, 0);
  WriteInput("opencalib/center_camera-intrinsic.json", data, nul - data);
  if (nul == data + size) {
    WriteInput("opencalib/lidar-to-center_camera-extrinsic.json",
               reinterpret_cast<Bytes>(kExtrinsic), sizeof(kExtrinsic) - 1);
  } else {
    WriteInput("opencalib/lidar-to-center_camera-extrinsic.json", nul + 1, data + size - nul - 1);
  }
  ExpectCleanFailure(dir, [&] { LoadFrames(dir); });
}

// Every target by harness name (tests/fuzz/<name>_fuzz.cc, fuzz_regressions/<name>/).
inline const std::map<std::string, void (*)(Bytes, std::size_t)>& Targets() {
  static const std::map<std::string, void (*)(Bytes, std::size_t)> targets = {
      {"kitti_bin", KittiBin},     {"pcd", Pcd},
      {"kitti_calib", KittiCalib}, {"poses", Poses},
      {"frames_json", FramesJson}, {"opencalib_json", OpenCalibJson}};
  return targets;
}

}  // namespace camreloc::fuzz
