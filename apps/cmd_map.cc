// camreloc map build | map info
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>

#include "apps/cli_common.h"
#include "localize/localizer.h"
#include "map/io/frames_io.h"
#include "map/store/pose_refinement.h"
#include "map/store/posed_scans.h"
#include "map/store/tiled_map.h"

namespace camreloc::cli {
namespace {

struct BuildArgs {
  std::string dataset, out, projector = "Local", json_out;
  std::vector<double> origin;  // lat, lon, alt
  std::vector<std::string> exclude;
  MapBuildOptions options;
  bool deskew = false;
};

nlohmann::json ToJson(const MapBuildStats& s, const std::string& dir) {
  return {{"map", dir},
          {"scans", s.num_scans},
          {"points_in", s.num_points_in},
          {"points_out", s.num_points_out},
          {"points_carved", s.num_points_carved},
          {"tiles", s.num_tiles},
          {"scan_clouds", s.num_scan_clouds},
          {"scan_agreement", !s.agreement.empty()}};
}

std::string Metres(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.3g", v);
  return buf;
}

// The measured pairs' offsets: their count, median and largest, and with `with_matrix` the
// matrix (null: not measured).
nlohmann::json AgreementJson(const ScanAgreement& a, bool with_matrix) {
  const std::vector<double> measured = a.MeasuredOffsets();
  nlohmann::json j = {{"measured_pairs", measured.size()}};
  if (!measured.empty()) {
    j["median_offset_m"] = measured[measured.size() / 2];
    j["largest_offset_m"] = measured.back();
  }
  if (!with_matrix) return j;
  nlohmann::json rows = nlohmann::json::array();
  for (Eigen::Index i = 0; i < a.offset_m.rows(); ++i) {
    nlohmann::json row = nlohmann::json::array();
    for (Eigen::Index k = 0; k < a.offset_m.cols(); ++k) {
      const double v = a.offset_m(i, k);
      row.push_back(std::isnan(v) ? nlohmann::json(nullptr) : nlohmann::json(v));
    }
    rows.push_back(row);
  }
  j["offsets_m"] = rows;
  return j;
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
      {"projector_type", type},
      {"scans", map.scan_poses().size()},
      {"scan_clouds", map.has_scan_clouds()},
      {"scan_agreement", !map.scan_agreement().empty()}};
  if (!map.scan_agreement().empty())  // `map agreement` prints the matrix
    j["agreement"] = AgreementJson(map.scan_agreement(), /*with_matrix=*/false);
  if (map.georeference().georeferenced()) {
    j["origin"] = {{"latitude", proj.origin_latitude_deg},
                   {"longitude", proj.origin_longitude_deg},
                   {"altitude", proj.origin_altitude_m}};
  }
  WriteJson(j, json_out);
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
  const ScanSource source = PosedScansFromFrames(
      Deskewed(LoadFrames(args.dataset, warnings.Sink()), args.deskew, args.dataset), args.exclude);
  Progress progress("map build", source.size, global);
  const MapBuildStats stats = BuildTiledMap(options, source, args.out, progress.Callback());
  nlohmann::json j = ToJson(stats, args.out);
  if (!stats.agreement.empty()) {
    const std::vector<double> offsets = stats.agreement.MeasuredOffsets();
    const double tolerance_m = LocalizerOptions{}.max_scan_offset_m;
    const auto above =
        std::count_if(offsets.begin(), offsets.end(), [&](double v) { return v > tolerance_m; });
    if (above > 0)
      warnings.Add(args.out + ": " + std::to_string(above) + " of " +
                   std::to_string(offsets.size()) + " scan pairs disagree by more than " +
                   Metres(tolerance_m) + " m (largest " + Metres(offsets.back()) +
                   " m): poses from GNSS/INS? `map refine-poses` registers them; the localizing "
                   "commands draw only the scans that agree with the nearest one (--map-scans "
                   "auto)");
    j["agreement"] = AgreementJson(stats.agreement, /*with_matrix=*/false);
  }
  j["warnings"] = warnings.Json();
  WriteJson(j, args.json_out);
}

struct RefineArgs {
  std::string dataset, out, json_out;
  PoseRefinementOptions options;
};

void RunRefine(const RefineArgs& args, const GlobalOptions& global) {
  args.options.Check();
  Warnings warnings;
  const std::vector<Frame> frames = LoadFrames(args.dataset, warnings.Sink());
  PoseRefinementResult result;
  std::set<std::string> scans;
  for (const Frame& f : frames) scans.insert(f.scan_path);
  Progress progress("refine poses", scans.size(), global);
  const std::vector<Frame> refined =
      RefineFramePoses(args.options, frames, &result, progress.Callback());
  nlohmann::json steps = nlohmann::json::array();
  double max_deg = 0.0, max_m = 0.0;  // over the registered steps
  for (std::size_t k = 0; k < result.steps.size(); ++k) {
    const ScanPoseStep& s = result.steps[k];
    nlohmann::json row = {{"frame", result.frame_ids[k]}, {"registered", s.registered}};
    if (k > 0) {
      row["change_deg"] = s.change_deg;
      row["change_m"] = s.change_m;
      row["fitness_m2"] = s.fitness_m2;
    }
    if (!s.reason.empty()) {
      row["reason"] = s.reason;
      warnings.Sink()(result.frame_ids[k] + ": kept the given relative motion: " + s.reason);
    }
    if (s.registered) {
      max_deg = std::max(max_deg, s.change_deg);
      max_m = std::max(max_m, s.change_m);
    }
    steps.push_back(row);
  }
  const std::filesystem::path parent = std::filesystem::path(args.out).parent_path();
  if (!parent.empty()) std::filesystem::create_directories(parent);
  WriteFramesJson(args.out, refined);
  nlohmann::json j = {{"frames", args.out},
                      {"scans", result.steps.size()},
                      {"registered", result.registered},
                      {"max_change_deg", max_deg},
                      {"max_change_m", max_m},
                      {"steps", steps}};
  j["warnings"] = warnings.Json();
  WriteJson(j, args.json_out);
}

void RunAgreement(const std::string& dir, const ScanAgreementOptions& options,
                  const std::string& json_out) {
  options.Check();
  TiledMap map(dir);
  if (!map.has_scan_clouds())
    throw std::runtime_error(dir +
                             ": the map keeps no scan clouds (scans/): rebuild it with "
                             "`map build` (--keep-scans is the default)");
  nlohmann::json j = {{"map", dir}, {"scans", map.scan_poses().size()}};
  j.update(AgreementJson(map.MeasureAgreement(options), /*with_matrix=*/true));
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
  AddDeskewFlag(build, &args->deskew);
  build->add_option("--tile-size", args->options.tile_size_m, "Tile edge (m)")
      ->capture_default_str();
  build->add_option("--voxel", args->options.voxel_size_m, "Voxel merge size (m)")
      ->capture_default_str();
  build->add_option("--min-range", args->options.min_range_m, "Drop points nearer the sensor (m)")
      ->capture_default_str();
  build->add_option("--max-range", args->options.max_range_m, "Drop points farther (m)")
      ->capture_default_str();
  build->add_flag("--carve-dynamic,!--no-carve-dynamic", args->options.carve_dynamic,
                  "Remove points in space other scans' rays pass through (OctoMap; default on)");
  build->add_flag("--keep-scans,!--no-keep-scans", args->options.keep_scans,
                  "Also write each scan's own points (scans/), for renders from the scans nearest "
                  "a camera (--map-scans; default on)");
  build->add_option("--projector", args->projector, "Georeference of the map frame")
      ->check(CLI::IsMember({"Local", "LocalCartesian", "LocalCartesianUTM"}))
      ->capture_default_str();
  build->add_option("--origin", args->origin, "Map origin LAT,LON,ALT (deg, deg, m)")
      ->delimiter(',')
      ->expected(3);
  build->add_option("--exclude", args->exclude, "Frame ids whose scans stay out of the map");
  build->add_option("--json", args->json_out, "Write the summary JSON here (default stdout)");
  build->callback([args, &global] { RunBuild(*args, global); });

  auto refine = std::make_shared<RefineArgs>();
  CLI::App* poses = map->add_subcommand(
      "refine-poses",
      "Make a sequence's scan poses consistent with its scans (each registered to the scans before "
      "it): writes a frames JSON to build the map and evaluate with");
  poses
      ->add_option(
          "--dataset", refine->dataset,
          "Posed scans in sequence order: KITTI odometry sequence, DGP scene or frames JSON")
      ->required();
  poses->add_option("--out", refine->out, "Frames JSON to write (the poses refined)")->required();
  poses->add_option("--voxel", refine->options.voxel_size_m, "Registration voxel size (m)")
      ->capture_default_str();
  poses
      ->add_option("--local-map", refine->options.local_map_scans,
                   "Each scan is registered to this many scans before it, merged")
      ->capture_default_str();
  poses
      ->add_option("--max-change-deg", refine->options.max_change_deg,
                   "A step's registration may change the given relative motion by this much")
      ->capture_default_str();
  poses->add_option("--max-change-m", refine->options.max_change_m, "Same, in metres")
      ->capture_default_str();
  poses->add_option("--json", refine->json_out, "Write the summary JSON here (default stdout)");
  poses->callback([refine, &global] { RunRefine(*refine, global); });

  auto agree_dir = std::make_shared<std::string>();
  auto agree_json = std::make_shared<std::string>();
  auto agree_options = std::make_shared<ScanAgreementOptions>();
  CLI::App* agree = map->add_subcommand(
      "agreement",
      "Measure how far apart the map's scans see their shared surfaces (scan_agreement.txt, "
      "which `map build` writes too) and print the offsets");
  agree->add_option("--map", *agree_dir, "Map directory (with scan clouds)")->required();
  agree
      ->add_option("--samples", agree_options->max_samples,
                   "Points of each scan compared with the others")
      ->capture_default_str();
  agree->add_option("--json", *agree_json, "Write the JSON here (default stdout)");
  agree->callback([agree_dir, agree_options, agree_json] {
    RunAgreement(*agree_dir, *agree_options, *agree_json);
  });

  auto info_dir = std::make_shared<std::string>();
  auto info_json = std::make_shared<std::string>();
  CLI::App* info = map->add_subcommand("info", "Print tiles, point count, bounds and origin");
  info->add_option("--map", *info_dir, "Map directory")->required();
  info->add_option("--json", *info_json, "Write the JSON here (default stdout)");
  info->callback([info_dir, info_json] { RunInfo(*info_dir, *info_json); });
}

}  // namespace camreloc::cli
