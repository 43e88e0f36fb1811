// The localizer on a small synthetic street with exact ground truth: pose recovery from
// +-10 deg / 1 m priors, honest failure for a place outside the map, malformed inputs.
#include "localize/localizer.h"

#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <filesystem>
#include <functional>
#include <limits>
#include <memory>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "localize/eval/pose_perturbation.h"
#include "localize/matchers/dense_matcher.h"
#include "map/store/tiled_map.h"
#include "map/synthetic/synthetic_dataset.h"
#include "test_support.h"

namespace camreloc {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

SyntheticDatasetOptions SmallWorldOptions() { return test::StraightStreet(3, 60); }

// Shared world and map (scans 0, 2, 4 in the map frame): built once for the whole binary.
class LocalizerTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    world_ = new SyntheticWorld(SmallWorldOptions());
    auto map = std::make_shared<PointCloud>();
    for (int frame : {0, 2, 4})
      map->Append(world_->Scan(frame).cloud, world_->map_from_lidar(frame));
    clouds_ = new std::vector<TilePtr>{map};
  }
  static void TearDownTestSuite() {
    delete world_;
    delete clouds_;
    world_ = nullptr;
    clouds_ = nullptr;
  }
  static LocalizerOptions Options() {
    LocalizerOptions o;
    o.up_in_map = world_->map_from_lidar(0).linear() * Eigen::Vector3d::UnitZ();
    return o;
  }
  // One hypothesis at the prior, no fallback or retry, and room for an estimate up to 12 m from
  // the prior (the along-view tests start 6-8 m off).
  static LocalizerOptions SingleHypothesisOptions() {
    LocalizerOptions o = Options();
    o.yaw_offsets_deg = {0.0};
    o.lateral_offsets_m = {0.0};
    o.fallback_hypotheses = 0;
    o.retry_forward_offsets_m.clear();
    o.max_correction_m = 12.0;
    return o;
  }
  static Eigen::Isometry3d CamFromMap(int frame) { return world_->map_from_cam(frame).inverse(); }
  // The true camera turned about the up axis and moved on the ground by (right, forward) metres.
  static Eigen::Isometry3d Prior(int frame, double yaw_deg, double right_m, double forward_m) {
    const Eigen::Vector3d up = Options().up_in_map;
    Eigen::Isometry3d map_from_cam = world_->map_from_cam(frame);
    Eigen::Vector3d right = map_from_cam.linear().col(0), forward = map_from_cam.linear().col(2);
    right = (right - right.dot(up) * up).normalized();
    forward = (forward - forward.dot(up) * up).normalized();
    map_from_cam.linear() = Eigen::AngleAxisd(yaw_deg * kDegToRad, up) * map_from_cam.linear();
    map_from_cam.translation() += right_m * right + forward_m * forward;
    return map_from_cam.inverse();
  }
  // Frame 2's image in the shared map from a prior turned 1 deg, `ahead_m` along the view and
  // `right_m` to the right.
  struct AheadQuery {
    static constexpr int frame = 2;
    MapSource map;
    cv::Mat image;
    Camera camera;
    Eigen::Isometry3d prior;
    LocalizationResult Run(const LocalizerOptions& o) const {
      return Localizer(o).Localize(map, camera, image, prior);
    }
  };
  static AheadQuery FrameAhead(double ahead_m, double right_m = 0.0) {
    return {MapSourceFromClouds(*clouds_), world_->Image(AheadQuery::frame).image,
            world_->options().camera, Prior(AheadQuery::frame, 1.0, right_m, ahead_m)};
  }
  // One hypothesis, a permissive verdict (12 inliers) whose reproduction runs only the starts
  // that look for a competing optimum (verify_forward_m / verify_lateral_m, set by the test).
  static LocalizerOptions CompetitorStartsOptions() {
    LocalizerOptions o = SingleHypothesisOptions();
    VerdictOptions verdict = VerdictOptions::Permissive();
    verdict.min_inliers = 12;
    verdict.verify = true;
    verdict.verify_yaw_deg = verdict.verify_shift_m = 0.0;
    verdict.verify_tolerance_deg = 1.0;
    verdict.verify_tolerance_m = 1.0;
    o.verdict = verdict;
    return o;
  }
  // Runs `q` with CompetitorStartsOptions, whose verdict accepts an estimate more than 1 m off;
  // then again with the competitor starts that far away (`set_starts_m` sets their offset):
  // the better-supported true pose replaces it. *with_starts: the options of the second run.
  static void ExpectStartsReplaceTheEstimate(
      const AheadQuery& q, const std::function<void(VerdictOptions*, double)>& set_starts_m,
      LocalizerOptions* with_starts) {
    const LocalizerOptions options = CompetitorStartsOptions();
    const LocalizationResult without = q.Run(options);
    ASSERT_TRUE(without.success) << without.failure_reason;
    const double off_m = ComputePoseError(without.cam_from_map, CamFromMap(q.frame)).center_m;
    ASSERT_GT(off_m, 1.0) << "the test needs an estimate accepted more than 1 m off";
    EXPECT_TRUE(std::isnan(without.along_competitor_m));  // the check did not run
    *with_starts = options;
    set_starts_m(&*with_starts->verdict, off_m);
    const LocalizationResult with = q.Run(*with_starts);
    ASSERT_TRUE(with.success) << with.failure_reason;
    EXPECT_LT(ComputePoseError(with.cam_from_map, CamFromMap(q.frame)).center_m, 0.2);
    EXPECT_GT(with.along_switch_m, 1.0);
    EXPECT_GT(with.num_inliers, without.num_inliers);
  }
  static SyntheticWorld* world_;
  static std::vector<TilePtr>* clouds_;
};
SyntheticWorld* LocalizerTest::world_ = nullptr;
std::vector<TilePtr>* LocalizerTest::clouds_ = nullptr;

TEST_F(LocalizerTest, RecoversPoseFromPaperPriors) {
  const Localizer localizer(Options());
  const MapSource map = MapSourceFromClouds(*clouds_);
  const int frame = 2;
  const cv::Mat image = world_->Image(frame).image;
  const Eigen::Isometry3d truth = CamFromMap(frame);
  struct Case {
    double yaw_deg, right_m, forward_m;
  };
  for (const Case& c :
       {Case{8.0, 0.7, 0.7}, Case{-9.5, -1.0, 0.0}, Case{4.0, 0.0, -1.0}, Case{-2.0, 0.6, -0.8}}) {
    const Eigen::Isometry3d prior = Prior(frame, c.yaw_deg, c.right_m, c.forward_m);
    const LocalizationResult r = localizer.Localize(map, world_->options().camera, image, prior);
    SCOPED_TRACE("prior yaw " + std::to_string(c.yaw_deg) + " deg, shift " +
                 std::to_string(c.right_m) + ", " + std::to_string(c.forward_m) +
                 " m: " + r.failure_reason);
    ASSERT_TRUE(r.success);
    const PoseError e = ComputePoseError(r.cam_from_map, truth);
    EXPECT_LT(e.rotation_deg, 0.5);
    EXPECT_LT(e.center_m, 0.2);
    EXPECT_GE(r.num_inliers, VerdictOptions{}.min_inliers);
    EXPECT_EQ(r.inlier_mask.size(), r.matches.size());
    EXPECT_GT(r.timings.total_ms, 0.0);
  }
}

// The hypotheses' rounds and the verdict's refinements from its starts run side by side on the
// worker threads: with a matcher whose results do not depend on the thread count (dense), one
// thread and two give the same result, field by field, with and without the starts that look for
// a competing optimum.
TEST_F(LocalizerTest, RoundsSideBySideGiveTheSameResultAsOneAtATime) {
  LocalizerOptions with_starts = Options();
  VerdictOptions verdict;
  verdict.verify_forward_m = 1.5;
  verdict.verify_lateral_m = 1.0;
  with_starts.verdict = verdict;
  const MapSource map = MapSourceFromClouds(*clouds_);
  const int frame = 2;
  const cv::Mat image = world_->Image(frame).image;
  const Eigen::Isometry3d prior = Prior(frame, 8.0, 0.7, 0.7);
  const int threads = omp_get_max_threads();
  for (const LocalizerOptions& options : {Options(), with_starts}) {
    const Localizer localizer(options);
    omp_set_num_threads(1);
    const LocalizationResult one = localizer.Localize(map, world_->options().camera, image, prior);
    omp_set_num_threads(2);
    const LocalizationResult two = localizer.Localize(map, world_->options().camera, image, prior);
    omp_set_num_threads(threads);
    ASSERT_TRUE(one.success) << one.failure_reason;
    EXPECT_EQ(one.success, two.success);
    EXPECT_TRUE(one.cam_from_map.matrix() == two.cam_from_map.matrix());
    EXPECT_EQ(one.num_inliers, two.num_inliers);
    EXPECT_EQ(one.num_matches, two.num_matches);
    EXPECT_EQ(one.hypothesis, two.hypothesis);
    EXPECT_EQ(one.iterations, two.iterations);
    EXPECT_EQ(one.reproduction_deg, two.reproduction_deg);
    EXPECT_EQ(one.reproduction_m, two.reproduction_m);
    EXPECT_EQ(one.along_competitor_inliers, two.along_competitor_inliers);
  }
}

// The verdict's starts along the view and sideways run one round first and the rest only when that
// round has VerdictOptions::verify_screen_ratio of the estimate's inliers: a start that goes on is
// refined exactly as one that was never screened, and one screened out is no competitor.
TEST_F(LocalizerTest, ScreenedCompetitorStartsGoOnAsUnscreenedOnes) {
  const MapSource map = MapSourceFromClouds(*clouds_);
  const int frame = 2;
  const cv::Mat image = world_->Image(frame).image;
  const Eigen::Isometry3d prior = Prior(frame, 8.0, 0.7, 0.7);
  const auto run = [&](double screen_ratio) {
    LocalizerOptions options = Options();
    VerdictOptions verdict;
    verdict.verify_forward_m = 1.5;
    verdict.verify_lateral_m = 1.0;
    verdict.verify_screen_ratio = screen_ratio;
    options.verdict = verdict;
    return Localizer(options).Localize(map, world_->options().camera, image, prior);
  };
  const LocalizationResult unscreened = run(0.0), all_go_on = run(1e-9), none = run(100.0);
  ASSERT_TRUE(unscreened.success) << unscreened.failure_reason;
  ASSERT_GT(unscreened.along_competitor_inliers, 0);   // the starts landed elsewhere
  ASSERT_TRUE(std::isnan(unscreened.along_switch_m));  // and did not replace the estimate
  EXPECT_TRUE(all_go_on.cam_from_map.matrix() == unscreened.cam_from_map.matrix());
  EXPECT_EQ(all_go_on.along_competitor_inliers, unscreened.along_competitor_inliers);
  EXPECT_EQ(all_go_on.along_competitor_m, unscreened.along_competitor_m);
  ASSERT_TRUE(none.success) << none.failure_reason;
  EXPECT_TRUE(none.cam_from_map.matrix() == unscreened.cam_from_map.matrix());
  EXPECT_EQ(none.along_competitor_inliers, 0);
  EXPECT_EQ(none.along_competitor_m, 0.0);  // the starts ran, none is a competitor
}

// A matcher that fails inside a hypothesis's round (on a worker thread): the error reaches the
// caller as the matcher threw it.
TEST_F(LocalizerTest, AMatcherErrorInAHypothesisRoundReachesTheCaller) {
  struct FailingMatcher : Matcher {
    std::string name() const override { return "failing_test"; }
    std::vector<Match> FindMatches(const RenderedView&, const cv::Mat&,
                                   const MatchRequest&) const override {
      throw std::runtime_error("failing_test: no matches today");
    }
  };
  RegisterMatcherType("failing_test",
                      [](const MatcherOptions&) { return std::make_unique<FailingMatcher>(); });
  LocalizerOptions options = Options();
  options.matcher.type = "failing_test";
  options.finish_matcher = "none";
  const Localizer localizer(options);
  const MapSource map = MapSourceFromClouds(*clouds_);
  test::ExpectError(
      [&] {
        localizer.Localize(map, world_->options().camera, world_->Image(2).image,
                           Prior(2, 8.0, 0.7, 0.7));
      },
      {"failing_test: no matches today"});
}

// Angular resolution: a camera with three times the reference focal length (and image size) is
// matched at the reference's pixels per degree, at a third of the image scale, and localizes as
// the reference camera does; cameras within the tolerance keep the nominal scales.
TEST_F(LocalizerTest, AHighResolutionCameraIsMatchedAtTheReferenceFocalLength) {
  const Camera& camera = world_->options().camera;  // KITTI's: 721.5 px
  const LocalizerOptions options = Options();
  EXPECT_EQ(FocalNormalization(options, camera), 1.0);
  const Camera large = camera.Scaled(3.0);
  EXPECT_NEAR(FocalNormalization(options, large), 3.0 * 721.5377 / 720.0, 1e-9);
  EXPECT_NEAR(FocalNormalization(options, camera.Scaled(0.5)), 0.5 * 721.5377 / 720.0, 1e-9);
  LocalizerOptions off = options;
  off.reference_focal_px = 0.0;
  EXPECT_EQ(FocalNormalization(off, large), 1.0);

  const int frame = 2;
  cv::Mat image;
  cv::resize(world_->Image(frame).image, image, cv::Size(large.width, large.height), 0, 0,
             cv::INTER_LINEAR);
  const MapSource map = MapSourceFromClouds(*clouds_);
  const Localizer localizer(options);
  for (const double yaw_deg : {8.0, -6.0}) {
    const LocalizationResult r =
        localizer.Localize(map, large, image, Prior(frame, yaw_deg, 0.7, -0.5));
    SCOPED_TRACE("prior yaw " + std::to_string(yaw_deg) + " deg: " + r.failure_reason);
    ASSERT_TRUE(r.success);
    const PoseError e = ComputePoseError(r.cam_from_map, CamFromMap(frame));
    EXPECT_LT(e.rotation_deg, 0.5);
    EXPECT_LT(e.center_m, 0.2);
    // The final round ran at the reference camera's resolution (scale 0.5 of 1242 px).
    EXPECT_NEAR(r.match_scale, 0.5 / FocalNormalization(options, large), 1e-9);
  }
}

// A prior 2 m off sideways, beyond what the only primary hypothesis (no shift) recovers: its pose
// has support but is rejected; the fallback's sideways hypotheses find the true pose, and the
// result names the fallback hypothesis that won.
TEST_F(LocalizerTest, FallbackHypothesesRecoverALargeSidewaysError) {
  LocalizerOptions options = Options();
  options.yaw_offsets_deg = {0.0};
  options.lateral_offsets_m = {0.0};
  options.fallback_lateral_offsets_m = {-2.0, 2.0};
  options.retry_forward_offsets_m.clear();  // the fallback alone
  const MapSource map = MapSourceFromClouds(*clouds_);
  const int frame = 2;
  const cv::Mat image = world_->Image(frame).image;
  for (const double right_m : {2.0, -2.0}) {
    SCOPED_TRACE("prior 1 deg, " + std::to_string(right_m) + " m sideways");
    const Eigen::Isometry3d prior = Prior(frame, 1.0, right_m, 0.0);
    options.fallback_hypotheses = 0;
    const LocalizationResult without =
        Localizer(options).Localize(map, world_->options().camera, image, prior);
    EXPECT_FALSE(without.success);
    EXPECT_GE(without.num_inliers, VerdictOptions{}.min_inliers) << without.failure_reason;
    options.fallback_hypotheses = 2;
    const LocalizationResult with =
        Localizer(options).Localize(map, world_->options().camera, image, prior);
    ASSERT_TRUE(with.success) << with.failure_reason;
    EXPECT_GE(with.hypothesis, 1);  // 0 is the primary hypothesis
    const PoseError e = ComputePoseError(with.cam_from_map, CamFromMap(frame));
    EXPECT_LT(e.rotation_deg, 0.5);
    EXPECT_LT(e.center_m, 0.2);
  }
}

// A prior metres off along the view: the hypotheses along the view (forward_offsets_m, or the
// retry's when the first ones pass nothing) start from a render near the camera. The hypothesis
// index counts yaw, lateral, then forward offsets; the retry's follow the fallback's.
TEST_F(LocalizerTest, HypothesesAlongTheViewRecoverALargeForwardError) {
  LocalizerOptions options = SingleHypothesisOptions();
  const AheadQuery q = FrameAhead(8.0);  // 8 m ahead of the camera
  const int frame = q.frame;
  const LocalizationResult without = q.Run(options);
  EXPECT_FALSE(without.success &&
               ComputePoseError(without.cam_from_map, CamFromMap(frame)).center_m < 0.2)
      << "the test needs a prior the single hypothesis does not recover";
  const auto expect_true_pose = [&](const LocalizationResult& r, int hypothesis) {
    ASSERT_TRUE(r.success) << r.failure_reason;
    EXPECT_EQ(r.hypothesis, hypothesis);
    const PoseError e = ComputePoseError(r.cam_from_map, CamFromMap(frame));
    EXPECT_LT(e.rotation_deg, 0.5);
    EXPECT_LT(e.center_m, 0.2);
  };
  LocalizerOptions grid = options;
  grid.forward_offsets_m = {0.0, -8.0};
  expect_true_pose(q.Run(grid), 1);
  LocalizerOptions retry = options;
  retry.retry_forward_offsets_m = {8.0, -8.0};
  // 1 primary hypothesis, 2 fallback ones (yaw x fallback_lateral_offsets_m), then the retry's.
  expect_true_pose(q.Run(retry), 1 + 2 + 1);
  retry.retry_hypotheses = 0;
  EXPECT_EQ(q.Run(retry).success, without.success);
}

// Starts along the view in the verdict: an estimate that a permissive verdict accepts metres off
// along the view is replaced by the better-supported pose a start along the view lands on; the
// true pose keeps itself (the starts land back on it or on weaker poses).
TEST_F(LocalizerTest, VerdictStartsAlongTheViewReplaceAWeakerEstimate) {
  const AheadQuery q = FrameAhead(6.0);  // 6 m ahead of the camera
  const int frame = q.frame;
  LocalizerOptions along;
  ExpectStartsReplaceTheEstimate(
      q, [](VerdictOptions* v, double off_m) { v->verify_forward_m = off_m; }, &along);
  if (HasFatalFailure()) return;
  // From a paper-protocol prior the true pose stays: no switch, the check measured.
  const LocalizationResult near =
      Localizer(along).Localize(q.map, q.camera, q.image, Prior(frame, 3.0, 0.4, -0.5));
  ASSERT_TRUE(near.success) << near.failure_reason;
  EXPECT_LT(ComputePoseError(near.cam_from_map, CamFromMap(frame)).center_m, 0.2);
  EXPECT_TRUE(std::isnan(near.along_switch_m));
  EXPECT_FALSE(std::isnan(near.along_competitor_m));
}

// Sideways starts in the verdict (VerdictOptions::verify_lateral_m): a prior 1.5 m to the side
// holds a weaker consensus of its own (accepted 1.6 m / 2.3 deg off by a permissive verdict), and
// a start that far sideways of it lands on the better-supported true pose, which replaces it.
TEST_F(LocalizerTest, VerdictStartsSidewaysReplaceAWeakerEstimate) {
  LocalizerOptions sideways;
  ExpectStartsReplaceTheEstimate(
      FrameAhead(0.0, 1.5),  // 1.5 m to the right of the camera
      [](VerdictOptions* v, double off_m) { v->verify_lateral_m = off_m; }, &sideways);
}

// A matcher on a coarse grid, as the learned one is: dense's matches with the query pixel moved to
// the centre of its 8 px cell (view pixels), and the matching noise that grid implies.
class GridMatcher : public Matcher {
 public:
  static constexpr double kCellPx = 8.0;
  std::string name() const override { return "test_grid"; }
  std::vector<Match> FindMatches(const RenderedView& view, const cv::Mat& query_gray,
                                 const MatchRequest& request) const override {
    return Snap(dense_.FindMatches(view, query_gray, request));
  }
  std::shared_ptr<const PreparedQuery> Prepare(const cv::Mat& query_gray) const override {
    return dense_.Prepare(query_gray);
  }
  std::vector<Match> FindMatchesPrepared(const RenderedView& view, const PreparedQuery& query,
                                         const MatchRequest& request) const override {
    return Snap(dense_.FindMatchesPrepared(view, query, request));
  }
  double MatchNoisePx(const RenderedView&, const MatchRequest&) const override {
    return kCellPx / std::sqrt(12.0);
  }

 private:
  static std::vector<Match> Snap(std::vector<Match> matches) {
    for (Match& m : matches)
      m.query_px = ((m.query_px / kCellPx).array().floor() + 0.5).matrix() * kCellPx;
    return matches;
  }
  DenseMatcher dense_{DenseMatcherOptions{}};
};

// A failed localization whose finishing matcher `finisher` verified no pose.
void ExpectFinishVerifiedNoPose(const LocalizationResult& r, const std::string& finisher) {
  EXPECT_FALSE(r.success);
  EXPECT_NE(r.failure_reason.find("finishing matcher (" + finisher + ") verified no pose"),
            std::string::npos)
      << r.failure_reason;
}

// The cascade: a grid matcher brings the pose into range, the dense matcher finishes it at full
// resolution; the verdict judges the finishing matcher's estimate, which is closer to the truth.
TEST_F(LocalizerTest, FinishingMatcherRefinesACoarseGridEstimate) {
  RegisterMatcherType("test_grid", [](const MatcherOptions&) -> std::unique_ptr<Matcher> {
    return std::make_unique<GridMatcher>();
  });
  LocalizerOptions options = Options();
  options.matcher.type = "test_grid";
  options.verdict = VerdictOptions{};
  options.verdict->verify = false;  // the grid estimates: the same verdict, without the replay
  const MapSource map = MapSourceFromClouds(*clouds_);
  const int frame = 2;
  const cv::Mat image = world_->Image(frame).image;
  const Camera& camera = world_->options().camera;
  double grid_error_deg = 0.0, finished_error_deg = 0.0;
  for (const double yaw_deg : {4.0, -3.0}) {
    SCOPED_TRACE("prior yaw " + std::to_string(yaw_deg) + " deg, 0.5 m sideways");
    const Eigen::Isometry3d prior = Prior(frame, yaw_deg, 0.5, 0.0);
    options.finish_matcher.clear();
    const LocalizationResult grid = Localizer(options).Localize(map, camera, image, prior);
    ASSERT_GE(grid.num_inliers, 4) << grid.failure_reason;
    EXPECT_EQ(grid.final_matcher, "test_grid");
    options.finish_matcher = "dense";
    const LocalizationResult finished = Localizer(options).Localize(map, camera, image, prior);
    ASSERT_TRUE(finished.success) << finished.failure_reason;
    EXPECT_EQ(finished.final_matcher, "dense");
    EXPECT_EQ(finished.finish_start, kFinishFromEstimate);
    EXPECT_TRUE(grid.finish_start.empty());
    EXPECT_EQ(grid.timings.finish_ms, 0.0);
    EXPECT_GT(finished.timings.finish_ms, 0.0);
    EXPECT_LT(finished.timings.finish_ms, finished.timings.total_ms);
    EXPECT_GT(finished.iterations, grid.iterations);
    const PoseError e = ComputePoseError(finished.cam_from_map, CamFromMap(frame));
    EXPECT_LT(e.rotation_deg, 0.3);
    EXPECT_LT(e.center_m, 0.1);
    grid_error_deg += ComputePoseError(grid.cam_from_map, CamFromMap(frame)).rotation_deg;
    finished_error_deg += e.rotation_deg;
  }
  EXPECT_LT(finished_error_deg, 0.5 * grid_error_deg);
  // A finishing matcher that finds nothing: the grid estimate is the last estimate, and it is
  // judged (and accepted, as above without a finish) only with judge_first_when_finish_fails.
  RegisterMatcherType("test_blind", [](const MatcherOptions&) -> std::unique_ptr<Matcher> {
    class Blind : public Matcher {
     public:
      std::string name() const override { return "test_blind"; }
      std::vector<Match> FindMatches(const RenderedView&, const cv::Mat&,
                                     const MatchRequest&) const override {
        return {};
      }
    };
    return std::make_unique<Blind>();
  });
  options.finish_matcher = "test_blind";
  const Eigen::Isometry3d prior = Prior(frame, 4.0, 0.5, 0.0);
  const LocalizationResult blind = Localizer(options).Localize(map, camera, image, prior);
  ExpectFinishVerifiedNoPose(blind, "test_blind");
  EXPECT_EQ(blind.final_matcher, "test_grid");
  EXPECT_GT(blind.num_inliers, 0);
  options.judge_first_when_finish_fails = true;
  const LocalizationResult judged = Localizer(options).Localize(map, camera, image, prior);
  EXPECT_EQ(judged.final_matcher, "test_grid");
  EXPECT_EQ(judged.failure_reason.find("finishing matcher"), std::string::npos);
  options.judge_first_when_finish_fails = false;
  LocalizerOptions bad = options;
  bad.finish_matcher = "nope";
  try {
    Localizer{bad};
    ADD_FAILURE() << "an unknown finishing matcher did not throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("finish_matcher"), std::string::npos) << e.what();
  }
  bad = options;
  bad.finish_scale = 0.0;
  EXPECT_THROW(Localizer{bad}, std::invalid_argument);
}

// The finishing rounds render with their own splat spacing (finish_surface_spacing_m: smaller
// splats cover fewer pixels); 0 keeps the first matcher's render.surface_spacing_m.
TEST_F(LocalizerTest, FinishingRoundsRenderWithTheirOwnSplatSpacing) {
  RegisterMatcherType("test_grid", [](const MatcherOptions&) -> std::unique_ptr<Matcher> {
    return std::make_unique<GridMatcher>();
  });
  // The dense matcher, counting the rendered pixels of every view it is given.
  class CountingDense : public Matcher {
   public:
    explicit CountingDense(std::shared_ptr<std::vector<int>> pixels) : pixels_(std::move(pixels)) {}
    std::string name() const override { return "test_counting_dense"; }
    std::vector<Match> FindMatches(const RenderedView& view, const cv::Mat& query_gray,
                                   const MatchRequest& request) const override {
      pixels_->push_back(cv::countNonZero(view.depth > 0.0f));
      return dense_.FindMatches(view, query_gray, request);
    }

   private:
    std::shared_ptr<std::vector<int>> pixels_;
    DenseMatcher dense_{DenseMatcherOptions{}};
  };
  const auto pixels = std::make_shared<std::vector<int>>();  // outlives the test in the registry
  RegisterMatcherType("test_counting_dense",
                      [pixels](const MatcherOptions&) -> std::unique_ptr<Matcher> {
                        return std::make_unique<CountingDense>(pixels);
                      });
  LocalizerOptions options = Options();
  options.matcher.type = "test_grid";
  options.finish_matcher = "test_counting_dense";
  options.verdict = VerdictOptions{};
  options.verdict->verify = false;
  options.finish_verdict = options.verdict;
  options.render.surface_spacing_m = 0.1;
  const MapSource map = MapSourceFromClouds(*clouds_);
  const int frame = 2;
  const Eigen::Isometry3d prior = Prior(frame, 3.0, 0.3, 0.0);
  const auto mean_pixels = [&](double finish_spacing_m) {
    pixels->clear();
    options.finish_surface_spacing_m = finish_spacing_m;
    const LocalizationResult r = Localizer(options).Localize(map, world_->options().camera,
                                                             world_->Image(frame).image, prior);
    EXPECT_TRUE(r.success) << r.failure_reason;
    EXPECT_EQ(r.final_matcher, "test_counting_dense");
    EXPECT_FALSE(pixels->empty());
    double sum = 0.0;
    for (const int n : *pixels) sum += n;
    return pixels->empty() ? 0.0 : sum / static_cast<double>(pixels->size());
  };
  const double same = mean_pixels(0.0), finer = mean_pixels(0.05);
  EXPECT_GT(same, 0.0);
  EXPECT_LT(finer, 0.95 * same) << "finishing renders with 0.05 m splats cover " << finer
                                << " pixels, with the first matcher's 0.1 m " << same;
  LocalizerOptions bad = options;
  bad.finish_surface_spacing_m = -0.1;
  test::ExpectError([&] { Localizer{bad}; }, {"finish_surface_spacing_m"});
  bad.finish_surface_spacing_m = NAN;
  test::ExpectError([&] { Localizer{bad}; }, {"finish_surface_spacing_m"});
}

// An oracle matcher: each rendered point's pixel in the view, paired with its projection in a
// camera at `target` (cam_from_map); the PnP of its matches gives `target` wherever the view is.
// `capture_m` > 0: it finds nothing in views rendered farther than that from `target` (a matcher
// with a short capture range); `capture_deg` > 0: nor in views turned farther than that from it.
class OracleMatcher : public Matcher {
 public:
  OracleMatcher(std::string name, const Eigen::Isometry3d& target, double capture_m,
                double capture_deg = 0.0)
      : name_(std::move(name)), target_(target), capture_m_(capture_m), capture_deg_(capture_deg) {}
  std::string name() const override { return name_; }
  std::vector<Match> FindMatches(const RenderedView& view, const cv::Mat&,
                                 const MatchRequest&) const override {
    std::vector<Match> out;
    const PoseError from_target = ComputePoseError(view.cam_from_map, target_);
    if (capture_m_ > 0.0 && from_target.center_m > capture_m_) return out;
    if (capture_deg_ > 0.0 && from_target.rotation_deg > capture_deg_) return out;
    for (int v = 4; v < view.camera.height; v += 12) {
      for (int u = 4; u < view.camera.width; u += 12) {
        Eigen::Vector3f p;
        if (!view.PointAt(u, v, false, &p, nullptr)) continue;
        Eigen::Vector2d uv;
        if (!view.camera.Project(target_ * p.cast<double>(), &uv) || !view.camera.InImage(uv))
          continue;
        out.push_back(Match{Eigen::Vector2d(u, v), uv, 1.0});
      }
    }
    return out;
  }

 private:
  std::string name_;
  Eigen::Isometry3d target_;
  double capture_m_, capture_deg_;
};

// A prior pitched 7 deg down, beyond a matcher that finds nothing in views turned more than 4 deg
// from the truth: no yaw hypothesis verifies anything; with the tilt unknown, the pitched
// hypotheses do. With the tilt known (a vehicle's), none are tried.
TEST_F(LocalizerTest, TiltHypothesesCoverAnUnknownTilt) {
  const int frame = 2;
  const Eigen::Isometry3d truth = CamFromMap(frame);
  RegisterMatcherType("test_narrow", [truth](const MatcherOptions&) {
    return std::unique_ptr<Matcher>(new OracleMatcher("test_narrow", truth, 0.0, 4.0));
  });
  LocalizerOptions options = Options();
  options.matcher.type = "test_narrow";
  options.finish_matcher = "none";
  options.verdict = VerdictOptions{};
  Eigen::Isometry3d prior = Prior(frame, 2.0, 0.3, 0.0);
  prior.linear() = Eigen::AngleAxisd(7.0 * kDegToRad, Eigen::Vector3d::UnitX()) * prior.linear();
  prior.translation() =
      Eigen::AngleAxisd(7.0 * kDegToRad, Eigen::Vector3d::UnitX()) * prior.translation();
  const MapSource map = MapSourceFromClouds(*clouds_);
  const cv::Mat image = world_->Image(frame).image;
  const Camera& camera = world_->options().camera;
  const LocalizationResult without = Localizer(options).Localize(map, camera, image, prior);
  EXPECT_FALSE(without.success);
  EXPECT_NE(without.failure_reason.find("no hypothesis verified"), std::string::npos)
      << without.failure_reason;
  options.tilt_offsets_deg = {-6.0, 6.0};
  const LocalizationResult with = Localizer(options).Localize(map, camera, image, prior);
  ASSERT_TRUE(with.success) << with.failure_reason;
  const PoseError e = ComputePoseError(with.cam_from_map, truth);
  EXPECT_LT(e.rotation_deg, 0.1);
  EXPECT_LT(e.center_m, 0.05);
  // Yaw-major, then the tilts: none, pitch -6, pitch +6, roll -6, roll +6.
  EXPECT_EQ(with.hypothesis % 5, 1) << with.hypothesis;
  options.prior_tilt_sigma_deg = 0.1;  // known: no tilt hypotheses
  EXPECT_FALSE(Localizer(options).Localize(map, camera, image, prior).success);
  LocalizerOptions bad = Options();
  bad.tilt_offsets_deg = {std::numeric_limits<double>::quiet_NaN()};
  EXPECT_THROW(Localizer{bad}, std::invalid_argument);
  bad.tilt_offsets_deg = {50.0};
  EXPECT_THROW(Localizer{bad}, std::invalid_argument);
}

// The cascade when the first matcher's estimate drifted along the camera's viewing direction
// (the part of the pose distant points constrain least) out of the finishing matcher's capture
// range: the finish verifies no pose there, and with finish_forward_offsets_m it starts again
// along that direction and finds the truth.
TEST_F(LocalizerTest, FinishStartsAgainAlongTheViewingDirection) {
  const int frame = 2;
  const Eigen::Isometry3d truth = CamFromMap(frame);
  const Eigen::Isometry3d drifted = Prior(frame, 0.0, 0.0, 2.3);  // 2.3 m ahead of the truth
  RegisterMatcherType("test_drifted", [drifted](const MatcherOptions&) {
    return std::unique_ptr<Matcher>(new OracleMatcher("test_drifted", drifted, 0.0));
  });
  RegisterMatcherType("test_short_range", [truth](const MatcherOptions&) {
    return std::unique_ptr<Matcher>(new OracleMatcher("test_short_range", truth, 0.6));
  });
  LocalizerOptions options = Options();
  options.finish_forward_offsets_m.clear();
  options.matcher.type = "test_drifted";
  options.finish_matcher = "test_short_range";
  options.verdict = VerdictOptions{};
  options.finish_verdict = VerdictOptions{};
  const MapSource map = MapSourceFromClouds(*clouds_);
  const cv::Mat image = world_->Image(frame).image;
  const Camera& camera = world_->options().camera;
  const Eigen::Isometry3d prior = Prior(frame, 5.0, 0.5, 0.5);
  const LocalizationResult stuck = Localizer(options).Localize(map, camera, image, prior);
  ExpectFinishVerifiedNoPose(stuck, "test_short_range");
  EXPECT_LT(ComputePoseError(stuck.cam_from_map, drifted).center_m, 0.05);
  options.finish_forward_offsets_m = {-3.0, -2.0, -1.0, 1.0, 2.0, 3.0};
  const LocalizationResult found = Localizer(options).Localize(map, camera, image, prior);
  ASSERT_TRUE(found.success) << found.failure_reason;
  EXPECT_EQ(found.final_matcher, "test_short_range");
  EXPECT_EQ(found.finish_start, kFinishAlongView);
  const PoseError e = ComputePoseError(found.cam_from_map, truth);
  EXPECT_LT(e.rotation_deg, 0.1);  // the view's pixels hold the splatted points: some noise
  EXPECT_LT(e.center_m, 0.05);
  // Only the best-supported start refined in full: the one within the capture range.
  options.finish_forward_full_starts = 1;
  const LocalizationResult first = Localizer(options).Localize(map, camera, image, prior);
  ASSERT_TRUE(first.success) << first.failure_reason;
  EXPECT_LT(ComputePoseError(first.cam_from_map, truth).center_m, 0.05);
  options.finish_forward_full_starts = 2;
  // The starts' first round at full resolution as well (the default screens at half).
  options.finish_forward_screen_scale = 1.0;
  const LocalizationResult screened = Localizer(options).Localize(map, camera, image, prior);
  ASSERT_TRUE(screened.success) << screened.failure_reason;
  EXPECT_EQ(screened.finish_start, kFinishAlongView);
  EXPECT_LT(ComputePoseError(screened.cam_from_map, truth).center_m, 0.05);
  options.finish_forward_screen_scale = LocalizerOptions{}.finish_forward_screen_scale;
  // Offsets that never come within the capture range: no pose, as without them.
  options.finish_forward_offsets_m = {1.0, 2.0};
  EXPECT_FALSE(Localizer(options).Localize(map, camera, image, prior).success);
  LocalizerOptions bad = options;
  bad.finish_forward_offsets_m = {1.0, 0.0};
  EXPECT_THROW(Localizer{bad}, std::invalid_argument);
  bad.finish_forward_offsets_m = {std::numeric_limits<double>::quiet_NaN()};
  EXPECT_THROW(Localizer{bad}, std::invalid_argument);
  bad = options;
  bad.finish_forward_full_starts = 0;
  EXPECT_THROW(Localizer{bad}, std::invalid_argument);
  bad = options;
  for (const double screen_scale : {0.0, 1.5, std::numeric_limits<double>::quiet_NaN()}) {
    bad.finish_forward_screen_scale = screen_scale;
    EXPECT_THROW(Localizer{bad}, std::invalid_argument) << screen_scale;
  }
}

// A matcher with two basins: views within `capture_m` of `target` give a dense grid of matches to
// it; every other view gives a sparse grid of matches to `decoy` (a competing optimum with little
// support).
class TwoBasinMatcher : public Matcher {
 public:
  TwoBasinMatcher(const Eigen::Isometry3d& target, double capture_m, const Eigen::Isometry3d& decoy)
      : near_("test_near", target, 0.0),
        far_("test_far", decoy, 0.0),
        target_(target),
        capture_m_(capture_m) {}
  std::string name() const override { return "test_two_basins"; }
  std::vector<Match> FindMatches(const RenderedView& view, const cv::Mat& query,
                                 const MatchRequest& request) const override {
    if (ComputePoseError(view.cam_from_map, target_).center_m <= capture_m_)
      return near_.FindMatches(view, query, request);
    std::vector<Match> sparse;
    const std::vector<Match> all = far_.FindMatches(view, query, request);
    for (std::size_t i = 0; i < all.size(); i += 8) sparse.push_back(all[i]);
    return sparse;
  }

 private:
  OracleMatcher near_, far_;
  Eigen::Isometry3d target_;
  double capture_m_;
};

// The finish verifies a pose 2.3 m ahead of the truth, with too little support for the verdict:
// with finish_forward_when_rejected the starts along the view find the better-supported truth,
// which the same verdict accepts; without, the rejection stands.
TEST_F(LocalizerTest, RejectedFinishStartsAgainAlongTheViewingDirection) {
  const int frame = 2;
  const Eigen::Isometry3d truth = CamFromMap(frame);
  const Eigen::Isometry3d drifted = Prior(frame, 0.0, 0.0, 2.3);
  RegisterMatcherType("test_drifted", [drifted](const MatcherOptions&) {
    return std::unique_ptr<Matcher>(new OracleMatcher("test_drifted", drifted, 0.0));
  });
  RegisterMatcherType("test_two_basins", [truth, drifted](const MatcherOptions&) {
    return std::unique_ptr<Matcher>(new TwoBasinMatcher(truth, 0.6, drifted));
  });
  LocalizerOptions options = Options();
  options.matcher.type = "test_drifted";
  options.finish_matcher = "test_two_basins";
  options.fallback_hypotheses = 0;
  options.verdict = VerdictOptions{};
  VerdictOptions strict;
  const MapSource map = MapSourceFromClouds(*clouds_);
  const cv::Mat image = world_->Image(frame).image;
  const Camera& camera = world_->options().camera;
  const Eigen::Isometry3d prior = Prior(frame, 5.0, 0.5, 0.5);
  // The decoy's support, and a verdict that needs more than it.
  options.finish_forward_when_rejected = false;
  options.finish_verdict = VerdictOptions{};
  options.finish_verdict->min_inliers = 4;
  const LocalizationResult decoy = Localizer(options).Localize(map, camera, image, prior);
  ASSERT_EQ(decoy.final_matcher, "test_two_basins");
  EXPECT_EQ(decoy.finish_start, kFinishFromEstimate);
  EXPECT_LT(ComputePoseError(decoy.cam_from_map, drifted).center_m, 0.05);
  ASSERT_GE(decoy.num_inliers, 15);
  strict.min_inliers = 4 * decoy.num_inliers;
  options.finish_verdict = strict;
  const LocalizationResult rejected = Localizer(options).Localize(map, camera, image, prior);
  EXPECT_FALSE(rejected.success);
  EXPECT_NE(rejected.failure_reason.find("too few inliers"), std::string::npos)
      << rejected.failure_reason;
  options.finish_forward_when_rejected = true;
  const LocalizationResult found = Localizer(options).Localize(map, camera, image, prior);
  ASSERT_TRUE(found.success) << found.failure_reason;
  EXPECT_EQ(found.final_matcher, "test_two_basins");
  EXPECT_EQ(found.finish_start, kFinishAlongViewAfterRejection);
  EXPECT_GE(found.num_inliers, strict.min_inliers);
  const PoseError e = ComputePoseError(found.cam_from_map, truth);
  EXPECT_LT(e.rotation_deg, 0.1);
  EXPECT_LT(e.center_m, 0.05);
}

// A tiled map of scans 0-2 and 4-8 whose last three poses drifted 0.4 m sideways and 1 deg (as
// GNSS/INS poses drift over a drive): drawn from the two scans nearest the prior (2 and 4), frame
// 3's query sees no offset copies of the street ahead.
// The map scans of the map-scans tests: frame 3 is the query.
const std::vector<int> kMapScanFrames = {0, 1, 2, 4, 5, 6, 7, 8};

// A map (in a fresh TempDir(suite, name)) of kMapScanFrames' scans, frames 6, 7 and 8 at poses
// drifted by 0.4 m sideways and 1 deg of yaw when `drifted`.
std::string BuildMapOfScans(const SyntheticWorld& world, const Eigen::Vector3d& up, bool drifted,
                            const std::string& suite, const std::string& name) {
  const Eigen::Isometry3d drift =
      Eigen::Translation3d(0.4 * world.map_from_lidar(0).linear() * Eigen::Vector3d::UnitY()) *
      Eigen::AngleAxisd(1.0 * kDegToRad, up);
  ScanSource scans;
  scans.size = kMapScanFrames.size();
  scans.load = [&](std::size_t i, Eigen::Isometry3d* map_from_lidar) {
    const int frame = kMapScanFrames[i];
    *map_from_lidar = world.map_from_lidar(frame);
    if (drifted && frame >= 6) *map_from_lidar = drift * *map_from_lidar;
    return world.Scan(frame).cloud;
  };
  const std::string dir = test::TempDir(suite, name, /*fresh=*/true);
  std::filesystem::remove(dir);
  BuildTiledMap(MapBuildOptions{}, scans, dir);
  return dir;
}

TEST_F(LocalizerTest, MapScansDrawOnlyTheScansNearestThePrior) {
  TiledMap map(BuildMapOfScans(*world_, Options().up_in_map, /*drifted=*/true,
                               "localizer_map_scans", "map"));
  ASSERT_TRUE(map.has_scan_clouds());
  const MapSource source = MapSourceFromTiledMap(&map);
  ASSERT_TRUE(source.nearest_scans);
  const int frame = 3;
  const Eigen::Vector3d center = world_->map_from_cam(frame).translation();
  const MapSource two = source.nearest_scans(CamFromMap(frame), 2);
  EXPECT_EQ(two.num_scans, 2);
  EXPECT_TRUE(two.from_other_scans);
  EXPECT_EQ(two.contains(center), source.contains(center));
  const std::vector<TilePtr> drawn = two.clouds(world_->options().camera, CamFromMap(frame), 100.0);
  ASSERT_EQ(drawn.size(), 2u);
  // Frames 2 and 4 (map scans 2 and 3), in either order.
  const auto& s2 = map.ScanCloud(2)->points;
  const auto& s3 = map.ScanCloud(3)->points;
  EXPECT_TRUE((drawn[0]->points == s2 && drawn[1]->points == s3) ||
              (drawn[0]->points == s3 && drawn[1]->points == s2));

  LocalizerOptions options = Options();
  options.map_scans = 2;
  const cv::Mat image = world_->Image(frame).image;
  const Eigen::Isometry3d prior = Prior(frame, 4.0, 0.5, 0.5);
  const LocalizationResult near =
      Localizer(options).Localize(source, world_->options().camera, image, prior);
  ASSERT_TRUE(near.success) << near.failure_reason;
  EXPECT_EQ(near.map_scans, 2);
  const PoseError e = ComputePoseError(near.cam_from_map, CamFromMap(frame));
  EXPECT_LT(e.rotation_deg, 0.5);
  EXPECT_LT(e.center_m, 0.2);
  options.map_scans = 0;  // the whole map, ghosts included
  options.retry_map_scans = 0;
  const LocalizationResult whole =
      Localizer(options).Localize(source, world_->options().camera, image, prior);
  EXPECT_EQ(whole.map_scans, 0);
  const double whole_m = ComputePoseError(whole.cam_from_map, CamFromMap(frame)).center_m;
  RecordProperty("whole_map_center_m", std::to_string(whole_m));         // 0.52 m when written
  RecordProperty("nearest_scans_center_m", std::to_string(e.center_m));  // 0.07 m
  EXPECT_GT(whole_m, 2.0 * e.center_m);  // the ghosts pull the whole map's estimate
  // Sources without kept scans (clouds, maps built without them) draw what they hold.
  EXPECT_FALSE(MapSourceFromClouds(*clouds_).nearest_scans);
}

TEST_F(LocalizerTest, MapScansAutoDrawsTheScansThatAgreeWithTheNearestOne) {
  const Eigen::Vector3d up = Options().up_in_map;
  TiledMap map(BuildMapOfScans(*world_, up, /*drifted=*/true, "localizer_map_scans_auto", "drift"));
  ASSERT_FALSE(map.scan_agreement().empty());
  const ScanAgreement& a = map.scan_agreement();
  RecordProperty("agreeing_m", std::to_string(a.offset_m(2, 3)));  // frames 2 and 4
  RecordProperty("drifted_m", std::to_string(a.offset_m(3, 5)));   // frames 4 and 6
  EXPECT_LT(a.offset_m(2, 3), 0.05);
  EXPECT_GT(a.offset_m(3, 5), 0.1);
  const int frame = 3;
  const Eigen::Vector3d center = world_->map_from_cam(frame).translation();
  bool all_agree = true;
  const std::vector<std::size_t> agreeing = map.AgreeingScans(center, 0.1, &all_agree);
  EXPECT_FALSE(all_agree);
  ASSERT_FALSE(agreeing.empty());
  EXPECT_EQ(agreeing.front(), map.NearestScans(center, 1).front());
  for (const std::size_t k : agreeing) EXPECT_LT(kMapScanFrames[k], 6) << "drifted scan " << k;

  const MapSource source = MapSourceFromTiledMap(&map);
  ASSERT_TRUE(source.agreeing_scans);
  LocalizerOptions options = Options();
  options.map_scans = kAgreeingScans;
  options.max_scan_offset_m = 0.1;
  const cv::Mat image = world_->Image(frame).image;
  const Eigen::Isometry3d prior = Prior(frame, 4.0, 0.5, 0.5);
  const LocalizationResult picked =
      Localizer(options).Localize(source, world_->options().camera, image, prior);
  ASSERT_TRUE(picked.success) << picked.failure_reason;
  EXPECT_EQ(picked.map_scans, static_cast<int>(agreeing.size()));
  EXPECT_EQ(picked.drawn_scans, agreeing);
  const PoseError e = ComputePoseError(picked.cam_from_map, CamFromMap(frame));
  RecordProperty("agreeing_scans_center_m", std::to_string(e.center_m));
  EXPECT_LT(e.rotation_deg, 0.5);
  EXPECT_LT(e.center_m, 0.2);

  // Where every scan agrees, auto draws the whole map: the same estimate as map_scans = 0.
  TiledMap consistent(
      BuildMapOfScans(*world_, up, /*drifted=*/false, "localizer_map_scans_auto", "consistent"));
  const MapSource whole_source = MapSourceFromTiledMap(&consistent);
  EXPECT_TRUE(consistent.AgreeingScans(center, 0.1, &all_agree).size() > 1);
  EXPECT_TRUE(all_agree);
  const LocalizationResult automatic =
      Localizer(options).Localize(whole_source, world_->options().camera, image, prior);
  options.map_scans = 0;
  const LocalizationResult whole =
      Localizer(options).Localize(whole_source, world_->options().camera, image, prior);
  ASSERT_TRUE(automatic.success) << automatic.failure_reason;
  EXPECT_EQ(automatic.map_scans, 0);
  EXPECT_TRUE(automatic.drawn_scans.empty());
  EXPECT_TRUE(automatic.cam_from_map.isApprox(whole.cam_from_map, 1e-12));
  // A map without scan clouds has no agreement: auto draws it whole.
  EXPECT_FALSE(MapSourceFromClouds(*clouds_).agreeing_scans);
}

TEST_F(LocalizerTest, NothingAcceptedFromTheWholeMapRetriesFromTheNearestScans) {
  TiledMap map(BuildMapOfScans(*world_, Options().up_in_map, /*drifted=*/false,
                               "localizer_retry_map_scans", "map"));
  // The whole map of this source draws nothing (no match can verify a pose); its scans are the
  // map's.
  MapSource source = MapSourceFromTiledMap(&map);
  ASSERT_TRUE(source.nearest_scans);
  const auto nothing = [](const Camera&, const Eigen::Isometry3d&, double) {
    return std::vector<TilePtr>{};
  };
  source.clouds = nothing;
  const int frame = 3;
  const cv::Mat image = world_->Image(frame).image;
  const Eigen::Isometry3d prior = Prior(frame, 4.0, 0.5, 0.5);
  LocalizerOptions options = Options();
  const auto localize = [&] {
    return Localizer(options).Localize(source, world_->options().camera, image, prior);
  };
  options.map_scans = 0;
  options.retry_map_scans = 0;
  const LocalizationResult none = localize();
  EXPECT_FALSE(none.success);
  EXPECT_FALSE(none.retried_map_scans);
  options.retry_map_scans = 3;
  const LocalizationResult retried = localize();
  ASSERT_TRUE(retried.success) << retried.failure_reason;
  EXPECT_TRUE(retried.retried_map_scans);
  EXPECT_EQ(retried.map_scans, 3);
  EXPECT_EQ(retried.drawn_scans, map.NearestScans(world_->map_from_cam(frame).translation(), 3));
  const PoseError e = ComputePoseError(retried.cam_from_map, CamFromMap(frame));
  EXPECT_LT(e.rotation_deg, 0.5);
  EXPECT_LT(e.center_m, 0.2);
  EXPECT_GT(retried.timings.total_ms, 0.0);
  // Drawn from the nearest scans already (no more than the retry's): no second try.
  options.map_scans = 3;
  source.nearest_scans = [inner = source.nearest_scans, nothing](
                             const Eigen::Isometry3d& cam_from_map, int count) {
    MapSource part = inner(cam_from_map, count);
    part.clouds = nothing;
    return part;
  };
  const LocalizationResult once = localize();
  EXPECT_FALSE(once.success);
  EXPECT_FALSE(once.retried_map_scans);
  // Failed both ways: the first part's result, with both reasons.
  options.map_scans = 0;
  const LocalizationResult both = localize();
  EXPECT_FALSE(both.success);
  EXPECT_TRUE(both.retried_map_scans);
  EXPECT_EQ(both.map_scans, 0);
  EXPECT_NE(both.failure_reason.find("; from the 3 nearest scans: "), std::string::npos)
      << both.failure_reason;
}

TEST_F(LocalizerTest, PlaceOutsideTheMapFails) {
  const Localizer localizer(Options());
  const MapSource map = MapSourceFromClouds(*clouds_);
  const Camera& camera = world_->options().camera;
  // A prior hundreds of metres away from every map point.
  Eigen::Isometry3d far_prior = CamFromMap(2);
  far_prior.translation() += far_prior.linear() * Eigen::Vector3d(500.0, 0.0, 0.0);
  const LocalizationResult outside =
      localizer.Localize(map, camera, world_->Image(2).image, far_prior);
  EXPECT_FALSE(outside.success);
  EXPECT_NE(outside.failure_reason.find("outside"), std::string::npos) << outside.failure_reason;
  // An image of another place (past the intersection, ~100 m on) with a prior inside the map.
  const LocalizationResult elsewhere =
      localizer.Localize(map, camera, world_->Image(55).image, Prior(2, 3.0, 0.5, 0.5));
  EXPECT_FALSE(elsewhere.success);
  EXPECT_FALSE(elsewhere.failure_reason.empty());
}

TEST_F(LocalizerTest, MalformedInputsThrow) {
  const Localizer localizer(Options());
  const MapSource map = MapSourceFromClouds(*clouds_);
  const Camera& camera = world_->options().camera;
  const cv::Mat image = world_->Image(2).image;
  cv::Mat small;
  cv::resize(image, small, cv::Size(image.cols / 2, image.rows / 2));
  EXPECT_THROW(localizer.Localize(map, camera, small, CamFromMap(2)), std::invalid_argument);
  EXPECT_THROW(localizer.Localize(map, camera, cv::Mat(), CamFromMap(2)), std::invalid_argument);
  Eigen::Isometry3d nan_prior = CamFromMap(2);
  nan_prior.translation().x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(localizer.Localize(map, camera, image, nan_prior), std::invalid_argument);
  LocalizerOptions bad = Options();
  bad.yaw_offsets_deg.clear();
  EXPECT_THROW(Localizer{bad}, std::invalid_argument);
  bad = Options();
  bad.hypothesis_scale = 0.0;
  EXPECT_THROW(Localizer{bad}, std::invalid_argument);
  bad = Options();
  bad.fallback_hypotheses = -1;
  EXPECT_THROW(Localizer{bad}, std::invalid_argument);
  bad = Options();
  bad.fallback_lateral_offsets_m = {std::numeric_limits<double>::quiet_NaN()};
  EXPECT_THROW(Localizer{bad}, std::invalid_argument);
  bad = Options();
  bad.forward_offsets_m.clear();
  test::ExpectError([&] { Localizer{bad}; }, {"LocalizerOptions.forward_offsets_m"});
  bad = Options();
  bad.retry_forward_offsets_m = {std::numeric_limits<double>::infinity()};
  test::ExpectError([&] { Localizer{bad}; }, {"LocalizerOptions.retry_forward_offsets_m"});
  bad = Options();
  bad.retry_hypotheses = -1;
  test::ExpectError([&] { Localizer{bad}; }, {"LocalizerOptions.retry_hypotheses"});
  for (const double spacing : {0.0, -0.5, std::numeric_limits<double>::quiet_NaN()}) {
    bad = Options();
    bad.keypoint_spacing = spacing;
    test::ExpectError([&] { Localizer{bad}; }, {"LocalizerOptions.keypoint_spacing"});
    bad = Options();
    bad.finish_keypoint_spacing = spacing;
    test::ExpectError([&] { Localizer{bad}; }, {"LocalizerOptions.finish_keypoint_spacing"});
  }
  bad = Options();
  bad.matcher.type = "nope";
  EXPECT_THROW(Localizer{bad}, std::invalid_argument);
  // This binary does not link camreloc::learned, so nothing registered "learned".
  bad = Options();
  bad.matcher.type = "learned";
  try {
    Localizer{bad};
    ADD_FAILURE() << "learned matcher without registration did not throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("no matcher 'learned' is registered"), std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace camreloc
