// Fixed-camera survey on a synthetic street: a 6 m pole camera with an unknown heading, its
// position known to a few metres, is recovered; the fused median image removes what moves; bad
// input is named.
#include "localize/survey/survey.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>
#include <sstream>

#include "localize/pose_metrics.h"
#include "localize/survey/survey_eval.h"
#include "map/camera_pose_ypr.h"
#include "map/synthetic/synthetic_dataset.h"
#include "test_support.h"

namespace camreloc {
namespace {

struct PoleWorld {
  SyntheticWorld world;
  MapSource source;
  Eigen::Vector3d up;
};

SyntheticDatasetOptions PoleStreet() {
  SyntheticDatasetOptions o = test::StraightStreet(11, 9);
  QueryCameraSpec pole;
  pole.name = "pole_6m";
  pole.frame = 2;
  pole.lateral_offset_m = -6.5;
  pole.height_m = 6.0;
  pole.yaw_deg = 25.0;
  pole.pitch_deg = 20.0;
  o.queries.push_back(pole);
  return o;
}

const PoleWorld& World() {
  static const PoleWorld* w = [] {
    auto* pw = new PoleWorld{SyntheticWorld(PoleStreet()), {}, {}};
    auto map = std::make_shared<PointCloud>();
    for (int k = 0; k < pw->world.num_frames(); ++k)
      map->Append(pw->world.Scan(k).cloud, pw->world.map_from_lidar(k));
    pw->source = MapSourceFromClouds({map});
    pw->up = pw->world.map_from_lidar(0).linear() * Eigen::Vector3d::UnitZ();
    return pw;
  }();
  return *w;
}

SurveyOptions DenseSurvey(const Eigen::Vector3d& up) {
  SurveyOptions o;
  o.up_in_map = up;
  o.localizer.matcher.type = "dense";
  return o;
}

TEST(Survey, PoleCameraWithUnknownHeadingIsRecovered) {
  const PoleWorld& w = World();
  const Eigen::Isometry3d truth = w.world.query_cam_from_map(0);
  const Eigen::Vector3d center = truth.inverse().translation();
  // The prior: 3.5 m off on the ground plane, heading unknown (all 360 deg), 6 m above ground.
  const Eigen::Vector3d off = Eigen::Vector3d(2.8, -2.1, 0.0);
  SurveyPrior prior;
  prior.position_in_map = center + off - off.dot(w.up) * w.up;
  prior.radius_m = 5.0;
  prior.height_above_ground_m = 6.0;
  const SurveyResult r = Survey(DenseSurvey(w.up), w.source, w.world.query_camera(0),
                                {w.world.QueryImage(0).image}, prior);
  ASSERT_TRUE(r.localization.success) << r.localization.failure_reason;
  const PoseError e = ComputePoseError(r.localization.cam_from_map, truth);
  EXPECT_LT(e.rotation_deg, 1.0);
  EXPECT_LT(e.center_m, 0.3);
  EXPECT_GT(r.num_positions, 50);  // a 1 m grid inside 5 m
  EXPECT_EQ(r.num_hypotheses, r.num_positions * 90 * 10);
  EXPECT_GE(r.winner, 0);
  EXPECT_GT(r.timings.rank_ms, 0.0);
  EXPECT_GT(r.timings.refine_ms, 0.0);
  // The ranking alone put a hypothesis near the truth among the refined ones.
  bool near = false;
  for (const SurveyHypothesis& h : r.refined) {
    const PoseError he = ComputePoseError(h.cam_from_map, truth);
    near = near || (he.rotation_deg < 8.0 && he.center_m < 1.5);
  }
  EXPECT_TRUE(near);
}

TEST(Survey, TemporalMedianRemovesWhatMoves) {
  cv::Mat base(40, 60, CV_8UC3, cv::Scalar(90, 90, 90));
  cv::rectangle(base, {10, 10}, {30, 30}, cv::Scalar(200, 200, 200), cv::FILLED);
  std::vector<cv::Mat> frames;
  for (int k = 0; k < 5; ++k) {
    cv::Mat f = base.clone();
    cv::circle(f, {5 + 12 * k, 35}, 3, cv::Scalar(0, 0, 0), cv::FILLED);  // a moving object
    frames.push_back(f);
  }
  const cv::Mat median = TemporalMedian(frames);
  cv::Mat gray;
  cv::cvtColor(base, gray, cv::COLOR_BGR2GRAY);
  EXPECT_EQ(cv::norm(median, gray, cv::NORM_INF), 0.0);
  test::ExpectError([] { TemporalMedian({}); }, {"no images"});
  test::ExpectError(
      [&] {
        TemporalMedian({base, cv::Mat(10, 10, CV_8U)});
      },
      {"image 1 is 10x10", "image 0 is 60x40"});
}

TEST(Survey, BadInputIsNamed) {
  const PoleWorld& w = World();
  const Camera& camera = w.world.query_camera(0);
  const cv::Mat image = w.world.QueryImage(0).image;
  SurveyPrior prior;
  prior.position_in_map = w.world.query_cam_from_map(0).inverse().translation();
  prior.height_above_ground_m = 6.0;
  const SurveyOptions options = DenseSurvey(w.up);
  test::ExpectError([&] { Survey(options, w.source, camera, {}, prior); }, {"no query images"});
  test::ExpectError([&] { Survey(options, w.source, camera, {cv::Mat(10, 20, CV_8U)}, prior); },
                    {"image 0 is 20x10", "the camera is"});
  SurveyPrior outside = prior;
  outside.position_in_map += Eigen::Vector3d(500.0, 0.0, 0.0);
  test::ExpectError([&] { Survey(options, w.source, camera, {image}, outside); },
                    {"prior position", "outside the map"});
  SurveyPrior bad = prior;
  bad.radius_m = -1.0;
  test::ExpectError([&] { Survey(options, w.source, camera, {image}, bad); },
                    {"SurveyPrior.radius_m"});
  SurveyOptions bad_options = options;
  bad_options.yaw_step_deg = 0.1;
  test::ExpectError([&] { Survey(bad_options, w.source, camera, {image}, prior); },
                    {"SurveyOptions.yaw_step_deg"});
  bad_options = options;
  bad_options.reranked_hypotheses = 0;
  test::ExpectError([&] { Survey(bad_options, w.source, camera, {image}, prior); },
                    {"SurveyOptions.reranked_hypotheses"});
}

// Rows without their times (which differ from run to run).
std::string RowsText(const std::vector<SurveyTrial>& rows) {
  std::ostringstream s;
  s.precision(17);
  for (const SurveyTrial& r : rows)
    s << r.trial << " " << r.prior_offset_m << " " << r.success << " " << r.within << " "
      << r.e_r_deg << " " << r.e_t_m << " " << r.hypotheses << " " << r.winner << " "
      << r.failure_reason << "\n";
  return s.str();
}

TEST(SurveyEval, MergedShardsEqualTheSingleRunAndRoundTrip) {
  const PoleWorld& w = World();
  const Eigen::Isometry3d truth = w.world.query_cam_from_map(0);
  SurveyEvalOptions o;
  o.survey = DenseSurvey(w.up);
  o.survey.position_step_m = 2.0;  // a coarse grid: fast, the same code
  o.survey.yaw_step_deg = 8.0;
  o.survey.pitch_min_deg = -30.0;
  o.survey.pitch_max_deg = -10.0;
  o.survey.refined_hypotheses = 2;
  o.trials = 3;
  o.seed = 5;
  o.max_offset_m = 2.0;
  SurveyPrior base;
  base.position_in_map = truth.inverse().translation();
  base.radius_m = 2.0;
  base.height_above_ground_m = 6.0;
  const Camera& camera = w.world.query_camera(0);
  const std::vector<cv::Mat> images = {w.world.QueryImage(0).image};
  SurveyEval single;
  single.options = o;
  single.dataset = "synthetic";
  single.rows = RunSurveyTrials(o, w.source, camera, images, base, truth);
  single.summary = SummarizeSurveyTrials(o, single.rows);
  ASSERT_EQ(single.rows.size(), 3u);
  EXPECT_GE(single.summary.within, 2);  // the coarse grid still finds the camera
  // Priors depend on (seed, trial) only.
  double offset = 0.0;
  SurveyTrialPrior(o, base, w.up, 1, &offset);
  EXPECT_DOUBLE_EQ(offset, single.rows[1].prior_offset_m);
  EXPECT_LE(offset, 2.0);

  const std::string dir = test::TempDir("survey", "merge", /*fresh=*/true);
  std::vector<SurveyEval> shards;
  for (int i = 0; i < 2; ++i) {
    SurveyEval shard = single;
    shard.options.shard_index = i;
    shard.options.shard_count = 2;
    shard.rows = RunSurveyTrials(shard.options, w.source, camera, images, base, truth);
    shard.summary = SummarizeSurveyTrials(shard.options, shard.rows);
    const std::string path = dir + "/shard" + std::to_string(i) + ".json";
    WriteSurveyEval(shard, path);
    ASSERT_TRUE(IsSurveyEvalFile(path));
    shards.push_back(ReadSurveyEval(path));
    EXPECT_EQ(RowsText(shards.back().rows), RowsText(shard.rows));  // round trip
  }
  EXPECT_EQ(shards[0].rows.size(), 2u);  // trials 0 and 2
  const SurveyEval merged = MergeSurveyEvals(shards);
  EXPECT_EQ(RowsText(merged.rows), RowsText(single.rows));
  EXPECT_EQ(merged.summary.within, single.summary.within);
  EXPECT_EQ(merged.summary.successes, single.summary.successes);
  EXPECT_DOUBLE_EQ(merged.summary.median_e_r_deg, single.summary.median_e_r_deg);
  EXPECT_DOUBLE_EQ(merged.summary.median_e_t_m, single.summary.median_e_t_m);
  test::ExpectError([&] { MergeSurveyEvals({shards[0]}); }, {"1 survey_eval files for 2 shards"});
  test::ExpectError([&] { MergeSurveyEvals({shards[0], shards[0]}); }, {"shard 0 is repeated"});
  SurveyEval foreign = shards[1];
  foreign.options.seed = 6;
  test::ExpectError([&] { MergeSurveyEvals({shards[0], foreign}); }, {"from another run"});
  test::WriteText(dir + "/bad.json", R"({"kind": "survey_eval", "dataset": 3})");
  test::ExpectError([&] { ReadSurveyEval(dir + "/bad.json"); }, {"bad.json.dataset: wrong type"});
}

}  // namespace
}  // namespace camreloc
