#include "map/io/frames_io.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <limits>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "test_support.h"

namespace camreloc {
namespace {

using test::ExpectError;
using test::WriteText;

namespace fs = std::filesystem;

const std::string kReal = test::RealDataDir();

std::string TempDir(const std::string& name) { return test::TempDir("frames_io", name); }

// kitti_object_kuixu3/training/calib/000000.txt, verbatim.
const char kKittiCalib[] =
    "P0: 7.070493000000e+02 0.000000000000e+00 6.040814000000e+02 0.000000000000e+00 "
    "0.000000000000e+00 7.070493000000e+02 1.805066000000e+02 0.000000000000e+00 "
    "0.000000000000e+00 "
    "0.000000000000e+00 1.000000000000e+00 0.000000000000e+00\n"
    "P1: 7.070493000000e+02 0.000000000000e+00 6.040814000000e+02 -3.797842000000e+02 "
    "0.000000000000e+00 7.070493000000e+02 1.805066000000e+02 0.000000000000e+00 "
    "0.000000000000e+00 "
    "0.000000000000e+00 1.000000000000e+00 0.000000000000e+00\n"
    "P2: 7.070493000000e+02 0.000000000000e+00 6.040814000000e+02 4.575831000000e+01 "
    "0.000000000000e+00 7.070493000000e+02 1.805066000000e+02 -3.454157000000e-01 "
    "0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 4.981016000000e-03\n"
    "P3: 7.070493000000e+02 0.000000000000e+00 6.040814000000e+02 -3.341081000000e+02 "
    "0.000000000000e+00 7.070493000000e+02 1.805066000000e+02 2.330660000000e+00 "
    "0.000000000000e+00 "
    "0.000000000000e+00 1.000000000000e+00 3.201153000000e-03\n"
    "R0_rect: 9.999128000000e-01 1.009263000000e-02 -8.511932000000e-03 -1.012729000000e-02 "
    "9.999406000000e-01 -4.037671000000e-03 8.470675000000e-03 4.123522000000e-03 "
    "9.999556000000e-01\n"
    "Tr_velo_to_cam: 6.927964000000e-03 -9.999722000000e-01 -2.757829000000e-03 "
    "-2.457729000000e-02 -1.162982000000e-03 2.749836000000e-03 -9.999955000000e-01 "
    "-6.127237000000e-02 9.999753000000e-01 6.931141000000e-03 -1.143899000000e-03 "
    "-3.321029000000e-01\n";

std::string ReplaceLine(const std::string& text, const std::string& key, const std::string& line) {
  std::istringstream in(text);
  std::string out;
  for (std::string l; std::getline(in, l);) {
    if (l.rfind(key + ":", 0) == 0) {
      if (!line.empty()) out += line + "\n";
    } else {
      out += l + "\n";
    }
  }
  return out;
}

// ---------------------------------------------------------------- calibration readers

TEST(FramesIo, KittiObjectCalibLiteralValues) {
  const std::string path = TempDir("calib") + "/000000.txt";
  WriteText(path, kKittiCalib);
  const KittiObjectCalib calib = ReadKittiObjectCalib(path);
  EXPECT_DOUBLE_EQ(calib.P[2](0, 0), 707.0493);
  EXPECT_DOUBLE_EQ(calib.P[2](0, 3), 45.75831);
  EXPECT_DOUBLE_EQ(calib.P[3](0, 3), -334.1081);
  EXPECT_DOUBLE_EQ(calib.R0_rect(0, 1), 1.009263e-02);
  // rect0_from_velo = R0_rect * Tr_velo_to_cam (both re-orthonormalized by < 1e-5).
  Eigen::Matrix4d R0 = Eigen::Matrix4d::Identity(), Tr = Eigen::Matrix4d::Identity();
  R0.topLeftCorner<3, 3>() = calib.R0_rect;
  Tr.row(0) << 6.927964e-03, -9.999722e-01, -2.757829e-03, -2.457729e-02;
  Tr.row(1) << -1.162982e-03, 2.749836e-03, -9.999955e-01, -6.127237e-02;
  Tr.row(2) << 9.999753e-01, 6.931141e-03, -1.143899e-03, -3.321029e-01;
  EXPECT_LT((calib.rect0_from_velo.matrix() - R0 * Tr).cwiseAbs().maxCoeff(), 1e-5);
  const Eigen::Matrix3d R = calib.rect0_from_velo.linear();
  EXPECT_LT((R.transpose() * R - Eigen::Matrix3d::Identity()).norm(), 1e-12);

  Eigen::Isometry3d cam_from_rect0;
  const Camera camera = CameraFromProjection(calib.P[2], &cam_from_rect0);
  EXPECT_DOUBLE_EQ(camera.fx, 707.0493);
  EXPECT_DOUBLE_EQ(camera.cy, 180.5066);
  // K^-1 p4 = ((45.75831 - 604.0814 * 0.004981016) / 707.0493, ..., 0.004981016).
  EXPECT_NEAR(cam_from_rect0.translation().x(), 0.0604616551, 1e-9);
  EXPECT_NEAR(cam_from_rect0.translation().y(), -0.0017601629, 1e-9);
  EXPECT_NEAR(cam_from_rect0.translation().z(), 0.004981016, 1e-12);
  EXPECT_TRUE(cam_from_rect0.linear().isIdentity());
}

TEST(FramesIo, MalformedKittiCalib) {
  const std::string dir = TempDir("bad_calib");
  const std::string no_p2 = dir + "/no_p2.txt";
  WriteText(no_p2, ReplaceLine(kKittiCalib, "P2", ""));
  ExpectError([&] { ReadKittiObjectCalib(no_p2); }, {no_p2, "P2", "missing"});

  const std::string short_tr = dir + "/short_tr.txt";
  WriteText(short_tr,
            ReplaceLine(kKittiCalib, "Tr_velo_to_cam", "Tr_velo_to_cam: 1 0 0 0 0 1 0 0 0 0 1"));
  ExpectError([&] { ReadKittiObjectCalib(short_tr); },
              {short_tr, "Tr_velo_to_cam", "expected 12 numbers, found 11"});

  const std::string skew_tr = dir + "/skew_tr.txt";
  WriteText(skew_tr, ReplaceLine(kKittiCalib, "Tr_velo_to_cam",
                                 "Tr_velo_to_cam: 1 0.1 0 0 0 1 0 0 0 0 1 0"));
  ExpectError([&] { ReadKittiObjectCalib(skew_tr); }, {skew_tr, "Tr_velo_to_cam", "orthonormal"});

  const std::string missing = dir + "/missing.txt";
  ExpectError([&] { ReadKittiObjectCalib(missing); }, {missing, "no such file"});
}

TEST(FramesIo, KittiOdometryCalibAndPoses) {
  const std::string dir = TempDir("odometry");
  const std::string calib_path = dir + "/calib.txt";
  std::string text = ReplaceLine(kKittiCalib, "R0_rect", "");
  text = ReplaceLine(text, "Tr_velo_to_cam", "");
  WriteText(calib_path, text);
  KittiOdometryCalib calib = ReadKittiOdometryCalib(calib_path);
  EXPECT_FALSE(calib.cam0_from_velo.has_value());
  EXPECT_DOUBLE_EQ(calib.P[1](0, 3), -379.7842);
  WriteText(calib_path, text + "Tr: 0 -1 0 0.1 0 0 -1 0.2 1 0 0 0.3\n");
  calib = ReadKittiOdometryCalib(calib_path);
  ASSERT_TRUE(calib.cam0_from_velo.has_value());
  EXPECT_TRUE(calib.cam0_from_velo->translation().isApprox(Eigen::Vector3d(0.1, 0.2, 0.3)));
  EXPECT_TRUE(
      (*calib.cam0_from_velo * Eigen::Vector3d(1, 0, 0)).isApprox(Eigen::Vector3d(0.1, 0.2, 1.3)));

  const std::string poses_path = dir + "/poses.txt";
  WriteText(poses_path, "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 1.5 0 1 0 0 0 0 1 -2\n\n");
  const auto poses = ReadKittiPoses(poses_path);
  ASSERT_EQ(poses.size(), 2u);
  EXPECT_TRUE(poses[1].translation().isApprox(Eigen::Vector3d(1.5, 0, -2)));
  WriteText(poses_path, "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 1.5 0 1 0 0 0 0 1\n");
  ExpectError([&] { ReadKittiPoses(poses_path); }, {poses_path, "line 2", "expected 12 numbers"});
}

TEST(FramesIo, ImageSizeFromHeaders) {
  const std::string dir = TempDir("images");
  const cv::Mat image(37, 53, CV_8UC3, cv::Scalar(10, 20, 30));
  for (const char* ext : {".png", ".jpg", ".bmp"}) {
    const std::string path = dir + "/image" + ext;
    ASSERT_TRUE(cv::imwrite(path, image));
    int w = 0, h = 0;
    ReadImageSize(path, &w, &h);
    EXPECT_EQ(w, 53) << ext;
    EXPECT_EQ(h, 37) << ext;
  }
  ExpectError(
      [&] {
        int w, h;
        ReadImageSize(dir + "/none.png", &w, &h);
      },
      {"none.png", "no such file"});
}

// ---------------------------------------------------------------- frames JSON

Frame SampleFrame(const std::string& dir, int i) {
  Frame f;
  f.id = "seq/" + std::to_string(i);
  f.image_path = dir + "/images/" + std::to_string(i) + ".png";
  f.scan_path = "/abs/elsewhere/" + std::to_string(i) + ".bin";
  f.scan_options.format = ScanFormat::kKittiBin;
  f.scan_options.intensity_scale = 255.0f;
  f.scan_options.drop_invalid_points = i % 2 == 0;
  f.camera.model = CameraModel::kRadTan;
  f.camera.width = 640;
  f.camera.height = 480;
  f.camera.fx = 500.25 + i;
  f.camera.fy = 501.5;
  f.camera.cx = 320.125;
  f.camera.cy = 239.75;
  f.camera.dist = {-0.1, 0.01, 0.001, -0.002, 0.0003};
  f.cam_from_lidar = Eigen::Translation3d(0.1 * i, -0.2, 0.3) *
                     Eigen::AngleAxisd(0.3 + i, Eigen::Vector3d(1, 2, 3).normalized());
  if (i == 1)
    f.map_from_lidar =
        Eigen::Translation3d(100, 200, -3) * Eigen::AngleAxisd(1.2, Eigen::Vector3d::UnitZ());
  return f;
}

TEST(FramesIo, FramesJsonRoundTrip) {
  const std::string dir = TempDir("json_round_trip");
  std::vector<Frame> frames = {SampleFrame(dir, 0), SampleFrame(dir, 1)};
  const std::string path = dir + "/frames.json";
  WriteFramesJson(path, frames);
  // The image lies below the JSON's folder: stored relative.
  std::ifstream in(path);
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("\"images/0.png\""), std::string::npos);
  EXPECT_NE(text.find("\"/abs/elsewhere/0.bin\""), std::string::npos);

  const std::vector<Frame> back = LoadFrames(path);
  ASSERT_EQ(back.size(), frames.size());
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const Frame& a = frames[i];
    const Frame& b = back[i];
    EXPECT_EQ(b.id, a.id);
    EXPECT_EQ(fs::path(b.image_path), fs::absolute(a.image_path).lexically_normal());
    EXPECT_EQ(b.scan_path, a.scan_path);
    EXPECT_EQ(b.scan_options.format, a.scan_options.format);
    EXPECT_EQ(b.scan_options.intensity_scale, a.scan_options.intensity_scale);
    EXPECT_EQ(b.scan_options.drop_invalid_points, a.scan_options.drop_invalid_points);
    EXPECT_EQ(b.camera.model, a.camera.model);
    EXPECT_EQ(b.camera.width, a.camera.width);
    EXPECT_EQ(b.camera.fx, a.camera.fx);
    EXPECT_EQ(b.camera.cy, a.camera.cy);
    EXPECT_EQ(b.camera.dist, a.camera.dist);
    EXPECT_LT((b.cam_from_lidar.matrix() - a.cam_from_lidar.matrix()).cwiseAbs().maxCoeff(), 1e-12);
    ASSERT_EQ(b.map_from_lidar.has_value(), a.map_from_lidar.has_value());
    if (a.map_from_lidar) {
      EXPECT_LT((b.map_from_lidar->matrix() - a.map_from_lidar->matrix()).cwiseAbs().maxCoeff(),
                1e-9);
    }
  }
}

const char kGoodFrame[] = R"({"id": "a", "image": "a.png", "scan": "a.bin",
  "camera": {"model": "pinhole", "width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 320, "cy": 240},
  "cam_from_lidar": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]})";

std::string FramesText(const std::string& frame3) {
  return std::string("{\"frames\": [") + kGoodFrame + "," + kGoodFrame + "," + kGoodFrame + "," +
         frame3 + "]}";
}

std::string Replace(std::string s, const std::string& from, const std::string& to) {
  const auto pos = s.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  return pos == std::string::npos ? s : s.replace(pos, from.size(), to);
}

TEST(FramesIo, MalformedFramesJson) {
  const std::string dir = TempDir("bad_json");
  const std::string path = dir + "/frames.json";
  auto expect = [&](const std::string& frame3, const std::vector<std::string>& parts) {
    WriteText(path, FramesText(frame3));
    std::vector<std::string> all = {"frames.json"};
    all.insert(all.end(), parts.begin(), parts.end());
    ExpectError([&] { ReadFramesJson(path); }, all);
  };
  WriteText(path, FramesText(kGoodFrame));
  EXPECT_EQ(ReadFramesJson(path).size(), 4u);
  EXPECT_EQ(ReadFramesJson(path)[3].image_path, (fs::path(dir) / "a.png").string());

  expect(Replace(kGoodFrame, R"("scan": "a.bin",)", ""), {"frames[3].scan", "missing"});
  expect(Replace(kGoodFrame, ",[0,0,0,1]]", "]"),
         {"frames[3].cam_from_lidar", "expected 4x4 matrix"});
  expect(Replace(kGoodFrame, "[0,0,0,1]]", "[0,0,1,1]]"), {"frames[3].cam_from_lidar", "last row"});
  expect(Replace(kGoodFrame, "[1,0,0,0]", "[1,0.2,0,0]"),
         {"frames[3].cam_from_lidar", "orthonormal"});
  expect(Replace(kGoodFrame, "[0,1,0,0]", "[0,null,0,0]"),
         {"frames[3].cam_from_lidar", "non-finite"});
  expect(Replace(kGoodFrame, "\"fx\": 500", "\"fx\": null"), {"frames[3].camera.fx", "non-finite"});
  expect(Replace(kGoodFrame, "\"width\": 640, ", ""), {"frames[3].camera.width", "missing"});
  expect(Replace(kGoodFrame, "pinhole", "kannala"), {"frames[3].camera.model"});

  WriteText(path, "{\"frames\": [1, 2");
  ExpectError([&] { ReadFramesJson(path); }, {path, "invalid JSON"});
  WriteText(path, "{\"frame\": []}");
  ExpectError([&] { ReadFramesJson(path); }, {path, "frames: missing"});
}

TEST(FramesIo, NanWrittenByNlohmannIsRejected) {
  // Tools that write NaN through nlohmann-json produce null; a NaN literal is invalid JSON.
  const std::string dir = TempDir("nan_json");
  const std::string path = dir + "/frames.json";
  std::vector<Frame> frames = {SampleFrame(dir, 0)};
  frames[0].camera.cx = std::numeric_limits<double>::quiet_NaN();
  WriteFramesJson(path, frames);
  ExpectError([&] { ReadFramesJson(path); }, {path, "frames[0].camera.cx", "non-finite"});
  WriteText(path, FramesText(Replace(kGoodFrame, "\"cx\": 320", "\"cx\": NaN")));
  ExpectError([&] { ReadFramesJson(path); }, {path, "invalid JSON"});
}

TEST(FramesIo, LoadFramesErrors) {
  const std::string dir = TempDir("empty_tree");
  ExpectError([&] { LoadFrames(dir); }, {dir, "no frames found"});
  ExpectError([&] { LoadFrames(dir + "/nothing_here"); }, {"nothing_here", "no such file"});
}

// ---------------------------------------------------------------- consistency checks

void WriteKittiScan(const std::string& path) {
  const float xyzi[] = {5, 0, 0, 0.5f, 6, 1, 0, 0.2f, 7, -1, 1, 0.1f};
  std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(xyzi), sizeof(xyzi));
}

std::string Stem(int i) {
  char stem[16];
  std::snprintf(stem, sizeof(stem), "%06d", i);
  return stem;
}

// A fresh KITTI object split `name`/training with frames 0..n-1: the kuixu3 calibration (made for
// 1242x375 images), a `width` x `height` image, a 3-point scan.
std::string WriteKittiSplit(const std::string& name, int n, int width = 1242, int height = 375) {
  const std::string dir = test::TempDir("frames_io", name, true) + "/training";
  for (const char* sub : {"calib", "image_2", "velodyne"}) fs::create_directories(dir + "/" + sub);
  for (int i = 0; i < n; ++i) {
    WriteText(dir + "/calib/" + Stem(i) + ".txt", kKittiCalib);
    cv::imwrite(dir + "/image_2/" + Stem(i) + ".png",
                cv::Mat(height, width, CV_8UC3, cv::Scalar(10, 20, 30)));
    WriteKittiScan(dir + "/velodyne/" + Stem(i) + ".bin");
  }
  return dir;
}

// LoadFrames with its warnings collected.
std::vector<Frame> LoadWithWarnings(const std::string& path, std::vector<std::string>* warnings) {
  return LoadFrames(path, [warnings](const std::string& w) { warnings->push_back(w); });
}

bool Contains(const std::string& s, const std::string& part) {
  return s.find(part) != std::string::npos;
}

TEST(FramesIoChecks, ImageScaledAgainstItsCalibrationIsAnError) {
  const std::string half = WriteKittiSplit("half_resolution", 1, 621, 187);
  ExpectError([&] { LoadFrames(half); },
              {half + "/image_2/000000.png", "621x187", "scaled against its calibration"});
  const std::string tiny = WriteKittiSplit("one_pixel", 1, 1, 1);
  ExpectError([&] { LoadFrames(tiny); }, {tiny + "/image_2/000000.png", "1x1", "outside"});
  const std::string full = WriteKittiSplit("full_resolution", 1);
  std::vector<std::string> warnings;
  EXPECT_EQ(LoadWithWarnings(full, &warnings).size(), 1u);
  EXPECT_TRUE(warnings.empty());
}

TEST(FramesIoChecks, DuplicateKeysAreAnError) {
  const std::string path = TempDir("duplicate") + "/calib.txt";
  const std::string p2 = std::string(kKittiCalib).substr(std::string(kKittiCalib).find("P2:"));
  WriteText(path, kKittiCalib + p2.substr(0, p2.find('\n') + 1));
  ExpectError([&] { ReadKittiObjectCalib(path); }, {path, "P2", "given twice", "lines 3 and 7"});
  ExpectError([&] { ReadKittiOdometryCalib(path); }, {path, "P2", "given twice"});
  const std::string json = TempDir("duplicate") + "/frames.json";
  WriteText(json, R"({"frames": [], "format": "camreloc_frames", "frames": []})");
  ExpectError([&] { ReadFramesJson(json); }, {json, "\"frames\"", "given twice"});
}

// A KITTI odometry sequence with scans 0..num_scans-1 and `num_poses` poses.
std::string WriteOdometry(const std::string& name, int num_scans, int num_poses) {
  const std::string dir = test::TempDir("frames_io", name, true);
  for (const char* sub : {"image_2", "velodyne"}) fs::create_directories(dir + "/" + sub);
  std::string calib = ReplaceLine(ReplaceLine(kKittiCalib, "R0_rect", ""), "Tr_velo_to_cam", "");
  WriteText(dir + "/calib.txt", calib + "Tr: 0 -1 0 0 0 0 -1 0 1 0 0 0\n");
  std::string poses;
  for (int k = 0; k < num_poses; ++k) poses += "1 0 0 " + std::to_string(k) + " 0 1 0 0 0 0 1 0\n";
  WriteText(dir + "/poses.txt", poses);
  for (int i = 0; i < num_scans; ++i) {
    cv::imwrite(dir + "/image_2/" + Stem(i) + ".png", cv::Mat(375, 1242, CV_8UC3));
    WriteKittiScan(dir + "/velodyne/" + Stem(i) + ".bin");
  }
  return dir;
}

// The sweep's motion comes from the neighbouring sweeps' poses; scans are compensated only when
// asked (EnableDeskew).
TEST(FramesIo, KittiOdometrySweepMotionFromPosesAndDeskewOnRequest) {
  // Poses move cam0 1 m along its x per sweep: the lidar (cam0 x = -lidar y) 1 m along -y.
  const std::string dir = WriteOdometry("sweep_motion", 3, 3);
  std::vector<Frame> frames = LoadFrames(dir);
  ASSERT_EQ(frames.size(), 3u);
  for (const Frame& f : frames) {
    ASSERT_TRUE(f.scan_options.sweep_motion.has_value()) << f.id;
    EXPECT_TRUE(f.scan_options.sweep_motion->translation.isApprox(Eigen::Vector3d(0, -1, 0)))
        << f.id << ": " << f.scan_options.sweep_motion->translation.transpose();
    EXPECT_LT(f.scan_options.sweep_motion->rotation.norm(), 1e-12);
    EXPECT_FALSE(f.scan_options.deskew);
  }
  const PointCloud raw = ReadScan(frames[1].scan_path, frames[1].scan_options);
  EXPECT_EQ(EnableDeskew(&frames), 3u);
  const PointCloud fixed = ReadScan(frames[1].scan_path, frames[1].scan_options);
  ASSERT_EQ(fixed.size(), raw.size());
  for (std::size_t i = 0; i < raw.size(); ++i) {
    const Eigen::Vector3f p = raw.points[i];
    const float s = -std::atan2(p.y(), p.x()) / (2.0f * static_cast<float>(M_PI));
    EXPECT_TRUE(fixed.points[i].isApprox(p + s * Eigen::Vector3f(0, -1, 0), 1e-5f)) << i;
  }
  EXPECT_NE(fixed.points[1], raw.points[1]);  // (6, 1, 0): 9.5 deg left, 0.026 sweeps early
  // Without poses nothing is known, and nothing changes.
  const std::string no_poses = WriteOdometry("no_poses", 2, 2);
  fs::remove(no_poses + "/poses.txt");
  std::vector<Frame> unposed = LoadFrames(no_poses);
  EXPECT_EQ(EnableDeskew(&unposed), 0u);
  EXPECT_FALSE(unposed[0].scan_options.deskew);
}

TEST(FramesIoChecks, FewerPosesThanScansIsAnError) {
  const std::string short_poses = WriteOdometry("short_poses", 3, 2);
  ExpectError([&] { LoadFrames(short_poses); },
              {short_poses + "/poses.txt", "2 poses", "000002.bin", "line 3"});
  const std::string enough = WriteOdometry("enough_poses", 3, 3);
  const auto frames = LoadFrames(enough);
  ASSERT_EQ(frames.size(), 3u);
  for (const Frame& f : frames) EXPECT_TRUE(f.map_from_lidar.has_value()) << f.id;
}

TEST(FramesIoChecks, IncompleteKittiFrameNamesTheFrameAndTheFile) {
  // Two frames, the second without its calibration: the layout is clear, frame 000001 lacks it.
  const std::string two = WriteKittiSplit("missing_calib", 2);
  fs::remove(two + "/calib/000001.txt");
  ExpectError([&] { LoadFrames(two); },
              {two + "/calib/000001.txt", "frame 000001", "no such file"});
  // The only frame without its calibration: no layout holds the folder; the nearest one says.
  const std::string one = WriteKittiSplit("missing_only_calib", 1);
  fs::remove(one + "/calib/000000.txt");
  ExpectError([&] { LoadFrames(one); },
              {"nearest layout", "KITTI object", one + "/calib/000000.txt", "frame 000000"});
  // A scan that is a directory.
  const std::string dir_scan = WriteKittiSplit("directory_scan", 2);
  fs::remove(dir_scan + "/velodyne/000001.bin");
  fs::create_directories(dir_scan + "/velodyne/000001.bin");
  ExpectError([&] { LoadFrames(dir_scan); }, {dir_scan + "/velodyne/000001.bin", "regular file"});
  // A flat folder whose frame lacks its calibration.
  const std::string flat = test::TempDir("frames_io", "flat_missing_calib", true);
  WriteKittiScan(flat + "/000003.bin");
  cv::imwrite(flat + "/000003.png", cv::Mat(375, 1242, CV_8UC3));
  ExpectError([&] { LoadFrames(flat); }, {"nearest layout", "frame 000003", "000003.txt"});
  // An odometry sequence with an image but no scan for frame 1.
  const std::string odometry = WriteOdometry("odometry_missing_scan", 2, 2);
  fs::remove(odometry + "/velodyne/000001.bin");
  ExpectError([&] { LoadFrames(odometry); },
              {odometry + "/velodyne/000001.bin", "frame 000001", "no such file"});
}

TEST(FramesIo, FramesWithIdsKeepsTheGivenOrderAndNamesAnUnknownId) {
  std::vector<Frame> frames(3);
  frames[0].id = "a";
  frames[1].id = "b";
  frames[2].id = "c";
  const std::vector<const Frame*> picked = FramesWithIds(frames, {"c", "a"}, "set");
  ASSERT_EQ(picked.size(), 2u);
  EXPECT_EQ(picked[0], &frames[2]);
  EXPECT_EQ(picked[1], &frames[0]);
  EXPECT_EQ(FramesWithIds(frames, {}, "set").size(), 3u);
  ExpectError(
      [&] {
        FramesWithIds(frames, {"a", "x"}, "set");
      },
      {"set: --frames: no frame with id 'x'"});
}

// Folders that resemble the other layouts, one part missing: the error names the layout and the
// part.
TEST(FramesIoChecks, NearestLayoutOfDgpSustechAndRellisFolders) {
  const std::string dgp = test::TempDir("frames_io", "dgp_without_calibration", true);
  test::WriteText(dgp + "/scene_0123.json", "{}");
  ExpectError([&] { LoadFrames(dgp); },
              {"nearest layout", "DGP scene folder " + dgp, "lacks its calibration/ folder"});
  const std::string dgp_scene = test::TempDir("frames_io", "dgp_without_scene", true);
  fs::create_directories(dgp_scene + "/calibration");
  test::WriteText(dgp_scene + "/calibration/abc.json", "{}");
  ExpectError([&] { LoadFrames(dgp_scene); }, {"DGP scene folder", "lacks its scene_*.json"});

  const std::string sustech = test::TempDir("frames_io", "sustech_without_lidar", true);
  fs::create_directories(sustech + "/calib/camera");
  fs::create_directories(sustech + "/camera/front");
  test::WriteText(sustech + "/calib/camera/front.json", "{}");
  ExpectError([&] { LoadFrames(sustech); },
              {"nearest layout", "SUSTechPOINTS scene " + sustech, "lacks its lidar/ folder"});
  const std::string sustech_calib = test::TempDir("frames_io", "sustech_without_calib", true);
  fs::create_directories(sustech_calib + "/lidar");
  fs::create_directories(sustech_calib + "/camera/front");
  ExpectError([&] { LoadFrames(sustech_calib); }, {"SUSTechPOINTS", "calib/camera/ folder"});

  const std::string rellis = test::TempDir("frames_io", "rellis_without_transforms", true);
  test::WriteText(rellis + "/camera_info.txt", "");
  ExpectError([&] { LoadFrames(rellis); },
              {"nearest layout", "RELLIS-3D folder " + rellis, "lacks transforms.yaml"});
  const std::string rellis_info = test::TempDir("frames_io", "rellis_without_info", true);
  test::WriteText(rellis_info + "/transforms.yaml", "");
  ExpectError([&] { LoadFrames(rellis_info); }, {"RELLIS-3D", "lacks camera_info.txt"});
  // A folder that resembles nothing names no layout.
  const std::string empty = test::TempDir("frames_io", "resembles_nothing", true);
  fs::create_directories(empty + "/lidar");
  try {
    LoadFrames(empty);
    ADD_FAILURE() << "an empty folder loaded";
  } catch (const std::exception& e) {
    EXPECT_EQ(std::string(e.what()).find("nearest layout"), std::string::npos) << e.what();
  }
}

TEST(FramesIoChecks, SurprisingImageFormatsAreAWarning) {
  const std::string dir = WriteKittiSplit("image_formats", 1);
  const std::string png = dir + "/image_2/000000.png";
  std::vector<uchar> jpeg;
  cv::imencode(".jpg", cv::Mat(375, 1242, CV_8UC3, cv::Scalar(1, 2, 3)), jpeg);
  std::ofstream(png, std::ios::binary)
      .write(reinterpret_cast<const char*>(jpeg.data()), jpeg.size());
  std::vector<std::string> warnings;
  auto frames = LoadWithWarnings(dir, &warnings);
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_EQ(frames[0].camera.width, 1242);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_TRUE(Contains(warnings[0], png) && Contains(warnings[0], "a JPEG file named .png"))
      << warnings[0];
  EXPECT_EQ(frames[0].warnings, warnings);

  cv::imwrite(png, cv::Mat(375, 1242, CV_16UC3, cv::Scalar(1000, 2000, 3000)));
  warnings.clear();
  frames = LoadWithWarnings(dir, &warnings);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_TRUE(Contains(warnings[0], png) && Contains(warnings[0], "16-bit PNG") &&
              Contains(warnings[0], "8 bits"))
      << warnings[0];

  cv::imwrite(png, cv::Mat(375, 1242, CV_8UC1, cv::Scalar(100)));  // grayscale: normal
  warnings.clear();
  frames = LoadWithWarnings(dir, &warnings);
  EXPECT_EQ(frames.size(), 1u);
  EXPECT_TRUE(warnings.empty());
  // The sink also becomes the scans' sink.
  EXPECT_TRUE(static_cast<bool>(frames[0].scan_options.warn));
}

// An OpenCalib folder: intrinsics of a 1920x1200 camera, the stated size, a width x height image.
std::string WriteOpenCalib(const std::string& name, int stated_w, int stated_h, int width,
                           int height) {
  const std::string dir = test::TempDir("frames_io", name, true);
  WriteText(dir + "/center_camera-intrinsic.json",
            "{\"center_camera-intrinsic\": {\"param\": {\"img_dist_w\": " +
                std::to_string(stated_w) + ", \"img_dist_h\": " + std::to_string(stated_h) +
                ", \"cam_K\": {\"data\": [[2000, 0, 950], [0, 2000, 600], [0, 0, 1]]}}}}");
  WriteText(dir + "/lidar-to-center_camera-extrinsic.json",
            "{\"lidar-to-center_camera-extrinsic\": {\"param\": {\"sensor_calib\": {\"data\": "
            "[[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]]}}}}");
  WriteText(dir + "/0.pcd",
            "VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
            "WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n5 0 0 10\n");
  cv::imwrite(dir + "/0.png", cv::Mat(height, width, CV_8UC3, cv::Scalar(1, 2, 3)));
  return dir;
}

TEST(FramesIoChecks, OpenCalibStatedImageSize) {
  std::vector<std::string> warnings;
  EXPECT_EQ(
      LoadWithWarnings(WriteOpenCalib("opencalib_same", 1920, 1200, 1920, 1200), &warnings).size(),
      1u);
  EXPECT_TRUE(warnings.empty());
  // As manual_calib: 1080 rows stated, 1200 in the PNG, intrinsics that fit the PNG.
  const std::string rows = WriteOpenCalib("opencalib_rows", 1920, 1080, 1920, 1200);
  const auto frames = LoadWithWarnings(rows, &warnings);
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_EQ(frames[0].camera.height, 1200);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_TRUE(Contains(warnings[0], rows + "/center_camera-intrinsic.json") &&
              Contains(warnings[0], "1920x1080") && Contains(warnings[0], "1920x1200"))
      << warnings[0];
  // The image at half the stated size (and of the intrinsics): an error.
  const std::string half = WriteOpenCalib("opencalib_half", 1920, 1200, 960, 600);
  ExpectError([&] { LoadFrames(half); }, {half + "/0.png", "scaled"});
  // A stated size that is a uniform scale of the image's, intrinsics fitting the image: an error.
  const std::string stated = WriteOpenCalib("opencalib_stated_double", 3840, 2400, 1920, 1200);
  ExpectError([&] { LoadFrames(stated); },
              {stated + "/center_camera-intrinsic.json", "param.img_dist_w/h", "scaled"});
}

TEST(FramesIoChecks, FramesJsonCameraSizeAgainstTheImage) {
  const std::string dir = test::TempDir("frames_io", "frames_json_size", true);
  Frame f = SampleFrame(dir, 0);
  fs::create_directories(dir + "/images");
  const std::string path = dir + "/frames.json";
  cv::imwrite(f.image_path, cv::Mat(480, 640, CV_8UC3));
  WriteFramesJson(path, {f});
  EXPECT_EQ(ReadFramesJson(path).size(), 1u);
  cv::imwrite(f.image_path, cv::Mat(240, 320, CV_8UC3));
  ExpectError([&] { ReadFramesJson(path); }, {f.image_path, "320x240", "scaled"});
  cv::imwrite(f.image_path, cv::Mat(500, 640, CV_8UC3));
  ExpectError([&] { ReadFramesJson(path); },
              {path, "frames[0].camera.width/height", "640x480", f.image_path, "640x500"});
}

TEST(FramesIoReal, ManualCalibLoadsWithAWarningAboutItsStatedSize) {
  if (!fs::exists(kReal)) GTEST_SKIP() << "no shared data at " << kReal;
  std::vector<std::string> warnings;
  const auto frames = LoadWithWarnings(kReal + "/opencalib/manual_calib", &warnings);
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_EQ(frames[0].camera.height, 1200);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_TRUE(Contains(warnings[0], "center_camera-intrinsic.json") &&
              Contains(warnings[0], "1920x1080"))
      << warnings[0];
}

// ---------------------------------------------------------------- real data

const std::vector<Frame>& RealFrames() {
  static const std::vector<Frame> frames = LoadFrames(kReal);
  return frames;
}

std::string DataSet(const Frame& f) { return f.id.substr(0, f.id.find('/')); }

const Frame* FindFrame(const std::string& id) {
  for (const auto& f : RealFrames()) {
    if (f.id == id) return &f;
  }
  return nullptr;
}

#define SKIP_WITHOUT_REAL_DATA() \
  if (!fs::exists(kReal)) GTEST_SKIP() << "no shared data at " << kReal

TEST(FramesIoReal, EveryDataSetLoadsWithExpectedFrames) {
  SKIP_WITHOUT_REAL_DATA();
  const std::map<std::string, int> expected = {
      {"dgp_test_scene", 27},                  // 3 samples x (3 + 6) cameras
      {"kitti_frame_balcilar_densedepth", 2},  // image_2 + image_3
      {"kitti_object_000114_darylclimb", 1},
      {"kitti_object_kuixu3", 3},
      {"kitti_object_mmdet3d_000008", 1},
      {"kitti_object_pointpillars", 2},
      {"kitti_object_testing000007", 1},
      {"kitti_object_zydczqcnydx", 2},
      {"kitti_odometry_minikitti", 18},  // 9 sequences x frames 000000, 000009
      {"opencalib", 2},
      {"rellis3d_example_000104", 1},
      {"rslidar_smoke", 2},          // test.json and test2.json calibrations
      {"sustechpoints_example", 9},  // 3 scans x front/left/right
  };
  std::map<std::string, int> counts;
  for (const auto& f : RealFrames()) ++counts[DataSet(f)];
  EXPECT_EQ(counts, expected);
  for (const auto& [set, n] : counts) std::cout << "  " << set << ": " << n << " frames\n";
  for (const auto& f : RealFrames()) {
    SCOPED_TRACE(f.id);
    EXPECT_NO_THROW(f.camera.Check());
    EXPECT_TRUE(fs::is_regular_file(f.image_path));
    EXPECT_TRUE(fs::is_regular_file(f.scan_path));
    const std::string set = DataSet(f);
    const bool posed = set == "dgp_test_scene" || set == "kitti_odometry_minikitti";
    EXPECT_EQ(f.map_from_lidar.has_value(), posed);
  }
}

TEST(FramesIoReal, ImageSizesAndIds) {
  SKIP_WITHOUT_REAL_DATA();
  struct Expect {
    const char* id;
    int width, height;
    CameraModel model;
  };
  const Expect expects[] = {
      {"opencalib/manual_calib/0", 1920, 1200, CameraModel::kRadTan},  // JSON says 1080
      {"opencalib/auto_calib/calib", 1920, 1200, CameraModel::kRadTan},
      {"dgp_test_scene/test_scene/scene_02/CAMERA_09/2", 1936, 1216, CameraModel::kPinhole},
      {"sustechpoints_example/front/000970", 2048, 1536, CameraModel::kPinhole},
      {"rellis3d_example_000104/000104", 1920, 1200, CameraModel::kPinhole},
      {"rslidar_smoke/test", 1280, 720, CameraModel::kRadTan},
      {"kitti_odometry_minikitti/sequences/01/000009", 1241, 376, CameraModel::kPinhole},
      {"kitti_odometry_minikitti/sequences/05/000000", 1226, 370, CameraModel::kPinhole},
      {"kitti_object_kuixu3/training/000000", 1224, 370, CameraModel::kPinhole},
      {"kitti_frame_balcilar_densedepth/data/image_3/0000000001", 1242, 375, CameraModel::kPinhole},
      {"kitti_object_testing000007/000007", 1242, 375, CameraModel::kPinhole},
  };
  for (const Expect& e : expects) {
    const Frame* f = FindFrame(e.id);
    ASSERT_NE(f, nullptr) << e.id;
    EXPECT_EQ(f->camera.width, e.width) << e.id;
    EXPECT_EQ(f->camera.height, e.height) << e.id;
    EXPECT_EQ(f->camera.model, e.model) << e.id;
  }
  EXPECT_EQ(FindFrame("opencalib/manual_calib/0")->camera.dist.size(), 4u);
  EXPECT_EQ(FindFrame("opencalib/auto_calib/calib")->camera.dist.size(), 5u);
  EXPECT_EQ(FindFrame("opencalib/auto_calib/calib")->scan_options.intensity_scale, 255.0f);
}

TEST(FramesIoReal, PosesMatchSourceDescription) {
  SKIP_WITHOUT_REAL_DATA();
  // seq 05 moves 5.1 m between frames 0 and 9; frame 0's lidar frame is the map frame (z up).
  const Frame* f0 = FindFrame("kitti_odometry_minikitti/sequences/05/000000");
  const Frame* f9 = FindFrame("kitti_odometry_minikitti/sequences/05/000009");
  ASSERT_TRUE(f0 && f9);
  EXPECT_TRUE(f0->map_from_lidar->isApprox(Eigen::Isometry3d::Identity(), 1e-6));
  // The car drives on the ground: the motion stays (nearly) in the map's x/y plane.
  const Eigen::Vector3d motion =
      f9->map_from_lidar->translation() - f0->map_from_lidar->translation();
  EXPECT_LT(std::abs(motion.z()), 0.1 * motion.norm());
  const double moved =
      (f9->map_from_lidar->translation() - f0->map_from_lidar->translation()).norm();
  EXPECT_NEAR(moved, 5.1, 0.2);
  // DGP scene_02 moves ~1.27 m per sample, scene_01 is static.
  const Frame* a = FindFrame("dgp_test_scene/test_scene/scene_02/CAMERA_01/0");
  const Frame* b = FindFrame("dgp_test_scene/test_scene/scene_02/CAMERA_01/1");
  const Frame* c = FindFrame("dgp_test_scene/test_scene/scene_01/CAMERA_01/2");
  const Frame* d = FindFrame("dgp_test_scene/test_scene/scene_01/CAMERA_01/0");
  ASSERT_TRUE(a && b && c && d);
  EXPECT_NEAR((b->map_from_lidar->translation() - a->map_from_lidar->translation()).norm(), 1.27,
              0.05);
  EXPECT_LT((c->map_from_lidar->translation() - d->map_from_lidar->translation()).norm(), 0.01);
}

TEST(FramesIoReal, EveryScanLoadsWithPlausibleSize) {
  SKIP_WITHOUT_REAL_DATA();
  std::map<std::string, std::size_t> loaded;
  for (const auto& f : RealFrames()) {
    if (loaded.count(f.scan_path)) continue;
    SCOPED_TRACE(f.id);
    const PointCloud cloud = ReadScan(f.scan_path, f.scan_options);
    loaded[f.scan_path] = cloud.size();
    EXPECT_GE(cloud.size(), 15000u);  // FOV-cropped KITTI: 17k; full scans 40k-160k
    EXPECT_LE(cloud.size(), 170000u);
    EXPECT_NO_THROW(cloud.Check());
  }
  EXPECT_GE(loaded.size(), 40u);
}

// ---------------------------------------------------------------- alignment checks

struct Box2d {
  double x1, y1, x2, y2;
};
struct LabelBox {
  std::string type;
  Box2d box;
  double h, w, l, x, y, z, ry;
};

// Ground-truth KITTI label_2 lines (15 columns; detector outputs with a score are skipped).
std::vector<LabelBox> ReadLabels(const std::string& path) {
  std::ifstream in(path);
  std::vector<LabelBox> out;
  for (std::string line; std::getline(in, line);) {
    std::istringstream ss(line);
    std::vector<std::string> tok;
    for (std::string t; ss >> t;) tok.push_back(t);
    if (tok.size() != 15 || tok[0] == "DontCare") continue;
    auto v = [&](int i) { return std::stod(tok[i]); };
    out.push_back(
        {tok[0], {v(4), v(5), v(6), v(7)}, v(8), v(9), v(10), v(11), v(12), v(13), v(14)});
  }
  return out;
}

// Label and calib files of a KITTI object frame (camera 2 only), or empty strings.
std::pair<std::string, std::string> LabelAndCalib(const Frame& f) {
  const fs::path scan(f.scan_path);
  const std::string stem = scan.stem().string();
  if (f.id.find("image_3/") != std::string::npos) return {};
  if (scan.parent_path().filename() == "velodyne") {
    const fs::path root = scan.parent_path().parent_path();
    return {(root / "label_2" / (stem + ".txt")).string(),
            (root / "calib" / (stem + ".txt")).string()};
  }
  const fs::path dir = scan.parent_path();
  for (const char* suffix : {"_gt.txt", "_label.txt"}) {
    if (fs::exists(dir / (stem + suffix))) {
      const std::string calib = fs::exists(dir / (stem + "_calib.txt"))
                                    ? (dir / (stem + "_calib.txt")).string()
                                    : (dir / (stem + ".txt")).string();
      return {(dir / (stem + suffix)).string(), calib};
    }
  }
  return {};
}

// Points (lidar frame) inside the 3D box: location = bottom centre in the rectified frame,
// object frame x along l, y down (height -h..0), z along w, rotated by ry about y.
bool InBox(const Eigen::Vector3d& p_rect, const LabelBox& b) {
  const double c = std::cos(b.ry), s = std::sin(b.ry);
  const Eigen::Vector3d d = p_rect - Eigen::Vector3d(b.x, b.y, b.z);
  const double ox = c * d.x() - s * d.z();  // R_y(ry)^T d
  const double oz = s * d.x() + c * d.z();
  return std::abs(ox) <= b.l / 2 && d.y() <= 0.0 && d.y() >= -b.h && std::abs(oz) <= b.w / 2;
}

TEST(FramesIoReal, KittiLabelledBoxesProjectIntoTheir2dBoxes) {
  SKIP_WITHOUT_REAL_DATA();
  constexpr double kTolerancePx = 5.0;
  int boxes_checked = 0, frames_checked = 0;
  double worst = 1.0;
  for (const auto& f : RealFrames()) {
    if (DataSet(f).rfind("kitti_object", 0) != 0 && DataSet(f).rfind("kitti_frame", 0) != 0)
      continue;
    const auto [label_path, calib_path] = LabelAndCalib(f);
    if (label_path.empty() || !fs::exists(label_path)) continue;
    SCOPED_TRACE(f.id);
    ++frames_checked;
    Eigen::Isometry3d cam_from_rect0;
    CameraFromProjection(ReadKittiObjectCalib(calib_path).P[2], &cam_from_rect0);
    const Eigen::Isometry3d rect0_from_lidar = cam_from_rect0.inverse() * f.cam_from_lidar;
    const PointCloud cloud = ReadScan(f.scan_path, f.scan_options);
    for (const LabelBox& b : ReadLabels(label_path)) {
      int inside = 0, total = 0;
      for (const auto& pf : cloud.points) {
        const Eigen::Vector3d p = pf.cast<double>();
        if (!InBox(rect0_from_lidar * p, b)) continue;
        Eigen::Vector2d uv;
        if (!f.camera.Project(f.cam_from_lidar * p, &uv) || !f.camera.InImage(uv)) continue;
        ++total;
        inside += uv.x() >= b.box.x1 - kTolerancePx && uv.x() <= b.box.x2 + kTolerancePx &&
                  uv.y() >= b.box.y1 - kTolerancePx && uv.y() <= b.box.y2 + kTolerancePx;
      }
      if (total < 30) continue;
      ++boxes_checked;
      const double fraction = double(inside) / total;
      worst = std::min(worst, fraction);
      EXPECT_GE(fraction, 0.9) << b.type << " box with " << total << " points";
    }
  }
  std::cout << "  KITTI label alignment: " << frames_checked << " frames, " << boxes_checked
            << " boxes >= 30 points, worst in-2D-box fraction " << worst << "\n";
  EXPECT_GE(frames_checked, 5);
  EXPECT_GE(boxes_checked, 10);
}

// Mean blurred image gradient magnitude at projected LiDAR depth discontinuities: points at
// least 0.5 m + 5 % nearer than a horizontal neighbour in the LiDAR's spherical range image
// (foreground edges, as in Levinson & Thrun 2013; independent of scan order and calibration).
struct EdgeScore {
  double score = 0.0;
  int num_edges = 0;
  double in_image_fraction = 0.0;
};

std::vector<std::size_t> DepthEdges(const PointCloud& cloud) {
  constexpr double kAzimuthDeg = 0.2, kElevationDeg = 0.4;
  constexpr int kCols = int(360 / kAzimuthDeg), kRows = int(180 / kElevationDeg);
  std::vector<int> nearest(kCols * kRows, -1);
  std::vector<float> range(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const Eigen::Vector3f& p = cloud.points[i];
    range[i] = p.norm();
    const double az = std::atan2(p.y(), p.x()) * 180.0 / M_PI + 180.0;
    const double el = std::asin(std::clamp(p.z() / range[i], -1.0f, 1.0f)) * 180.0 / M_PI + 90.0;
    const int c = std::min(kCols - 1, int(az / kAzimuthDeg)),
              r = std::min(kRows - 1, int(el / kElevationDeg));
    int& n = nearest[r * kCols + c];
    if (n < 0 || range[i] < range[n]) n = int(i);
  }
  std::vector<std::size_t> edges;
  for (int r = 2; r < kRows - 2; ++r) {
    for (int c = 0; c < kCols; ++c) {
      const int n = nearest[r * kCols + c];
      if (n < 0) continue;
      float far = 0.0f;
      for (int dc = -3; dc <= 3;
           ++dc) {  // same elevation row: ring gaps on the ground are no edges
        const int m = nearest[r * kCols + (c + dc + kCols) % kCols];
        if (m >= 0) far = std::max(far, range[m]);
      }
      if (far - range[n] > 0.5f + 0.05f * range[n]) edges.push_back(std::size_t(n));
    }
  }
  return edges;
}

// Pixel of a lidar point, restricted to the undistorted image (+20 %): radial polynomials fold
// points far outside the field of view back into the image.
bool ProjectInImage(const Camera& cam, const Eigen::Vector3d& p, Eigen::Vector2d* uv) {
  if (p.z() < 1.0) return false;
  const double un = cam.fx * p.x() / p.z() + cam.cx, vn = cam.fy * p.y() / p.z() + cam.cy;
  if (un < -0.2 * cam.width || un > 1.2 * cam.width || vn < -0.2 * cam.height ||
      vn > 1.2 * cam.height) {
    return false;
  }
  return cam.Project(p, uv) && cam.InImage(*uv);
}

EdgeScore ScoreEdges(const Camera& camera, const PointCloud& cloud,
                     const std::vector<std::size_t>& edges, const cv::Mat& gradient,
                     const Eigen::Isometry3d& cam_from_lidar) {
  EdgeScore result;
  Eigen::Vector2d uv;
  int in_image = 0;
  for (const auto& p : cloud.points)
    in_image += ProjectInImage(camera, cam_from_lidar * p.cast<double>(), &uv);
  result.in_image_fraction = double(in_image) / cloud.size();
  double sum = 0.0;
  for (std::size_t i : edges) {
    if (!ProjectInImage(camera, cam_from_lidar * cloud.points[i].cast<double>(), &uv)) continue;
    sum += gradient.at<float>(int(std::lround(uv.y())), int(std::lround(uv.x())));
    ++result.num_edges;
  }
  result.score = result.num_edges > 0 ? sum / result.num_edges : 0.0;
  return result;
}

// Gradient magnitude of the image resized to `camera` (the frame's camera, scaled).
cv::Mat GradientMagnitude(const std::string& image_path, const Camera& camera) {
  cv::Mat gray = cv::imread(image_path, cv::IMREAD_GRAYSCALE), gx, gy, mag;
  cv::resize(gray, gray, cv::Size(camera.width, camera.height), 0, 0, cv::INTER_AREA);
  gray.convertTo(gray, CV_32F);
  cv::GaussianBlur(gray, gray, cv::Size(0, 0), 2.0);
  cv::Sobel(gray, gx, CV_32F, 1, 0);
  cv::Sobel(gray, gy, CV_32F, 0, 1);
  cv::magnitude(gx, gy, mag);
  cv::GaussianBlur(mag, mag, cv::Size(0, 0), 2.0);
  return mag;
}

// Camera rotated by yaw_deg about its own y axis (image-horizontal misalignment).
Eigen::Isometry3d Yawed(const Eigen::Isometry3d& cam_from_lidar, double yaw_deg) {
  return Eigen::Isometry3d(Eigen::AngleAxisd(yaw_deg * M_PI / 180.0, Eigen::Vector3d::UnitY())) *
         cam_from_lidar;
}

// What a correct calibration gives per data set: the fraction of scan points that project into
// the image (a wrong direction or frame puts it far outside) and whether the edge score is known
// to prefer the true calibration over a 2-degree yaw error (it is not discriminative for the
// sparse DGP scans, the SUSTech 2048 px views and the rslidar smoke calibration: printed only).
struct SetExpectation {
  double min_in_image, max_in_image;
  bool edges_discriminate;
};

const std::map<std::string, SetExpectation>& SetExpectations() {
  static const std::map<std::string, SetExpectation> e = {
      {"dgp_test_scene", {0.08, 0.32, false}},
      {"kitti_frame_balcilar_densedepth", {0.13, 0.20, true}},
      {"kitti_object_000114_darylclimb", {0.13, 0.20, true}},
      {"kitti_object_kuixu3", {0.13, 0.20, true}},
      {"kitti_object_mmdet3d_000008", {0.95, 1.0, true}},  // FOV-cropped scans
      {"kitti_object_pointpillars", {0.95, 1.0, true}},
      {"kitti_object_testing000007", {0.13, 0.20, true}},
      {"kitti_object_zydczqcnydx", {0.13, 0.20, true}},
      {"kitti_odometry_minikitti", {0.12, 0.19, true}},
      {"opencalib", {0.10, 0.15, true}},
      {"rellis3d_example_000104", {0.07, 0.12, true}},
      {"rslidar_smoke", {0.17, 0.25, false}},
      {"sustechpoints_example", {0.18, 0.26, false}},
  };
  return e;
}

TEST(FramesIoReal, ProjectionFractionAndEdgeAlignment) {
  SKIP_WITHOUT_REAL_DATA();
  struct SetStats {
    int frames = 0, wins = 0;
    double min_in = 1.0, max_in = 0.0, ratio_sum = 0.0;
  };
  std::map<std::string, SetStats> stats;
  for (const auto& f : RealFrames()) {
    const std::string set = DataSet(f);
    // One sample per DGP camera and one KITTI odometry frame per sequence keep this fast.
    if (set == "dgp_test_scene" && f.id.back() != '1') continue;
    if (set == "kitti_odometry_minikitti" && f.id.find("000009") != std::string::npos) continue;
    SCOPED_TRACE(f.id);
    const SetExpectation& expect = SetExpectations().at(set);
    const PointCloud cloud = ReadScan(f.scan_path, f.scan_options);
    const Camera camera = f.camera.Scaled(std::min(1.0, 1000.0 / f.camera.width));
    const cv::Mat gradient = GradientMagnitude(f.image_path, camera);
    const std::vector<std::size_t> edges = DepthEdges(cloud);
    const EdgeScore truth = ScoreEdges(camera, cloud, edges, gradient, f.cam_from_lidar);
    const EdgeScore left = ScoreEdges(camera, cloud, edges, gradient, Yawed(f.cam_from_lidar, 2.0));
    const EdgeScore right =
        ScoreEdges(camera, cloud, edges, gradient, Yawed(f.cam_from_lidar, -2.0));
    SetStats& s = stats[set];
    ++s.frames;
    s.wins += truth.score > std::max(left.score, right.score);
    s.ratio_sum += truth.score / std::max(left.score, right.score);
    s.min_in = std::min(s.min_in, truth.in_image_fraction);
    s.max_in = std::max(s.max_in, truth.in_image_fraction);
    EXPECT_GE(truth.num_edges, 100);
    EXPECT_GE(truth.in_image_fraction, expect.min_in_image);
    EXPECT_LE(truth.in_image_fraction, expect.max_in_image);
    if (set == "rellis3d_example_000104") {
      // transforms.yaml gives lidar_from_cam: forgetting the inversion must fail the range check.
      const double wrong =
          ScoreEdges(camera, cloud, edges, gradient, f.cam_from_lidar.inverse()).in_image_fraction;
      EXPECT_TRUE(wrong < expect.min_in_image || wrong > expect.max_in_image) << wrong;
    }
  }
  for (const auto& [set, s] : stats) {
    std::cout << "  " << set << ": edge score beats +-2 deg yaw in " << s.wins << "/" << s.frames
              << " frames, mean ratio " << s.ratio_sum / s.frames << ", in-image fraction "
              << s.min_in << ".." << s.max_in << "\n";
    if (SetExpectations().at(set).edges_discriminate) {
      EXPECT_GE(s.wins, s.frames - 1) << set;
    }
  }
  EXPECT_EQ(stats.size(), SetExpectations().size());
}

// rslidar_smoke/points.json: the author's 13 manual LiDAR point <-> pixel correspondences for
// test.json (SOURCE.txt: median reprojection ~4 px, max ~26 px).
TEST(FramesIoReal, RslidarManualCorrespondencesReproject) {
  SKIP_WITHOUT_REAL_DATA();
  const Frame* f = FindFrame("rslidar_smoke/test");
  ASSERT_NE(f, nullptr);
  std::ifstream in(kReal + "/rslidar_smoke/points.json");
  std::stringstream text;
  text << in.rdbuf();
  // Parse the two arrays of number pairs/triples without a JSON dependency in the test.
  std::string s = text.str();
  for (char& c : s) {
    if (!std::isdigit(static_cast<unsigned char>(c)) && c != '.' && c != '-') c = ' ';
  }
  std::istringstream numbers(s);
  std::vector<double> v;
  for (double x; numbers >> x;) v.push_back(x);
  ASSERT_EQ(v.size(), 13u * 5u);
  auto median_error = [&](const Eigen::Isometry3d& cam_from_lidar) {
    std::vector<double> errors;
    for (int i = 0; i < 13; ++i) {
      const Eigen::Vector3d p(v[3 * i], v[3 * i + 1], v[3 * i + 2]);
      const Eigen::Vector2d pixel(v[39 + 2 * i], v[39 + 2 * i + 1]);
      Eigen::Vector2d uv;
      errors.push_back(f->camera.Project(cam_from_lidar * p, &uv) ? (uv - pixel).norm() : 1e9);
    }
    std::nth_element(errors.begin(), errors.begin() + 6, errors.end());
    return errors[6];
  };
  const double error = median_error(f->cam_from_lidar);
  std::cout << "  rslidar manual correspondences: median reprojection error " << error << " px\n";
  EXPECT_LT(error, 8.0);
  EXPECT_GT(median_error(f->cam_from_lidar.inverse()), 100.0);  // the un-inverted file transform
}

}  // namespace
}  // namespace camreloc
