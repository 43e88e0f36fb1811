// camreloc localize: the pose of one query image in a map from a prior.
#include <algorithm>
#include <filesystem>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "apps/cli_common.h"
#include "localize/localizer.h"
#include "localize/result_pictures.h"
#include "map/render/frame_view.h"
#include "map/rigid_transform.h"

namespace camreloc::cli {
namespace {

struct LocalizeArgs {
  std::string dataset, frame_id, image, map_dir, out;
  LocalizerOptions localizer;
  std::vector<double> prior;        // 16 numbers, row-major cam_from_map
  std::vector<double> prior_wgs84;  // lat, lon, alt
  double heading_deg = 0.0;
};

Eigen::Isometry3d PriorFromWgs84(const TiledMap& map, const std::vector<double>& lla,
                                 double heading_deg) {
  if (!map.georeference().georeferenced())
    throw std::invalid_argument("--prior-wgs84: the map " + map.dir() +
                                " has no georeference (projector_type Local)");
  return map.georeference().LevelCamFromMap({lla[0], lla[1], lla[2]}, heading_deg);
}

int Run(const LocalizeArgs& args) {
  const std::vector<Frame> frames = LoadFrames(args.dataset);
  const auto it = std::find_if(frames.begin(), frames.end(), [&](const Frame& f) {
    return args.frame_id.empty() || f.id == args.frame_id;
  });
  if (it == frames.end())
    throw std::runtime_error(args.dataset + ": no frame with id '" + args.frame_id + "'");
  const Frame& frame = *it;
  const std::string image_path = args.image.empty() ? frame.image_path : args.image;
  const cv::Mat image = cv::imread(image_path, cv::IMREAD_COLOR);
  if (image.empty()) throw std::runtime_error(image_path + ": cannot read image");
  if (image.cols != frame.camera.width || image.rows != frame.camera.height) {
    throw std::runtime_error(image_path + ": image is " + std::to_string(image.cols) + "x" +
                             std::to_string(image.rows) + " but the camera is " +
                             std::to_string(frame.camera.width) + "x" +
                             std::to_string(frame.camera.height));
  }
  std::unique_ptr<TiledMap> map;
  MapSource source;
  if (!args.map_dir.empty()) {
    map = std::make_unique<TiledMap>(args.map_dir);
    source = MapSourceFromTiledMap(map.get());
  } else {
    source = MapSourceFromClouds(
        {std::make_shared<PointCloud>(ReadScan(frame.scan_path, frame.scan_options))});
  }
  if (args.prior.empty() == args.prior_wgs84.empty())
    throw std::invalid_argument("give exactly one of --prior and --prior-wgs84");
  if (!args.prior_wgs84.empty() && !map) throw std::invalid_argument("--prior-wgs84 needs --map");
  const Eigen::Isometry3d prior = args.prior.empty()
                                      ? PriorFromWgs84(*map, args.prior_wgs84, args.heading_deg)
                                      : RigidFromRowMajor(args.prior, "--prior");
  LocalizerOptions options = args.localizer;
  if (!map) options.up_in_map = Eigen::Vector3d::UnitZ();  // single scan: the lidar frame, z up
  const Localizer localizer(options);
  const LocalizationResult r = localizer.Localize(source, frame.camera, image, prior);

  std::filesystem::create_directories(args.out);
  RenderOptions pictures = options.render;
  pictures.fill_holes = false;
  const RenderedView before = Render(pictures, frame.camera, prior,
                                     source.clouds(frame.camera, prior, pictures.max_depth_m));
  const RenderedView after =
      Render(pictures, frame.camera, r.cam_from_map,
             source.clouds(frame.camera, r.cam_from_map, pictures.max_depth_m));
  WritePng(args.out + "/overlay_prior.png", DrawOverlay(before, image, 60.0));
  WritePng(args.out + "/overlay_result.png", DrawOverlay(after, image, 60.0));
  cv::Mat gray;
  cv::cvtColor(image, gray, cv::COLOR_BGR2GRAY);
  WritePng(args.out + "/matches.png", DrawMatchPairs(after.Intensity8U(), gray, r));
  WritePng(args.out + "/displacements.png", DrawMatchDisplacements(gray, r));
  nlohmann::json j = {{"success", r.success},
                      {"failure_reason", r.failure_reason},
                      {"cam_from_map", RowMajor(r.cam_from_map)},
                      {"prior_cam_from_map", RowMajor(prior)},
                      {"num_matches", r.num_matches},
                      {"num_inliers", r.num_inliers},
                      {"rms_reproj_error_px", r.rms_reproj_error_px},
                      {"iterations", r.iterations},
                      {"hypothesis", r.hypothesis},
                      {"timings_ms",
                       {{"render", r.timings.render_ms},
                        {"match", r.timings.match_ms},
                        {"pnp", r.timings.pnp_ms},
                        {"total", r.timings.total_ms}}}};
  nlohmann::json cov = nlohmann::json::array();
  for (int i = 0; i < 36; ++i) cov.push_back(r.covariance(i / 6, i % 6));
  j["covariance_6x6"] = cov;
  WriteJson(j, args.out + "/result.json");
  WriteJson(j, "");
  if (!r.success) {
    std::cerr << "camreloc: localization failed: " << r.failure_reason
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
  cmd->add_option("--image", args->image, "Query image (default: the frame's image)");
  cmd->add_option("--map", args->map_dir, "Tiled map (default: the frame's own scan)");
  cmd->add_option("--prior", args->prior, "Prior cam_from_map, 16 numbers row-major")
      ->expected(16)
      ->delimiter(',');
  cmd->add_option("--prior-wgs84", args->prior_wgs84,
                  "Prior position LAT,LON,ALT (needs a georeferenced map)")
      ->expected(3)
      ->delimiter(',');
  cmd->add_option("--heading", args->heading_deg,
                  "Prior heading with --prior-wgs84 (deg clockwise from north)");
  AddLocalizerOptions(cmd, &args->localizer);
  cmd->add_option("--out", args->out, "Output directory (result.json, overlays, matches.png)")
      ->required();
  cmd->callback([args] {
    const int code = Run(*args);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace camreloc::cli
