// camreloc map build | map info
#include <nlohmann/json.hpp>

#include "apps/cli_common.h"
#include "map/io/frames_io.h"
#include "map/store/posed_scans.h"
#include "map/store/tiled_map.h"

namespace camreloc::cli {
namespace {

struct BuildArgs {
  std::string dataset, out, projector = "Local", json_out;
  std::vector<double> origin;  // lat, lon, alt
  std::vector<std::string> exclude;
  MapBuildOptions options;
};

nlohmann::json ToJson(const MapBuildStats& s, const std::string& dir) {
  return {{"map", dir},
          {"scans", s.num_scans},
          {"points_in", s.num_points_in},
          {"points_out", s.num_points_out},
          {"points_carved", s.num_points_carved},
          {"tiles", s.num_tiles}};
}

void RunBuild(const BuildArgs& args, const GlobalOptions& global) {
  MapBuildOptions options = args.options;
  options.projector.type = args.projector == "Local"            ? ProjectorType::kLocal
                           : args.projector == "LocalCartesian" ? ProjectorType::kLocalCartesian
                                                                : ProjectorType::kLocalCartesianUTM;
  if (options.projector.type != ProjectorType::kLocal) {
    if (args.origin.size() != 3)
      throw std::invalid_argument("--origin LAT,LON,ALT is required with --projector " +
                                  args.projector);
    options.projector.origin_latitude_deg = args.origin[0];
    options.projector.origin_longitude_deg = args.origin[1];
    options.projector.origin_altitude_m = args.origin[2];
  }
  Warnings warnings;
  const ScanSource source =
      PosedScansFromFrames(LoadFrames(args.dataset, warnings.Sink()), args.exclude);
  Progress progress("map build", source.size, global);
  const MapBuildStats stats = BuildTiledMap(options, source, args.out, progress.Callback());
  nlohmann::json j = ToJson(stats, args.out);
  j["warnings"] = warnings.Json();
  WriteJson(j, args.json_out);
}

void RunInfo(const std::string& dir, const std::string& json_out) {
  TiledMap map(dir);
  const MapInfo info = map.Info();
  const ProjectorInfo& proj = map.georeference().info();
  const char* type = proj.type == ProjectorType::kLocal            ? "Local"
                     : proj.type == ProjectorType::kLocalCartesian ? "LocalCartesian"
                                                                   : "LocalCartesianUTM";
  nlohmann::json j = {
      {"map", dir},
      {"tiles", info.num_tiles},
      {"tile_size_m", map.tile_size_m()},
      {"points", info.num_points},
      {"bounds_min_m", {info.min_in_map.x(), info.min_in_map.y(), info.min_in_map.z()}},
      {"bounds_max_m", {info.max_in_map.x(), info.max_in_map.y(), info.max_in_map.z()}},
      {"projector_type", type}};
  if (map.georeference().georeferenced()) {
    j["origin"] = {{"latitude", proj.origin_latitude_deg},
                   {"longitude", proj.origin_longitude_deg},
                   {"altitude", proj.origin_altitude_m}};
  }
  WriteJson(j, json_out);
}

}  // namespace

void AddMapCommands(CLI::App& app, const GlobalOptions& global) {
  CLI::App* map = app.add_subcommand("map", "Build and inspect tiled intensity maps");
  map->require_subcommand(1);

  auto args = std::make_shared<BuildArgs>();
  CLI::App* build = map->add_subcommand("build", "Build a tiled map from posed scans");
  build
      ->add_option("--dataset", args->dataset,
                   "Posed scans: KITTI odometry sequence, DGP scene or frames JSON")
      ->required();
  build->add_option("--out", args->out, "Map directory to write")->required();
  build->add_option("--tile-size", args->options.tile_size_m, "Tile edge (m)")
      ->capture_default_str();
  build->add_option("--voxel", args->options.voxel_size_m, "Voxel merge size (m)")
      ->capture_default_str();
  build->add_option("--min-range", args->options.min_range_m, "Drop points nearer the sensor (m)")
      ->capture_default_str();
  build->add_option("--max-range", args->options.max_range_m, "Drop points farther (m)")
      ->capture_default_str();
  build->add_flag("--carve-dynamic", args->options.carve_dynamic,
                  "Remove points in space that later rays pass through (OctoMap)");
  build->add_option("--projector", args->projector, "Georeference of the map frame")
      ->check(CLI::IsMember({"Local", "LocalCartesian", "LocalCartesianUTM"}))
      ->capture_default_str();
  build->add_option("--origin", args->origin, "Map origin LAT,LON,ALT (deg, deg, m)")
      ->delimiter(',')
      ->expected(3);
  build->add_option("--exclude", args->exclude, "Frame ids whose scans stay out of the map");
  build->add_option("--json", args->json_out, "Write the summary JSON here (default stdout)");
  build->callback([args, &global] { RunBuild(*args, global); });

  auto info_dir = std::make_shared<std::string>();
  auto info_json = std::make_shared<std::string>();
  CLI::App* info = map->add_subcommand("info", "Print tiles, point count, bounds and origin");
  info->add_option("--map", *info_dir, "Map directory")->required();
  info->add_option("--json", *info_json, "Write the JSON here (default stdout)");
  info->callback([info_dir, info_json] { RunInfo(*info_dir, *info_json); });
}

}  // namespace camreloc::cli
