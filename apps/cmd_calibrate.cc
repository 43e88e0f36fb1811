// camreloc calibrate: LiDAR-camera extrinsics from one frame or many (localize/calib/), the
// decalibration check (--check) and the evaluation mode (--evaluate).
#include <algorithm>
#include <filesystem>
#include <iostream>

#include "apps/build_info.h"
#include "apps/cli_common.h"
#include "localize/calib/calibration.h"
#include "localize/calib/calibration_eval.h"
#include "localize/calib/calibration_io.h"
#include "localize/calib/calibration_report.h"
#include "map/io/scan_io.h"
#include "map/render/renderer.h"
#include "map/rigid_transform.h"

namespace camreloc::cli {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

struct CalibrateArgs {
  std::string dataset, out, init_file;
  std::vector<std::string> frame_ids;
  bool init_from_dataset = false;
  bool deskew = false;
  bool check = false;
  bool evaluate = false;
  std::string protocol = "paper";
  double max_shift_m = 0.25;  // cmrnet protocol: the translation range on every axis
  bool no_truth_check = false;
  CalibrationEvalOptions eval;
  CalibrationOptions& calibration = eval.calibration;
  bool report = false;
  ReportOptions report_options;
};

std::vector<const Frame*> SelectFrames(const std::vector<Frame>& frames, const CalibrateArgs& a) {
  return FramesWithIds(frames, a.frame_ids, a.dataset);
}

std::vector<CalibrationFrame> LoadCalibrationFrames(const std::vector<const Frame*>& frames,
                                                    const ExtrinsicGuess* guess,
                                                    const std::string& guess_source) {
  std::vector<CalibrationFrame> out;
  for (const Frame* f : frames) {
    CalibrationFrame c;
    c.id = f->id;
    c.camera = f->camera;
    c.image = ReadCameraImage(f->image_path, f->camera);
    c.scan = std::make_shared<PointCloud>(ReadScan(f->scan_path, f->scan_options));
    if (c.scan->empty()) throw std::runtime_error(f->scan_path + ": the scan has no points");
    c.cam_from_lidar_init = guess ? guess->For(f->id, guess_source) : f->cam_from_lidar;
    out.push_back(std::move(c));
  }
  return out;
}

std::string FileStem(const std::string& id) {
  std::string s = id;
  for (char& c : s)
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '-' && c != '_') c = '_';
  return s;
}

json SigmaJson(const Eigen::Vector3d& t, const Eigen::Vector3d& r) {
  return {{"translation_m", {t.x(), t.y(), t.z()}}, {"rotation_deg", {r.x(), r.y(), r.z()}}};
}

json Finite(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

json ResultJson(const CalibrationResult& r, const std::vector<CalibrationFrame>& frames,
                const CalibrateArgs& args) {
  json covariance = json::array();
  for (int i = 0; i < 6; ++i) {
    json row = json::array();
    for (int k = 0; k < 6; ++k) row.push_back(r.covariance(i, k));
    covariance.push_back(row);
  }
  json per_frame = json::array();
  for (const FrameCalibration& f : r.frames) {
    per_frame.push_back({{"id", f.id},
                         {"verified", f.result.success},
                         {"failure_reason", f.result.failure_reason},
                         {"inliers", f.result.num_inliers},
                         {"rms_reproj_error_px", f.result.rms_reproj_error_px},
                         {"used", f.used},
                         {"outlier", f.outlier},
                         {"to_joint_deg", Finite(f.to_joint_deg)},
                         {"to_joint_m", Finite(f.to_joint_m)},
                         {"estimate", ExtrinsicJson(f.result.cam_from_map)},
                         {"initial", ExtrinsicJson(f.cam_from_lidar_init)},
                         {"time_ms", f.result.timings.total_ms}});
  }
  json j = {
      {"camreloc", BuildInfoJson()},
      {"dataset", args.dataset},
      {"matcher", args.calibration.localizer.matcher.type},
      {"verdict", ToString(r.verdict)},
      {"reason", r.reason},
      {"initial", ExtrinsicJson(frames.front().cam_from_lidar_init)},
      {"estimate", r.has_estimate ? ExtrinsicJson(r.cam_from_lidar) : json(nullptr)},
      {"correction",
       {{"rotation_deg", r.correction_deg},
        {"translation_m", r.correction_m},
        {"cam_from_cam_initial", ExtrinsicJson(r.correction)}}},
      {"covariance", covariance},
      {"covariance_convention",
       "left perturbation [translation m, rotation rad] in the camera frame"},
      {"sigma", SigmaJson(r.sigma_translation_m, r.sigma_rotation_deg)},
      {"sigma_max",
       {{"rotation_deg", r.sigma_rotation_max_deg}, {"translation_m", r.sigma_translation_max_m}}},
      {"reprojection",
       {{"correspondences", r.num_correspondences},
        {"inliers", r.num_inliers},
        {"rms_px", Finite(r.rms_px)},
        {"median_px", Finite(r.median_px)},
        {"rms_initial_px", Finite(r.rms_init_px)},
        {"median_initial_px", Finite(r.median_init_px)}}},
      {"frames_used", r.frames_used},
      {"frames_rejected", r.frames_rejected},
      {"edge_score",
       {{"estimate", Finite(r.edge_score_estimate)}, {"guess", Finite(r.edge_score_guess)}}},
      {"edge_alignment",
       {{"enabled", args.calibration.edges.enabled},
        {"applied", r.edge_alignment.applied},
        {"reason", r.edge_alignment.reason},
        {"frames", r.edge_alignment.frames},
        {"edge_points", r.edge_alignment.edge_points},
        {"score_start", r.edge_alignment.score_start},
        {"score_end", r.edge_alignment.score_end},
        {"moved_deg", r.edge_alignment.moved_deg},
        {"moved_m", r.edge_alignment.moved_m},
        {"time_ms", r.edge_alignment.time_ms}}},
      {"frames", per_frame},
      {"time_ms", r.total_ms}};
  // The result in the extrinsic JSON's keys (ReadExtrinsicGuess reads this file as a guess),
  // only when there is a result to load.
  if (r.verdict != CalibrationVerdict::kUnreliable) j.update(ExtrinsicJson(r.cam_from_lidar));
  return j;
}

// Overlays of the scan on the image at the guess and at the estimate.
void WriteOverlays(const std::string& dir, const CalibrationResult& r,
                   const std::vector<CalibrationFrame>& frames, const RenderOptions& render) {
  fs::create_directories(dir);
  RenderOptions o = render;
  o.fill_holes = false;
  for (std::size_t k = 0; k < frames.size(); ++k) {
    const CalibrationFrame& f = frames[k];
    const std::string stem = dir + "/" + FileStem(f.id);
    WritePng(stem + "_before.png",
             DrawOverlay(Render(o, f.camera, f.cam_from_lidar_init, {f.scan}), f.image, 60.0));
    if (r.has_estimate)
      WritePng(stem + "_after.png",
               DrawOverlay(Render(o, f.camera, r.correction * f.cam_from_lidar_init, {f.scan}),
                           f.image, 60.0));
  }
}

// The files the extrinsic is written to (WriteExtrinsics).
const std::vector<std::string>& ExtrinsicFiles() {
  static const std::vector<std::string> names = {"extrinsic.json", "calib_kitti.txt",
                                                 "lidar-to-camera-extrinsic.json", "frames.json"};
  return names;
}

// The extrinsic in every format; removed when there is no result to load.
std::vector<std::string> WriteExtrinsics(const std::string& out, const CalibrationResult& r,
                                         const std::vector<CalibrationFrame>& frames,
                                         const std::vector<const Frame*>& dataset_frames) {
  if (r.verdict == CalibrationVerdict::kUnreliable) {
    for (const std::string& n : ExtrinsicFiles()) fs::remove(out + "/" + n);
    return {};
  }
  std::vector<std::string> written;
  WriteExtrinsicJson(out + "/extrinsic.json", r.cam_from_lidar);
  written.push_back("extrinsic.json");
  if (frames.front().camera.model == CameraModel::kPinhole) {
    WriteKittiCalib(out + "/calib_kitti.txt", frames.front().camera, r.cam_from_lidar);
    written.push_back("calib_kitti.txt");
  } else {
    fs::remove(out + "/calib_kitti.txt");
  }
  WriteOpenCalibExtrinsic(out + "/lidar-to-camera-extrinsic.json", r.cam_from_lidar);
  written.push_back("lidar-to-camera-extrinsic.json");
  std::vector<Frame> updated;
  for (std::size_t k = 0; k < frames.size(); ++k) {
    Frame f = *dataset_frames[k];
    f.image_path = fs::absolute(f.image_path).string();
    f.scan_path = fs::absolute(f.scan_path).string();
    f.cam_from_lidar = r.correction * frames[k].cam_from_lidar_init;
    updated.push_back(f);
  }
  WriteFramesJson(out + "/frames.json", updated);
  written.push_back("frames.json");
  return written;
}

// What one camera's calibration wrote and says.
struct CameraOutcome {
  CalibrationResult result;
  std::string check_status;  // --check: ok / decalibrated / unknown; else empty
};

// The verdicts of the cameras of one run, and its exit code: --check 4 when any camera is
// decalibrated, else 3 when any cannot tell; without --check 3 when any is unreliable.
struct Tally {
  int improved = 0, unchanged = 0, unreliable = 0, decalibrated = 0, unknown = 0;
  void Add(const CameraOutcome& o) {
    improved += o.result.verdict == CalibrationVerdict::kImproved;
    unchanged += o.result.verdict == CalibrationVerdict::kUnchanged;
    unreliable += o.result.verdict == CalibrationVerdict::kUnreliable;
    decalibrated += o.check_status == "decalibrated";
    unknown += o.check_status == "unknown";
  }
  int ExitCode(bool check) const {
    if (check) return decalibrated > 0 ? 4 : unknown > 0 ? 3 : 0;
    return unreliable > 0 ? 3 : 0;
  }
};

// One camera's frames: CombineFrames, the check, and every output under `dir`.
CameraOutcome WriteCamera(const std::string& dir, std::vector<FrameCalibration> per_frame,
                          const std::vector<CalibrationFrame>& frames,
                          const std::vector<const Frame*>& selected, const CalibrateArgs& args,
                          const Warnings& warnings, const GlobalOptions& global) {
  CameraOutcome o;
  o.result = CombineFrames(args.calibration, std::move(per_frame));
  const CalibrationResult& r = o.result;
  fs::create_directories(dir);
  json j = ResultJson(r, frames, args);
  CalibrationRecord record;
  record.dataset = args.dataset;
  record.matcher = args.calibration.localizer.matcher.type;
  record.init_source = args.init_file.empty() ? "the dataset's extrinsic" : args.init_file;
  record.check_rotation_deg = args.calibration.check_rotation_deg;
  record.check_translation_m = args.calibration.check_translation_m;
  if (args.check) {
    const DecalibrationCheck c = CheckDecalibration(args.calibration, r);
    record.check = c;
    o.check_status = !c.decided ? "unknown" : c.decalibrated ? "decalibrated" : "ok";
    j["check"] = {{"status", o.check_status},
                  {"reason", c.reason},
                  {"threshold_deg", args.calibration.check_rotation_deg},
                  {"threshold_m", args.calibration.check_translation_m},
                  {"correction_deg", c.correction_deg},
                  {"correction_m", c.correction_m},
                  {"correction", ExtrinsicJson(c.correction)},
                  {"resolution_deg", c.resolution_deg},
                  {"resolution_m", c.resolution_m},
                  {"mahalanobis", c.mahalanobis},
                  {"confidence", c.confidence}};
    std::cout << "check: " << o.check_status << ": " << c.reason << "\n";
  }
  WriteOverlays(dir + "/overlays", r, frames, args.calibration.localizer.render);
  j["outputs"] = WriteExtrinsics(dir, r, frames, selected);
  j["warnings"] = warnings.Json();
  WriteJson(j, dir + "/calibration.json");
  if (args.report) {
    record.result = r;
    WriteReport(dir,
                CalibrationHtmlReport(args.report_options, ReportRunInfo(global),
                                      args.calibration.localizer.render, record, frames),
                global);
  }
  std::cout << ToString(r.verdict) << ": " << r.reason << " (" << r.frames_used << " of "
            << frames.size() << " frames used, " << r.frames_rejected << " rejected; " << dir
            << "/calibration.json)" << std::endl;
  return o;
}

int RunCalibrate(CalibrateArgs& args, const GlobalOptions& global) {
  if (!args.init_file.empty() && args.init_from_dataset)
    throw std::invalid_argument("give at most one of --init and --init-from-dataset");
  args.report_options.Check();
  Warnings warnings;
  const std::vector<Frame> all =
      Deskewed(LoadFrames(args.dataset, warnings.Sink()), args.deskew, args.dataset);
  const std::vector<const Frame*> selected = SelectFrames(all, args);
  std::optional<ExtrinsicGuess> guess;
  if (!args.init_file.empty()) guess = ReadExtrinsicGuess(args.init_file);
  const std::vector<CalibrationFrame> frames =
      LoadCalibrationFrames(selected, guess ? &*guess : nullptr, args.init_file);
  Progress progress("calibrate", frames.size(), global);
  std::vector<FrameCalibration> per_frame =
      CalibrateFrames(args.calibration, frames, progress.Callback());
  const std::vector<CameraGroup> groups = GroupFramesByCamera(frames);
  Tally tally;
  if (groups.size() == 1) {
    tally.Add(
        WriteCamera(args.out, std::move(per_frame), frames, selected, args, warnings, global));
    return tally.ExitCode(args.check);
  }
  // Several cameras: one calibration each, under cameras/<name>/, and an index of them here.
  fs::create_directories(args.out);
  for (const std::string& n : ExtrinsicFiles())
    fs::remove(args.out + "/" + n);  // a single-camera run's, stale now
  fs::remove(args.out + "/report.html");
  json cameras = json::array();
  for (const CameraGroup& g : groups) {
    std::vector<FrameCalibration> sub_calibrations;
    std::vector<CalibrationFrame> sub_frames;
    std::vector<const Frame*> sub_selected;
    json ids = json::array();
    for (const std::size_t k : g.frames) {
      sub_calibrations.push_back(std::move(per_frame[k]));  // each frame is in one group
      sub_frames.push_back(frames[k]);
      sub_selected.push_back(selected[k]);
      ids.push_back(frames[k].id);
    }
    const std::string rel = "cameras/" + FileStem(g.name);
    std::cout << g.name << ": ";
    const CameraOutcome o = WriteCamera(args.out + "/" + rel, std::move(sub_calibrations),
                                        sub_frames, sub_selected, args, warnings, global);
    tally.Add(o);
    json c = {{"name", g.name},
              {"dir", rel},
              {"verdict", ToString(o.result.verdict)},
              {"reason", o.result.reason},
              {"frames", ids}};
    if (args.check) c["check"] = o.check_status;
    cameras.push_back(c);
  }
  const CalibrationVerdict overall = tally.unreliable > 0 ? CalibrationVerdict::kUnreliable
                                     : tally.improved > 0 ? CalibrationVerdict::kImproved
                                                          : CalibrationVerdict::kUnchanged;
  const std::string reason =
      std::to_string(groups.size()) +
      " cameras, calibrated each on its own: " + std::to_string(tally.improved) + " improved, " +
      std::to_string(tally.unchanged) + " unchanged, " + std::to_string(tally.unreliable) +
      " unreliable";
  json j = {{"camreloc", BuildInfoJson()},
            {"dataset", args.dataset},
            {"matcher", args.calibration.localizer.matcher.type},
            {"verdict", ToString(overall)},
            {"reason", reason},
            {"cameras", cameras},
            {"warnings", warnings.Json()}};
  if (args.check)
    j["check"] = {{"status", tally.decalibrated > 0 ? "decalibrated"
                             : tally.unknown > 0    ? "unknown"
                                                    : "ok"},
                  {"decalibrated", tally.decalibrated},
                  {"unknown", tally.unknown}};
  WriteJson(j, args.out + "/calibration.json");
  std::cout << ToString(overall) << ": " << reason << " (" << args.out << "/calibration.json)"
            << std::endl;
  return tally.ExitCode(args.check);
}

int RunEvaluate(CalibrateArgs& args, const GlobalOptions& global) {
  if (!args.init_file.empty() || args.init_from_dataset || args.check)
    throw std::invalid_argument(
        "--evaluate perturbs the dataset's own extrinsic: --init, --init-from-dataset and "
        "--check do not apply");
  args.eval.perturbation.protocol = PerturbationProtocolFromString(args.protocol);
  args.eval.perturbation.max_xy_m = args.max_shift_m;
  args.eval.perturbation.max_z_m = args.max_shift_m;
  args.eval.check_at_truth = !args.no_truth_check;
  args.report_options.Check();
  Warnings warnings;
  const std::vector<Frame> all =
      Deskewed(LoadFrames(args.dataset, warnings.Sink()), args.deskew, args.dataset);
  const std::vector<CalibrationFrame> frames =
      LoadCalibrationFrames(SelectFrames(all, args), nullptr, "");
  args.eval.Check();
  Progress progress("calibrate --evaluate",
                    args.eval.beams.size() * args.eval.trials * frames.size() *
                        (args.eval.check_at_truth ? 2 : 1),
                    global);
  CalibrationEvalReport report = RunCalibrationEvaluation(args.eval, frames, progress.Callback());
  report.dataset = args.dataset;
  report.warnings = warnings.List();
  report.software = BuildInfo();
  std::cout << WriteCalibrationEvalReport(report, args.out) << std::flush;
  if (args.report)
    WriteReport(args.out,
                CalibrationEvalHtmlReport(args.report_options, ReportRunInfo(global), report),
                global);
  return 0;
}

}  // namespace

void AddCalibrateCommand(CLI::App& app, const GlobalOptions& global) {
  auto args = std::make_shared<CalibrateArgs>();
#ifdef CAMRELOC_HAVE_LEARNED
  args->calibration.localizer.matcher.type = "learned";  // the best on real frames (issue 13)
#endif
  CLI::App* cmd = app.add_subcommand(
      "calibrate",
      "LiDAR-camera extrinsic (cam_from_lidar) from each frame's own scan and image; several "
      "frames of one rig give one joint estimate. Verdict improved / unchanged / unreliable "
      "(exit 3: unreliable; --check: exit 4 decalibrated)");
  cmd->add_option("--dataset", args->dataset, "Dataset (any layout LoadFrames reads)")->required();
  AddDeskewFlag(cmd, &args->deskew);
  cmd->add_option("--frames", args->frame_ids, "Only these frame ids (default: all)")
      ->delimiter(',');
  cmd->add_option("--init", args->init_file,
                  "Initial extrinsic: a KITTI calib (Tr_velo_to_cam), an OpenCalib extrinsic JSON, "
                  "a frames JSON or an extrinsic/calibration JSON (cam_from_lidar)");
  cmd->add_flag("--init-from-dataset", args->init_from_dataset,
                "Initial extrinsic = the dataset's own (the default without --init)");
  cmd->add_option(
         "--out", args->out,
         "Output directory: calibration.json, extrinsic.json, calib_kitti.txt, "
         "lidar-to-camera-extrinsic.json, frames.json, overlays/, report.html (--evaluate: "
         "calibration_eval.json, calibration_eval.md, report.html)")
      ->required();
  cmd->add_flag("--check", args->check,
                "Decalibration check of the initial extrinsic: status ok / decalibrated / unknown");
  cmd->add_option("--check-deg", args->calibration.check_rotation_deg,
                  "--check: rotation beyond which the extrinsic is decalibrated (deg)")
      ->capture_default_str();
  cmd->add_option("--check-m", args->calibration.check_translation_m,
                  "--check: translation beyond which the extrinsic is decalibrated (m)")
      ->capture_default_str();
  cmd->add_option("--sigma-floor-deg", args->calibration.sigma_floor_deg,
                  "Verdict: one frame's rotation uncertainty (deg, 1 sigma) at least")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--sigma-floor-m", args->calibration.sigma_floor_m,
                  "Verdict: one frame's translation uncertainty (m, 1 sigma) at least")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--sigma-rig-floor-deg", args->calibration.sigma_rig_floor_deg,
                  "Verdict: the joint estimate's rotation uncertainty (deg, 1 sigma) that more "
                  "frames do not reduce (errors all frames of the rig share)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--sigma-rig-floor-m", args->calibration.sigma_rig_floor_m,
                  "Verdict: the same for the translation (m)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--hold-rotation", args->calibration.hold_insignificant_rotation,
                  "Verdict: when only the translation of the correction is significant and its "
                  "rotation within --hold-rotation-sigmas, keep the guess's rotation and refit "
                  "the translation (1), or apply both (0)")
      ->capture_default_str();
  cmd->add_option("--edges", args->calibration.edges.enabled,
                  "Refine the joint estimate of --edge-min-frames or more frames by aligning the "
                  "scans' edges with the images' (1), or keep the matches' estimate (0)")
      ->capture_default_str();
  cmd->add_option("--edge-compare", args->calibration.edges.compare,
                  "Score the estimate and the guess by their image edges (calibration.json "
                  "edge_score): a change the edges do not support is unreliable (1), or the "
                  "matches alone decide (0)")
      ->capture_default_str();
  cmd->add_option("--edge-blur", args->calibration.edges.blur_px,
                  "--edges: blur of the image's edge map (px), coarse to fine, one search each")
      ->capture_default_str();
  cmd->add_option("--edge-min-frames", args->calibration.edges.min_frames,
                  "--edges: frames used the joint estimate needs for the alignment (1: also each "
                  "frame alone)")
      ->capture_default_str();
  cmd->add_option("--edge-between", args->calibration.edges.between_returns,
                  "--edges: a depth edge half-way between its two returns (1) or at the nearer (0)")
      ->capture_default_str();
  cmd->add_option("--edge-across-deg", args->calibration.edges.across_deg,
                  "--edges: also pair each return with the first below it in the image within "
                  "this angle (the next ring: horizontal edges); 0: along the scan's order only")
      ->capture_default_str();
  cmd->add_option("--edge-intensity-weight", args->calibration.edges.intensity_weight,
                  "--edges: weight of the scan's intensity steps against its depth edges")
      ->capture_default_str();
  cmd->add_option("--hold-rotation-sigmas", args->calibration.hold_rotation_sigmas,
                  "Verdict: --hold-rotation holds rotations within this many sigmas")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_flag("--evaluate", args->evaluate,
                "Evaluation: perturb the dataset's extrinsic, calibrate, score against it");
  cmd->add_option("--protocol", args->protocol,
                  "--evaluate: paper (+-10 deg yaw, 1 m on the ground plane) or cmrnet (+-10 deg "
                  "and +-MAX_SHIFT m on every axis)")
      ->check(CLI::IsMember({"paper", "cmrnet"}))
      ->capture_default_str();
  cmd->add_option("--max-shift", args->max_shift_m, "--evaluate, cmrnet: translation range (m)")
      ->capture_default_str();
  cmd->add_option("--trials", args->eval.trials, "--evaluate: perturbations")
      ->capture_default_str();
  cmd->add_option("--seed", args->eval.seed, "--evaluate: seed of the perturbations")
      ->capture_default_str();
  cmd->add_option("--beams", args->eval.beams,
                  "--evaluate: emulated beam counts (ring dropout), e.g. 64,32,16")
      ->delimiter(',');
  cmd->add_option("--source-beams", args->eval.source_beams,
                  "--evaluate: beams of the dataset's LiDAR")
      ->capture_default_str();
  cmd->add_flag("--no-truth-check", args->no_truth_check,
                "--evaluate: skip the runs from the true extrinsic (false-alarm rate)");
  AddLocalizerOptions(cmd, &args->calibration.localizer);
  AddReportOptions(cmd, &args->report, &args->report_options, /*with_samples=*/true);
  cmd->callback([args, &global] {
    const int code = args->evaluate ? RunEvaluate(*args, global) : RunCalibrate(*args, global);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace camreloc::cli
