// Shared pieces of the camreloc subcommands: global flags, progress on stderr, JSON output.
#pragma once

#include <CLI/CLI.hpp>
#include <cstddef>
#include <functional>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "localize/eval/report.h"
#include "localize/localizer.h"
#include "localize/trajectory_prior.h"
#include "map/io/scan_io.h"
#include "map/store/georeference.h"
#include "map/store/tiled_map.h"

namespace camreloc::cli {

struct GlobalOptions {
  bool quiet = false;        // no progress indicator
  int num_threads = 2;       // OpenMP threads, set once in main
  std::string command_line;  // as typed (ShellCommandLine), for the reports
};

// `frames` with their scans motion-compensated when `deskew` (EnableDeskew); throws
// std::invalid_argument naming `dataset` when none of them has a known sweep motion.
std::vector<Frame> Deskewed(std::vector<Frame> frames, bool deskew, const std::string& dataset);
// The --deskew flag of the commands that read a dataset's scans.
void AddDeskewFlag(CLI::App* cmd, bool* deskew);
// --trajectory-sigmas TILT_DEG,HEIGHT_M into options->tilt_sigma_deg / height_sigma_m.
void AddTrajectorySigmasOption(CLI::App* cmd, TrajectoryPriorOptions* options);

// argv as one line a shell reads back to the same words (words with special characters quoted).
std::string ShellCommandLine(int argc, const char* const* argv);

// A one-line progress indicator on stderr, drawn only when stderr is a terminal and not quiet.
class Progress {
 public:
  Progress(std::string label, std::size_t total, const GlobalOptions& global);
  ~Progress();
  void Update(std::size_t done);
  std::function<void(std::size_t, std::size_t)> Callback();

 private:
  std::string label_;
  std::size_t total_;
  bool enabled_;
  int last_percent_ = -1;
};

// {"version": ..., "git_commit": ..., ...} (apps/build_info.h): the "camreloc" object of every
// result.json and summary.json.
nlohmann::json BuildInfoJson();
// A camera pose in the forms people use: {"map_from_cam": 16 numbers row-major, "position_m":
// [x, y, z] (camera centre in the map), "yaw_deg", "pitch_deg", "roll_deg" (map/camera_pose_ypr.h)}
// and, when `georeference` is georeferenced, "wgs84": {"latitude_deg", "longitude_deg",
// "altitude_m", "heading_deg"} (Georeference::CameraWgs84Pose).
nlohmann::json PoseJson(const Eigen::Isometry3d& cam_from_map, const Georeference* georeference);

// Writes `j` (pretty) to `path` atomically, or to stdout when path is "-" or empty.
void WriteJson(const nlohmann::json& j, const std::string& path);
// The image at `path` (colour), which must have the camera's size; throws std::runtime_error naming
// the file otherwise.
cv::Mat ReadCameraImage(const std::string& path, const Camera& camera);
// Encodes `image` as PNG and writes it atomically (WriteFileAtomic).
void WritePng(const std::string& path, const cv::Mat& image);
// The shipped learned weights: the first that exists of <binary dir>/<file>,
// <binary dir>/../share/camreloc/models/<file> (an install) and, for the build tree's binary only,
// the source tree's data/models/<file>; none: the install path (the error then names it).
std::string DefaultModelPath();
// --matcher dense|sift|learned, --model PATH (learned weights; default DefaultModelPath()),
// --coarse-threshold X and --fine -1|0|1 on `cmd`, writing into *options.
void AddMatcherOptions(CLI::App* cmd, MatcherOptions* options);
// The matcher options plus the localizer's hypothesis search: --yaw-hypotheses,
// --lateral-hypotheses, --fallback-hypotheses and --fallback-lateral.
void AddLocalizerOptions(CLI::App* cmd, LocalizerOptions* options);
// --report (*report: write report.html, localize/eval/report.h) on `cmd`; with_samples:
// --report-samples N as well (options->detailed_samples, >= 0, needs --report).
void AddReportOptions(CLI::App* cmd, bool* report, ReportOptions* options, bool with_samples);
// The run for a report: the command line and BuildInfo().
RunInfo ReportRunInfo(const GlobalOptions& global);
// Writes `html` to DIR/report.html (atomically) and names it on stderr (unless --quiet).
void WriteReport(const std::string& dir, const std::string& html, const GlobalOptions& global);
// The frame of `--frame ID` (the first when `id` is empty); throws std::runtime_error
// "<dataset>: no frame with id '<id>'" when none has it.
const Frame& FrameWithId(const std::vector<Frame>& frames, const std::string& id,
                         const std::string& dataset);
// Informational line on stderr (suppressed by --quiet).
void Info(const GlobalOptions& global, const std::string& message);

// The one place where the warnings of a command go (the libraries hand them to a WarningSink):
// each distinct warning is printed once as one line "camreloc: warning: ..." on stderr (also with
// --quiet) and kept for the command's JSON output ("warnings": [...]). Thread-safe.
class Warnings {
 public:
  void Add(const std::string& message);
  WarningSink Sink();  // valid while this object lives
  std::vector<std::string> List() const;
  nlohmann::json Json() const { return List(); }

 private:
  mutable std::mutex mutex_;
  std::vector<std::string> list_;
};

// Warns when --map-scans asks for scan clouds (LocalizerOptions::map_scans) that `map` does not
// keep, or (auto) for the agreement of the scans it keeps: its renders then draw the whole map.
void WarnWithoutScanClouds(int map_scans, const TiledMap& map, Warnings* warnings);

// Each subcommand registers itself on the root app; its callback does the work and throws on error.
using CommandRegistrar = void (*)(CLI::App& app, const GlobalOptions& global);
void AddMapCommands(CLI::App& app, const GlobalOptions& global);
void AddRenderCommand(CLI::App& app, const GlobalOptions& global);
void AddSynthCommand(CLI::App& app, const GlobalOptions& global);
void AddEvalCommand(CLI::App& app, const GlobalOptions& global);
void AddMergeCommand(CLI::App& app, const GlobalOptions& global);
void AddLocalizeCommand(CLI::App& app, const GlobalOptions& global);
void AddPairsCommand(CLI::App& app, const GlobalOptions& global);
void AddTrainPlotCommand(CLI::App& app, const GlobalOptions& global);
void AddVerdictCommands(CLI::App& app, const GlobalOptions& global);
void AddCalibrateCommand(CLI::App& app, const GlobalOptions& global);
void AddTrackCommand(CLI::App& app, const GlobalOptions& global);
void AddSurveyCommand(CLI::App& app, const GlobalOptions& global);

// A comma-separated list of finite, non-zero offsets (in `unit`) of option `flag`, or "none": the
// empty list. Throws CLI::ValidationError naming the flag.
std::vector<double> OffsetList(const std::string& flag, const std::vector<std::string>& values,
                               const std::string& unit);

}  // namespace camreloc::cli
