#include "apps/cli_common.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <stdexcept>

#include "apps/build_info.h"
#include "localize/learned/learned_matcher.h"
#include "localize/matcher.h"
#include "localize/matchers/dense_matcher.h"
#include "map/camera_pose_ypr.h"
#include "map/io/atomic_file.h"
#include "map/rigid_transform.h"

namespace camreloc::cli {

std::string DefaultModelPath() {
  namespace fs = std::filesystem;
  std::vector<fs::path> candidates;
  std::error_code error;
  const fs::path exe_dir = fs::read_symlink("/proc/self/exe", error).parent_path();
  const bool located = !error;
  if (located) {
    candidates.push_back(exe_dir / CAMRELOC_MODEL_FILE_NAME);
    candidates.push_back(
        (exe_dir / CAMRELOC_MODEL_DIR_FROM_BIN / CAMRELOC_MODEL_FILE_NAME).lexically_normal());
  }
  // The build tree's binary (only that one: an install never reads the source tree).
  if (!located || fs::equivalent(exe_dir, CAMRELOC_BUILD_TREE_BIN_DIR, error))
    candidates.push_back(CAMRELOC_SOURCE_TREE_MODEL);
  for (const fs::path& path : candidates) {
    if (fs::is_regular_file(path, error)) return path.string();
  }
  // None there: where an install keeps them, so that the error names that place.
  return candidates.size() > 1 ? candidates[1].string() : candidates[0].string();
}

void AddMatcherOptions(CLI::App* cmd, MatcherOptions* options) {
  LearnedMatcherOptions& learned = options->Of<LearnedMatcherOptions>();
  if (learned.model_path.empty()) learned.model_path = DefaultModelPath();
  cmd->add_option("--matcher", options->type, "dense, sift or learned")
      ->check(CLI::IsMember({"dense", "sift", "learned"}))
      ->capture_default_str();
  cmd->add_option("--model", learned.model_path,
                  "Weights of the learned matcher (default: the shipped " CAMRELOC_MODEL_FILE_NAME
                  ", found next to the camreloc binary, in <prefix>/share/camreloc/models/ of an "
                  "install, or in the source tree's data/models/ for the build tree's binary)");
  cmd->add_option("--coarse-threshold", learned.coarse_threshold,
                  "Learned matcher: minimum coarse confidence (negative: the weights' own)")
      ->capture_default_str();
  cmd->add_option("--min-coarse-matches", learned.min_coarse_matches,
                  "Learned matcher: keep at least this many coarse matches per view, the most "
                  "confident below the threshold when fewer reach it (0: the threshold alone)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--intensity-normalization", learned.intensity_normalization.enabled,
                  "Learned matcher: map a render whose median intensity is more than 2x from "
                  "KITTI's onto KITTI's distribution (1), or feed it as read (0)")
      ->capture_default_str();
  cmd->add_option("--crop-to-band", learned.crop_to_band,
                  "Learned matcher: match a view taller than KITTI's aspect on the band of rows "
                  "(at KITTI's aspect) where its LiDAR points are (1), or whole (0)")
      ->capture_default_str();
  cmd->add_option("--fine", learned.use_fine,
                  "Learned matcher: fine stage 1 on, 0 off, -1 as the weights recommend")
      ->check(CLI::Range(-1, 1))
      ->capture_default_str();
  DenseMatcherOptions& dense = options->Of<DenseMatcherOptions>();
  cmd->add_option("--dense-cell", dense.cell_px,
                  "Dense matcher (also as the finish): one keypoint per cell of this many "
                  "full-resolution pixels of the rendered view")
      ->check(CLI::Range(4, 200))
      ->capture_default_str();
  cmd->add_option("--dense-min-cornerness", dense.min_cornerness,
                  "Dense matcher: smallest / largest structure-tensor eigenvalue a keypoint's "
                  "patch needs (0: straight edges too)")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  cmd->add_option("--dense-min-score", dense.min_score,
                  "Dense matcher: minimum normalized correlation of a match")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
}

// A comma-separated list of finite, non-zero offsets (in `unit`), or "none": the empty list.
std::vector<double> OffsetList(const std::string& flag, const std::vector<std::string>& values,
                               const std::string& unit) {
  std::vector<double> offsets;
  if (values.size() == 1 && values[0] == "none") return offsets;
  for (const std::string& v : values) {
    std::size_t end = 0;
    double x = NAN;
    try {
      x = std::stod(v, &end);
    } catch (const std::exception&) {
      end = 0;
    }
    if (end != v.size() || !std::isfinite(x) || x == 0.0)
      throw CLI::ValidationError(flag,
                                 "'" + v + "' is not a finite, non-zero offset (" + unit + ")");
    offsets.push_back(x);
  }
  return offsets;
}

void AddLocalizerOptions(CLI::App* cmd, LocalizerOptions* options) {
  AddMatcherOptions(cmd, &options->matcher);
  cmd->add_option("--yaw-hypotheses", options->yaw_offsets_deg,
                  "Yaw offsets (deg) about the up axis tried around the prior")
      ->delimiter(',')
      ->capture_default_str();
  cmd->add_option_function<std::vector<std::string>>(
         "--tilt-hypotheses",
         [options](const std::vector<std::string>& values) {
           options->tilt_offsets_deg = OffsetList("--tilt-hypotheses", values, "deg");
         },
         "When the prior's tilt is unknown: each hypothesis also pitched and rolled by each of "
         "these offsets (deg), e.g. -6,6; none: no tilt hypotheses (default)")
      ->delimiter(',');
  cmd->add_option("--lateral-hypotheses", options->lateral_offsets_m,
                  "Sideways offsets (m) tried around the prior, with each yaw offset")
      ->delimiter(',')
      ->capture_default_str();
  cmd->add_option("--forward-hypotheses", options->forward_offsets_m,
                  "Offsets (m) along the view (on the ground) tried around the prior, with each "
                  "yaw and sideways offset")
      ->delimiter(',')
      ->capture_default_str();
  cmd->add_option("--finish", options->finish_matcher,
                  "Cascade: refine the matcher's estimate again with this matcher (dense, sift or "
                  "learned) at --finish-scale, and judge that estimate; none; or auto: as the "
                  "matcher recommends (the learned weights' metadata.inference.finish_matcher)")
      ->capture_default_str();
  const auto verdict = [](const std::string& v) {
    return v == "permissive" ? VerdictOptions::Permissive() : ReadVerdictFile(v);
  };
  cmd->add_option_function<std::string>(
      "--verdict", [options, verdict](const std::string& v) { options->verdict = verdict(v); },
      "Verdict file (camreloc verdict fit), or 'permissive' (every gate open, the reproduction "
      "measured: to collect calibration samples); default: the matcher's own (the learned "
      "weights' metadata.verdict) or the built-in thresholds");
  cmd->add_option_function<std::string>(
      "--finish-verdict",
      [options, verdict](const std::string& v) { options->finish_verdict = verdict(v); },
      "Same, for the finishing matcher's estimate");
  cmd->add_option("--judge-first", options->judge_first_when_finish_fails,
                  "Cascade: when the finishing matcher verifies no pose or its estimate is "
                  "rejected, judge the first matcher's own estimate by its verdict (1) or fail (0)")
      ->capture_default_str();
  cmd->add_option("--finish-scale", options->finish_scale,
                  "Image scale of the finishing rounds (1 = full resolution)")
      ->capture_default_str();
  cmd->add_option("--refine-radius", options->refine_search_radius_px,
                  "Matcher window (full-resolution px) of the re-render rounds after the first")
      ->capture_default_str();
  cmd->add_option("--iterations", options->max_iterations,
                  "Re-render + re-match rounds per refined hypothesis (fewer when converged)")
      ->capture_default_str();
  cmd->add_option_function<std::vector<std::string>>(
         "--finish-forward",
         [options](const std::vector<std::string>& values) {
           options->finish_forward_offsets_m = OffsetList("--finish-forward", values, "m");
         },
         "Cascade: when the finishing matcher verifies no pose, start it again from the "
         "estimate moved by each of these offsets (m) along its viewing direction on the "
         "ground, and judge the best-supported start; none: no further starts (default "
         "-3,-2,-1,1,2,3)")
      ->delimiter(',');
  cmd->add_option("--finish-forward-full-starts", options->finish_forward_full_starts,
                  "Cascade: how many of those starts (the most supported after one round) get "
                  "the full finishing rounds")
      ->check(CLI::Range(1, 16))
      ->capture_default_str();
  cmd->add_option("--finish-forward-screen-scale", options->finish_forward_screen_scale,
                  "Cascade: image scale of those starts' first round (1 = full resolution)")
      ->capture_default_str();
  cmd->add_option("--finish-forward-when-rejected", options->finish_forward_when_rejected,
                  "Cascade: the same starts along the view when the finishing matcher verifies a "
                  "pose that the verdict rejects (1), or only when it verifies none (0)")
      ->capture_default_str();
  cmd->add_option("--finish-keypoint-spacing", options->finish_keypoint_spacing,
                  "Cascade: keypoint spacing of the finishing rounds as a factor of the finishing "
                  "matcher's own (dense: --dense-cell); 0.7 = twice the keypoints")
      ->check(CLI::Range(0.1, 4.0))
      ->capture_default_str();
  cmd->add_option("--finish-iterations", options->finish_iterations,
                  "Cascade: rounds of the finishing matcher")
      ->capture_default_str();
  cmd->add_option("--surface-spacing", options->render.surface_spacing_m,
                  "Render: point spacing (m) that sets the splat size (about the map's voxel size "
                  "or a scan's point spacing at 1 m)")
      ->capture_default_str();
  cmd->add_option("--finish-surface-spacing", options->finish_surface_spacing_m,
                  "Cascade: --surface-spacing of the finishing rounds' renders (0: the same)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--max-splat", options->render.max_splat_radius_px,
                  "Render: largest splat half-size (full-resolution px)")
      ->capture_default_str();
  cmd->add_option("--reference-focal", options->reference_focal_px,
                  "Focal length (px) the scales and pixel sizes refer to: a camera more than 25% "
                  "from it is matched as if resized to it (0: each camera's own pixels)")
      ->capture_default_str();
  cmd->add_option("--prior-tilt-sigma", options->prior_tilt_sigma_deg,
                  "1-sigma uncertainty (deg) of the prior's roll and pitch, e.g. from an IMU: the "
                  "estimate is kept near the prior's tilt by it (0: unknown)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--prior-height-sigma", options->prior_height_sigma_m,
                  "1-sigma uncertainty (m) of the prior camera's height along the up axis (0: "
                  "unknown)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--sparse-ring-spacing", options->sparse_ring_spacing_deg,
                  "A single scan whose rings lie this far apart (deg) or more is judged by the "
                  "weights' verdict for sparse LiDARs (e.g. dense+prior+sparse; 0: never)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option_function<std::string>(
         "--map-scans",
         [options](const std::string& v) {
           if (v == "auto") {
             options->map_scans = kAgreeingScans;
             return;
           }
           std::size_t used = 0;
           int n = -1;
           try {
             n = std::stoi(v, &used);
           } catch (const std::exception&) {
             used = 0;
           }
           if (used != v.size() || n < 0)
             throw CLI::ValidationError("--map-scans", "'" + v + "' is not auto or a count >= 0");
           options->map_scans = n;
         },
         "In a map that keeps its scans (map build --keep-scans): auto draws the scans that "
         "agree with the one nearest the prior (the whole map where all agree), N only the N "
         "scans nearest the prior, 0 the whole map")
      ->default_str(options->map_scans == kAgreeingScans ? "auto"
                                                         : std::to_string(options->map_scans));
  cmd->add_option("--retry-map-scans", options->retry_map_scans,
                  "When nothing drawn from the whole map (or more agreeing scans) is accepted, "
                  "localize once more from this many scans nearest the prior (0: never)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--max-scan-offset", options->max_scan_offset_m,
                  "--map-scans auto: scans whose shared surfaces lie farther apart (m) are not "
                  "drawn together")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--fallback-hypotheses", options->fallback_hypotheses,
                  "Hypotheses refined when the winner's pose has support but is rejected")
      ->capture_default_str();
  cmd->add_option("--fallback-lateral", options->fallback_lateral_offsets_m,
                  "Sideways offsets (m) ranked for the fallback")
      ->delimiter(',')
      ->capture_default_str();
  cmd->add_option_function<std::vector<std::string>>(
         "--retry-forward",
         [options](const std::vector<std::string>& values) {
           options->retry_forward_offsets_m = OffsetList("--retry-forward", values, "m");
         },
         "When no pose passed: the hypotheses again with the prior moved along the view by each "
         "of these offsets (m), the best --retry-hypotheses refined; none: no retry")
      ->delimiter(',')
      ->default_str("-1,1");
  cmd->add_option("--retry-hypotheses", options->retry_hypotheses,
                  "Hypotheses of --retry-forward refined")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
}

Progress::Progress(std::string label, std::size_t total, const GlobalOptions& global)
    : label_(std::move(label)), total_(total), enabled_(!global.quiet && isatty(STDERR_FILENO)) {}

Progress::~Progress() {
  if (enabled_ && last_percent_ >= 0) std::cerr << "\n";
}

void Progress::Update(std::size_t done) {
  if (!enabled_ || total_ == 0) return;
  const int percent = static_cast<int>(100 * done / total_);
  if (percent == last_percent_) return;
  last_percent_ = percent;
  std::cerr << "\r" << label_ << ": " << done << "/" << total_ << " (" << percent << "%)"
            << std::flush;
}

std::function<void(std::size_t, std::size_t)> Progress::Callback() {
  return [this](std::size_t done, std::size_t) { Update(done); };
}

nlohmann::json BuildInfoJson() {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& [key, value] : BuildInfo()) j[key] = value;
  return j;
}

nlohmann::json PoseJson(const Eigen::Isometry3d& cam_from_map, const Georeference* georeference) {
  const CameraPoseYpr ypr = CameraPoseYprFromCamFromMap(cam_from_map);
  const Eigen::Vector3d& p = ypr.position_in_map;
  nlohmann::json j = {{"map_from_cam", RowMajor(cam_from_map.inverse())},
                      {"position_m", {p.x(), p.y(), p.z()}},
                      {"yaw_deg", ypr.yaw_deg},
                      {"pitch_deg", ypr.pitch_deg},
                      {"roll_deg", ypr.roll_deg}};
  if (georeference && georeference->georeferenced()) {
    const Wgs84Pose geo = georeference->CameraWgs84Pose(cam_from_map);
    j["wgs84"] = {{"latitude_deg", geo.lat_lon_alt.x()},
                  {"longitude_deg", geo.lat_lon_alt.y()},
                  {"altitude_m", geo.lat_lon_alt.z()},
                  {"heading_deg", geo.heading_deg}};
  }
  return j;
}

void WriteJson(const nlohmann::json& j, const std::string& path) {
  if (path.empty() || path == "-") {
    std::cout << j.dump(2) << std::endl;
    return;
  }
  WriteFileAtomic(path, j.dump(2) + "\n");
}

cv::Mat ReadCameraImage(const std::string& path, const Camera& camera) {
  const cv::Mat image = cv::imread(path, cv::IMREAD_COLOR);
  if (image.empty()) throw std::runtime_error(path + ": cannot read image");
  if (image.cols != camera.width || image.rows != camera.height) {
    throw std::runtime_error(path + ": image is " + std::to_string(image.cols) + "x" +
                             std::to_string(image.rows) + " but the camera is " +
                             std::to_string(camera.width) + "x" + std::to_string(camera.height));
  }
  return image;
}

void WritePng(const std::string& path, const cv::Mat& image) {
  std::vector<uchar> bytes;
  if (image.empty() || !cv::imencode(".png", image, bytes)) {
    throw std::runtime_error(path + ": cannot encode image as PNG");
  }
  WriteFileAtomic(path, std::string(bytes.begin(), bytes.end()));
}

std::vector<Frame> Deskewed(std::vector<Frame> frames, bool deskew, const std::string& dataset) {
  if (deskew && EnableDeskew(&frames) == 0) {
    throw std::invalid_argument("--deskew: " + dataset +
                                ": no frame has a known sweep motion (a KITTI odometry layout "
                                "with a pose per sweep in poses.txt)");
  }
  return frames;
}

void AddDeskewFlag(CLI::App* cmd, bool* deskew) {
  cmd->add_flag("--deskew", *deskew,
                "Motion-compensate the scans (KITTI odometry layouts: the sweep's motion from the "
                "poses of the neighbouring sweeps, per-point time from the azimuth)");
}

void AddTrajectorySigmasOption(CLI::App* cmd, TrajectoryPriorOptions* options) {
  std::ostringstream help;
  help << "Tilt (deg) and height (m) sigmas of the trajectory prior (default "
       << options->tilt_sigma_deg << "," << options->height_sigma_m << ")";
  cmd->add_option_function<std::vector<double>>(
         "--trajectory-sigmas",
         [options](const std::vector<double>& v) {
           options->tilt_sigma_deg = v[0];
           options->height_sigma_m = v[1];
         },
         help.str())
      ->check(CLI::PositiveNumber)
      ->expected(2)
      ->delimiter(',');
}

std::string ShellCommandLine(int argc, const char* const* argv) {
  std::string line;
  for (int i = 0; i < argc; ++i) {
    const std::string word = argv[i];
    const bool plain = !word.empty() && word.find_first_not_of(
                                            "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                                            "0123456789_-+=/.,:@%") == std::string::npos;
    std::string quoted = "'";
    for (const char c : word) quoted += c == '\'' ? std::string("'\\''") : std::string(1, c);
    line += (i ? " " : "") + (plain ? word : quoted + "'");
  }
  return line;
}

void AddReportOptions(CLI::App* cmd, bool* report, ReportOptions* options, bool with_samples) {
  CLI::Option* flag = cmd->add_flag(
      "--report", *report,
      "Also write report.html: one self-contained page (pictures embedded, no network) to look "
      "at the run in a browser");
  if (!with_samples) return;
  cmd->add_option("--report-samples", options->detailed_samples,
                  "Samples (eval) or frames (calibrate, track) the report shows in detail, with "
                  "pictures: a third the worst, a third the best, the rest at random (0: none)")
      ->check(CLI::NonNegativeNumber)
      ->needs(flag)
      ->capture_default_str();
}

RunInfo ReportRunInfo(const GlobalOptions& global) { return {global.command_line, BuildInfo()}; }

void WriteReport(const std::string& dir, const std::string& html, const GlobalOptions& global) {
  std::filesystem::create_directories(dir);
  const std::string path = dir + "/report.html";
  WriteFileAtomic(path, html);
  Info(global, "camreloc: wrote " + path);
}

const Frame& FrameWithId(const std::vector<Frame>& frames, const std::string& id,
                         const std::string& dataset) {
  const auto it = std::find_if(frames.begin(), frames.end(),
                               [&](const Frame& f) { return id.empty() || f.id == id; });
  if (it == frames.end()) throw std::runtime_error(dataset + ": no frame with id '" + id + "'");
  return *it;
}

void Info(const GlobalOptions& global, const std::string& message) {
  if (!global.quiet) std::cerr << message << "\n";
}

void WarnWithoutScanClouds(int map_scans, const TiledMap& map, Warnings* warnings) {
  if (map_scans == kAgreeingScans) {
    // Maps by other tools (no scan poses) are drawn whole without a word.
    if (map.has_scan_clouds() && map.scan_agreement().empty())
      warnings->Add(map.dir() +
                    ": --map-scans auto: the map has no scan agreement "
                    "(scan_agreement.txt; `camreloc map agreement --map " +
                    map.dir() + "` measures it): renders draw the whole map");
    return;
  }
  if (map_scans <= 0 || map.has_scan_clouds()) return;
  warnings->Add(map.dir() + ": --map-scans " + std::to_string(map_scans) +
                ": the map keeps no scan clouds (built with --no-keep-scans, before session 43, "
                "or by another tool): renders draw the whole map");
}

void Warnings::Add(const std::string& message) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (std::find(list_.begin(), list_.end(), message) != list_.end()) return;
  list_.push_back(message);
  std::cerr << "camreloc: warning: " << message << std::endl;
}

WarningSink Warnings::Sink() {
  return [this](const std::string& message) { Add(message); };
}

std::vector<std::string> Warnings::List() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return list_;
}

}  // namespace camreloc::cli
