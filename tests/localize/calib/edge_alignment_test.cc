// Edge alignment of a scan with its image on synthetic frames with exact ground truth: a small
// decalibration pulled back (one frame and jointly), the score peaked at the truth, an unordered
// cloud left alone along its order (and paired in the image instead), a pull beyond the move limit
// refused, calibrate's joint estimate refined, and bad input.
#include "localize/calib/edge_alignment.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>

#include "localize/calib/calibration.h"
#include "localize/eval/pose_perturbation.h"
#include "localize/pose_metrics.h"
#include "map/render/renderer.h"
#include "map/synthetic/synthetic_dataset.h"
#include "test_support.h"

namespace camreloc {
namespace {

class EdgeAlignmentTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { world_ = new SyntheticWorld(test::StraightStreet(7, 8)); }
  static void TearDownTestSuite() {
    delete world_;
    world_ = nullptr;
  }
  static EdgeAlignmentOptions Options() {
    EdgeAlignmentOptions o;
    o.enabled = true;
    return o;
  }
  static Eigen::Isometry3d Truth() { return world_->cam_from_lidar(); }
  // The image whose edges lie where the scan's are at the truth: the scan rendered there as single
  // pixels, holes filled by the nearest (so a boundary lies half-way between two returns), its
  // intensity and log depth mixed. The synthetic camera images are not used: their shading and
  // textures give no edge at many of the scan's.
  static cv::Mat ImageOf(int k) {
    const Camera& camera = world_->options().camera;
    const auto scan = std::make_shared<const PointCloud>(world_->Scan(k).cloud);
    RenderOptions ro;
    ro.max_splat_radius_px = 0;
    const RenderedView v = Render(ro, camera, Truth(), {scan});
    cv::Mat gray(camera.height, camera.width, CV_8UC1, cv::Scalar(0));
    for (int y = 0; y < camera.height; ++y)
      for (int x = 0; x < camera.width; ++x) {
        const int i = v.filled_index.at<int>(y, x);
        const float d = v.filled_depth.at<float>(y, x);
        if (i < 0 || d <= 0.0f) continue;
        const double depth = std::clamp(std::log(d) / std::log(100.0), 0.0, 1.0);
        gray.at<std::uint8_t>(y, x) =
            cv::saturate_cast<std::uint8_t>(255.0 * (0.5 * scan->intensity[i] + 0.5 * depth));
      }
    return gray;
  }
  static EdgeTargetPtr Target(int k, const EdgeAlignmentOptions& o = Options()) {
    return std::make_shared<const EdgeTarget>(MakeEdgeTarget(o, world_->options().camera,
                                                             ImageOf(k), world_->Scan(k).cloud,
                                                             Truth(), "frame" + std::to_string(k)));
  }
  // A camera-frame correction that decalibrates the truth: turned about an oblique axis and moved.
  static Eigen::Isometry3d Offset(double deg, double m) {
    Eigen::Isometry3d c = Eigen::Isometry3d::Identity();
    c.linear() = Eigen::AngleAxisd(deg * M_PI / 180.0, Eigen::Vector3d(0.3, 1.0, 0.2).normalized())
                     .toRotationMatrix();
    c.translation() = m * Eigen::Vector3d(1.0, -0.4, 0.6).normalized();
    return c;
  }
  static SyntheticWorld* world_;
};
SyntheticWorld* EdgeAlignmentTest::world_ = nullptr;

TEST_F(EdgeAlignmentTest, TheScoreIsHighestAtTheTruth) {
  const EdgeTargetPtr t = Target(2);
  ASSERT_TRUE(t->usable) << t->reason;
  const int finest = static_cast<int>(Options().blur_px.size()) - 1;
  const double at_truth = EdgeScore(*t, finest, Truth());
  for (const auto& [deg, m] : {std::pair{0.5, 0.0}, {0.0, 0.1}, {0.3, 0.05}})
    EXPECT_LT(EdgeScore(*t, finest, Offset(deg, m) * Truth()), at_truth) << deg << " " << m;
}

TEST_F(EdgeAlignmentTest, JointAlignmentPullsASmallDecalibrationBack) {
  std::vector<EdgeTargetPtr> targets;
  std::vector<Eigen::Isometry3d> inits;
  for (int k : {1, 3, 5}) {
    targets.push_back(Target(k));
    inits.push_back(Truth());
  }
  const Eigen::Isometry3d start = Offset(0.6, 0.12);
  const EdgeAlignmentResult r = AlignEdges(Options(), targets, inits, start);
  ASSERT_TRUE(r.applied) << r.reason;
  EXPECT_EQ(r.frames, 3);
  EXPECT_GT(r.score_end, r.score_start);
  const PoseError e = ComputePoseError(r.correction * Truth(), Truth());
  // Measured: 0.14 deg / 1.1 cm, 785 evaluations, 0.25-0.4 s.
  EXPECT_LT(e.rotation_deg, 0.15);
  EXPECT_LT(e.center_m, 0.03);
}

TEST_F(EdgeAlignmentTest, OneFrameAlone) {
  const Eigen::Isometry3d start = Offset(0.5, 0.08);
  const EdgeAlignmentResult r = AlignEdges(Options(), {Target(2)}, {Truth()}, start);
  ASSERT_TRUE(r.applied) << r.reason;
  const PoseError e = ComputePoseError(r.correction * Truth(), Truth());
  // Measured: 0.16 deg / 3.5 cm (on these exact images; real frames alone drift, README).
  EXPECT_LT(e.rotation_deg, 0.25);
  EXPECT_LT(e.center_m, 0.05);
}

TEST_F(EdgeAlignmentTest, AnUnorderedCloudHasEdgesOnlyWhenPairedInTheImage) {
  PointCloud shuffled = world_->Scan(2).cloud;
  std::vector<std::size_t> order(shuffled.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::shuffle(order.begin(), order.end(), std::mt19937(5));
  PointCloud cloud;
  for (std::size_t i : order) cloud.Add(shuffled.points[i], shuffled.intensity[i]);
  const auto t = std::make_shared<const EdgeTarget>(MakeEdgeTarget(
      Options(), world_->options().camera, world_->Image(2).image, cloud, Truth(), "shuffled"));
  EXPECT_FALSE(t->usable);
  EXPECT_NE(t->reason.find("too few scan edges"), std::string::npos) << t->reason;
  const Eigen::Isometry3d start = Offset(0.5, 0.08);
  const EdgeAlignmentResult r = AlignEdges(Options(), {t}, {Truth()}, start);
  EXPECT_FALSE(r.applied);
  EXPECT_EQ(r.frames, 0);
  EXPECT_TRUE(r.correction.isApprox(start));
  // Paired in the image instead (each return with the first below it), the same cloud has edges.
  EdgeAlignmentOptions across = Options();
  across.across_deg = 2.0;
  const EdgeTarget a = MakeEdgeTarget(across, world_->options().camera, world_->Image(2).image,
                                      cloud, Truth(), "shuffled");
  EXPECT_TRUE(a.usable) << a.reason;
  EXPECT_GT(a.points_in_lidar.size(), 1000u);
}

TEST_F(EdgeAlignmentTest, APullBeyondTheMoveLimitIsRefused) {
  EdgeAlignmentOptions o = Options();
  o.max_move_deg = 0.05;  // the start is 0.5 deg off: the pull back exceeds this
  const Eigen::Isometry3d start = Offset(0.5, 0.0);
  const EdgeAlignmentResult r = AlignEdges(o, {Target(2, o)}, {Truth()}, start);
  EXPECT_FALSE(r.applied);
  EXPECT_NE(r.reason.find("not applied"), std::string::npos) << r.reason;
  EXPECT_GT(r.moved_deg, 0.05);
  EXPECT_TRUE(r.correction.isApprox(start));
}

TEST_F(EdgeAlignmentTest, CalibrateRefinesTheJointEstimate) {
  CalibrationOptions o;
  o.localizer.matcher.type = "dense";
  o.edges.enabled = true;
  std::vector<CalibrationFrame> frames;
  const Eigen::Isometry3d init = OffsetPrior(Truth(), 2.0, 0.2, Eigen::Vector3d::UnitZ());
  for (int k = 1; k <= o.edges.min_frames; ++k) {
    CalibrationFrame f;
    f.id = "frame" + std::to_string(k);
    f.camera = world_->options().camera;
    f.image = ImageOf(k);
    f.scan = std::make_shared<PointCloud>(world_->Scan(k).cloud);
    f.cam_from_lidar_init = init;
    frames.push_back(f);
  }
  const std::vector<FrameCalibration> per_frame = CalibrateFrames(o, frames);
  for (const FrameCalibration& f : per_frame) {
    EXPECT_TRUE(f.edges && f.edges->usable) << f.id;
    EXPECT_FALSE(f.edge_alignment.applied) << f.id;  // one frame alone is not aligned
  }
  const CalibrationResult r = CombineFrames(o, per_frame);
  ASSERT_EQ(r.verdict, CalibrationVerdict::kImproved) << r.reason;
  EXPECT_TRUE(r.edge_alignment.applied) << r.edge_alignment.reason;
  EXPECT_EQ(r.edge_alignment.frames, r.frames_used);
  CalibrationOptions off = o;
  off.edges.enabled = false;
  const CalibrationResult matched = CombineFrames(off, per_frame);
  ASSERT_TRUE(matched.has_estimate) << matched.reason;
  EXPECT_FALSE(matched.edge_alignment.applied);
  const PoseError e = ComputePoseError(r.cam_from_lidar, Truth());
  const PoseError e_matched = ComputePoseError(matched.cam_from_lidar, Truth());
  // Measured: the matches' joint 0.035 deg / 1.1 cm, with edges 0.12 deg / 0.5 cm (these images
  // suit the matcher: no gain in rotation here; on real drives, README "Calibration").
  EXPECT_LT(e_matched.center_m, 0.05);
  EXPECT_LT(e.rotation_deg, 0.15);
  EXPECT_LT(e.center_m, 0.03);
  // Fewer frames than min_frames: the matches' joint estimate, and the reason says why.
  const CalibrationResult two =
      CombineFrames(o, std::vector<FrameCalibration>(per_frame.begin(), per_frame.begin() + 2));
  EXPECT_FALSE(two.edge_alignment.applied);
  EXPECT_NE(two.edge_alignment.reason.find("edge alignment asks"), std::string::npos)
      << two.edge_alignment.reason;
}

TEST_F(EdgeAlignmentTest, AChangeTheEdgesDoNotSupportIsUnreliable) {
  // The frame's estimate from its true extrinsic, then moved 2.5 deg / 0.8 m as matches that
  // wandered off would move it: beyond the verdict's bounds, so "improved" on the matches alone.
  CalibrationOptions o;
  o.localizer.matcher.type = "dense";
  CalibrationFrame f;
  f.id = "frame2";
  f.camera = world_->options().camera;
  f.image = ImageOf(2);
  f.scan = std::make_shared<PointCloud>(world_->Scan(2).cloud);
  f.cam_from_lidar_init = Truth();
  FrameCalibration fc = CalibrateFrame(o, f);
  ASSERT_TRUE(fc.result.success) << fc.result.failure_reason;
  ASSERT_TRUE(fc.edges && fc.edges->usable);
  const Eigen::Isometry3d wander = OffsetPrior(Truth(), 2.5, 0.8, Eigen::Vector3d::UnitZ());
  fc.result.cam_from_map = wander;
  const CalibrationResult r = CombineFrames(o, {fc});
  EXPECT_EQ(r.verdict, CalibrationVerdict::kUnreliable) << r.reason;
  EXPECT_NE(r.reason.find("image edges agree with the guess"), std::string::npos) << r.reason;
  EXPECT_GT(r.edge_score_guess, r.edge_score_estimate);
  const DecalibrationCheck c = CheckDecalibration(o, r);
  EXPECT_FALSE(c.decided) << c.reason;
  EXPECT_FALSE(c.decalibrated) << c.reason;
  o.edges.compare = false;
  const CalibrationResult matches_only = CombineFrames(o, {fc});
  EXPECT_EQ(matches_only.verdict, CalibrationVerdict::kImproved) << matches_only.reason;
  // A real change the edges support stays "improved": the guess moved, the estimate true.
  o.edges.compare = true;
  FrameCalibration moved = fc;
  moved.cam_from_lidar_init = wander;
  moved.result.cam_from_map = Truth();
  const CalibrationResult real = CombineFrames(o, {moved});
  EXPECT_EQ(real.verdict, CalibrationVerdict::kImproved) << real.reason;
  EXPECT_GT(real.edge_score_estimate, real.edge_score_guess);
}

TEST_F(EdgeAlignmentTest, BadInputGetsClearErrors) {
  EdgeAlignmentOptions bad = Options();
  bad.blur_px.clear();
  test::ExpectError([&] { bad.Check(); }, {"EdgeAlignmentOptions.blur_px"});
  bad = Options();
  bad.neighbour_deg = NAN;
  test::ExpectError([&] { bad.Check(); }, {"EdgeAlignmentOptions.neighbour_deg"});
  const cv::Mat small(10, 10, CV_8UC1, cv::Scalar(0));
  test::ExpectError(
      [&] {
        MakeEdgeTarget(Options(), world_->options().camera, small, world_->Scan(2).cloud, Truth(),
                       "frame2");
      },
      {"frame2", "image is 10x10"});
  test::ExpectError([&] { AlignEdges(Options(), {Target(2)}, {}, Truth()); },
                    {"AlignEdges", "1 targets, 0 initial"});
  EdgeAlignmentOptions fewer = Options();
  fewer.blur_px = {2.0};
  test::ExpectError([&] { AlignEdges(fewer, {Target(2)}, {Truth()}, Truth()); },
                    {"frame2", "scales"});
  test::ExpectError(
      [&] {
        MakeEdgeTarget(Options(), world_->options().camera, ImageOf(2), world_->Scan(2).cloud,
                       Truth(), "frame2", {3});
      },
      {"frame2", "scale 3"});
}

TEST_F(EdgeAlignmentTest, ATargetOfOneScaleScoresAsTheFullOne) {
  const EdgeAlignmentOptions o = Options();
  const int scale = CompareScale(o);
  const EdgeTarget full = *Target(2);
  const EdgeTarget one = MakeEdgeTarget(o, world_->options().camera, ImageOf(2),
                                        world_->Scan(2).cloud, Truth(), "frame2", {scale});
  ASSERT_EQ(one.maps.size(), full.maps.size());
  for (std::size_t k = 0; k < one.maps.size(); ++k)
    EXPECT_EQ(one.maps[k].empty(), static_cast<int>(k) != scale);
  EXPECT_EQ(one.points_in_lidar.size(), full.points_in_lidar.size());
  for (const Eigen::Isometry3d& pose : {Truth(), Offset(0.5, 0.1) * Truth()})
    EXPECT_EQ(EdgeScore(one, scale, pose), EdgeScore(full, scale, pose));
  test::ExpectError([&] { EdgeScore(one, 0, Truth()); }, {"frame2", "no map of scale 0"});
}

}  // namespace
}  // namespace camreloc
