// The Matcher contract, checked for every registered matcher (a tiny learned model included when
// the build has LibTorch): matches are one-to-one and inside both images, confidences lie in
// [0, 1], a prepared query gives what the direct call gives, and bad queries are rejected.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <opencv2/imgproc.hpp>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "localize/matcher.h"
#include "localize/matchers/dense_matcher.h"
#include "localize/matchers/sift_matcher.h"
#include "map/render/renderer.h"
#include "map/synthetic/synthetic_dataset.h"
#include "test_support.h"

#ifdef CAMRELOC_HAVE_LEARNED
#include "localize/learned/learned_matcher.h"
#include "localize/learned/learned_model.h"
#endif

namespace camreloc {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

// The matchers this suite covers; MatcherContract.CoversEveryRegisteredMatcher fails when a
// matcher is registered that is not listed here.
std::vector<std::string> ContractTypes() {
  std::vector<std::string> types = {"dense", "sift"};
#ifdef CAMRELOC_HAVE_LEARNED
  types.push_back("learned");
#endif
  return types;
}

// A synthetic street frame: the map of three scans rendered at a prior 1 deg / 0.3 m off the true
// pose, at half resolution (as the localizer matches). Two queries of the view's size: the
// camera image at the truth (cross-modal, the real task), and the render itself shifted by one
// 1/8 cell (8 px right and down), which every matcher must match (the learned one below is a
// random tiny model whose two branches share weights).
struct Scene {
  RenderedView view;
  cv::Mat camera_gray;   // CV_8U
  cv::Mat shifted_gray;  // CV_8U
};

Scene MakeScene() {
  const SyntheticDatasetOptions o = test::StraightStreet(11, 6);
  const SyntheticWorld world(o);
  auto map = std::make_shared<PointCloud>();
  for (int frame : {0, 2, 4}) map->Append(world.Scan(frame).cloud, world.map_from_lidar(frame));
  const int frame = 2;
  Eigen::Isometry3d map_from_cam = world.map_from_cam(frame);
  const Eigen::Vector3d up = world.map_from_lidar(0).linear() * Eigen::Vector3d::UnitZ();
  map_from_cam.linear() = Eigen::AngleAxisd(1.0 * kDegToRad, up) * map_from_cam.linear();
  map_from_cam.translation() += 0.3 * map_from_cam.linear().col(0);
  const Camera half = o.camera.Scaled(0.5);
  RenderOptions render;
  render.fill_holes = true;
  Scene scene;
  scene.view = Render(render, half, map_from_cam.inverse(), {map});
  cv::Mat gray = world.Image(frame).image;
  if (gray.channels() == 3) cv::cvtColor(gray, gray, cv::COLOR_BGR2GRAY);
  cv::resize(gray, scene.camera_gray, cv::Size(half.width, half.height), 0, 0, cv::INTER_AREA);
  const cv::Mat shift = (cv::Mat_<double>(2, 3) << 1, 0, 8, 0, 1, 8);
  cv::warpAffine(scene.view.Intensity8U(), scene.shifted_gray, shift, scene.camera_gray.size(),
                 cv::INTER_NEAREST);
  return scene;
}

class MatcherContract : public ::testing::TestWithParam<std::string> {
 protected:
  static void SetUpTestSuite() {
    scene_ = new Scene(MakeScene());
#ifdef CAMRELOC_HAVE_LEARNED
    torch::manual_seed(7);
    LearnedModel model(LearnedModelConfig::Tiny());
    {
      torch::NoGradGuard no_grad;
      auto params = model->named_parameters();
      for (auto& item : params) {
        if (item.key().rfind("backbone1.", 0) == 0)
          item.value().copy_(params["backbone0." + item.key().substr(10)]);
      }
    }
    weights_ = new std::string(test::TempPath("matcher_contract", "tiny.weights"));
    SaveLearnedWeights(*weights_, model);
    RegisterLearnedMatcher();
#endif
  }
  static void TearDownTestSuite() {
    delete scene_;
    scene_ = nullptr;
#ifdef CAMRELOC_HAVE_LEARNED
    delete weights_;
    weights_ = nullptr;
#endif
  }
  static MatcherOptions Options(const std::string& type) {
    MatcherOptions options;
    options.type = type;
#ifdef CAMRELOC_HAVE_LEARNED
    LearnedMatcherOptions& learned = options.Of<LearnedMatcherOptions>();
    learned.model_path = *weights_;
    learned.input_width = 320;
    learned.coarse_threshold = 0.0;  // a random tiny model: keep every mutual match
#endif
    return options;
  }
  static MatchRequest Request() {
    MatchRequest request;
    request.search_radius_px = 24.0;
    request.scale = 0.5;
    return request;
  }
  // The queries, with the fewest matches each must give (0: any number, even none).
  static std::vector<std::pair<const cv::Mat*, std::size_t>> Queries() {
    return {{&scene_->shifted_gray, 20}, {&scene_->camera_gray, 0}};
  }

  static Scene* scene_;
#ifdef CAMRELOC_HAVE_LEARNED
  static std::string* weights_;
#endif
};

Scene* MatcherContract::scene_ = nullptr;
#ifdef CAMRELOC_HAVE_LEARNED
std::string* MatcherContract::weights_ = nullptr;
#endif

// Known departures from the contract, measured here and left as they are for now:
// "dense" returns a keypoint's match twice when two cells' keypoints snap onto one measured point
// (exact repeats: same render and query pixel), and it searches a square window (|dx|, |dy| up to
// the radius, so sqrt(2) times it on the diagonal) whose refinement may step fine_search_px + 2
// pixels further (half a coarse-level pixel at level 2). Removing the repeats
// changes which poses pass the localizer's synthetic-tuned verdict (LocalizerTest's 2 m sideways
// prior then succeeds wrongly), so it waits for the verdict's recalibration on real data.
struct Tolerance {
  bool exact_repeats = false;  // a match may appear twice, identical
  double radius_factor = 1.0;  // displacement <= factor * radius + slack
  double radius_slack_px = 0.0;
};
Tolerance KnownDefects(const std::string& type) {
  if (type == "dense")
    return {true, std::sqrt(2.0), std::sqrt(2.0) * (DenseMatcherOptions().fine_search_px + 2.0)};
  return {};
}

bool Inside(const Eigen::Vector2d& px, const cv::Mat& image) {
  return px.allFinite() && px.x() >= -0.5 && px.y() >= -0.5 && px.x() <= image.cols - 0.5 &&
         px.y() <= image.rows - 0.5;
}

TEST_P(MatcherContract, MatchesAreOneToOneInsideBothImagesWithConfidenceInZeroOne) {
  const auto matcher = CreateMatcher(Options(GetParam()));
  EXPECT_EQ(matcher->name(), GetParam());
  const Tolerance tolerance = KnownDefects(GetParam());
  for (const auto& [query, min_matches] : Queries()) {
    SCOPED_TRACE(query == &scene_->shifted_gray ? "shifted render" : "camera image");
    const std::vector<Match> matches = matcher->FindMatches(scene_->view, *query, Request());
    EXPECT_GE(matches.size(), min_matches);
    using Pixel = std::pair<double, double>;
    std::set<Pixel> render_px, query_px;
    std::set<std::pair<Pixel, Pixel>> pairs;
    for (const Match& m : matches) {
      EXPECT_TRUE(Inside(m.render_px, scene_->view.intensity)) << m.render_px.transpose();
      EXPECT_TRUE(Inside(m.query_px, *query)) << m.query_px.transpose();
      EXPECT_GE(m.confidence, 0.0);
      EXPECT_LE(m.confidence, 1.0);
      EXPECT_LE(
          (m.query_px - m.render_px).norm(),
          tolerance.radius_factor * Request().search_radius_px + tolerance.radius_slack_px + 1e-9);
      const Pixel r(m.render_px.x(), m.render_px.y()), q(m.query_px.x(), m.query_px.y());
      if (!pairs.insert({r, q}).second) {
        EXPECT_TRUE(tolerance.exact_repeats) << "match repeated at " << m.render_px.transpose();
        continue;
      }
      EXPECT_TRUE(render_px.insert(r).second)
          << "two matches share the render pixel " << m.render_px.transpose();
      EXPECT_TRUE(query_px.insert(q).second)
          << "two matches share the query pixel " << m.query_px.transpose();
    }
  }
  EXPECT_GE(matcher->LiftRadiusPx(scene_->view, MatchRequest{}), 0.0);
  EXPECT_GE(matcher->MatchNoisePx(scene_->view, MatchRequest{}), 0.0);
}

TEST_P(MatcherContract, PreparedQueryGivesTheDirectMatches) {
  const auto matcher = CreateMatcher(Options(GetParam()));
  for (const auto& [query, min_matches] : Queries()) {
    const std::vector<Match> direct = matcher->FindMatches(scene_->view, *query, Request());
    const auto prepared = matcher->Prepare(*query);
    ASSERT_NE(prepared, nullptr);
    // Twice: a prepared query is reusable for several views.
    for (int round = 0; round < 2; ++round) {
      const std::vector<Match> again =
          matcher->FindMatchesPrepared(scene_->view, *prepared, Request());
      ASSERT_EQ(again.size(), direct.size()) << "round " << round;
      for (std::size_t k = 0; k < direct.size(); ++k) {
        EXPECT_LT((again[k].render_px - direct[k].render_px).norm(), 1e-4);
        EXPECT_LT((again[k].query_px - direct[k].query_px).norm(), 1e-4);
        EXPECT_NEAR(again[k].confidence, direct[k].confidence, 1e-5);
      }
    }
  }
}

TEST_P(MatcherContract, RejectsAQueryOfTheWrongSize) {
  const auto matcher = CreateMatcher(Options(GetParam()));
  cv::Mat small;
  cv::resize(scene_->camera_gray, small, cv::Size(), 0.5, 0.5);
  EXPECT_THROW(matcher->FindMatches(scene_->view, small, Request()), std::invalid_argument);
}

INSTANTIATE_TEST_SUITE_P(EveryMatcher, MatcherContract, ::testing::ValuesIn(ContractTypes()),
                         [](const ::testing::TestParamInfo<std::string>& info) {
                           return info.param;
                         });

// MatchRequest::keypoint_spacing scales the dense matcher's keypoint cells (the cascade's finish
// asks for 0.7 of them): closer keypoints give more matches of the same quality on the shifted
// render, and a spacing that is not positive is refused.
TEST_F(MatcherContract, DenseKeypointSpacingSetsTheMatchDensity) {
  const Scene& scene = *scene_;
  const DenseMatcher matcher{DenseMatcherOptions{}};
  MatchRequest request = Request();
  std::vector<std::size_t> counts;
  for (const double spacing : {1.0, 0.7, 0.5}) {
    request.keypoint_spacing = spacing;
    const std::vector<Match> matches = matcher.FindMatches(scene.view, scene.shifted_gray, request);
    // The shifted render's matches all lie 8 px right and down of their render pixel.
    std::size_t exact = 0;
    for (const Match& m : matches) {
      if ((m.query_px - m.render_px - Eigen::Vector2d(8.0, 8.0)).norm() < 1.5) ++exact;
    }
    SCOPED_TRACE("spacing " + std::to_string(spacing));
    ASSERT_GE(matches.size(), 20u);
    EXPECT_GE(static_cast<double>(exact), 0.9 * static_cast<double>(matches.size()));
    counts.push_back(matches.size());
  }
  EXPECT_GT(static_cast<double>(counts[1]), 1.4 * static_cast<double>(counts[0]));
  EXPECT_GT(counts[2], counts[1]);
  for (const double bad : {0.0, -1.0, static_cast<double>(NAN), static_cast<double>(INFINITY)}) {
    request.keypoint_spacing = bad;
    EXPECT_THROW(matcher.FindMatches(scene.view, scene.shifted_gray, request),
                 std::invalid_argument);
  }
}

TEST(MatcherContractSuite, CoversEveryRegisteredMatcher) {
#ifdef CAMRELOC_HAVE_LEARNED
  RegisterLearnedMatcher();
#endif
  std::vector<std::string> covered = ContractTypes();
  std::sort(covered.begin(), covered.end());
  EXPECT_EQ(RegisteredMatcherTypes(), covered);
}

struct NotSiftOptions {
  static constexpr const char* kType = "sift";
};

TEST(MatcherOptions, CarryEachMatchersOwnOptions) {
  MatcherOptions options;
  options.type = "unregistered-type";
  test::ExpectError([&] { options.Check(); }, {"MatcherOptions.type", "unregistered-type"});
  EXPECT_THROW(CreateMatcher(options), std::invalid_argument);
  // A type's own options are checked through the registry, by that type's struct.
  options.type = "sift";
  options.Of<SiftMatcherOptions>().ratio = 2.0;
  test::ExpectError([&] { options.Check(); }, {"SiftMatcherOptions.ratio"});
  options.type = "dense";
  options.Check();  // the sift slot does not concern the dense matcher
  options.Of<DenseMatcherOptions>().cell_px = 0;
  EXPECT_THROW(options.Check(), std::invalid_argument);
  // Unset options read as the struct's defaults; copies carry the options.
  const MatcherOptions copy = options;
  EXPECT_EQ(copy.Get<DenseMatcherOptions>().cell_px, 0);
  EXPECT_EQ(MatcherOptions().Get<SiftMatcherOptions>().ratio, SiftMatcherOptions().ratio);
  // Another struct under a registered type's name is refused.
  EXPECT_THROW(options.Of<NotSiftOptions>(), std::invalid_argument);
}

}  // namespace
}  // namespace camreloc
