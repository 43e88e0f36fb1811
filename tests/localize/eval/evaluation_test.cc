// Summarize() on hand-made samples (literal metric values) and the priors-file round trip.
#include "localize/eval/evaluation.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

namespace camreloc {
namespace {

EvalSample Sample(const std::string& frame, int trial, bool success, double e_r_deg, double e_t_m,
                  double total_ms) {
  EvalSample s;
  s.frame_id = frame;
  s.trial = trial;
  s.result.success = success;
  if (!success) s.result.failure_reason = "too few inliers (3)";
  s.error.rotation_deg = e_r_deg;
  s.error.center_m = e_t_m;
  s.error.translation_m = 2.0 * e_t_m;
  s.prior_error.rotation_deg = 4.0;
  s.prior_error.center_m = 1.0;
  s.result.timings.total_ms = total_ms;
  s.result.timings.render_ms = total_ms / 10.0;
  return s;
}

TEST(Summarize, LiteralMetrics) {
  const std::vector<EvalSample> samples = {
      Sample("a", 0, true, 0.5, 0.1, 100.0),    // within every tier
      Sample("a", 1, true, 1.5, 0.4, 200.0),    // within 2 deg / 0.5 m only
      Sample("b", 0, true, 3.0, 1.0, 300.0),    // within 5 deg / 2 m only: a dishonest success
      Sample("b", 1, false, 0.2, 0.05, 400.0),  // failure: counts as failure even though close
  };
  const EvalSummary s = Summarize(samples);
  EXPECT_EQ(s.n, 4);
  EXPECT_EQ(s.failures, 1);
  EXPECT_DOUBLE_EQ(s.success_rate, 0.75);
  EXPECT_DOUBLE_EQ(s.success_precision_2deg_0p5m, 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(s.acc_5deg_2m, 0.75);
  EXPECT_DOUBLE_EQ(s.acc_2deg_0p5m, 0.5);
  EXPECT_DOUBLE_EQ(s.acc_1deg_0p25m, 0.25);
  EXPECT_DOUBLE_EQ(s.e_r_median_deg, 1.5);
  EXPECT_DOUBLE_EQ(s.e_t_median_m, 0.4);
  EXPECT_NEAR(s.e_r_mean_deg, 5.0 / 3.0, 1e-12);
  EXPECT_NEAR(s.e_t_mean_m, 0.5, 1e-12);
  EXPECT_NEAR(s.e_t_paper_mean_m, 1.0, 1e-12);
  EXPECT_DOUBLE_EQ(s.prior_acc_5deg_2m, 1.0);
  EXPECT_DOUBLE_EQ(s.prior_acc_2deg_0p5m, 0.0);
  EXPECT_DOUBLE_EQ(s.time_ms_median, 250.0);
  EXPECT_DOUBLE_EQ(s.render_ms_median, 25.0);
}

TEST(Summarize, EmptyAndAllFailed) {
  const EvalSummary empty = Summarize({});
  EXPECT_EQ(empty.n, 0);
  EXPECT_DOUBLE_EQ(empty.success_rate, 0.0);
  const EvalSummary failed =
      Summarize({Sample("a", 0, false, 0.1, 0.1, 10.0), Sample("a", 1, false, 0.1, 0.1, 30.0)});
  EXPECT_EQ(failed.failures, 2);
  EXPECT_DOUBLE_EQ(failed.acc_1deg_0p25m, 0.0);
  // Statistics over successes are undefined, not zero (a zero error would read as perfect).
  EXPECT_TRUE(std::isnan(failed.success_precision_2deg_0p5m));
  EXPECT_TRUE(std::isnan(failed.e_r_median_deg));
  EXPECT_TRUE(std::isnan(failed.e_t_mean_m));
  EXPECT_DOUBLE_EQ(failed.time_ms_median, 20.0);
}

TEST(EvalReport, PriorsRoundTrip) {
  const std::string dir =
      (std::filesystem::temp_directory_path() / "camreloc_evaluation_test").string();
  std::filesystem::remove_all(dir);
  EvalReport report;
  report.dataset = "hand-made";
  report.matcher = "dense";
  report.protocol = "paper";
  report.mode = "single-frame";
  for (int k = 0; k < 3; ++k) {
    EvalSample s = Sample(k == 2 ? "seq/000009" : "frame", k, k != 1, 0.1 * k, 0.05 * k, 10.0);
    Eigen::Isometry3d prior = Eigen::Isometry3d::Identity();
    prior.linear() = Eigen::AngleAxisd(0.1 + 0.2 * k, Eigen::Vector3d(0.2, 1.0, 0.1).normalized())
                         .toRotationMatrix();
    prior.translation() = Eigen::Vector3d(1.0 / 3.0 + k, -2.0, 0.123456789);
    s.prior = prior;
    s.result.finish_start = k == 0 ? kFinishAlongViewAfterRejection : "";
    s.result.hypothesis = 4 * k - 1;
    if (k == 1) s.trajectory_prior = Eigen::Translation3d(0.0, 0.04, 0.0) * prior;
    report.samples.push_back(s);
  }
  report.prior_tilt_sigma_deg = 0.1;
  report.prior_height_sigma_m = 0.025;
  report.tilt_offsets_deg = {-6.0, 6.0};
  report.lateral_offsets_m = {-1.0, 0.0, 1.0};
  report.retry_forward_offsets_m = {-1.0, 1.0};
  report.beams = 32;
  report.trajectory_prior = true;
  report.trajectory_tilt_sigma_deg = 0.1;
  report.trajectory_height_sigma_m = 0.05;
  report.summary = Summarize(report.samples);
  const std::string line = WriteEvalReport(report, dir);
  EXPECT_NE(line.find("n=3"), std::string::npos);
  EXPECT_NE(line.find("prior-sigmas=0.100deg/0.025m"), std::string::npos) << line;
  EXPECT_NE(line.find("tilt-hypotheses=-6.000,6.000"), std::string::npos) << line;
  EXPECT_NE(line.find("beams=32"), std::string::npos) << line;
  EXPECT_NE(line.find("trajectory-prior=0.100deg/0.050m(1)"), std::string::npos) << line;
  const EvalReport back = ReadEvalReport(dir + "/summary.json");
  EXPECT_TRUE(back.trajectory_prior);
  EXPECT_DOUBLE_EQ(back.trajectory_tilt_sigma_deg, 0.1);
  EXPECT_DOUBLE_EQ(back.trajectory_height_sigma_m, 0.05);
  ASSERT_EQ(back.samples.size(), 3u);
  EXPECT_FALSE(back.samples[0].trajectory_prior.has_value());
  ASSERT_TRUE(back.samples[1].trajectory_prior.has_value());
  EXPECT_TRUE(
      back.samples[1].trajectory_prior->isApprox(*report.samples[1].trajectory_prior, 1e-12));
  EXPECT_EQ(back.beams, 32);
  EXPECT_DOUBLE_EQ(back.prior_tilt_sigma_deg, 0.1);
  EXPECT_DOUBLE_EQ(back.prior_height_sigma_m, 0.025);
  EXPECT_EQ(back.tilt_offsets_deg, report.tilt_offsets_deg);
  EXPECT_EQ(back.lateral_offsets_m, report.lateral_offsets_m);
  EXPECT_NE(line.find("lateral-hypotheses=-1.000,0.000,1.000"), std::string::npos) << line;
  EXPECT_EQ(back.retry_forward_offsets_m, report.retry_forward_offsets_m);
  EXPECT_NE(line.find("retry-forward=-1.000,1.000"), std::string::npos) << line;
  ASSERT_EQ(back.samples.size(), 3u);
  EXPECT_EQ(back.samples[0].result.finish_start, kFinishAlongViewAfterRejection);
  EXPECT_TRUE(back.samples[1].result.finish_start.empty());
  for (int k = 0; k < 3; ++k) EXPECT_EQ(back.samples[k].result.hypothesis, 4 * k - 1);
  // Shards of runs with other tilt hypotheses are not one run.
  EvalReport first = back, second = back;  // samples 0, 2 and sample 1 as shards 0 and 1 of 2
  first.shard_count = second.shard_count = 2;
  second.shard_index = 1;
  first.samples = {back.samples[0], back.samples[2]};
  second.samples = {back.samples[1]};
  first.samples[1].index = 2;
  second.samples[0].index = 1;
  EXPECT_EQ(MergeEvalReports({first, second}).tilt_offsets_deg, report.tilt_offsets_deg);
  second.tilt_offsets_deg.clear();
  try {
    MergeEvalReports({first, second});
    ADD_FAILURE() << "merged shards with other tilt hypotheses";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("tilt hypotheses"), std::string::npos) << e.what();
  }
  // Nor are shards of runs with and without the trajectory prior.
  second.tilt_offsets_deg = first.tilt_offsets_deg;
  second.trajectory_prior = false;
  try {
    MergeEvalReports({first, second});
    ADD_FAILURE() << "merged shards with and without the trajectory prior";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("trajectory prior"), std::string::npos) << e.what();
  }
  second.trajectory_prior = true;
  // Nor are shards of runs with another retry along the view.
  second.retry_forward_offsets_m.clear();
  try {
    MergeEvalReports({first, second});
    ADD_FAILURE() << "merged shards with another retry along the view";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("retry along the view"), std::string::npos) << e.what();
  }
  second.retry_forward_offsets_m = first.retry_forward_offsets_m;
  // Nor are shards of runs on other emulated sensors.
  second.beams = 16;
  try {
    MergeEvalReports({first, second});
    ADD_FAILURE() << "merged shards with other beams";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("beams"), std::string::npos) << e.what();
  }
  EXPECT_TRUE(std::filesystem::exists(dir + "/summary.md"));
  const auto priors = ReadEvalPriors(dir + "/summary.json");
  ASSERT_EQ(priors.size(), 3u);
  for (const EvalSample& s : report.samples) {
    const auto it = priors.find({s.frame_id, s.trial});
    ASSERT_NE(it, priors.end()) << s.frame_id << " " << s.trial;
    EXPECT_TRUE(it->second.matrix().isApprox(s.prior.matrix(), 1e-12));
  }
  std::ofstream(dir + "/bad.json") << "{\"samples\": [{\"frame\": \"a\", \"trial\": 0}]}";
  EXPECT_THROW(ReadEvalPriors(dir + "/bad.json"), std::runtime_error);
  EXPECT_THROW(ReadEvalPriors(dir + "/missing.json"), std::runtime_error);
  std::filesystem::remove_all(dir);
}

TEST(EvalOptions, BeamsOnlyInSingleFrameMode) {
  EvalOptions o;
  o.beams = 32;
  o.Check();  // single-frame mode: a sparser sensor emulated from each frame's scan
  o.map_dir = "some/map";
  try {
    o.Check();
    ADD_FAILURE() << "accepted beams in map mode";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("EvalOptions.beams"), std::string::npos) << e.what();
  }
  o.map_dir.clear();
  o.beams = -1;
  EXPECT_THROW(o.Check(), std::invalid_argument);
  o.beams = 16;
  o.source_beams = 0;
  EXPECT_THROW(o.Check(), std::invalid_argument);
}

}  // namespace
}  // namespace camreloc

namespace camreloc {
namespace {

TEST(EvalDiagnostics, InliersAtPoseCountsTheMatchesTheTruthExplains) {
  const Camera camera = Camera::Pinhole(200, 100, 100.0, 100.0, 99.5, 49.5);
  LocalizationResult r;
  EXPECT_EQ(InliersAtPose(r, camera, Eigen::Isometry3d::Identity()), -1);  // no final round
  r.match_scale = 0.5;
  r.inlier_threshold_px = 1.0;
  const Camera half = camera.Scaled(0.5);
  // Three points in front of the identity camera: two matched where they project, one 3 px off.
  for (const auto& [p, offset] : std::vector<std::pair<Eigen::Vector3d, double>>{
           {{1.0, 0.5, 10.0}, 0.0}, {{-2.0, 0.0, 20.0}, 0.5}, {{0.5, -0.5, 5.0}, 3.0}}) {
    Eigen::Vector2d uv;
    ASSERT_TRUE(half.Project(p, &uv));
    Match m;
    m.render_px = uv;
    m.query_px = uv + Eigen::Vector2d(offset, 0.0);
    r.matches.push_back(m);
    r.match_points_in_map.push_back(p);
  }
  EXPECT_EQ(InliersAtPose(r, camera, Eigen::Isometry3d::Identity()), 2);
  // Moved 1 m sideways, the truth explains none of them.
  Eigen::Isometry3d moved = Eigen::Isometry3d::Identity();
  moved.translation().x() = 1.0;
  EXPECT_EQ(InliersAtPose(r, camera, moved), 0);
}

}  // namespace
}  // namespace camreloc
