// camreloc localize: the pose of one query image in a map from a prior.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <set>

#include "apps/build_info.h"
#include "apps/cli_common.h"
#include "localize/eval/evaluation.h"
#include "localize/eval/localize_list.h"
#include "localize/eval/pose_perturbation.h"
#include "localize/learned/learned_matcher.h"
#include "localize/localizer.h"
#include "localize/result_pictures.h"
#include "localize/trajectory_prior.h"
#include "map/camera_pose_ypr.h"
#include "map/render/frame_view.h"
#include "map/rigid_transform.h"

namespace camreloc::cli {
namespace {

struct LocalizeArgs {
  std::string dataset, frame_id, image, map_dir, out;
  LocalizerOptions localizer;
  // The prior, exactly one of:
  std::vector<double> prior;          // 16 numbers, row-major cam_from_map
  std::vector<double> prior_wgs84;    // lat, lon, alt (+ heading_deg)
  std::vector<double> prior_xyz_ypr;  // x, y, z (m), yaw, pitch, roll (deg): map/camera_pose_ypr.h
  bool prior_from_dataset = false;    // the frame's own pose
  double heading_deg = 0.0;
  // ... then moved by OffsetPrior (localize/eval/pose_perturbation.h).
  double perturb_yaw_deg = 0.0, perturb_shift_m = 0.0;
  // With --map: the prior's tilt and height from the map's scan poses (PriorOnTrajectory), for a
  // camera on the rig that recorded the map, when no prior sigma is given.
  bool trajectory_prior = false;
  TrajectoryPriorOptions trajectory;
  bool report = false;
  ReportOptions report_options;
  // A query list: these frames (or all), each with its prior from the dataset; --shard I/N.
  std::vector<std::string> frames;
  bool all_frames = false;
  std::string shard;
};

Eigen::Isometry3d PriorFromWgs84(const TiledMap* map, const std::vector<double>& lla,
                                 double heading_deg) {
  if (!map) throw std::invalid_argument("--prior-wgs84 needs --map");
  if (!map->georeference().georeferenced())
    throw std::invalid_argument("--prior-wgs84: the map " + map->dir() +
                                " has no georeference (projector_type Local)");
  return map->georeference().LevelCamFromMap({lla[0], lla[1], lla[2]}, heading_deg);
}

// The frame's true camera pose: in the map (map mode: map_from_lidar + cam_from_lidar; none when
// the frame has no map_from_lidar) or in its own scan's lidar frame (single-frame mode: the
// calibration).
std::optional<Eigen::Isometry3d> DatasetPose(const Frame& frame, const TiledMap* map) {
  if (!map) return frame.cam_from_lidar;
  if (!frame.map_from_lidar) return std::nullopt;
  return FrameCamFromMap(frame);
}

Eigen::Isometry3d PriorFromDataset(const Frame& frame, const TiledMap* map) {
  const std::optional<Eigen::Isometry3d> pose = DatasetPose(frame, map);
  if (!pose)
    throw std::invalid_argument("--prior-from-dataset: frame '" + frame.id +
                                "' has no map_from_lidar (a pose in the map)");
  return *pose;
}

Eigen::Isometry3d Prior(const LocalizeArgs& args, const Frame& frame, const TiledMap* map) {
  const int given = !args.prior.empty() + !args.prior_wgs84.empty() + !args.prior_xyz_ypr.empty() +
                    args.prior_from_dataset;
  if (given != 1)
    throw std::invalid_argument(
        "give exactly one of --prior, --prior-wgs84, --prior-xyz-ypr and --prior-from-dataset");
  Eigen::Isometry3d prior;
  if (!args.prior.empty()) {
    prior = RigidFromRowMajor(args.prior, "--prior");
  } else if (!args.prior_wgs84.empty()) {
    prior = PriorFromWgs84(map, args.prior_wgs84, args.heading_deg);
  } else if (!args.prior_xyz_ypr.empty()) {
    const std::vector<double>& v = args.prior_xyz_ypr;
    try {
      prior = CamFromMap(CameraPoseYpr{{v[0], v[1], v[2]}, v[3], v[4], v[5]});
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument(std::string("--prior-xyz-ypr: ") + e.what());
    }
  } else {
    prior = PriorFromDataset(frame, map);
  }
  if (args.perturb_yaw_deg == 0.0 && args.perturb_shift_m == 0.0) return prior;
  return OffsetPrior(prior, args.perturb_yaw_deg, args.perturb_shift_m, Eigen::Vector3d::UnitZ());
}

void WritePictures(const std::string& out, const ResultPictures& pictures) {
  std::filesystem::create_directories(out);
  WritePng(out + "/overlay_prior.png", pictures.overlay_prior);
  WritePng(out + "/overlay_result.png", pictures.overlay_estimate);
  WritePng(out + "/matches.png", pictures.matches);
  WritePng(out + "/displacements.png", pictures.displacements);
}

nlohmann::json ResultJson(const LocalizationResult& r, const Eigen::Isometry3d& prior,
                          const MatcherOptions& matcher, const Georeference* georeference) {
  nlohmann::json j = {{"success", r.success},
                      {"failure_reason", r.failure_reason},
                      {"cam_from_map", RowMajor(r.cam_from_map)},
                      {"prior_cam_from_map", RowMajor(prior)},
                      {"pose", PoseJson(r.cam_from_map, georeference)},
                      {"prior_pose", PoseJson(prior, georeference)},
                      {"num_matches", r.num_matches},
                      {"num_inliers", r.num_inliers},
                      {"rms_reproj_error_px", r.rms_reproj_error_px},
                      {"iterations", r.iterations},
                      {"hypothesis", r.hypothesis},
                      {"map_scans", r.map_scans},
                      {"retried_map_scans", r.retried_map_scans},
                      {"timings_ms",
                       {{"render", r.timings.render_ms},
                        {"match", r.timings.match_ms},
                        {"pnp", r.timings.pnp_ms},
                        {"finish", r.timings.finish_ms},
                        {"total", r.timings.total_ms}}},
                      {"matcher", matcher.type},
                      {"final_matcher", r.final_matcher},
                      {"finish_start", r.finish_start},
                      {"verdict",
                       {{"source", r.verdict_source},
                        {"spread", r.spread},
                        {"sigma_rotation_deg", r.sigma_rotation_deg},
                        {"sigma_translation_m", r.sigma_translation_m},
                        {"final_update_deg", r.final_update_deg},
                        {"final_update_m", r.final_update_m},
                        {"reproduction_deg", r.reproduction_deg},
                        {"reproduction_m", r.reproduction_m},
                        {"along_competitor_inliers", r.along_competitor_inliers},
                        {"along_competitor_m", r.along_competitor_m},
                        {"along_switch_m", r.along_switch_m}}},
                      {"camreloc", BuildInfoJson()}};
  if (matcher.type == LearnedMatcherOptions::kType)
    j["model"] = matcher.Get<LearnedMatcherOptions>().model_path;
  nlohmann::json cov = nlohmann::json::array();
  for (int i = 0; i < 36; ++i) cov.push_back(r.covariance(i / 6, i % 6));
  j["covariance_6x6"] = cov;
  return j;
}

struct OneResult {
  LocalizationResult result;
  std::optional<Eigen::Isometry3d> truth;
  nlohmann::json json;
};

// One query: localization, result.json, pictures and (--report) report.html in `out`.
OneResult LocalizeOne(const LocalizeArgs& args, const Frame& frame, TiledMap* map,
                      const std::string& out, const GlobalOptions& global,
                      const Warnings& warnings) {
  const std::string image_path = args.image.empty() ? frame.image_path : args.image;
  const cv::Mat image = ReadCameraImage(image_path, frame.camera);
  const MapSource source = MapSourceForFrame(frame, map);
  const Eigen::Isometry3d prior = Prior(args, frame, map);
  LocalizerOptions options = args.localizer;
  if (!map) options.up_in_map = Eigen::Vector3d::UnitZ();  // single scan: the lidar frame, z up
  TrajectoryPrior trajectory;
  if (args.trajectory_prior) {
    if (!map) throw std::invalid_argument("--trajectory-prior needs --map");
    if (options.prior_tilt_sigma_deg == 0.0 && options.prior_height_sigma_m == 0.0) {
      trajectory =
          PriorOnTrajectory(map->scan_poses(), frame.cam_from_lidar, prior, args.trajectory);
      if (trajectory.applied) {
        options.prior_tilt_sigma_deg = args.trajectory.tilt_sigma_deg;
        options.prior_height_sigma_m = args.trajectory.height_sigma_m;
      } else {
        std::cerr << "camreloc: warning: --trajectory-prior: " << trajectory.reason
                  << "; the prior is used as given\n";
      }
    }
  }
  OneResult one;
  const Localizer localizer(options);
  const LocalizationResult& r = one.result = localizer.Localize(
      source, frame.camera, image, trajectory.applied ? trajectory.cam_from_map : prior);
  // The dataset's pose is the truth of the frame's own image only.
  one.truth = args.image.empty() ? DatasetPose(frame, map) : std::nullopt;
  const ResultPictures pictures =
      DrawResultPictures(options.render, source, frame.camera, image, prior, r, one.truth);
  WritePictures(out, pictures);
  one.json = ResultJson(r, prior, options.matcher, map ? &map->georeference() : nullptr);
  one.json["trajectory_prior_cam_from_map"] =
      trajectory.applied ? nlohmann::json(RowMajor(trajectory.cam_from_map)) : nlohmann::json();
  // The single scan's ring spacing (null for a map, or a scan without rings) and whether the
  // verdict for sparse scans judged it.
  one.json["scan_ring_spacing_deg"] = std::isfinite(source.ring_spacing_deg)
                                          ? nlohmann::json(source.ring_spacing_deg)
                                          : nlohmann::json();
  one.json["sparse_scan"] = localizer.IsSparse(source);
  one.json["warnings"] = warnings.Json();
  WriteJson(one.json, out + "/result.json");
  if (args.report) {
    const LocalizeRecord record{args.dataset,         frame.id, image_path, args.map_dir,
                                options.matcher.type, prior,    one.truth,  r};
    WriteReport(out,
                LocalizeHtmlReport(args.report_options, ReportRunInfo(global), record, pictures),
                global);
  }
  return one;
}

// A folder name for a frame id ("query/pole_6m" -> "query_pole_6m").
std::string SafeName(const std::string& id) {
  std::string name = id;
  for (char& c : name)
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '-' && c != '_' && c != '.') c = '_';
  return name.empty() || name == "." || name == ".." ? "_" + name : name;
}

// --frames / --all-frames: every listed query (of this --shard) into OUT/<id>/, and
// OUT/localize_list.json.
int RunList(const LocalizeArgs& args, const GlobalOptions& global) {
  if (!args.image.empty() || !args.frame_id.empty())
    throw std::invalid_argument("--frames / --all-frames take neither --image nor --frame");
  if (!args.prior_from_dataset || !args.prior.empty() || !args.prior_wgs84.empty() ||
      !args.prior_xyz_ypr.empty())
    throw std::invalid_argument(
        "a query list takes each query's prior from the dataset: give --prior-from-dataset "
        "(and --perturb-yaw / --perturb-shift)");
  Warnings warnings;
  const std::vector<Frame> all = LoadFrames(args.dataset, warnings.Sink());
  const std::vector<const Frame*> frames =
      FramesWithIds(all, args.all_frames ? std::vector<std::string>{} : args.frames, args.dataset);
  if (frames.empty()) throw std::invalid_argument(args.dataset + ": the query list is empty");
  std::unique_ptr<TiledMap> map;
  if (!args.map_dir.empty()) map = std::make_unique<TiledMap>(args.map_dir);
  if (map) WarnWithoutScanClouds(args.localizer.map_scans, *map, &warnings);
  LocalizeList list;
  list.dataset = args.dataset;
  list.map = args.map_dir;
  list.matcher = args.localizer.matcher.type;
  list.list_size = static_cast<int>(frames.size());
  if (!args.shard.empty()) ParseShard(args.shard, &list.shard_index, &list.shard_count);
  list.software = BuildInfo();
  std::set<std::string> names;
  for (const Frame* f : frames)
    if (!names.insert(SafeName(f->id)).second)
      throw std::invalid_argument(args.dataset + ": frame ids give the same folder name '" +
                                  SafeName(f->id) + "'");
  Progress progress("localize", frames.size(), global);
  for (std::size_t k = static_cast<std::size_t>(list.shard_index); k < frames.size();
       k += static_cast<std::size_t>(list.shard_count)) {
    const Frame& frame = *frames[k];
    const OneResult one =
        LocalizeOne(args, frame, map.get(), args.out + "/" + SafeName(frame.id), global, warnings);
    LocalizeListRow row;
    row.index = static_cast<int>(k);
    row.id = frame.id;
    row.success = one.result.success;
    row.failure_reason = one.result.failure_reason;
    row.cam_from_map = one.result.cam_from_map;
    row.num_inliers = one.result.num_inliers;
    row.time_ms = one.result.timings.total_ms;
    if (one.truth) {
      const PoseError e = ComputePoseError(one.result.cam_from_map, *one.truth);
      row.e_r_deg = e.rotation_deg;
      row.e_t_m = e.center_m;
    }
    list.rows.push_back(row);
    progress.Update(k + 1);
  }
  list.summary = SummarizeLocalizeList(list.rows);
  list.warnings = warnings.List();
  WriteLocalizeList(list, args.out + "/localize_list.json");
  std::cout << LocalizeListLine(list) << std::endl;
  return 0;
}

int Run(const LocalizeArgs& args, const GlobalOptions& global) {
  args.report_options.Check();
  if (!args.frames.empty() || args.all_frames) return RunList(args, global);
  if (!args.shard.empty()) throw std::invalid_argument("--shard needs --frames or --all-frames");
  Warnings warnings;
  const std::vector<Frame> frames = LoadFrames(args.dataset, warnings.Sink());
  const Frame& frame = FrameWithId(frames, args.frame_id, args.dataset);
  std::unique_ptr<TiledMap> map;
  if (!args.map_dir.empty()) map = std::make_unique<TiledMap>(args.map_dir);
  if (map) WarnWithoutScanClouds(args.localizer.map_scans, *map, &warnings);
  const OneResult one = LocalizeOne(args, frame, map.get(), args.out, global, warnings);
  WriteJson(one.json, "");
  if (!one.result.success) {
    std::cerr << "camreloc: localization failed: " << one.result.failure_reason
              << " (the prior is not a result)\n";
    return 3;
  }
  return 0;
}

}  // namespace

void AddLocalizeCommand(CLI::App& app, const GlobalOptions& global) {
  auto args = std::make_shared<LocalizeArgs>();
  CLI::App* cmd = app.add_subcommand(
      "localize", "Pose of a query image in the map from a prior (exit 3: localization failed)");
  cmd->add_option("--dataset", args->dataset,
                  "Dataset holding the query frame (camera intrinsics, image)")
      ->required();
  cmd->add_option("--frame", args->frame_id, "Frame id (default: the first)");
  cmd->add_option("--frames", args->frames,
                  "A query list: these frames, each into OUT/<id>/ with its prior from the "
                  "dataset (--prior-from-dataset), and OUT/localize_list.json")
      ->delimiter(',');
  cmd->add_flag("--all-frames", args->all_frames, "A query list of every frame of the dataset");
  cmd->add_option("--shard", args->shard,
                  "I/N with a query list: only queries k with k % N == I; `camreloc merge` "
                  "joins the shards' localize_list.json files");
  cmd->add_option("--image", args->image, "Query image (default: the frame's image)");
  cmd->add_option("--map", args->map_dir, "Tiled map (default: the frame's own scan)");
  cmd->add_option("--trajectory-prior", args->trajectory_prior,
                  "With --map and no --prior-tilt-sigma / --prior-height-sigma: the prior's tilt "
                  "and height from the map's scan poses where the prior is (the camera rides on "
                  "the rig that recorded the map)")
      ->capture_default_str();
  AddTrajectorySigmasOption(cmd, &args->trajectory);
  CLI::Option_group* priors = cmd->add_option_group("prior", "The prior pose: exactly one of");
  priors->add_option("--prior", args->prior, "Prior cam_from_map, 16 numbers row-major")
      ->expected(16)
      ->delimiter(',');
  priors
      ->add_option("--prior-wgs84", args->prior_wgs84,
                   "Prior position LAT,LON,ALT (deg, deg, m ellipsoidal; needs a georeferenced "
                   "map), a level camera looking along --heading")
      ->expected(3)
      ->delimiter(',');
  priors
      ->add_option(
          "--prior-xyz-ypr", args->prior_xyz_ypr,
          "Prior X,Y,Z,YAW,PITCH,ROLL: camera centre in the map (m) and angles (deg). Start "
          "level, looking along map +x; then roll about the optical axis (+: camera clockwise "
          "seen from behind), pitch about the camera's right axis (+: looking up), yaw about "
          "map +z (+: counter-clockwise seen from above; yaw 0 looks along map +x, 90 along +y, "
          "i.e. east and north in a georeferenced map)")
      ->expected(6)
      ->delimiter(',');
  priors->add_flag("--prior-from-dataset", args->prior_from_dataset,
                   "Prior = the frame's own pose: map_from_lidar + cam_from_lidar with --map, "
                   "its calibration cam_from_lidar without");
  cmd->add_option("--heading", args->heading_deg,
                  "Prior heading with --prior-wgs84 (deg clockwise from north)");
  cmd->add_option("--perturb-yaw", args->perturb_yaw_deg,
                  "Turn the prior by DEG about map +z through the camera centre "
                  "(+: counter-clockwise seen from above)")
      ->capture_default_str();
  cmd->add_option("--perturb-shift", args->perturb_shift_m,
                  "Move the prior M metres along its camera's right axis (before the turn) on "
                  "the ground plane (negative: to the left)")
      ->capture_default_str();
  AddLocalizerOptions(cmd, &args->localizer);
  cmd->add_option("--out", args->out,
                  "Output directory (result.json, overlays, matches.png, report.html)")
      ->required();
  AddReportOptions(cmd, &args->report, &args->report_options, /*with_samples=*/false);
  cmd->callback([args, &global] {
    const int code = Run(*args, global);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace camreloc::cli
