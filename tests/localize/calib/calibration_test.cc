// LiDAR-camera calibration on synthetic frames with exact ground truth: single-frame and joint
// recovery of a perturbed extrinsic, the verdict (unchanged at the truth, unreliable without
// structure), the decalibration check, ring emulation, the output formats' round trips and bad
// input.
#include "localize/calib/calibration.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "localize/calib/calibration_eval.h"
#include "localize/calib/calibration_io.h"
#include "localize/calib/calibration_report.h"
#include "localize/eval/pose_perturbation.h"
#include "map/synthetic/synthetic_dataset.h"
#include "test_support.h"

namespace camreloc {
namespace {

int Count(const std::string& text, const std::string& part) {
  int n = 0;
  for (std::size_t at = text.find(part); at != std::string::npos; at = text.find(part, at + 1)) ++n;
  return n;
}

class CalibrationTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { world_ = new SyntheticWorld(test::StraightStreet(7, 8)); }
  static void TearDownTestSuite() {
    delete world_;
    world_ = nullptr;
  }
  static CalibrationOptions Options() {
    CalibrationOptions o;
    o.localizer.matcher.type = "dense";
    return o;
  }
  static Eigen::Isometry3d Truth() { return world_->cam_from_lidar(); }
  // Frame k of the rig with the guess `init`.
  static CalibrationFrame Frame(int k, const Eigen::Isometry3d& init) {
    CalibrationFrame f;
    f.id = "frame" + std::to_string(k);
    f.camera = world_->options().camera;
    f.image = world_->Image(k).image;
    f.scan = std::make_shared<PointCloud>(world_->Scan(k).cloud);
    f.cam_from_lidar_init = init;
    return f;
  }
  // The truth decalibrated: turned about the LiDAR's z axis and moved on its ground plane.
  static Eigen::Isometry3d Decalibrated(double yaw_deg, double right_m) {
    return OffsetPrior(Truth(), yaw_deg, right_m, Eigen::Vector3d::UnitZ());
  }
  static SyntheticWorld* world_;
};
SyntheticWorld* CalibrationTest::world_ = nullptr;

TEST_F(CalibrationTest, SingleFrameRecoversAPerturbedExtrinsic) {
  const Eigen::Isometry3d init = Decalibrated(4.0, 0.4);
  const CalibrationResult r = Calibrate(Options(), {Frame(2, init)});
  ASSERT_EQ(r.verdict, CalibrationVerdict::kImproved) << r.reason;
  ASSERT_TRUE(r.has_estimate);
  // Measured (dense, this world): 0.12-0.25 deg, 5-9 cm from 4 deg / 0.4 m off; the matches
  // carry about 0.5 px of bias at the truth (see README "Calibration").
  const PoseError e = ComputePoseError(r.cam_from_lidar, Truth());
  EXPECT_LT(e.rotation_deg, 0.5);
  EXPECT_LT(e.center_m, 0.12);
  EXPECT_GT(ComputePoseError(init, Truth()).rotation_deg, 3.9);
  EXPECT_EQ(r.frames_used, 1);
  EXPECT_GE(r.num_inliers, Options().min_joint_inliers);
  EXPECT_LT(r.rms_px, r.rms_init_px);  // the estimate explains the matches, the guess does not
  EXPECT_GT(r.sigma_rotation_max_deg, 0.0);
  const DecalibrationCheck c = CheckDecalibration(Options(), r);
  EXPECT_TRUE(c.decided);
  EXPECT_TRUE(c.decalibrated) << c.reason;
  EXPECT_GT(c.confidence, 0.99);
  EXPECT_NEAR(c.correction_deg, r.correction_deg, 1e-12);
}

TEST_F(CalibrationTest, ARotationWithinItsBoundIsHeldAtTheGuess) {
  // Only moved (beyond the translation's 3-sigma floor of 0.51 m): the rotation part of the
  // correction is noise, held at the (exact) guess.
  const Eigen::Isometry3d moved = Decalibrated(0.0, 0.8);
  const CalibrationResult t = Calibrate(Options(), {Frame(2, moved)});
  ASSERT_EQ(t.verdict, CalibrationVerdict::kImproved) << t.reason;
  EXPECT_NE(t.reason.find("its rotation"), std::string::npos) << t.reason;
  EXPECT_NE(t.reason.find("kept from the guess"), std::string::npos) << t.reason;
  const PoseError et = ComputePoseError(t.cam_from_lidar, Truth());
  EXPECT_LT(et.rotation_deg, 1e-6);  // the guess's rotation, exactly
  EXPECT_LT(et.center_m, 0.12);
  EXPECT_LT(t.rms_px, t.rms_init_px);
  // Only turned about the camera centre: the translation is estimated too (never held).
  const Eigen::Isometry3d turned = Decalibrated(3.0, 0.0);
  const CalibrationResult r = Calibrate(Options(), {Frame(2, turned)});
  ASSERT_EQ(r.verdict, CalibrationVerdict::kImproved) << r.reason;
  EXPECT_EQ(r.reason.find("kept from the guess"), std::string::npos) << r.reason;
  const PoseError er = ComputePoseError(r.cam_from_lidar, Truth());
  EXPECT_LT(er.rotation_deg, 0.5);
  EXPECT_LT(er.center_m, 0.12);
  // Off: the joint estimate as it is.
  CalibrationOptions o = Options();
  o.hold_insignificant_rotation = false;
  const CalibrationResult free = Calibrate(o, {Frame(2, moved)});
  EXPECT_EQ(free.reason.find("kept from the guess"), std::string::npos) << free.reason;
}

TEST_F(CalibrationTest, TheEvaluationScoresAFrameAsCalibrateReportsIt) {
  // A translation-only decalibration: calibrate holds the rotation at the guess, and the
  // evaluation's row must score that result, not the frame's own localizer estimate.
  CalibrationEvalOptions o;
  o.calibration = Options();
  o.perturbation.max_yaw_deg = 0.0;
  o.perturbation.translation_m = 0.8;
  o.check_at_truth = false;
  CalibrationFrame f = Frame(2, Truth());
  const CalibrationEvalReport report = RunCalibrationEvaluation(o, {f});
  ASSERT_EQ(report.trials.size(), 1u);
  ASSERT_EQ(report.trials[0].frames.size(), 1u);
  const CalibrationEvalFrame& row = report.trials[0].frames[0];
  ASSERT_EQ(row.verdict, CalibrationVerdict::kImproved) << row.reason;
  EXPECT_NE(row.reason.find("kept from the guess"), std::string::npos) << row.reason;
  EXPECT_NEAR(row.error.rotation_deg, row.init_error.rotation_deg, 1e-6);
  EXPECT_LT(row.error.center_m, 0.12);
  EXPECT_NEAR(row.init_error.center_m, 0.8, 1e-6);
}

TEST_F(CalibrationTest, JointEstimateOfSeveralFramesRecoversTheRigExtrinsic) {
  const Eigen::Isometry3d init = Decalibrated(-3.0, -0.3);
  std::vector<CalibrationFrame> frames;
  for (int k : {1, 3, 5}) frames.push_back(Frame(k, init));
  const CalibrationResult joint = Calibrate(Options(), frames);
  ASSERT_EQ(joint.verdict, CalibrationVerdict::kImproved) << joint.reason;
  EXPECT_EQ(joint.frames_used, 3);
  EXPECT_EQ(joint.frames_rejected, 0);
  const PoseError e = ComputePoseError(joint.cam_from_lidar, Truth());
  EXPECT_LT(e.rotation_deg, 0.35);
  EXPECT_LT(e.center_m, 0.08);
  for (const FrameCalibration& f : joint.frames) {
    EXPECT_TRUE(f.used) << f.id << ": " << f.result.failure_reason;
    EXPECT_LT(f.to_joint_deg, 0.6);  // each frame agrees with the joint estimate
  }
  // The joint correspondences are those of the frames together.
  int pooled = 0;
  for (const FrameCalibration& f : joint.frames) pooled += static_cast<int>(f.uv.size());
  EXPECT_EQ(joint.num_correspondences, pooled);
}

TEST_F(CalibrationTest, AnInconsistentFrameIsRejected) {
  const Eigen::Isometry3d init = Decalibrated(2.0, 0.2);
  std::vector<FrameCalibration> frames;
  for (int k : {0, 2, 4, 6}) frames.push_back(CalibrateFrame(Options(), Frame(k, init)));
  for (const FrameCalibration& f : frames) ASSERT_TRUE(f.result.success) << f.result.failure_reason;
  // Frame 6 "was taken after the sensor moved": its points are shifted 0.5 m in the LiDAR frame.
  Eigen::Isometry3d moved = Eigen::Isometry3d::Identity();
  moved.translation() = Eigen::Vector3d(0.0, 0.5, 0.0);
  for (Eigen::Vector3d& p : frames[3].p_in_lidar) p = moved * p;
  frames[3].result.cam_from_map = frames[3].result.cam_from_map * moved.inverse();
  const CalibrationResult r = CombineFrames(Options(), frames);
  ASSERT_NE(r.verdict, CalibrationVerdict::kUnreliable) << r.reason;
  EXPECT_TRUE(r.frames[3].outlier);
  EXPECT_EQ(r.frames_rejected, 1);
  EXPECT_EQ(r.frames_used, 3);
  EXPECT_LT(ComputePoseError(r.cam_from_lidar, Truth()).center_m, 0.05);

  // The report of this result: the verdict, every frame in the table, the outlier among the two
  // frames shown in detail, each with its five pictures.
  std::vector<CalibrationFrame> inputs;
  for (int k : {0, 2, 4, 6}) inputs.push_back(Frame(k, init));
  CalibrationRecord record;
  record.dataset = "synthetic street";
  record.matcher = "dense";
  record.init_source = "a test";
  record.result = r;
  ReportOptions report;
  report.detailed_samples = 2;
  const std::string page = CalibrationHtmlReport(report, {"calibrate --test", {}},
                                                 Options().localizer.render, record, inputs);
  EXPECT_NE(page.find("camreloc calibrate: synthetic street"), std::string::npos);
  EXPECT_NE(page.find(ToString(r.verdict)), std::string::npos);
  for (int k : {0, 2, 4, 6})
    EXPECT_NE(page.find(">frame" + std::to_string(k) + "<"), std::string::npos) << k;
  EXPECT_NE(page.find("<h3 id=\"frame-3\">frame6 (worst 1)</h3>"), std::string::npos);
  EXPECT_EQ(Count(page, "<img "), 2 * 5);
  EXPECT_EQ(Count(page, "<svg"), 4);
  EXPECT_NE(page.find("Left out: the other 2 frames"), std::string::npos);
  // Frames that are not the result's are refused.
  inputs.pop_back();
  test::ExpectError([&] { CalibrationHtmlReport(report, {}, {}, record, inputs); },
                    {"CalibrationHtmlReport", "3 frames for a result of 4"});
}

TEST_F(CalibrationTest, StartedAtTheTruthTheVerdictIsUnchanged) {
  // Measured: unchanged on 3 of these 4 frames (frame 3 ends 0.45 deg away: "improved").
  int unchanged = 0;
  for (int k : {1, 2, 3, 5}) {
    const CalibrationResult r = Calibrate(Options(), {Frame(k, Truth())});
    SCOPED_TRACE("frame " + std::to_string(k) + ": " + r.reason);
    EXPECT_NE(r.verdict, CalibrationVerdict::kUnreliable);
    EXPECT_TRUE(r.has_estimate);
    if (r.verdict != CalibrationVerdict::kUnchanged) continue;
    ++unchanged;
    // One frame resolves at best 1.8 deg / 0.51 m (3 sigma of the floors): not the default 0.5 deg
    // / 0.05 m, so the check cannot tell; at thresholds above that it calls the guess calibrated.
    const DecalibrationCheck c = CheckDecalibration(Options(), r);
    EXPECT_FALSE(c.decided) << c.reason;
    EXPECT_FALSE(c.decalibrated) << c.reason;
    EXPECT_NE(c.reason.find("resolves"), std::string::npos) << c.reason;
    EXPECT_GE(c.resolution_deg, 1.8 - 1e-9);
    EXPECT_GE(c.resolution_m, 0.51 - 1e-9);
    CalibrationOptions loose = Options();
    loose.check_rotation_deg = 2.0;
    loose.check_translation_m = 0.6;
    const DecalibrationCheck ok = CheckDecalibration(loose, r);
    EXPECT_TRUE(ok.decided) << ok.reason;
    EXPECT_FALSE(ok.decalibrated) << ok.reason;
  }
  EXPECT_GE(unchanged, 3);
}

TEST_F(CalibrationTest, AFeaturelessSceneIsUnreliable) {
  CalibrationFrame f = Frame(2, Decalibrated(3.0, 0.3));
  f.image.setTo(cv::Scalar::all(128));  // no texture
  auto flat = std::make_shared<PointCloud>();
  for (int i = 0; i < 20000; ++i)  // a featureless ground plane
    flat->Add(Eigen::Vector3f(2.0f + 0.01f * (i % 200), -10.0f + 0.1f * (i / 200), -1.7f), 0.5f);
  f.scan = flat;
  const CalibrationResult r = Calibrate(Options(), {f});
  EXPECT_EQ(r.verdict, CalibrationVerdict::kUnreliable);
  EXPECT_FALSE(r.reason.empty());
  const DecalibrationCheck c = CheckDecalibration(Options(), r);
  EXPECT_FALSE(c.decided);
  EXPECT_NE(c.reason.find("cannot tell"), std::string::npos);
}

TEST_F(CalibrationTest, BadInputGetsClearErrors) {
  test::ExpectError([] { Calibrate(Options(), {}); }, {"no frames"});
  CalibrationFrame empty = Frame(1, Truth());
  empty.scan = std::make_shared<PointCloud>();
  test::ExpectError([&] { Calibrate(Options(), {empty}); }, {"frame1", "no points"});
  CalibrationFrame small = Frame(1, Truth());
  small.image = cv::Mat(10, 10, CV_8UC1, cv::Scalar(0));
  test::ExpectError([&] { Calibrate(Options(), {small}); }, {"frame1", "image"});
  CalibrationFrame nan = Frame(1, Truth());
  nan.cam_from_lidar_init.translation().x() = NAN;
  test::ExpectError([&] { Calibrate(Options(), {nan}); }, {"frame1", "not finite"});
  CalibrationOptions bad = Options();
  bad.sigma_floor_deg = -1.0;
  test::ExpectError([&] { bad.Check(); }, {"CalibrationOptions.sigma_floor_deg"});
}

TEST(CalibrationIo, EveryOutputFormatRoundTrips) {
  const std::string dir = test::TempDir("CalibrationIo", "round_trip");
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = (Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()) *
                Eigen::AngleAxisd(-M_PI / 2, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  t.translation() = Eigen::Vector3d(0.27, -0.08, -1.2);
  const Camera camera = Camera::Pinhole(1242, 375, 721.5, 721.5, 609.6, 172.9);
  WriteKittiCalib(dir + "/calib.txt", camera, t);
  WriteOpenCalibExtrinsic(dir + "/top-to-front-extrinsic.json", t, "top", "front");
  WriteExtrinsicJson(dir + "/extrinsic.json", t);
  for (const std::string name : {"calib.txt", "top-to-front-extrinsic.json", "extrinsic.json"}) {
    const ExtrinsicGuess g = ReadExtrinsicGuess(dir + "/" + name);
    ASSERT_TRUE(g.common.has_value()) << name;
    EXPECT_LT((g.common->matrix() - t.matrix()).cwiseAbs().maxCoeff(), 1e-9) << name;
    EXPECT_LT((g.For("any", name).matrix() - t.matrix()).cwiseAbs().maxCoeff(), 1e-9) << name;
  }
  // The KITTI calib is a valid KITTI object calib: P2 is the camera.
  const KittiObjectCalib kitti = ReadKittiObjectCalib(dir + "/calib.txt");
  EXPECT_NEAR(kitti.P[2](0, 0), 721.5, 1e-9);
  // A frames JSON gives a guess per frame.
  Frame f;
  f.id = "a";
  f.image_path = dir + "/a.png";
  f.scan_path = dir + "/a.bin";
  f.camera = camera;
  f.cam_from_lidar = t;
  WriteFramesJson(dir + "/frames.json", {f});
  const ExtrinsicGuess frames = ReadExtrinsicGuess(dir + "/frames.json");
  EXPECT_FALSE(frames.common.has_value());
  EXPECT_LT((frames.For("a", "frames.json").matrix() - t.matrix()).cwiseAbs().maxCoeff(), 1e-9);
  test::ExpectError([&] { frames.For("b", "frames.json"); }, {"frames.json", "'b'"});
  // The quaternion form matches the matrix.
  const nlohmann::json j = ExtrinsicJson(t);
  const Eigen::Quaterniond q(j["quaternion_wxyz"][0].get<double>(), j["quaternion_wxyz"][1],
                             j["quaternion_wxyz"][2], j["quaternion_wxyz"][3]);
  EXPECT_LT((q.toRotationMatrix() - t.linear()).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(CalibrationIo, MalformedFilesNameTheFileAndField) {
  const std::string dir = test::TempDir("CalibrationIo", "malformed");
  test::ExpectError([&] { ReadExtrinsicGuess(dir + "/missing.json"); }, {"missing.json", "open"});
  test::WriteText(dir + "/empty.txt", "");
  test::ExpectError([&] { ReadExtrinsicGuess(dir + "/empty.txt"); }, {"empty.txt", "empty"});
  test::WriteText(dir + "/bad.json", "{\"cam_from_lidar\": [[1, 0, 0, 0], [0, 1, 0]]}");
  test::ExpectError([&] { ReadExtrinsicGuess(dir + "/bad.json"); }, {"bad.json", "cam_from_lidar"});
  test::WriteText(dir + "/scaled.json",
                  "{\"cam_from_lidar\": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}");
  test::ExpectError([&] { ReadExtrinsicGuess(dir + "/scaled.json"); },
                    {"scaled.json", "not a rotation"});
  test::WriteText(dir + "/nan.json",
                  "{\"cam_from_lidar\": [[1,0,0,\"x\"],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}");
  test::ExpectError([&] { ReadExtrinsicGuess(dir + "/nan.json"); }, {"nan.json", "not a number"});
  test::WriteText(dir + "/other.json", "{\"hello\": 1, \"world\": 2}");
  test::ExpectError([&] { ReadExtrinsicGuess(dir + "/other.json"); },
                    {"other.json", "no extrinsic"});
  test::WriteText(dir + "/calib.txt", "P2: 1 0 0 0 0 1 0 0 0 0 1 0\n");
  test::ExpectError([&] { ReadExtrinsicGuess(dir + "/calib.txt"); },
                    {"calib.txt", "Tr_velo_to_cam"});
  test::WriteText(dir + "/broken.json", "{\"cam_from_lidar\": ");
  test::ExpectError([&] { ReadExtrinsicGuess(dir + "/broken.json"); }, {"broken.json", "JSON"});
}

// Frames of a rig's cameras are grouped by camera: intrinsics and guesses that agree (a camera
// recalibrated another day) stay together; a camera turned 60 deg or moved 0.5 m is another one.
TEST(CalibrationGroups, FramesAreGroupedByCamera) {
  Camera camera;
  camera.width = 1242;
  camera.height = 375;
  camera.fx = camera.fy = 720.0;
  camera.cx = 621.0;
  camera.cy = 187.0;
  const Eigen::Isometry3d front = Eigen::Isometry3d(Eigen::Translation3d(0.0, -0.08, -0.27));
  const auto frame = [&](const std::string& id, const Eigen::Isometry3d& init, double fx) {
    CalibrationFrame f;
    f.id = id;
    f.camera = camera;
    f.camera.fx = f.camera.fy = fx;
    f.cam_from_lidar_init = init;
    return f;
  };
  const Eigen::Isometry3d left =
      Eigen::Isometry3d(Eigen::AngleAxisd(60.0 * M_PI / 180.0, Eigen::Vector3d::UnitY())) * front;
  const Eigen::Isometry3d day2 =
      Eigen::Isometry3d(Eigen::AngleAxisd(1.0 * M_PI / 180.0, Eigen::Vector3d::UnitX())) * front;
  const Eigen::Isometry3d moved = Eigen::Isometry3d(Eigen::Translation3d(0.5, 0.0, 0.0)) * front;
  const std::vector<CameraGroup> groups =
      GroupFramesByCamera({frame("front/000001", front, 720.0), frame("left/000001", left, 720.0),
                           frame("front/000002", day2, 727.0), frame("a", moved, 720.0),
                           frame("b", moved, 720.0), frame("front/000003", front, 900.0)});
  ASSERT_EQ(groups.size(), 4u);
  EXPECT_EQ(groups[0].name, "front");
  EXPECT_EQ(groups[0].frames, (std::vector<std::size_t>{0, 2}));
  EXPECT_EQ(groups[1].name, "left");
  EXPECT_EQ(groups[1].frames, (std::vector<std::size_t>{1}));
  EXPECT_EQ(groups[2].name, "camera_3");  // the ids share no component
  EXPECT_EQ(groups[2].frames, (std::vector<std::size_t>{3, 4}));
  EXPECT_EQ(groups[3].name, "front_2");  // another focal length: another camera, a unique name
  EXPECT_EQ(groups[3].frames, (std::vector<std::size_t>{5}));

  // Components shared at the same position name the group: the scene differs, the camera not.
  const std::vector<CameraGroup> dgp = GroupFramesByCamera(
      {frame("scene_01/CAMERA_01/1", front, 720.0), frame("scene_02/CAMERA_01/1", front, 720.0)});
  ASSERT_EQ(dgp.size(), 1u);
  EXPECT_EQ(dgp[0].name, "CAMERA_01");
  EXPECT_TRUE(GroupFramesByCamera({}).empty());
}

// The summary's literal metrics over hand-made trials.
TEST(CalibrationEval, SummaryOfHandMadeTrials) {
  auto frame = [](double e_r, double e_t_m, CalibrationVerdict v, bool detected, bool alarm) {
    CalibrationEvalFrame f;
    f.init_error.rotation_deg = 5.0;
    f.init_error.center_m = 1.0;
    f.error.rotation_deg = e_r;
    f.error.center_m = e_t_m;
    f.verdict = v;
    f.detected = detected;
    f.truth_checked = true;
    f.false_alarm = alarm;
    f.time_ms = 1000.0 * e_r;
    return f;
  };
  CalibrationEvalTrial t;
  t.frames = {frame(0.05, 0.01, CalibrationVerdict::kImproved, true, false),
              frame(0.4, 0.05, CalibrationVerdict::kImproved, true, true),
              frame(6.0, 2.0, CalibrationVerdict::kImproved, false, false),  // wrong "improved"
              frame(1.0, 0.1, CalibrationVerdict::kUnreliable, false, false)};
  t.joint_verdict = CalibrationVerdict::kImproved;
  t.joint_error.rotation_deg = 0.02;
  t.joint_error.center_m = 0.004;
  t.joint_detected = true;
  t.joint_truth_checked = true;
  const CalibrationEvalSummary s = SummarizeCalibrationTrials(32, {t});
  EXPECT_EQ(s.beams, 32);
  EXPECT_EQ(s.frames, 4);
  EXPECT_EQ(s.accepted, 3);
  EXPECT_DOUBLE_EQ(s.e_r_median_deg, 0.4);
  EXPECT_DOUBLE_EQ(s.e_t_median_cm, 5.0);
  EXPECT_DOUBLE_EQ(s.acc_5deg_2m, 0.5);
  EXPECT_DOUBLE_EQ(s.acc_0p5deg_0p1m, 0.5);
  EXPECT_DOUBLE_EQ(s.acc_0p1deg_0p02m, 0.25);
  EXPECT_EQ(s.improved, 3);
  EXPECT_DOUBLE_EQ(s.improved_right, 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(s.detection_rate, 0.5);
  EXPECT_DOUBLE_EQ(s.false_alarm_rate, 0.25);
  EXPECT_DOUBLE_EQ(s.joint_e_t_median_cm, 0.4);
  EXPECT_DOUBLE_EQ(s.joint_detection_rate, 1.0);
  EXPECT_DOUBLE_EQ(s.joint_false_alarm_rate, 0.0);
  EXPECT_DOUBLE_EQ(s.time_ms_median, 0.5 * (400.0 + 1000.0));

  // Its page: the summary row, the curves, one table row per frame and one for the joint estimate.
  CalibrationEvalReport report;
  report.dataset = "hand-made";
  report.trials = {t};
  report.trials[0].beams = 32;
  report.summaries = {s};
  const std::string page = CalibrationEvalHtmlReport({}, {"calibrate --evaluate", {}}, report);
  EXPECT_NE(page.find("camreloc calibrate --evaluate: hand-made"), std::string::npos);
  EXPECT_EQ(Count(page, "<svg"), 2);
  EXPECT_EQ(Count(page, "<td>unreliable</td>"), 1);
  EXPECT_EQ(Count(page, "<td>improved</td>"), 4);        // three frames and the joint estimate
  EXPECT_NE(page.find("0.667 (3)"), std::string::npos);  // improved right
  report.trials.clear();
  test::ExpectError([&] { CalibrationEvalHtmlReport({}, {}, report); }, {"no trials"});
}

}  // namespace
}  // namespace camreloc
