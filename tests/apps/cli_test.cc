// End-to-end checks of the camreloc CLI: exit codes, one clear error naming the file, outputs.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>
#include <set>
#include <sstream>

#include "localize/calib/calibration_io.h"
#include "localize/eval/pose_perturbation.h"
#include "localize/localizer.h"
#include "map/camera_pose_ypr.h"
#include "map/io/frames_io.h"
#include "map/io/scan_io.h"
#include "map/render/frame_view.h"
#include "map/rigid_transform.h"
#include "map/store/georeference.h"
#include "test_support.h"

namespace camreloc {
namespace {

namespace fs = std::filesystem;

struct RunResult {
  int exit_code = -1;
  std::string output;  // stdout and stderr
};

// Runs `camreloc <args>` (with quiet_first: `camreloc --quiet <args>`).
// A shell command's output (stdout and stderr) and exit code.
RunResult RunCommand(const std::string& cmd) {
  RunResult r;
  FILE* pipe = popen(cmd.c_str(), "r");
  if (!pipe) return r;
  std::array<char, 4096> buf;
  while (fgets(buf.data(), buf.size(), pipe)) r.output += buf.data();
  const int status = pclose(pipe);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

RunResult RunCli(const std::string& args, bool quiet_first = true) {
  return RunCommand(std::string(CAMRELOC_CLI) + (quiet_first ? " --quiet " : " ") + args + " 2>&1");
}

std::string TempDir(const std::string& name) { return test::TempDir("cli", name, /*fresh=*/true); }

// A tiny posed dataset: two scans of a textured wall 10 m ahead, one camera per scan.
std::string WriteTinyDataset(const std::string& dir, int image_width) {
  const Camera cam = Camera::Pinhole(160, 120, 100.0, 100.0, 79.5, 59.5);
  PointCloud wall;
  for (int i = 0; i < 200; ++i) {
    for (int j = 0; j < 120; ++j) {
      // lidar frame: x forward, y left, z up; a 20 m x 12 m wall at x = 10 (offsets keep points
      // off voxel boundaries).
      wall.Add({10.012f, -10.0f + 0.1f * i + 0.013f, -6.0f + 0.1f * j + 0.017f},
               ((i / 10 + j / 10) % 2) ? 0.8f : 0.2f);
    }
  }
  Eigen::Isometry3d cam_from_lidar = Eigen::Isometry3d::Identity();
  cam_from_lidar.linear() << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  std::vector<Frame> frames;
  for (int k = 0; k < 2; ++k) {
    Frame f;
    f.id = "f" + std::to_string(k);
    f.image_path = dir + "/image" + std::to_string(k) + ".png";
    f.scan_options.format = ScanFormat::kPcd;
    f.scan_path = dir + "/scan" + std::to_string(k) + ".pcd";
    Eigen::Isometry3d map_from_lidar = Eigen::Isometry3d::Identity();
    map_from_lidar.translation() = Eigen::Vector3d(0.5 * k, 0, 0);
    f.map_from_lidar = map_from_lidar;
    f.camera = cam;
    f.cam_from_lidar = cam_from_lidar;
    WritePcdBinary(f.scan_path, Transformed(wall, map_from_lidar.inverse()));
    cv::imwrite(f.image_path, cv::Mat(cam.height, image_width, CV_8UC3, cv::Scalar(90, 90, 90)));
    frames.push_back(f);
  }
  const std::string path = dir + "/frames.json";
  WriteFramesJson(path, frames);
  return path;
}

TEST(Cli, HelpAndUsageErrors) {
  EXPECT_EQ(RunCli("--help").exit_code, 0);
  EXPECT_EQ(RunCli("render --help").exit_code, 0);
  const RunResult none = RunCli("");
  EXPECT_NE(none.exit_code, 0);
  const RunResult missing = RunCli("map build --out x");
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_NE(missing.output.find("--dataset"), std::string::npos) << missing.output;
}

TEST(Cli, MissingInputsNameTheFile) {
  const RunResult r = RunCli("render --dataset /nonexistent/frames.json --out /tmp/x");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("/nonexistent/frames.json"), std::string::npos) << r.output;
  const RunResult m = RunCli("map info --map /nonexistent/map");
  EXPECT_EQ(m.exit_code, 1);
  EXPECT_NE(m.output.find("/nonexistent/map"), std::string::npos) << m.output;
}

TEST(Cli, BuildInfoRenderRoundTrip) {
  const std::string dir = TempDir("roundtrip");
  const std::string frames = WriteTinyDataset(dir, 160);
  const RunResult build =
      RunCli("map build --dataset " + frames + " --out " + dir + "/map --voxel 0.05");
  ASSERT_EQ(build.exit_code, 0) << build.output;
  const nlohmann::json stats = nlohmann::json::parse(build.output);
  EXPECT_EQ(stats["scans"], 2);
  EXPECT_EQ(stats["points_in"], 48000);
  // Both scans see the same wall points: the voxel merge keeps one per occupied 5 cm cell.
  EXPECT_EQ(stats["points_out"], 24000);

  const RunResult info = RunCli("map info --map " + dir + "/map");
  ASSERT_EQ(info.exit_code, 0) << info.output;
  const nlohmann::json j = nlohmann::json::parse(info.output);
  EXPECT_EQ(j["points"], stats["points_out"]);
  EXPECT_NEAR(j["bounds_min_m"][0].get<double>(), 10.0, 0.06);

  const RunResult render = RunCli("render --dataset " + frames + " --frame f1 --map " + dir +
                                  "/map --out " + dir + "/view");
  ASSERT_EQ(render.exit_code, 0) << render.output;
  const cv::Mat intensity = cv::imread(dir + "/view/intensity.png", cv::IMREAD_UNCHANGED);
  ASSERT_EQ(intensity.size(), cv::Size(160, 120));
  EXPECT_TRUE(fs::exists(dir + "/view/depth.png"));
  EXPECT_TRUE(fs::exists(dir + "/view/overlay.png"));
  // The wall fills the whole view of the 100 px focal camera 9.5 m away.
  EXPECT_GT(nlohmann::json::parse(render.output)["measured_pixel_fraction"].get<double>(), 0.9);
}

TEST(Cli, RefinePosesWritesAFramesFileToBuildWith) {
  const std::string dir = TempDir("refine_poses");
  const std::string frames = WriteTinyDataset(dir, 160);
  const std::string out = dir + "/refined/frames.json";
  const RunResult r = RunCli("map refine-poses --dataset " + frames + " --out " + out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const nlohmann::json j = nlohmann::json::parse(r.output);
  EXPECT_EQ(j["scans"], 2);
  ASSERT_EQ(j["steps"].size(), 2u);
  EXPECT_EQ(j["steps"][0]["frame"], "f0");
  EXPECT_EQ(j["steps"][0]["registered"], false);
  EXPECT_TRUE(j["steps"][1].contains("change_m"));
  const std::vector<Frame> given = ReadFramesJson(frames);
  const std::vector<Frame> refined = ReadFramesJson(out);
  ASSERT_EQ(refined.size(), given.size());
  for (std::size_t k = 0; k < refined.size(); ++k) {
    EXPECT_EQ(refined[k].id, given[k].id);
    ASSERT_TRUE(refined[k].map_from_lidar.has_value());
    EXPECT_TRUE(refined[k].cam_from_lidar.isApprox(given[k].cam_from_lidar));
  }
  // The first scan anchors the sequence; the second stays within the change limit of its given
  // pose (0.5 m apart in the data).
  EXPECT_TRUE(refined[0].map_from_lidar->isApprox(*given[0].map_from_lidar));
  EXPECT_LE(
      (refined[1].map_from_lidar->translation() - given[1].map_from_lidar->translation()).norm(),
      0.5 + 1e-9);
  // The refined file builds a map.
  EXPECT_EQ(RunCli("map build --dataset " + out + " --out " + dir + "/map").exit_code, 0);

  // Scans without poses: an error naming the frame, nothing written.
  std::vector<Frame> unposed = given;
  for (Frame& f : unposed) f.map_from_lidar.reset();
  WriteFramesJson(dir + "/unposed.json", unposed);
  const RunResult bad = RunCli("map refine-poses --dataset " + dir + "/unposed.json --out " + dir +
                               "/bad/frames.json");
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.output.find("frame 'f0'"), std::string::npos) << bad.output;
  EXPECT_FALSE(fs::exists(dir + "/bad"));
}

TEST(Cli, WrongImageSizeIsAnError) {
  const std::string dir = TempDir("wrongsize");
  const std::string frames = WriteTinyDataset(dir, 200);
  const RunResult r = RunCli("render --dataset " + frames + " --out " + dir + "/view");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("image0.png"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir + "/view/intensity.png"));
}

TEST(Cli, ScaledImageIsAnErrorWithNoOutput) {
  const std::string dir = TempDir("scaled_image");
  const std::string frames = WriteTinyDataset(dir, 160);
  cv::imwrite(dir + "/image0.png", cv::Mat(60, 80, CV_8UC3, cv::Scalar(90, 90, 90)));
  const RunResult r = RunCli("render --dataset " + frames + " --frame f0 --out " + dir + "/view");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find(dir + "/image0.png"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("scaled against its calibration"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir + "/view"));
}

// Accepted but damaged input: one line on stderr per warning, and the same in the JSON output.
TEST(Cli, WarningsGoToStderrAndTheJsonOutput) {
  const std::string dir = TempDir("warnings");
  const std::string frames = WriteTinyDataset(dir, 160);
  std::vector<uchar> jpeg;
  cv::imencode(".jpg", cv::Mat(120, 160, CV_8UC3, cv::Scalar(90, 90, 90)), jpeg);
  std::ofstream(dir + "/image1.png", std::ios::binary)
      .write(reinterpret_cast<const char*>(jpeg.data()), jpeg.size());
  PointCloud scan = ReadScan(dir + "/scan1.pcd");
  scan.Add({std::numeric_limits<float>::quiet_NaN(), 0.0f, 0.0f}, 0.5f);
  scan.Add({1e30f, 0.0f, 0.0f}, 0.5f);
  WritePcdBinary(dir + "/scan1.pcd", scan);
  const RunResult r = RunCli("render --dataset " + frames + " --frame f1 --out " + dir + "/view");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string image_warning =
      "camreloc: warning: " + dir + "/image1.png: a JPEG file named .png";
  const std::string scan_warning =
      "camreloc: warning: " + dir + "/scan1.pcd: dropped 2 of 24002 points";
  EXPECT_NE(r.output.find(image_warning), std::string::npos) << r.output;
  EXPECT_NE(r.output.find(scan_warning), std::string::npos) << r.output;
  const nlohmann::json j = nlohmann::json::parse(r.output.substr(r.output.find("\n{") + 1));
  ASSERT_EQ(j["warnings"].size(), 2u) << j.dump();
  EXPECT_EQ(j["warnings"][0].get<std::string>().find(dir + "/image1.png"), 0u);
  EXPECT_EQ(j["warnings"][1].get<std::string>().find(dir + "/scan1.pcd"), 0u);
  // pairs (training data) reads the same frames: the same warnings.
  const RunResult p =
      RunCli("pairs --dataset " + frames + " --count 2 --seed 1 --out " + dir + "/pairs");
  ASSERT_EQ(p.exit_code, 0) << p.output;
  EXPECT_NE(p.output.find(image_warning), std::string::npos) << p.output;
  const nlohmann::json pj = nlohmann::json::parse(p.output.substr(p.output.find("\n{") + 1));
  ASSERT_EQ(pj["warnings"].size(), 2u) << pj.dump();
  EXPECT_EQ(pj["warnings"][1].get<std::string>().find(dir + "/scan1.pcd"), 0u);
}

TEST(Cli, PriorOutsideTheMapIsAnError) {
  const std::string dir = TempDir("outside");
  const std::string frames = WriteTinyDataset(dir, 160);
  ASSERT_EQ(RunCli("map build --dataset " + frames + " --out " + dir + "/map").exit_code, 0);
  // Camera 500 m away from every tile.
  const RunResult r =
      RunCli("render --dataset " + frames + " --map " + dir +
             "/map --cam-from-map 0,-1,0,0,0,0,-1,0,1,0,0,-500,0,0,0,1 --out " + dir + "/view");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("outside the map"), std::string::npos) << r.output;
}

TEST(Cli, SurveyFusesAVideoAndNamesBadInputsWithNoOutput) {
  const std::string dir = TempDir("survey_bad");
  const std::string frames = WriteTinyDataset(dir, 160);
  ASSERT_EQ(RunCli("map build --dataset " + frames + " --out " + dir + "/map").exit_code, 0);
  const std::string base = "survey --dataset " + frames + " --frame f0 --map " + dir + "/map ";
  struct Case {
    std::string args, expected;
  };
  test::WriteText(dir + "/broken.mp4", "not a video at all");
  const std::vector<Case> cases = {
      {"--position-from-dataset --video " + dir + "/broken.mp4",
       "broken.mp4: --video: cannot be read"},
      {"--position-from-dataset --video " + dir + "/none.mp4", "none.mp4: --video: no such file"},
      {"--position 500,0,0", "outside the map"},
      {"--position 0,0", "the position has no height"},
      {"--position 0,0,0 --position-from-dataset", "exactly one of"},
      {"--position-from-dataset --images " + dir + "/missing.png", "missing.png"},
      {"--position-from-dataset --heading-range 0,90", "has no georeference"},
      {"--position-from-dataset --trials 2 --images " + dir + "/image1.png",
       "--trials needs the frame's own image"},
      {"--position-from-dataset --radius -2", "--radius must be in [0, 100]"},
  };
  for (const Case& c : cases) {
    const std::string out = dir + "/out";
    const RunResult r = RunCli(base + c.args + " --out " + out);
    EXPECT_EQ(r.exit_code, 1) << c.args << ": " << r.output;
    EXPECT_NE(r.output.find(c.expected), std::string::npos) << c.args << ": " << r.output;
    EXPECT_FALSE(fs::exists(out + "/survey.json")) << c.args;
  }
  // A readable video: its frames are fused (the tiny wall may or may not be found: exit 0 or 3).
  const std::string video = dir + "/cam.avi";
  {
    cv::VideoWriter writer(video, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 5.0, {160, 120});
    ASSERT_TRUE(writer.isOpened());
    for (int k = 0; k < 3; ++k) writer.write(cv::imread(dir + "/image0.png"));
  }
  const RunResult v =
      RunCli(base + "--position-from-dataset --radius 1 --position-step 1 --video " + video +
             " --out " + dir + "/video_out");
  EXPECT_TRUE(v.exit_code == 0 || v.exit_code == 3) << v.output;
  std::ifstream in(dir + "/video_out/survey.json");
  ASSERT_TRUE(in.good()) << v.output;
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_EQ(j["images"], 3);
  EXPECT_EQ(j["success"].get<bool>(), v.exit_code == 0);
  if (v.exit_code == 3) {
    EXPECT_TRUE(j["pose"].is_null());
  }
  // An empty query list.
  const RunResult empty =
      RunCli(base + "--position-from-dataset --images \"\" --out " + dir + "/out");
  EXPECT_EQ(empty.exit_code, 1) << empty.output;
  EXPECT_NE(empty.output.find("--images: an empty file name"), std::string::npos) << empty.output;
  EXPECT_FALSE(fs::exists(dir + "/out/survey.json"));
}

TEST(Cli, GlobalOptionsOnEitherSideOfTheSubcommand) {
  const std::string dir = TempDir("global_options");
  const std::string frames = WriteTinyDataset(dir, 160);
  const std::string map = " --dataset " + frames + " --out " + dir + "/map";
  // After a nested subcommand, after a subcommand, before it.
  const RunResult build = RunCli("map build" + map + " --quiet -j 1", false);
  EXPECT_EQ(build.exit_code, 0) << build.output;
  const std::string view = "render --dataset " + frames + " --map " + dir + "/map --out " + dir;
  const RunResult after = RunCli(view + "/view_after -j 1 --quiet", false);
  EXPECT_EQ(after.exit_code, 0) << after.output;
  EXPECT_EQ(RunCli("-q --threads 1 " + view + "/view_before", false).exit_code, 0);
  const RunResult eval = RunCli(
      "eval --dataset " + frames + " --trials 1 --out " + dir + "/eval --quiet -j 1 --matcher sift",
      false);
  EXPECT_EQ(eval.exit_code, 0) << eval.output;
  // Still checked where it is given.
  const RunResult bad = RunCli(view + "/view_bad -j 0", false);
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.output.find("--threads"), std::string::npos) << bad.output;
  // summary.json carries the build.
  std::ifstream in(dir + "/eval/summary.json");
  const nlohmann::json summary = nlohmann::json::parse(in);
  for (const char* key : {"version", "git_commit", "build_type", "render_kernel", "libtorch"})
    EXPECT_TRUE(summary["camreloc"].contains(key)) << key;
}

TEST(Cli, VersionNamesTheBuild) {
  const RunResult r = RunCli("--version", false);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(r.output.rfind("camreloc 0.", 0), 0u) << r.output;
  for (const char* key :
       {"\nversion: ", "\ngit_commit: ", "\nbuild_type: ", "\nrender_kernel: ", "\nlibtorch: "})
    EXPECT_NE(r.output.find(key), std::string::npos) << key << " in " << r.output;
  const bool known_kernel = r.output.find("render_kernel: avx512\n") != std::string::npos ||
                            r.output.find("render_kernel: avx2\n") != std::string::npos ||
                            r.output.find("render_kernel: scalar\n") != std::string::npos;
  EXPECT_TRUE(known_kernel) << r.output;
  EXPECT_EQ(r.output.find("git_commit: \n"), std::string::npos) << r.output;
  // OpenMP waits passively unless the caller chose a policy.
  const auto version_with = [](const std::string& env) {
    return RunCommand(env + " " + CAMRELOC_CLI + " --version 2>&1");
  };
  const RunResult unset = version_with("env -u OMP_WAIT_POLICY");
  EXPECT_NE(unset.output.find("\nopenmp_wait_policy: PASSIVE"), std::string::npos) << unset.output;
  const RunResult given = version_with("env OMP_WAIT_POLICY=active");
  EXPECT_NE(given.output.find("\nopenmp_wait_policy: active"), std::string::npos) << given.output;
}

// A georeferenced map of the tiny dataset (LocalCartesian at 49 N, 8.4 E, 110 m).
struct GeoScene {
  std::string dir, frames, map;
  Georeference georeference{ProjectorInfo{}};
};

GeoScene MakeGeoScene(const std::string& name) {
  GeoScene s;
  s.dir = TempDir(name);
  s.frames = WriteTinyDataset(s.dir, 160);
  s.map = s.dir + "/map";
  const RunResult build = RunCli("map build --dataset " + s.frames + " --out " + s.map +
                                 " --projector LocalCartesian --origin 49.0,8.4,110.0");
  EXPECT_EQ(build.exit_code, 0) << build.output;
  s.georeference = Georeference(ReadProjectorInfo(s.map + "/map_projector_info.yaml"));
  return s;
}

// `localize ... <prior_args> --out DIR/<out>`: result.json (the localization itself may fail on the
// gray image: exit 3; the prior and the pose forms are written either way).
nlohmann::json Localize(const GeoScene& s, const std::string& prior_args, const std::string& out,
                        bool with_map = true) {
  const RunResult r =
      RunCli("localize --dataset " + s.frames + (with_map ? " --map " + s.map : "") + " " +
             prior_args + " --matcher sift --out " + s.dir + "/" + out);
  EXPECT_TRUE(r.exit_code == 0 || r.exit_code == 3) << r.output;
  std::ifstream in(s.dir + "/" + out + "/result.json");
  if (!in) {
    ADD_FAILURE() << "no result.json: " << r.output;
    return {};
  }
  return nlohmann::json::parse(in);
}

std::string Joined(const std::vector<double>& v) {
  std::ostringstream s;
  s.precision(17);
  for (std::size_t i = 0; i < v.size(); ++i) s << (i ? "," : "") << v[i];
  return s.str();
}

void ExpectPose(const nlohmann::json& pose, const Eigen::Vector3d& position, double yaw_deg,
                double pitch_deg, double roll_deg, double tolerance = 1e-9) {
  ASSERT_TRUE(pose.is_object()) << pose;
  for (int i = 0; i < 3; ++i)
    EXPECT_NEAR(pose["position_m"][i].get<double>(), position[i], tolerance);
  EXPECT_NEAR(pose["yaw_deg"].get<double>(), yaw_deg, tolerance);
  EXPECT_NEAR(pose["pitch_deg"].get<double>(), pitch_deg, tolerance);
  EXPECT_NEAR(pose["roll_deg"].get<double>(), roll_deg, tolerance);
}

TEST(Cli, LocalizeWgs84OutputIsTheWgs84Prior) {
  const GeoScene s = MakeGeoScene("wgs84");
  const Eigen::Vector3d lla = s.georeference.Wgs84FromMap({1.0, 0.5, 0.2});
  const double heading_deg = 80.0;
  const nlohmann::json j =
      Localize(s, "--prior-wgs84 " + Joined({lla.x(), lla.y(), lla.z()}) + " --heading 80", "out");
  const nlohmann::json& geo = j["prior_pose"]["wgs84"];
  ASSERT_TRUE(geo.is_object()) << j.dump(2);
  const Eigen::Vector3d out(geo["latitude_deg"].get<double>(), geo["longitude_deg"].get<double>(),
                            geo["altitude_m"].get<double>());
  EXPECT_LT((s.georeference.MapFromWgs84(out) - s.georeference.MapFromWgs84(lla)).norm(), 1e-3);
  EXPECT_NEAR(geo["heading_deg"].get<double>(), heading_deg, 1e-7);
  // A level camera heading 80 deg (east of north) has yaw 10 deg from map +x (east) here (up to
  // the turn of the local ENU frame 1 m from the origin, ~1e-5 deg).
  ExpectPose(j["prior_pose"], {1.0, 0.5, 0.2}, 10.0, 0.0, 0.0, 1e-4);
  EXPECT_TRUE(j["pose"]["wgs84"].is_object()) << j.dump(2);
  EXPECT_EQ(j["pose"]["map_from_cam"].size(), 16u);
  for (const char* key : {"version", "git_commit", "build_type", "render_kernel", "libtorch"})
    EXPECT_TRUE(j["camreloc"].contains(key)) << key;
  // What judged the estimate: the matcher whose round gave it and the verdict's inputs (empty
  // when, as on this gray image, no hypothesis verified a pose).
  ASSERT_TRUE(j["final_matcher"].is_string()) << j.dump(2);
  if (j["num_inliers"].get<int>() > 0) {
    EXPECT_EQ(j["final_matcher"], "sift") << j.dump(2);
    EXPECT_EQ(j["verdict"]["source"], "built-in") << j.dump(2);
  }
  for (const char* key : {"spread", "sigma_rotation_deg", "final_update_deg", "reproduction_m"})
    EXPECT_TRUE(j["verdict"].contains(key)) << key;
}

TEST(Cli, XyzYprPriorRoundTripsToSixteenNumbers) {
  const GeoScene s = MakeGeoScene("xyz_ypr");
  const nlohmann::json j = Localize(s, "--prior-xyz-ypr 0.3,0.2,0.1,5,-3,2", "ypr");
  ExpectPose(j["prior_pose"], {0.3, 0.2, 0.1}, 5.0, -3.0, 2.0);
  const std::vector<double> sixteen = j["prior_cam_from_map"].get<std::vector<double>>();
  EXPECT_TRUE(RigidFromRowMajor(sixteen, "prior_cam_from_map")
                  .isApprox(CamFromMap({{0.3, 0.2, 0.1}, 5.0, -3.0, 2.0}), 1e-12));
  // The 16 numbers as --prior give the same prior back.
  const nlohmann::json back = Localize(s, "--prior " + Joined(sixteen), "sixteen");
  ExpectPose(back["prior_pose"], {0.3, 0.2, 0.1}, 5.0, -3.0, 2.0);
  // map_from_cam is the inverse of cam_from_map.
  const Eigen::Isometry3d map_from_cam = RigidFromRowMajor(
      back["prior_pose"]["map_from_cam"].get<std::vector<double>>(), "map_from_cam");
  EXPECT_TRUE((map_from_cam * RigidFromRowMajor(sixteen, "prior"))
                  .isApprox(Eigen::Isometry3d::Identity(), 1e-12));
}

TEST(Cli, PriorFromDatasetWithPerturbation) {
  const GeoScene s = MakeGeoScene("from_dataset");
  // Map mode: frame f1's camera sits at its lidar, map (0.5, 0, 0), looking along map +x.
  const nlohmann::json map_mode = Localize(s, "--frame f1 --prior-from-dataset", "map_mode");
  ExpectPose(map_mode["prior_pose"], {0.5, 0.0, 0.0}, 0.0, 0.0, 0.0);
  // Turned 10 deg counter-clockwise and moved 1 m to the camera's right (map -y).
  const nlohmann::json moved =
      Localize(s, "--frame f1 --prior-from-dataset --perturb-yaw 10 --perturb-shift 1", "moved");
  ExpectPose(moved["prior_pose"], {0.5, -1.0, 0.0}, 10.0, 0.0, 0.0);
  // Single-frame mode: the calibration (the camera at the scan's origin).
  const nlohmann::json single =
      Localize(s, "--frame f1 --prior-from-dataset", "single", /*with_map=*/false);
  ExpectPose(single["prior_pose"], {0.0, 0.0, 0.0}, 0.0, 0.0, 0.0);
  EXPECT_FALSE(single["prior_pose"].contains("wgs84"));
  // The ring spacing is a single scan's (a map has none), and the sparse verdict follows it.
  EXPECT_TRUE(map_mode["scan_ring_spacing_deg"].is_null()) << map_mode.dump(2);
  EXPECT_EQ(map_mode["sparse_scan"], false);
  ASSERT_TRUE(single.contains("scan_ring_spacing_deg")) << single.dump(2);
  ASSERT_TRUE(single["sparse_scan"].is_boolean()) << single.dump(2);
  const nlohmann::json& spacing = single["scan_ring_spacing_deg"];
  EXPECT_EQ(
      single["sparse_scan"].get<bool>(),
      spacing.is_number() && spacing.get<double>() >= LocalizerOptions{}.sparse_ring_spacing_deg);
}

// Runs `camreloc <args>`, expects it to fail with a message containing `part`; returns the exit
// code.
int ExpectRefused(const std::string& args, const std::string& part) {
  const RunResult r = RunCli(args);
  EXPECT_NE(r.exit_code, 0) << args;
  EXPECT_NE(r.output.find(part), std::string::npos) << r.output;
  return r.exit_code;
}

// map build keeps each scan's points unless --no-keep-scans; --map-scans draws the nearest of
// them, and says when a map has none.
// A tiny dataset in TempDir(suite) and two maps of it: DIR/kept with its scan clouds (the
// default), DIR/none without. Returns the frames file.
std::string BuildKeptAndBareMaps(const std::string& dir) {
  const std::string frames = WriteTinyDataset(dir, 160);
  EXPECT_EQ(RunCli("map build --dataset " + frames + " --out " + dir + "/kept").exit_code, 0);
  EXPECT_EQ(
      RunCli("map build --dataset " + frames + " --no-keep-scans --out " + dir + "/none").exit_code,
      0);
  return frames;
}

TEST(Cli, MapScansDrawTheKeptScansOrWarn) {
  const std::string dir = TempDir("map_scans");
  const std::string frames = BuildKeptAndBareMaps(dir);
  EXPECT_TRUE(fs::exists(dir + "/kept/scans/000001.pcd"));
  EXPECT_FALSE(fs::exists(dir + "/none/scans"));
  const auto info = [&](const std::string& map) {
    const RunResult r = RunCli("map info --map " + dir + "/" + map);
    EXPECT_EQ(r.exit_code, 0) << r.output;
    return nlohmann::json::parse(r.output.substr(r.output.find('{')));
  };
  EXPECT_TRUE(info("kept")["scan_clouds"].get<bool>());
  EXPECT_FALSE(info("none")["scan_clouds"].get<bool>());
  const auto localize = [&](const std::string& map, const std::string& out) {
    const RunResult r =
        RunCli("localize --dataset " + frames + " --frame f1 --map " + dir + "/" + map +
               " --prior-from-dataset --map-scans 1 --matcher sift --out " + dir + "/" + out);
    EXPECT_TRUE(r.exit_code == 0 || r.exit_code == 3) << r.output;  // a gray image: may fail
    std::ifstream in(dir + "/" + out + "/result.json");
    return std::make_pair(r.output, nlohmann::json::parse(in));
  };
  const auto [kept_output, kept] = localize("kept", "kept_out");
  EXPECT_EQ(kept["map_scans"].get<int>(), 1);
  EXPECT_EQ(kept_output.find("scan clouds"), std::string::npos) << kept_output;
  const auto [none_output, none] = localize("none", "none_out");
  EXPECT_EQ(none["map_scans"].get<int>(), 0);
  EXPECT_NE(none_output.find("camreloc: warning: " + dir +
                             "/none: --map-scans 1: the map keeps no "
                             "scan clouds"),
            std::string::npos)
      << none_output;
  ASSERT_EQ(none["warnings"].size(), 1u) << none.dump();
  EXPECT_NE(none["warnings"][0].get<std::string>().find("no scan clouds"), std::string::npos);
  ExpectRefused("localize --dataset " + frames + " --frame f1 --map " + dir +
                    "/kept --prior-from-dataset --map-scans -1 --out " + dir + "/bad",
                "--map-scans");
  EXPECT_FALSE(fs::exists(dir + "/bad"));
}

TEST(Cli, MapAgreementIsMeasuredAndDrivesMapScansAuto) {
  const std::string dir = TempDir("map_agreement");
  const std::string frames = BuildKeptAndBareMaps(dir);
  const std::string file = dir + "/kept/scan_agreement.txt";
  ASSERT_TRUE(fs::exists(file));
  EXPECT_FALSE(fs::exists(dir + "/none/scan_agreement.txt"));
  const RunResult info = RunCli("map info --map " + dir + "/kept");
  ASSERT_EQ(info.exit_code, 0) << info.output;
  EXPECT_TRUE(nlohmann::json::parse(info.output.substr(info.output.find('{')))["scan_agreement"]
                  .get<bool>());
  // `map agreement` measures again (the same file) and prints the matrix, one row per scan.
  std::ifstream built(file);
  const std::string built_text((std::istreambuf_iterator<char>(built)), {});
  fs::remove(file);
  const RunResult measured = RunCli("map agreement --map " + dir + "/kept");
  ASSERT_EQ(measured.exit_code, 0) << measured.output;
  const nlohmann::json m = nlohmann::json::parse(measured.output.substr(measured.output.find('{')));
  EXPECT_EQ(m["offsets_m"].size(), m["scans"].get<std::size_t>());
  std::ifstream again(file);
  EXPECT_EQ(std::string((std::istreambuf_iterator<char>(again)), {}), built_text);
  EXPECT_NE(ExpectRefused("map agreement --map " + dir + "/none", "keeps no scan clouds"), 0);
  // The second scan's pose 0.3 m off along the wall's normal: the build measures it and says so,
  // and auto draws the nearest scan alone.
  std::vector<Frame> shifted = ReadFramesJson(frames);
  shifted[1].map_from_lidar->translation().x() += 0.3;
  WriteFramesJson(dir + "/shifted.json", shifted);
  const RunResult build =
      RunCli("map build --dataset " + dir + "/shifted.json --out " + dir + "/shifted");
  ASSERT_EQ(build.exit_code, 0) << build.output;
  EXPECT_NE(build.output.find("camreloc: warning: " + dir +
                              "/shifted: 1 of 1 scan pairs disagree by more than 0.1 m"),
            std::string::npos)
      << build.output;
  const nlohmann::json summary = nlohmann::json::parse(build.output.substr(build.output.find('{')));
  EXPECT_NEAR(summary["agreement"]["largest_offset_m"].get<double>(), 0.3, 0.02) << summary.dump();
  EXPECT_EQ(summary["warnings"].size(), 1u);
  const RunResult consistent = RunCli("map build --dataset " + frames + " --out " + dir + "/again");
  EXPECT_EQ(consistent.output.find("camreloc: warning"), std::string::npos) << consistent.output;

  const auto localize = [&](const std::string& map, const std::string& scans,
                            const std::string& out) {
    return RunCli("localize --dataset " + frames + " --frame f1 --map " + dir + "/" + map +
                  " --prior-from-dataset --map-scans " + scans + " --matcher sift --out " + dir +
                  "/" + out);
  };
  const auto drawn = [&](const std::string& out) {
    std::ifstream in(dir + "/" + out + "/result.json");
    return nlohmann::json::parse(in)["map_scans"].get<int>();
  };
  const RunResult automatic = localize("kept", "auto", "auto_out");
  EXPECT_TRUE(automatic.exit_code == 0 || automatic.exit_code == 3) << automatic.output;
  EXPECT_EQ(automatic.output.find("camreloc: warning"), std::string::npos) << automatic.output;
  EXPECT_EQ(drawn("auto_out"), 0);  // the scans agree: the whole map
  const RunResult apart = localize("shifted", "auto", "shifted_out");
  EXPECT_TRUE(apart.exit_code == 0 || apart.exit_code == 3) << apart.output;
  EXPECT_EQ(drawn("shifted_out"), 1);
  std::ifstream shifted_result(dir + "/shifted_out/result.json");
  const nlohmann::json shifted_json = nlohmann::json::parse(shifted_result);
  // One scan drawn: no retry from the 3 nearest (nothing larger to retry from).
  EXPECT_FALSE(shifted_json["retried_map_scans"].get<bool>());
  // Maps without scan clouds are drawn whole without a word; with scan clouds but no agreement,
  // the warning says how to measure it.
  const RunResult none = localize("none", "auto", "none_out");
  EXPECT_EQ(none.output.find("camreloc: warning"), std::string::npos) << none.output;
  fs::remove(file);
  const RunResult unmeasured = localize("kept", "auto", "unmeasured_out");
  EXPECT_NE(unmeasured.output.find("no scan agreement"), std::string::npos) << unmeasured.output;
  EXPECT_NE(unmeasured.output.find("map agreement --map"), std::string::npos) << unmeasured.output;
  // A malformed agreement file is refused, naming the file (and line); nothing is written.
  std::ofstream(file) << "0 0.1\n";  // the map has two scans
  EXPECT_NE(ExpectRefused("localize --dataset " + frames + " --frame f1 --map " + dir +
                              "/kept --prior-from-dataset --out " + dir + "/bad",
                          file + ": 1 rows, 2 expected"),
            0);
  std::ofstream(file) << "0 0.1\n0.1 x\n";
  EXPECT_NE(ExpectRefused("localize --dataset " + frames + " --frame f1 --map " + dir +
                              "/kept --prior-from-dataset --out " + dir + "/bad",
                          file + ": line 2: offset 2"),
            0);
  EXPECT_FALSE(fs::exists(dir + "/bad"));
  ExpectRefused("localize --dataset " + frames + " --frame f1 --map " + dir +
                    "/none --prior-from-dataset --map-scans some --out " + dir + "/bad",
                "--map-scans");
  ExpectRefused("localize --dataset " + frames + " --frame f1 --map " + dir +
                    "/none --prior-from-dataset --max-scan-offset 0 --out " + dir + "/bad",
                "--max-scan-offset");
  ExpectRefused("localize --dataset " + frames + " --frame f1 --map " + dir +
                    "/none --prior-from-dataset --retry-map-scans -1 --out " + dir + "/bad",
                "--retry-map-scans");
  EXPECT_FALSE(fs::exists(dir + "/bad"));
}

TEST(Cli, PriorErrorsNameTheOption) {
  const GeoScene s = MakeGeoScene("prior_errors");
  const std::string localize =
      "localize --dataset " + s.frames + " --map " + s.map + " --out " + s.dir + "/x ";
  EXPECT_EQ(ExpectRefused(localize + "--prior-from-dataset --prior-xyz-ypr 1,0,0,0,0,0",
                          "exactly one of"),
            1);
  EXPECT_EQ(ExpectRefused(localize + "--prior-xyz-ypr 1,0,0,0,95,0", "--prior-xyz-ypr: pitch_deg"),
            1);
}

TEST(Cli, TrajectoryPriorTakesTiltAndHeightFromTheMapsScanPoses) {
  const GeoScene s = MakeGeoScene("trajectory_prior");
  std::ifstream poses(s.map + "/scan_poses.txt");
  ASSERT_TRUE(poses.good());
  int lines = 0;
  for (std::string line; std::getline(poses, line);) ++lines;
  EXPECT_EQ(lines, 2);  // one per scan
  // A prior 0.8 m too high, pitched and rolled, between the two scan poses (the rig's camera sits
  // at the lidar, level, 0 m high): its tilt and height become the rig's, its heading and ground
  // position stay.
  const nlohmann::json j =
      Localize(s, "--frame f0 --prior-xyz-ypr 0.25,0.3,0.8,3,4,-5 --trajectory-prior 1", "t");
  ASSERT_FALSE(j["trajectory_prior_cam_from_map"].is_null()) << j.dump();
  const Eigen::Isometry3d map_from_prior =
      RigidFromRowMajor(j["prior_cam_from_map"].get<std::vector<double>>(), "prior").inverse();
  const Eigen::Isometry3d map_from_cam =
      RigidFromRowMajor(j["trajectory_prior_cam_from_map"].get<std::vector<double>>(), "traj")
          .inverse();
  EXPECT_TRUE(map_from_cam.translation().isApprox(Eigen::Vector3d(0.25, 0.3, 0.0), 1e-9))
      << map_from_cam.translation().transpose();
  EXPECT_TRUE(map_from_cam.linear().col(1).isApprox(-Eigen::Vector3d::UnitZ(), 1e-9));
  const auto heading = [](const Eigen::Isometry3d& m) {
    return std::atan2(m.linear()(1, 2), m.linear()(0, 2));
  };
  EXPECT_NEAR(heading(map_from_cam), heading(map_from_prior), 1e-9);
  EXPECT_NEAR(heading(map_from_cam), 3.0 * M_PI / 180.0, 1e-9);
  ExpectRefused("localize --dataset " + s.frames + " --frame f0 --prior-from-dataset " +
                    "--trajectory-prior 1 --out " + s.dir + "/n",
                "--trajectory-prior needs --map");
}

TEST(Cli, DeskewNeedsAKnownSweepMotion) {
  const std::string dir = TempDir("deskew");
  const std::string frames = WriteTinyDataset(dir, 160);  // a frames file: no sweep motion
  for (const std::string cmd : {"eval", "calibrate"}) {
    ExpectRefused(cmd + " --dataset " + frames + " --deskew --out " + dir + "/o",
                  "--deskew: " + frames + ": no frame has a known sweep motion");
  }
  ExpectRefused("map build --dataset " + frames + " --deskew --out " + dir + "/map",
                "no frame has a known sweep motion");
  EXPECT_FALSE(fs::exists(dir + "/o"));
  EXPECT_FALSE(fs::exists(dir + "/map"));
}

TEST(Cli, ReportOptionsAreChecked) {
  const std::string dir = TempDir("report_options");
  const std::string eval = "eval --dataset " + WriteTinyDataset(dir, 160) + " --out " + dir + "/e ";
  ExpectRefused(eval + "--report --report-samples -1", "--report-samples");
  ExpectRefused(eval + "--report-samples 3", "requires --report");
  ExpectRefused(eval + "--beams 16 --map " + dir, "EvalOptions.beams");  // single-frame only
  ExpectRefused(eval + "--beams -2", "--beams");
  EXPECT_FALSE(fs::exists(dir + "/e/summary.json"));  // refused before the run
  // calibrate and track take the same options.
  const std::string frames = dir + "/tiny";
  ExpectRefused("calibrate --dataset " + frames + " --report-samples 2 --out " + dir + "/c",
                "requires --report");
  ExpectRefused(
      "track --dataset " + frames + " --map " + dir + " --report-samples 2 --out " + dir + "/t",
      "requires --report");
  EXPECT_FALSE(fs::exists(dir + "/c/calibration.json"));
  EXPECT_FALSE(fs::exists(dir + "/t/track.json"));
}

int Occurrences(const std::string& text, const std::string& part) {
  int n = 0;
  for (std::size_t at = text.find(part); at != std::string::npos; at = text.find(part, at + 1)) ++n;
  return n;
}

TEST(Cli, LocalizeReportIsOneSelfContainedPage) {
  const GeoScene s = MakeGeoScene("localize_report");
  const RunResult r = RunCli("localize --dataset " + s.frames + " --map " + s.map +
                             " --frame f1 --prior-from-dataset --perturb-yaw 2 --matcher sift "
                             "--report --out " +
                             s.dir + "/r");
  EXPECT_TRUE(r.exit_code == 0 || r.exit_code == 3) << r.output;
  std::ifstream in(s.dir + "/r/report.html");
  ASSERT_TRUE(in) << r.output;
  const std::string page((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(page.find("<title>camreloc localize: f1</title>"), std::string::npos);
  // The command line as typed, and the build.
  EXPECT_NE(page.find("--perturb-yaw 2 --matcher sift --report --out"), std::string::npos);
  EXPECT_NE(page.find("git_commit"), std::string::npos);
  // The frame's own image with a map pose: the truth is known (prior, estimate, truth, matches,
  // intensity), and every picture is embedded.
  EXPECT_NE(page.find("map at the ground truth"), std::string::npos);
  EXPECT_EQ(Occurrences(page, "<img "), 5);
  EXPECT_EQ(Occurrences(page, "<img src=\"data:image/jpeg;base64,"), 5);
}

TEST(Cli, TrainPlotDrawsCurvesAndNamesAMissingLog) {
  const std::string dir = TempDir("train_plot");
  {
    std::ofstream log(dir + "/log.csv"), val(dir + "/val.csv");
    log << "step,loss,coarse,fine,rep,mnn_precision,mnn_own_cell_fraction,mnn_same_position,"
           "mnn_matches,sec_per_step\n";
    for (int s = 20; s <= 400; s += 20)
      log << s << "," << 12.0 - s / 100.0 << "," << 11.0 - s / 100.0 << ",0,0.3," << s / 1000.0
          << ",0.01,0.02,200,0.3\n";
    val << "step,precision,matches_per_pair,own_cell_fraction,gt_own_cell_fraction,coarse_loss,"
           "mnn_precision,mnn_matches_per_pair,mnn_own_cell_fraction\n";
    val << "200,0,0,0,0.06,10,0.05,150,0.01\n400,0,0,0,0.06,9,0.1,170,0.02\n";
  }
  const RunResult r = RunCli("train-plot --run " + dir);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const cv::Mat png = cv::imread(dir + "/curves.png");
  ASSERT_FALSE(png.empty());
  // Curves were drawn: coloured (non-gray) pixels exist.
  cv::Mat channels[3];
  cv::split(png, channels);
  EXPECT_GT(cv::countNonZero(cv::abs(channels[0] - channels[2]) > 100), 100);
  const RunResult missing = RunCli("train-plot --run " + dir + "/absent");
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_NE(missing.output.find("absent/log.csv"), std::string::npos) << missing.output;
}

// A two-scan synthetic sequence in DIR/seq (the calibrate tests' rig); its frames.
std::vector<Frame> SynthesizeTwoScans(const std::string& dir) {
  test::WriteText(dir + "/scene.json",
                  R"({"trajectory": {"num_scans": 2, "scan_spacing_m": 2.0, "turns": "S"},
                      "lidar": {"num_beams": 64, "horizontal_resolution_deg": 0.25},
                      "write_ground_truth": false})");
  if (RunCli("synth --config " + dir + "/scene.json --out " + dir + "/seq").exit_code != 0)
    return {};
  return LoadFrames(dir + "/seq");
}

// calibrate on a two-scan synthetic sequence: a perturbed guess is improved and every output format
// loads back to the estimate; --check flags the guess (exit 4); a gray image is unreliable (exit 3,
// no extrinsic files); --evaluate writes one summary per beam count; conflicting options fail.
TEST(Cli, CalibrateImprovesAPerturbedGuessAndWritesEveryFormat) {
  const std::string dir = TempDir("calibrate");
  const std::vector<Frame> frames = SynthesizeTwoScans(dir);
  ASSERT_EQ(frames.size(), 2u);
  const Eigen::Isometry3d truth = frames[1].cam_from_lidar;
  WriteExtrinsicJson(dir + "/guess.json", OffsetPrior(truth, 3.0, 0.3, Eigen::Vector3d::UnitZ()));
  const std::string calibrate = "calibrate --dataset " + dir + "/seq --frames " + frames[1].id +
                                " --matcher dense --init " + dir + "/guess.json ";
  const RunResult r = RunCli(calibrate + "--check --out " + dir + "/cal");
  EXPECT_EQ(r.exit_code, 4) << r.output;  // decalibrated
  EXPECT_NE(r.output.find("check: decalibrated"), std::string::npos) << r.output;
  std::ifstream in(dir + "/cal/calibration.json");
  ASSERT_TRUE(in) << r.output;
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_EQ(j["verdict"], "improved") << j["reason"];
  EXPECT_EQ(j["check"]["status"], "decalibrated");
  EXPECT_TRUE(j["camreloc"].is_object());
  EXPECT_EQ(j["edge_alignment"]["enabled"], false);  // off by default (--edges)
  EXPECT_EQ(j["edge_alignment"]["applied"], false);
  Eigen::Matrix4d estimate;
  for (int a = 0; a < 4; ++a)
    for (int b = 0; b < 4; ++b) estimate(a, b) = j["estimate"]["cam_from_lidar"][a][b];
  EXPECT_LT(ComputePoseError(Eigen::Isometry3d(estimate), truth).rotation_deg, 0.5);
  for (const std::string name : {"extrinsic.json", "calib_kitti.txt",
                                 "lidar-to-camera-extrinsic.json", "calibration.json"}) {
    const ExtrinsicGuess g = ReadExtrinsicGuess(dir + "/cal/" + name);
    ASSERT_TRUE(g.common) << name;
    EXPECT_LT((g.common->matrix() - estimate).cwiseAbs().maxCoeff(), 1e-6) << name;
  }
  const std::vector<Frame> updated = LoadFrames(dir + "/cal/frames.json");
  ASSERT_EQ(updated.size(), 1u);
  EXPECT_LT((updated[0].cam_from_lidar.matrix() - estimate).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_TRUE(std::filesystem::exists(dir + "/cal/overlays/" + frames[1].id + "_after.png"));

  // A gray image: unreliable, and the earlier run's extrinsic files are gone from that folder.
  const std::string gray = dir + "/seq/image_2/" + frames[1].id + ".png";
  cv::imwrite(gray,
              cv::Mat(frames[1].camera.height, frames[1].camera.width, CV_8UC1, cv::Scalar(100)));
  const RunResult u = RunCli(calibrate + "--out " + dir + "/cal");
  EXPECT_EQ(u.exit_code, 3) << u.output;
  EXPECT_NE(u.output.find("unreliable"), std::string::npos) << u.output;
  EXPECT_FALSE(std::filesystem::exists(dir + "/cal/extrinsic.json"));
  EXPECT_FALSE(std::filesystem::exists(dir + "/cal/calib_kitti.txt"));

  // Evaluation: frame 0 from one perturbation, 64 and 16 beams.
  const RunResult e =
      RunCli("calibrate --evaluate --dataset " + dir + "/seq --frames " + frames[0].id +
             " --matcher dense --beams 64,16 --no-truth-check --out " + dir + "/eval");
  ASSERT_EQ(e.exit_code, 0) << e.output;
  std::ifstream ein(dir + "/eval/calibration_eval.json");
  ASSERT_TRUE(ein);
  const nlohmann::json ej = nlohmann::json::parse(ein);
  ASSERT_EQ(ej["summaries"].size(), 2u);
  EXPECT_EQ(ej["summaries"][1]["beams"], 16);
  EXPECT_EQ(ej["trials"].size(), 2u);
  EXPECT_NE(e.output.find("| 64 |"), std::string::npos) << e.output;

  const RunResult both = RunCli(calibrate + "--init-from-dataset --out " + dir + "/x");
  EXPECT_NE(both.exit_code, 0);
  EXPECT_NE(both.output.find("--init-from-dataset"), std::string::npos) << both.output;
  const RunResult missing = RunCli("calibrate --dataset " + dir + "/seq --init " + dir +
                                   "/absent.json --out " + dir + "/x");
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_NE(missing.output.find("absent.json"), std::string::npos) << missing.output;
  const RunResult blur = RunCli(calibrate + "--edges 1 --edge-blur 0 --out " + dir + "/x");
  EXPECT_NE(blur.exit_code, 0);
  EXPECT_NE(blur.output.find("EdgeAlignmentOptions.blur_px"), std::string::npos) << blur.output;
}

// calibrate on frames of two cameras (one image and scan seen as a front camera at its true
// extrinsic and a side camera whose guess is 4 deg / 0.4 m off): each camera is calibrated on its
// own under cameras/<name>/, the index names both, and --check flags only the side camera.
TEST(Cli, CalibrateGivesEachCameraOfARigItsOwnEstimate) {
  const std::string dir = TempDir("calibrate_rig");
  const std::vector<Frame> frames = SynthesizeTwoScans(dir);
  ASSERT_EQ(frames.size(), 2u);
  Frame front = frames[1], side = frames[1];
  front.id = "rig/front/1";
  side.id = "rig/side/1";
  side.cam_from_lidar = OffsetPrior(front.cam_from_lidar, 4.0, 0.4, Eigen::Vector3d::UnitZ());
  WriteFramesJson(dir + "/rig.json", {front, side});
  const RunResult r = RunCli("calibrate --dataset " + dir +
                             "/rig.json --matcher dense --check --out " + dir + "/cal");
  EXPECT_EQ(r.exit_code, 4) << r.output;  // the side camera is decalibrated
  std::ifstream in(dir + "/cal/calibration.json");
  ASSERT_TRUE(in) << r.output;
  const nlohmann::json j = nlohmann::json::parse(in);
  ASSERT_EQ(j["cameras"].size(), 2u) << j.dump(2);
  EXPECT_EQ(j["cameras"][0]["name"], "rig/front");
  EXPECT_EQ(j["cameras"][0]["verdict"], "unchanged") << j["cameras"][0]["reason"];
  EXPECT_EQ(j["cameras"][0]["check"], "unknown");  // one frame cannot resolve 0.05 m
  EXPECT_EQ(j["cameras"][1]["name"], "rig/side");
  EXPECT_EQ(j["cameras"][1]["verdict"], "improved") << j["cameras"][1]["reason"];
  EXPECT_EQ(j["cameras"][1]["check"], "decalibrated");
  EXPECT_EQ(j["check"]["status"], "decalibrated");
  EXPECT_EQ(j["verdict"], "improved");
  EXPECT_FALSE(std::filesystem::exists(dir + "/cal/extrinsic.json"));  // no rig-wide extrinsic
  const ExtrinsicGuess g = ReadExtrinsicGuess(dir + "/cal/cameras/rig_side/extrinsic.json");
  ASSERT_TRUE(g.common);
  EXPECT_LT(ComputePoseError(*g.common, frames[1].cam_from_lidar).rotation_deg, 0.5);
  const std::vector<Frame> updated = LoadFrames(dir + "/cal/cameras/rig_front/frames.json");
  ASSERT_EQ(updated.size(), 1u);
  EXPECT_EQ(updated[0].id, "rig/front/1");
}

// eval --shard I/N: disjoint shards whose merge is the single run, metric for metric; merge
// refuses a missing or repeated shard.
TEST(Cli, LocalizeQueryListShardsMergeToTheSingleRun) {
  const std::string dir = TempDir("query_list");
  const std::string frames = WriteTinyDataset(dir, 160);
  const std::string list =
      "localize --dataset " + frames +
      " --all-frames --prior-from-dataset --perturb-yaw 2 --matcher sift --out " + dir;
  ASSERT_EQ(RunCli(list + "/single").exit_code, 0);
  for (int i = 0; i < 2; ++i) {
    const RunResult r =
        RunCli(list + "/shard" + std::to_string(i) + " --shard " + std::to_string(i) + "/2");
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
  EXPECT_TRUE(fs::exists(dir + "/shard0/f0/result.json"));
  EXPECT_FALSE(fs::exists(dir + "/shard0/f1"));  // query 1 is shard 1's
  EXPECT_TRUE(fs::exists(dir + "/shard1/f1/overlay_result.png"));
  const RunResult merge =
      RunCli("merge --out " + dir + "/merged " + dir + "/shard1/localize_list.json " + dir +
             "/shard0/localize_list.json");
  ASSERT_EQ(merge.exit_code, 0) << merge.output;
  auto rows = [](const std::string& path) {
    std::ifstream in(path);
    EXPECT_TRUE(in) << path;
    nlohmann::json j = nlohmann::json::parse(in);
    for (auto& row : j["rows"]) row.erase("time_ms");  // differs from run to run
    return j;
  };
  const nlohmann::json single = rows(dir + "/single/localize_list.json");
  const nlohmann::json merged = rows(dir + "/merged/localize_list.json");
  EXPECT_EQ(single["rows"].size(), 2u);
  EXPECT_EQ(single["rows"].dump(), merged["rows"].dump());
  EXPECT_EQ(single["summary"]["successes"], merged["summary"]["successes"]);
  EXPECT_EQ(merged["shard"]["count"], 1);
  const RunResult missing =
      RunCli("merge --out " + dir + "/bad " + dir + "/shard0/localize_list.json");
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_NE(missing.output.find("1 localize_list files for 2 shards"), std::string::npos)
      << missing.output;
  const RunResult mixed = RunCli("merge --out " + dir + "/bad " + dir +
                                 "/shard0/localize_list.json " + dir + "/shard1/f1/result.json");
  EXPECT_EQ(mixed.exit_code, 1);
  EXPECT_NE(mixed.output.find("different kinds"), std::string::npos) << mixed.output;
  // Query-list errors name the option.
  const std::string base = "localize --dataset " + frames + " --out " + dir + "/err ";
  for (const auto& [args, expected] : std::vector<std::pair<std::string, std::string>>{
           {"--frames f0,f9 --prior-from-dataset", "no frame with id 'f9'"},
           {"--frames f0 --prior-xyz-ypr 0,0,0,0,0,0", "--prior-from-dataset"},
           {"--frames f0 --frame f1 --prior-from-dataset", "neither --image nor --frame"},
           {"--prior-from-dataset --shard 0/2", "--shard needs --frames or --all-frames"}}) {
    const RunResult r = RunCli(base + args);
    EXPECT_EQ(r.exit_code, 1) << args << ": " << r.output;
    EXPECT_NE(r.output.find(expected), std::string::npos) << args << ": " << r.output;
  }
  EXPECT_FALSE(fs::exists(dir + "/err/localize_list.json"));
}

TEST(Cli, MergedShardsEqualTheSingleRun) {
  const std::string dir = TempDir("shards");
  const std::string frames = WriteTinyDataset(dir, 160);
  const std::string eval =
      "eval --dataset " + frames + " --matcher sift --trials 3 --seed 4 --out " + dir;
  ASSERT_EQ(RunCli(eval + "/single").exit_code, 0);
  for (int i = 0; i < 3; ++i) {
    const RunResult r =
        RunCli(eval + "/shard" + std::to_string(i) + " --shard " + std::to_string(i) + "/3");
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
  auto read = [](const std::string& path) {
    std::ifstream in(path);
    EXPECT_TRUE(in) << path;
    return nlohmann::json::parse(in);
  };
  std::set<int> indices;
  for (int i = 0; i < 3; ++i) {
    const nlohmann::json shard = read(dir + "/shard" + std::to_string(i) + "/summary.json");
    EXPECT_EQ(shard["shard"]["count"], 3);
    for (const auto& row : shard["samples"]) {
      EXPECT_EQ(row["index"].get<int>() % 3, i);
      EXPECT_TRUE(indices.insert(row["index"].get<int>()).second);  // disjoint
    }
  }
  EXPECT_EQ(indices.size(), 6u);  // 2 frames x 3 trials, all of them
  const std::string shards =
      dir + "/shard2/summary.json " + dir + "/shard0/summary.json " + dir + "/shard1/summary.json";
  const RunResult merge = RunCli("merge --out " + dir + "/merged " + shards);
  ASSERT_EQ(merge.exit_code, 0) << merge.output;
  nlohmann::json single = read(dir + "/single/summary.json");
  nlohmann::json merged = read(dir + "/merged/summary.json");
  ASSERT_EQ(single["samples"].size(), merged["samples"].size());
  for (std::size_t k = 0; k < single["samples"].size(); ++k) {
    EXPECT_EQ(single["samples"][k]["frame"], merged["samples"][k]["frame"]);
    EXPECT_EQ(single["samples"][k]["trial"], merged["samples"][k]["trial"]);
    EXPECT_EQ(single["samples"][k]["e_r_deg"].dump(), merged["samples"][k]["e_r_deg"].dump());
  }
  single.erase("samples");
  merged.erase("samples");
  single["camreloc"].erase("command");
  merged["camreloc"].erase("command");
  for (auto& [key, value] : single.items()) {  // timings differ from run to run: not metrics
    if (key.find("_ms_") != std::string::npos) continue;
    EXPECT_EQ(value.dump(), merged[key].dump()) << key;
  }
  EXPECT_EQ(single.size(), merged.size());
  const RunResult missing = RunCli("merge --out " + dir + "/bad " + dir + "/shard0/summary.json " +
                                   dir + "/shard1/summary.json");
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_NE(missing.output.find("shard(s) 2 of 3 missing"), std::string::npos) << missing.output;
  const RunResult twice =
      RunCli("merge --out " + dir + "/bad " + shards + " " + dir + "/shard1/summary.json");
  EXPECT_NE(twice.exit_code, 0);
  EXPECT_NE(twice.output.find("twice"), std::string::npos) << twice.output;
  const RunResult bad = RunCli(eval + "/x --shard 3/3");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.output.find("--shard '3/3'"), std::string::npos) << bad.output;
}

}  // namespace
}  // namespace camreloc
