// Tracking along a synthetic street: every frame tracked from the constant-velocity prior, a
// forced loss (a blank image) reported as lost and recovered by the wide search, a frame far ahead
// of the only good pose found along the view, the metrics, the TUM trajectory and bad input.
#include "localize/track/tracker.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>
#include <sstream>

#include "localize/eval/html_page.h"
#include "localize/track/track_report.h"
#include "map/synthetic/synthetic_dataset.h"
#include "test_support.h"

namespace camreloc {
namespace {

int Count(const std::string& text, const std::string& part) {
  int n = 0;
  for (std::size_t at = text.find(part); at != std::string::npos; at = text.find(part, at + 1)) ++n;
  return n;
}

// The scans of every frame of `world` in one map.
MapSource StreetMap(const SyntheticWorld& world) {
  auto map = std::make_shared<PointCloud>();
  for (int k = 0; k < world.num_frames(); ++k)
    map->Append(world.Scan(k).cloud, world.map_from_lidar(k));
  return MapSourceFromClouds({map});
}

// The tracker with the dense matcher for both searches.
TrackerOptions DenseTracking(const Eigen::Vector3d& up) {
  TrackerOptions options;
  for (LocalizerOptions* o : {&options.tracking, &options.relocalization}) {
    o->matcher.type = "dense";
    o->up_in_map = up;
  }
  return options;
}

TEST(Tracker, TracksASyntheticDriveAndRecoversAfterAForcedLoss) {
  const SyntheticWorld world(test::StraightStreet(11, 9));
  const MapSource source = StreetMap(world);
  const Eigen::Vector3d up = world.map_from_lidar(0).linear() * Eigen::Vector3d::UnitZ();
  TrackerOptions options = DenseTracking(up);
  std::vector<TrackInput> inputs;
  for (int k = 1; k <= 7; ++k) {
    TrackInput in;
    in.id = std::to_string(k);
    in.time_s = 0.2 * k;  // 2 m apart at 10 m/s
    in.camera = world.options().camera;
    in.image = world.Image(k).image;
    in.cam_from_map_gt = world.map_from_cam(k).inverse();
    if (k == 4) in.image.setTo(cv::Scalar::all(0));  // the forced loss
    inputs.push_back(in);
  }
  const std::vector<TrackFrame> track =
      RunTracking(options, source, inputs, *inputs.front().cam_from_map_gt);
  ASSERT_EQ(track.size(), 7u);
  const std::vector<TrackState> expected = {
      TrackState::kInitialized, TrackState::kTracked, TrackState::kTracked, TrackState::kLost,
      TrackState::kRelocalized, TrackState::kTracked, TrackState::kTracked};
  for (std::size_t k = 0; k < track.size(); ++k) {
    EXPECT_EQ(ToString(track[k].state), ToString(expected[k]))
        << "frame " << track[k].id << ": " << track[k].result.failure_reason;
  }
  // Tracking frames start from the velocity prediction: close to the truth before matching.
  EXPECT_LT(ComputePoseError(track[2].prior, *inputs[2].cam_from_map_gt).center_m, 0.3);
  EXPECT_FALSE(track[1].relocalization);
  EXPECT_TRUE(track[4].relocalization);  // the wide search after the loss
  const TrackSummary s = SummarizeTrack(track);
  EXPECT_EQ(s.lost, 1);
  EXPECT_EQ(s.relocalized, 1);
  EXPECT_NEAR(s.fraction_tracked, 6.0 / 7.0, 1e-12);
  // 0.0996 m with cv::matchTemplate in the dense matcher, 0.101 m with its direct correlation
  // (session 29; RPE 0.088 -> 0.061 m): the bound leaves room for such rounding differences.
  EXPECT_LE(s.ate_rmse_m, 0.12);
  EXPECT_LT(s.rpe_translation_rmse_m, 0.1);
  EXPECT_GT(s.tracking_ms_median, 0.0);
  // TUM: one line per non-lost frame, the header first.
  std::istringstream tum(TumTrajectory(track));
  std::string line;
  int lines = 0;
  while (std::getline(tum, line)) lines += line.empty() || line[0] == '#' ? 0 : 1;
  EXPECT_EQ(lines, 6);
  const cv::Mat plot = DrawTrajectory(track, up, 400);
  EXPECT_EQ(plot.rows, 400);
  cv::Mat gray;
  cv::cvtColor(plot, gray, cv::COLOR_BGR2GRAY);
  EXPECT_GT(cv::countNonZero(gray != 255), 100);  // something was drawn

  // The report: the lost frame first among the two details (five pictures each, with the truth),
  // the trajectory, every frame in the table, the loss among the reasons.
  TrackRecord record;
  record.dataset = "straight street";
  record.map_dir = "clouds";
  record.matcher = "dense";
  record.up_in_map = up;
  record.frames = track;
  ReportOptions report;
  report.detailed_samples = 2;
  const std::string page = TrackHtmlReport(report, {"track --test", {}}, options.tracking.render,
                                           source, record, inputs);
  EXPECT_NE(page.find("camreloc track: straight street"), std::string::npos);
  EXPECT_NE(page.find("<h3 id=\"frame-3\">4 (worst 1)</h3>"), std::string::npos);
  EXPECT_NE(page.find("map at the last estimate tried (lost)"), std::string::npos);
  EXPECT_EQ(Count(page, "<img "), 1 + 2 * 5);
  // Rows of the frames table: state, then the wide search (no after tracked frames).
  EXPECT_EQ(Count(page, "<td>tracked</td><td data-sort=\"0\">no</td>"), 4);
  EXPECT_EQ(Count(page, "<td>lost</td><td data-sort=\"1\">yes</td>"), 1);  // searched widely too
  EXPECT_EQ(Count(page, "<td>relocalized</td><td data-sort=\"1\">yes</td>"), 1);
  EXPECT_NE(page.find("Why frames were lost"), std::string::npos);
  EXPECT_NE(page.find(HtmlEscape(track[3].result.failure_reason)), std::string::npos);
  std::vector<TrackInput> fewer(inputs.begin(), inputs.end() - 1);
  test::ExpectError(
      [&] { TrackHtmlReport(report, {}, options.tracking.render, source, record, fewer); },
      {"TrackHtmlReport", "6 inputs for 7 frames"});
}

// With one good pose there is no velocity to predict with: a frame 6 m further on is out of the
// wide search's reach from that pose, and found from the pose moved along the view.
TEST(Tracker, AFrameFarAheadOfTheOnlyGoodPoseIsFoundAlongTheView) {
  const SyntheticWorld world(test::StraightStreet(11, 9));
  const MapSource source = StreetMap(world);
  const Eigen::Vector3d up = world.map_from_lidar(0).linear() * Eigen::Vector3d::UnitZ();
  TrackerOptions options = DenseTracking(up);
  options.relocalization_yaw_turns_deg.clear();
  std::vector<TrackInput> inputs;
  for (int k : {1, 4}) {  // 6 m apart
    TrackInput in;
    in.id = std::to_string(k);
    in.time_s = 0.2 * k;
    in.camera = world.options().camera;
    in.image = world.Image(k).image;
    in.cam_from_map_gt = world.map_from_cam(k).inverse();
    inputs.push_back(in);
  }
  const std::vector<TrackFrame> track =
      RunTracking(options, source, inputs, *inputs.front().cam_from_map_gt);
  ASSERT_EQ(track.size(), 2u);
  EXPECT_EQ(ToString(track[0].state), "initialized") << track[0].result.failure_reason;
  EXPECT_EQ(ToString(track[1].state), "relocalized") << track[1].result.failure_reason;
  ASSERT_TRUE(track[1].error);
  EXPECT_LT(track[1].error->center_m, 0.3);
  // The prior it started from is the first pose, 6 m behind.
  EXPECT_GT(ComputePoseError(track[1].prior, *inputs[1].cam_from_map_gt).center_m, 5.0);

  // Without the moves along the view the frame is lost.
  options.relocalization_forward_offsets_m.clear();
  const std::vector<TrackFrame> without =
      RunTracking(options, source, inputs, *inputs.front().cam_from_map_gt);
  EXPECT_EQ(ToString(without[1].state), "lost");
}

TEST(Tracker, BadInputGetsClearErrors) {
  TrackerOptions options;
  options.max_velocity_gap_s = 0.0;
  test::ExpectError([&] { options.Check(); }, {"TrackerOptions.max_velocity_gap_s"});
  test::ExpectError(
      [] {
        RunTracking(TrackerOptions(), MapSourceFromClouds({}), {}, Eigen::Isometry3d::Identity());
      },
      {"no frames"});
}

}  // namespace
}  // namespace camreloc
