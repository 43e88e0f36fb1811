// Tracking along a synthetic street: every frame tracked from the constant-velocity prior, a
// forced loss (a blank image) reported as lost and recovered by the wide search, the metrics, the
// TUM trajectory and bad input.
#include "localize/track/tracker.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>
#include <sstream>

#include "map/synthetic/synthetic_dataset.h"
#include "test_support.h"

namespace camreloc {
namespace {

TEST(Tracker, TracksASyntheticDriveAndRecoversAfterAForcedLoss) {
  const SyntheticWorld world(test::StraightStreet(11, 9));
  auto map = std::make_shared<PointCloud>();
  for (int k = 0; k < world.num_frames(); ++k)
    map->Append(world.Scan(k).cloud, world.map_from_lidar(k));
  const MapSource source = MapSourceFromClouds({map});
  TrackerOptions options;
  const Eigen::Vector3d up = world.map_from_lidar(0).linear() * Eigen::Vector3d::UnitZ();
  for (LocalizerOptions* o : {&options.tracking, &options.relocalization}) {
    o->matcher.type = "dense";
    o->up_in_map = up;
  }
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
      TrackState::kInitialized, TrackState::kTracked,     TrackState::kTracked,
      TrackState::kLost,        TrackState::kRelocalized, TrackState::kTracked,
      TrackState::kTracked};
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
  EXPECT_LE(s.ate_rmse_m, 0.1);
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
