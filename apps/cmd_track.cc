// camreloc track: a camera moving through the map, localized frame after frame
// (localize/track/tracker.h).
#include <algorithm>
#include <filesystem>
#include <iostream>

#include "apps/cli_common.h"
#include "localize/eval/pose_perturbation.h"
#include "localize/track/track_report.h"
#include "localize/track/tracker.h"
#include "map/io/atomic_file.h"
#include "map/render/frame_view.h"
#include "map/rigid_transform.h"

namespace camreloc::cli {
namespace {

using nlohmann::json;

struct TrackArgs {
  std::string dataset, map_dir, out;
  std::vector<std::string> frame_ids;
  std::vector<double> prior;  // 16 numbers: the first frame's prior
  double perturb_yaw_deg = 0.0, perturb_shift_m = 0.0;
  double fps = 10.0;
  TrackerOptions tracker;
  bool report = false;
  ReportOptions report_options;
};

json Finite(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

int Run(TrackArgs& args, const GlobalOptions& global) {
  if (!(args.fps > 0.0)) throw std::invalid_argument("--fps must be > 0");
  args.report_options.Check();
  Warnings warnings;
  const std::vector<Frame> all = LoadFrames(args.dataset, warnings.Sink());
  const std::vector<const Frame*> frames = FramesWithIds(all, args.frame_ids, args.dataset);
  if (frames.empty()) throw std::runtime_error(args.dataset + ": no frames to track");
  TiledMap map(args.map_dir);
  WarnWithoutScanClouds(args.tracker.relocalization.map_scans, map, &warnings);
  // Up axis of the plot and of --perturb-yaw: the first frame's LiDAR z axis in the map
  // (vehicle-mounted LiDARs are level). The searches take each prior camera's -y axis, as
  // localize and eval do (with the LiDAR's z axis, 0.8 deg from it on the refined poses of drive
  // 0009, that drive's first frame failed its reproduction check from its true pose; README
  // "Tracking").
  Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
  if (frames.front()->map_from_lidar)
    up = frames.front()->map_from_lidar->linear() * Eigen::Vector3d::UnitZ();
  std::vector<TrackInput> inputs;
  for (std::size_t k = 0; k < frames.size(); ++k) {
    const Frame& f = *frames[k];
    TrackInput in;
    in.id = f.id;
    in.time_s = k / args.fps;
    in.camera = f.camera;
    in.image = ReadCameraImage(f.image_path, f.camera);
    if (f.map_from_lidar) in.cam_from_map_gt = FrameCamFromMap(f);
    inputs.push_back(std::move(in));
  }
  Eigen::Isometry3d first_prior;
  if (!args.prior.empty()) {
    first_prior = RigidFromRowMajor(args.prior, "--prior");
  } else {
    if (!inputs.front().cam_from_map_gt)
      throw std::invalid_argument("frame '" + inputs.front().id +
                                  "' has no pose in the map: give --prior (16 numbers)");
    first_prior = *inputs.front().cam_from_map_gt;
  }
  if (args.perturb_yaw_deg != 0.0 || args.perturb_shift_m != 0.0)
    first_prior = OffsetPrior(first_prior, args.perturb_yaw_deg, args.perturb_shift_m, up);
  if (!map.Contains(first_prior.inverse().translation()))
    throw std::invalid_argument("the first prior's camera centre lies outside the map " +
                                args.map_dir);
  Progress progress("track", inputs.size(), global);
  const std::vector<TrackFrame> track = RunTracking(args.tracker, MapSourceFromTiledMap(&map),
                                                    inputs, first_prior, progress.Callback());
  const TrackSummary s = SummarizeTrack(track);

  std::filesystem::create_directories(args.out);
  WriteFileAtomic(args.out + "/trajectory.tum", TumTrajectory(track));
  WritePng(args.out + "/trajectory.png", DrawTrajectory(track, up));
  json rows = json::array();
  for (const TrackFrame& f : track) {
    json row = {{"id", f.id},
                {"time_s", f.time_s},
                {"state", ToString(f.state)},
                {"wide_search", f.relocalization},
                {"failure_reason", f.result.failure_reason},
                {"prior_cam_from_map", RowMajor(f.prior)},
                {"inliers", f.result.num_inliers},
                {"time_ms", f.result.timings.total_ms}};
    row["pose"] =
        f.state == TrackState::kLost ? json(nullptr) : PoseJson(f.result.cam_from_map, nullptr);
    if (f.error) row["error"] = {{"e_r_deg", f.error->rotation_deg}, {"e_t_m", f.error->center_m}};
    rows.push_back(row);
  }
  const json j = {{"camreloc", BuildInfoJson()},
                  {"dataset", args.dataset},
                  {"map", args.map_dir},
                  {"matcher", args.tracker.tracking.matcher.type},
                  {"summary",
                   {{"frames", s.frames},
                    {"lost", s.lost},
                    {"relocalized", s.relocalized},
                    {"fraction_tracked", s.fraction_tracked},
                    {"ate_rmse_m", Finite(s.ate_rmse_m)},
                    {"ate_max_m", Finite(s.ate_max_m)},
                    {"rotation_rmse_deg", Finite(s.rotation_rmse_deg)},
                    {"rpe_translation_rmse_m", Finite(s.rpe_translation_rmse_m)},
                    {"rpe_rotation_rmse_deg", Finite(s.rpe_rotation_rmse_deg)},
                    {"tracking_ms_median", s.tracking_ms_median},
                    {"relocalization_ms_median", s.relocalization_ms_median}}},
                  {"frames", rows},
                  {"warnings", warnings.Json()}};
  WriteJson(j, args.out + "/track.json");
  if (args.report) {
    TrackRecord record;
    record.dataset = args.dataset;
    record.map_dir = args.map_dir;
    record.matcher = args.tracker.tracking.matcher.type;
    record.up_in_map = up;
    record.frames = track;
    WriteReport(
        args.out,
        TrackHtmlReport(args.report_options, ReportRunInfo(global), args.tracker.tracking.render,
                        MapSourceFromTiledMap(&map), record, inputs),
        global);
  }
  char line[320];
  std::snprintf(line, sizeof(line),
                "track: %d frames, %d lost, %d relocalized, tracked %.3f, ATE %.3f m, RPE %.3f m / "
                "%.3f deg, %.0f ms per tracking frame, %.0f ms per wide search",
                s.frames, s.lost, s.relocalized, s.fraction_tracked, s.ate_rmse_m,
                s.rpe_translation_rmse_m, s.rpe_rotation_rmse_deg, s.tracking_ms_median,
                s.relocalization_ms_median);
  std::cout << line << std::endl;
  return 0;
}

}  // namespace

void AddTrackCommand(CLI::App& app, const GlobalOptions& global) {
  auto args = std::make_shared<TrackArgs>();
  CLI::App* cmd = app.add_subcommand(
      "track",
      "Localize the frames of a sequence one after the other in a map (constant-velocity "
      "prior, wide search after a loss): trajectory.tum, track.json, trajectory.png");
  cmd->add_option("--dataset", args->dataset, "Sequence (any layout LoadFrames reads)")->required();
  cmd->add_option("--map", args->map_dir, "Tiled map")->required();
  cmd->add_option("--frames", args->frame_ids, "These frames, in this order (default: all)")
      ->delimiter(',');
  cmd->add_option("--prior", args->prior,
                  "First frame's prior cam_from_map, 16 numbers row-major (default: its pose in "
                  "the dataset)")
      ->expected(16)
      ->delimiter(',');
  cmd->add_option("--perturb-yaw", args->perturb_yaw_deg,
                  "Turn the first prior by DEG about the map's up axis")
      ->capture_default_str();
  cmd->add_option("--perturb-shift", args->perturb_shift_m,
                  "Move the first prior M metres along its camera's right axis")
      ->capture_default_str();
  cmd->add_option("--fps", args->fps, "Frame rate (the frames' times are index / fps)")
      ->capture_default_str();
  cmd->add_option_function<std::vector<std::string>>(
         "--relocalize-forward",
         [args](const std::vector<std::string>& values) {
           args->tracker.relocalization_forward_offsets_m =
               OffsetList("--relocalize-forward", values, "m");
         },
         "When no velocity is known and the wide search fails: search again from the prediction "
         "moved by each of these offsets (m) along the view; none: no such searches (default "
         "4,8)")
      ->delimiter(',');
  // One matcher for both searches: the option sets the wide search's, copied to tracking below.
  // A ground vehicle's camera keeps its tilt and height from frame to frame: the priors' tilt and
  // height are held within eval's paper-protocol sigmas by default (--prior-tilt-sigma 0 and
  // --prior-height-sigma 0: unknown). Measured on the real KITTI sequences (README "Tracking"):
  // seq 04 5 -> 9 of 13 frames tracked, drive 0009 0 -> 6.
  args->tracker.relocalization.prior_tilt_sigma_deg = kVehicleTiltSigmaDeg;
  args->tracker.relocalization.prior_height_sigma_m = kVehicleHeightSigmaM;
  AddLocalizerOptions(cmd, &args->tracker.relocalization);
  cmd->add_option("--out", args->out,
                  "Output directory (trajectory.tum, track.json, trajectory.png, report.html)")
      ->required();
  AddReportOptions(cmd, &args->report, &args->report_options, /*with_samples=*/true);
  cmd->callback([args, &global] {
    const LocalizerOptions tracking_shape = TrackerOptions::TrackingDefaults();
    LocalizerOptions& t = args->tracker.tracking;
    t = args->tracker.relocalization;  // matcher, model, finish, verdict as given
    t.yaw_offsets_deg = tracking_shape.yaw_offsets_deg;
    t.lateral_offsets_m = tracking_shape.lateral_offsets_m;
    t.fallback_hypotheses = tracking_shape.fallback_hypotheses;
    t.first_search_radius_px = tracking_shape.first_search_radius_px;
    t.max_iterations = tracking_shape.max_iterations;
    Run(*args, global);
  });
}

}  // namespace camreloc::cli
