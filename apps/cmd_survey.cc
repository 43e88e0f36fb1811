// camreloc survey: the pose of a fixed (roadside, pole) camera from a position prior of a few
// metres and an unknown heading (localize/survey/survey.h).
#include <algorithm>
#include <filesystem>
#include <iostream>
#include <opencv2/videoio.hpp>

#include "apps/build_info.h"
#include "apps/cli_common.h"
#include "localize/eval/evaluation.h"
#include "localize/pose_metrics.h"
#include "localize/result_pictures.h"
#include "localize/survey/survey.h"
#include "localize/survey/survey_eval.h"
#include "map/camera_pose_ypr.h"
#include "map/render/frame_view.h"
#include "map/rigid_transform.h"

namespace camreloc::cli {
namespace {

using nlohmann::json;

struct SurveyArgs {
  std::string dataset, frame_id, map_dir, video, out;
  std::vector<std::string> images;
  int video_frames = 15;
  // The position prior, exactly one of:
  std::vector<double> position;        // X,Y[,Z] in the map
  std::vector<double> position_wgs84;  // LAT,LON[,ALT]
  bool position_from_dataset = false;  // the frame's true camera centre (evaluation)
  double perturb_position_m = 0.0;     // ... moved this far on the ground plane
  double radius_m = 5.0;
  std::optional<double> height_m;
  std::vector<double> yaw_range = {-180.0, 180.0};
  std::vector<double> heading_range;  // compass, georeferenced maps
  std::vector<double> pitch_range = {-40.0, 5.0};
  int trials = 0;
  std::uint64_t seed = 1;
  std::string shard;
  SurveyOptions survey;
};

// Evenly spaced frames of the video, each of the camera's size.
std::vector<cv::Mat> ReadVideo(const std::string& path, int max_frames, const Camera& camera) {
  if (!std::filesystem::is_regular_file(path))
    throw std::runtime_error(path + ": --video: no such file");
  cv::VideoCapture video(path);
  if (!video.isOpened())
    throw std::runtime_error(path + ": --video: cannot be read as a video (OpenCV videoio)");
  std::vector<cv::Mat> all;
  cv::Mat frame;
  while (video.read(frame)) all.push_back(frame.clone());
  if (all.empty()) throw std::runtime_error(path + ": --video: no frame could be decoded");
  std::vector<cv::Mat> picked;
  const std::size_t n = std::min<std::size_t>(all.size(), static_cast<std::size_t>(max_frames));
  for (std::size_t i = 0; i < n; ++i) {
    const cv::Mat& f = all[i * all.size() / n];
    if (f.cols != camera.width || f.rows != camera.height)
      throw std::runtime_error(path + ": --video: frames are " + std::to_string(f.cols) + "x" +
                               std::to_string(f.rows) + ", the camera is " +
                               std::to_string(camera.width) + "x" + std::to_string(camera.height));
    picked.push_back(f);
  }
  return picked;
}

std::vector<cv::Mat> QueryImages(const SurveyArgs& args, const Frame& frame) {
  if (!args.video.empty() && !args.images.empty())
    throw std::invalid_argument("give --images or --video, not both");
  if (!args.video.empty()) return ReadVideo(args.video, args.video_frames, frame.camera);
  std::vector<cv::Mat> images;
  if (args.images.empty()) {
    images.push_back(ReadCameraImage(frame.image_path, frame.camera));
  } else {
    for (const std::string& path : args.images) {
      if (path.empty()) throw std::invalid_argument("--images: an empty file name");
      images.push_back(ReadCameraImage(path, frame.camera));
    }
  }
  return images;
}

std::optional<Eigen::Isometry3d> Truth(const Frame& frame) {
  if (!frame.map_from_lidar) return std::nullopt;
  return FrameCamFromMap(frame);
}

SurveyPrior MakePrior(const SurveyArgs& args, const Frame& frame, const TiledMap& map) {
  const int given =
      !args.position.empty() + !args.position_wgs84.empty() + args.position_from_dataset;
  if (given != 1)
    throw std::invalid_argument(
        "give exactly one of --position, --position-wgs84 and --position-from-dataset");
  if (!(args.radius_m >= 0.0 && args.radius_m <= 100.0))
    throw std::invalid_argument("--radius must be in [0, 100] m");
  SurveyPrior prior;
  prior.radius_m = args.radius_m;
  prior.height_above_ground_m = args.height_m;
  const bool has_z =
      args.position.size() == 3 || args.position_wgs84.size() == 3 || args.position_from_dataset;
  if (!args.height_m && !has_z)
    throw std::invalid_argument(
        "the position has no height: give --height (above the map's ground) or a third "
        "coordinate");
  if (!args.position.empty()) {
    if (args.position.size() < 2 || args.position.size() > 3)
      throw std::invalid_argument("--position: expected X,Y or X,Y,Z");
    prior.position_in_map = {args.position[0], args.position[1],
                             args.position.size() == 3 ? args.position[2] : 0.0};
  } else if (!args.position_wgs84.empty()) {
    if (args.position_wgs84.size() < 2 || args.position_wgs84.size() > 3)
      throw std::invalid_argument("--position-wgs84: expected LAT,LON or LAT,LON,ALT");
    if (!map.georeference().georeferenced())
      throw std::invalid_argument("--position-wgs84: the map " + map.dir() +
                                  " has no georeference (projector_type Local)");
    prior.position_in_map = map.georeference().MapFromWgs84(
        {args.position_wgs84[0], args.position_wgs84[1],
         args.position_wgs84.size() == 3 ? args.position_wgs84[2] : 0.0});
  } else {
    const std::optional<Eigen::Isometry3d> truth = Truth(frame);
    if (!truth)
      throw std::invalid_argument("--position-from-dataset: frame '" + frame.id +
                                  "' has no map_from_lidar (a pose in the map)");
    prior.position_in_map = truth->inverse().translation();
  }
  if (!args.heading_range.empty()) {
    if (!map.georeference().georeferenced())
      throw std::invalid_argument("--heading-range: the map " + map.dir() +
                                  " has no georeference; give --yaw-range (map convention)");
    const Eigen::Vector3d lla = map.georeference().Wgs84FromMap(prior.position_in_map);
    // Compass headings turn clockwise, map yaw counter-clockwise: the range flips.
    const double a = map.georeference().MapYawFromHeading(args.heading_range[1], lla) * 180 / M_PI;
    double b = map.georeference().MapYawFromHeading(args.heading_range[0], lla) * 180 / M_PI;
    while (b < a) b += 360.0;
    prior.yaw_min_deg = a;
    prior.yaw_max_deg = b;
  } else {
    prior.yaw_min_deg = args.yaw_range[0];
    prior.yaw_max_deg = args.yaw_range[1];
  }
  return prior;
}

json HypothesisJson(const SurveyHypothesis& h, const LocalizationResult& r) {
  return {{"position_m", {h.position_in_map.x(), h.position_in_map.y(), h.position_in_map.z()}},
          {"yaw_deg", h.yaw_deg},
          {"pitch_deg", h.pitch_deg},
          {"rank_score", h.score},
          {"success", r.success},
          {"inliers", r.num_inliers},
          {"failure_reason", r.failure_reason}};
}

json TimingsJson(const SurveyTimings& t) {
  return {{"fuse", t.fuse_ms},     {"panorama", t.panorama_ms}, {"rank", t.rank_ms},
          {"rerank", t.rerank_ms}, {"refine", t.refine_ms},     {"total", t.total_ms}};
}

json ResultJson(const SurveyResult& s, const SurveyPrior& prior, const Georeference& georef,
                const std::optional<Eigen::Isometry3d>& truth) {
  const LocalizationResult& r = s.localization;
  json j = {{"success", r.success},
            {"failure_reason", r.failure_reason},
            {"prior",
             {{"position_m",
               {prior.position_in_map.x(), prior.position_in_map.y(), prior.position_in_map.z()}},
              {"radius_m", prior.radius_m},
              {"height_above_ground_m",
               prior.height_above_ground_m ? json(*prior.height_above_ground_m) : json(nullptr)},
              {"yaw_range_deg", {prior.yaw_min_deg, prior.yaw_max_deg}}}},
            {"positions", s.num_positions},
            {"hypotheses", s.num_hypotheses},
            {"winner", s.winner},
            {"timings_ms", TimingsJson(s.timings)},
            {"num_inliers", r.num_inliers},
            {"rms_reproj_error_px", r.rms_reproj_error_px},
            {"sigma_rotation_deg", r.sigma_rotation_deg},
            {"sigma_translation_m", r.sigma_translation_m},
            {"camreloc", BuildInfoJson()}};
  if (r.success) {
    j["cam_from_map"] = RowMajor(r.cam_from_map);
    json pose = PoseJson(r.cam_from_map, georef.georeferenced() ? &georef : nullptr);
    if (pose.contains("wgs84")) {
      pose["wgs84"]["pitch_deg"] = pose["pitch_deg"];
      pose["wgs84"]["roll_deg"] = pose["roll_deg"];
    }
    j["pose"] = pose;
    json cov = json::array();
    for (int i = 0; i < 36; ++i) cov.push_back(r.covariance(i / 6, i % 6));
    j["covariance_6x6"] = cov;
  } else {
    j["pose"] = nullptr;  // a failed survey has no result
  }
  json refined = json::array();
  for (std::size_t i = 0; i < s.refined.size(); ++i)
    refined.push_back(HypothesisJson(s.refined[i], s.refined_results[i]));
  j["refined"] = refined;
  if (truth) {
    const PoseError e = ComputePoseError(r.cam_from_map, *truth);
    j["error"] = {{"e_r_deg", e.rotation_deg}, {"e_t_m", e.center_m}};
  }
  return j;
}

// --trials: surveys from priors moved at random around the truth (localize/survey/survey_eval.h).
int RunTrials(const SurveyArgs& args, const Frame& frame, const std::vector<cv::Mat>& images,
              const MapSource& source, const SurveyPrior& base, const Eigen::Isometry3d& truth,
              const GlobalOptions& global, Warnings& warnings) {
  SurveyEval eval;
  SurveyEvalOptions& o = eval.options;
  o.survey = args.survey;
  o.trials = args.trials;
  o.seed = args.seed;
  o.max_offset_m = args.perturb_position_m > 0.0 ? args.perturb_position_m : base.radius_m;
  if (!args.shard.empty()) ParseShard(args.shard, &o.shard_index, &o.shard_count);
  eval.dataset = args.dataset;
  eval.frame = frame.id;
  eval.map = args.map_dir;
  eval.matcher = args.survey.localizer.matcher.type;
  eval.software = BuildInfo();
  Progress progress("survey", static_cast<std::size_t>(args.trials), global);
  eval.rows = RunSurveyTrials(o, source, frame.camera, images, base, truth, [&](int done, int) {
    progress.Update(static_cast<std::size_t>(done));
  });
  eval.summary = SummarizeSurveyTrials(o, eval.rows);
  eval.warnings = warnings.List();
  std::filesystem::create_directories(args.out);
  WriteSurveyEval(eval, args.out + "/survey_eval.json");
  std::cout << SurveyEvalLine(eval) << std::endl;
  return 0;
}

int Run(SurveyArgs& args, const GlobalOptions& global) {
  if (args.yaw_range.size() != 2 || args.pitch_range.size() != 2 ||
      (!args.heading_range.empty() && args.heading_range.size() != 2))
    throw std::invalid_argument("--yaw-range, --heading-range and --pitch-range take MIN,MAX");
  if (args.video_frames < 1) throw std::invalid_argument("--video-frames must be >= 1");
  if (args.trials < 0) throw std::invalid_argument("--trials must be >= 0");
  args.survey.pitch_min_deg = args.pitch_range[0];
  args.survey.pitch_max_deg = args.pitch_range[1];
  Warnings warnings;
  const std::vector<Frame> frames = LoadFrames(args.dataset, warnings.Sink());
  const Frame& frame = FrameWithId(frames, args.frame_id, args.dataset);
  TiledMap map(args.map_dir);
  WarnWithoutScanClouds(args.survey.localizer.map_scans, map, &warnings);
  const MapSource source = MapSourceFromTiledMap(&map);
  // The map's up axis: the frame's LiDAR z axis in the map when known (mounted level), else +z.
  args.survey.up_in_map = frame.map_from_lidar
                              ? Eigen::Vector3d(frame.map_from_lidar->linear().col(2))
                              : Eigen::Vector3d::UnitZ();
  const SurveyPrior prior = MakePrior(args, frame, map);
  const std::vector<cv::Mat> images = QueryImages(args, frame);
  // The dataset's pose is the truth of the frame's own image only.
  const std::optional<Eigen::Isometry3d> truth =
      args.images.empty() && args.video.empty() ? Truth(frame) : std::nullopt;
  if (!args.shard.empty() && args.trials == 0)
    throw std::invalid_argument("--shard needs --trials");
  if (args.trials > 0) {
    if (!truth)
      throw std::invalid_argument("--trials needs the frame's own image and its pose in the map");
    return RunTrials(args, frame, images, source, prior, *truth, global, warnings);
  }
  SurveyPrior moved = prior;
  if (args.perturb_position_m != 0.0) {
    // Along map +x on the ground plane (the level frame's first axis).
    moved.position_in_map +=
        args.perturb_position_m * LevelFromMap(args.survey.up_in_map).row(0).transpose();
  }
  const SurveyResult s = Survey(args.survey, source, frame.camera, images, moved);
  std::filesystem::create_directories(args.out);
  const Eigen::Isometry3d shown_prior =
      s.refined.empty() ? Eigen::Isometry3d::Identity() : s.refined.front().cam_from_map;
  const ResultPictures pictures =
      DrawResultPictures(args.survey.localizer.render, source, frame.camera, s.query, shown_prior,
                         s.localization, truth);
  WritePng(args.out + "/query_fused.png", s.query);
  WritePng(args.out + "/overlay_best_ranked.png", pictures.overlay_prior);
  WritePng(args.out + "/overlay_result.png", pictures.overlay_estimate);
  WritePng(args.out + "/matches.png", pictures.matches);
  json j = ResultJson(s, moved, map.georeference(), truth);
  j["images"] = images.size();
  j["warnings"] = warnings.Json();
  WriteJson(j, args.out + "/survey.json");
  WriteJson(j, "");
  if (!s.localization.success) {
    std::cerr << "camreloc: survey failed: " << s.localization.failure_reason
              << " (no pose is reported)\n";
    return 3;
  }
  return 0;
}

}  // namespace

void AddSurveyCommand(CLI::App& app, const GlobalOptions& global) {
  auto args = std::make_shared<SurveyArgs>();
  CLI::App* cmd = app.add_subcommand(
      "survey",
      "Pose of a fixed (roadside, pole) camera: position known to a few metres, heading unknown "
      "(exit 3: not found)");
  cmd->add_option("--dataset", args->dataset,
                  "Dataset holding the camera's frame (intrinsics; default image; its pose, when "
                  "known, is the truth the errors are measured against)")
      ->required();
  cmd->add_option("--frame", args->frame_id, "Frame id (default: the first)");
  cmd->add_option("--map", args->map_dir, "Tiled map")->required();
  cmd->add_option("--images", args->images,
                  "Images of the static camera (default: the frame's image); several are fused "
                  "into their temporal median")
      ->delimiter(',');
  cmd->add_option("--video", args->video, "A video of the static camera (OpenCV videoio)");
  cmd->add_option("--video-frames", args->video_frames,
                  "Frames taken from the video, evenly spaced")
      ->capture_default_str();
  CLI::Option_group* pos = cmd->add_option_group("position", "The position prior: exactly one of");
  pos->add_option("--position", args->position, "X,Y[,Z]: camera centre in the map (m)")
      ->delimiter(',');
  pos->add_option("--position-wgs84", args->position_wgs84,
                  "LAT,LON[,ALT]: deg, deg, m ellipsoidal (a georeferenced map)")
      ->delimiter(',');
  pos->add_flag("--position-from-dataset", args->position_from_dataset,
                "The frame's true camera centre (for evaluation, with --perturb-position or "
                "--trials)");
  cmd->add_option("--perturb-position", args->perturb_position_m,
                  "Move the prior centre M metres along map +x on the ground plane; with "
                  "--trials, the largest random offset (default: --radius)")
      ->capture_default_str();
  cmd->add_option("--radius", args->radius_m, "Prior uncertainty on the ground plane (m)")
      ->capture_default_str();
  cmd->add_option("--height", args->height_m,
                  "Camera height above the map's ground (m); default: the position's own height");
  cmd->add_option("--yaw-range", args->yaw_range,
                  "MIN,MAX yaw of the search (deg, map convention: counter-clockwise from map +x)")
      ->delimiter(',')
      ->capture_default_str();
  cmd->add_option("--heading-range", args->heading_range,
                  "MIN,MAX compass heading of the search (deg clockwise from north; georeferenced "
                  "maps), instead of --yaw-range")
      ->delimiter(',');
  cmd->add_option("--pitch-range", args->pitch_range,
                  "MIN,MAX pitch of the search (deg, + = looking up)")
      ->delimiter(',')
      ->capture_default_str();
  cmd->add_option("--pitch-step", args->survey.pitch_step_deg, "Pitch grid step (deg)")
      ->capture_default_str();
  cmd->add_option("--yaw-step", args->survey.yaw_step_deg, "Yaw grid step (deg)")
      ->capture_default_str();
  cmd->add_option("--position-step", args->survey.position_step_m, "Position grid step (m)")
      ->capture_default_str();
  cmd->add_option("--refine", args->survey.refined_hypotheses,
                  "Best-ranked distinct hypotheses handed to the localizer")
      ->capture_default_str();
  cmd->add_option("--trials", args->trials,
                  "Evaluation: N surveys from priors moved at random around the frame's true "
                  "centre (needs --position-from-dataset); writes survey_eval.json")
      ->capture_default_str();
  cmd->add_option("--seed", args->seed, "Seed of --trials")->capture_default_str();
  cmd->add_option("--shard", args->shard,
                  "I/N with --trials: only the trials t with t % N == I (each trial's prior "
                  "depends on the seed and t only); `camreloc merge` joins the shards' "
                  "survey_eval.json files");
  AddLocalizerOptions(cmd, &args->survey.localizer);
  cmd->add_option("--out", args->out,
                  "Output directory (survey.json, overlays, matches.png, query_fused.png)")
      ->required();
  cmd->callback([args, &global] {
    const int code = Run(*args, global);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace camreloc::cli
