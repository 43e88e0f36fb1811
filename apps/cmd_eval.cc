// camreloc eval: the benchmark harness (see localize/evaluation.h).
#include <algorithm>
#include <filesystem>
#include <iostream>
#include <set>

#include "apps/build_info.h"
#include "apps/cli_common.h"
#include "localize/eval/evaluation.h"
#include "localize/eval/localize_list.h"
#include "localize/survey/survey_eval.h"

namespace camreloc::cli {
namespace {

struct EvalArgs {
  std::string dataset, out, protocol = "paper", shard;
  EvalOptions options;
  bool report = false;
  ReportOptions report_options;
  bool deskew = false;
};

void Run(EvalArgs& args, const GlobalOptions& global) {
  args.report_options.seed = args.options.seed;
  args.report_options.Check();
  args.options.perturbation.protocol = PerturbationProtocolFromString(args.protocol);
  if (!args.shard.empty())
    ParseShard(args.shard, &args.options.shard_index, &args.options.shard_count);
  Warnings warnings;
  const std::vector<Frame> frames =
      Deskewed(LoadFrames(args.dataset, warnings.Sink()), args.deskew, args.dataset);
  args.options.Check();  // bad options before the map is opened
  if (!args.options.map_dir.empty())
    WarnWithoutScanClouds(args.options.localizer.map_scans, TiledMap(args.options.map_dir),
                          &warnings);
  Progress progress(
      "eval",
      (args.options.frame_ids.empty() ? frames.size() : args.options.frame_ids.size()) *
          args.options.trials,
      global);
  EvalReport report = RunEvaluation(args.options, frames, progress.Callback());
  report.dataset = args.dataset;
  report.software = BuildInfo();
  report.warnings = warnings.List();
  std::cout << WriteEvalReport(report, args.out) << std::endl;
  if (args.report) {
    WriteReport(
        args.out,
        EvalHtmlReport(args.report_options, ReportRunInfo(global), args.options, frames, report),
        global);
  }
}

}  // namespace

void AddEvalCommand(CLI::App& app, const GlobalOptions& global) {
  auto args = std::make_shared<EvalArgs>();
  CLI::App* cmd =
      app.add_subcommand("eval", "Localize perturbed priors of every frame and score the results");
  cmd->add_option("--dataset", args->dataset, "Dataset (any layout LoadFrames reads)")->required();
  AddDeskewFlag(cmd, &args->deskew);
  cmd->add_option("--out", args->out, "Output directory (summary.json, summary.md, report.html)")
      ->required();
  cmd->add_option("--protocol", args->protocol, "Prior perturbation: paper or cmrnet")
      ->check(CLI::IsMember({"paper", "cmrnet"}))
      ->capture_default_str();
  cmd->add_option("--trials", args->options.trials, "Priors per frame")->capture_default_str();
  cmd->add_option("--seed", args->options.seed, "Seed of the priors")->capture_default_str();
  AddLocalizerOptions(cmd, &args->options.localizer);
  cmd->add_option("--prior-from-protocol", args->options.prior_sigmas_from_protocol,
                  "Tell the localizer how well the protocol's priors know tilt and height (paper: "
                  "a ground vehicle's 0.1 deg / 0.025 m; cmrnet: none, it moves both) "
                  "unless --prior-tilt-sigma / --prior-height-sigma are given; 0: no prior")
      ->capture_default_str();
  cmd->add_option("--map", args->options.map_dir,
                  "Tiled map (map mode); default: each frame's own scan");
  cmd->add_option("--trajectory-prior", args->options.trajectory_prior,
                  "Map mode, priors without tilt and height (cmrnet): take them from the map's "
                  "scan poses (scan_poses.txt) at the prior's place; 0: the priors as drawn")
      ->capture_default_str();
  AddTrajectorySigmasOption(cmd, &args->options.trajectory);
  cmd->add_option("--frames", args->options.frame_ids, "Only these frame ids")->delimiter(',');
  cmd->add_option("--priors", args->options.priors_file,
                  "Rerun the priors of an earlier summary.json");
  cmd->add_option("--max-yaw", args->options.perturbation.max_yaw_deg,
                  "Yaw range of the priors (deg)")
      ->capture_default_str();
  cmd->add_option("--shift", args->options.perturbation.translation_m,
                  "Paper protocol: ground shift of the priors (m)")
      ->capture_default_str();
  cmd->add_option("--max-tilt", args->options.perturbation.max_roll_pitch_deg,
                  "cmrnet protocol: roll and pitch range of the priors (deg)")
      ->capture_default_str();
  cmd->add_option("--max-xy", args->options.perturbation.max_xy_m,
                  "cmrnet protocol: range of the priors on each ground axis (m)")
      ->capture_default_str();
  cmd->add_option("--max-z", args->options.perturbation.max_z_m,
                  "cmrnet protocol: height range of the priors (m)")
      ->capture_default_str();
  cmd->add_option("--beams", args->options.beams,
                  "Single-frame mode: emulate a sparser LiDAR, every (source/beams)-th ring of "
                  "each scan kept (e.g. 32, 16); 0: the scans as read")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--source-beams", args->options.source_beams, "--beams: the dataset's LiDAR")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--shard", args->shard,
                  "I/N: only shard I of N (sample g = frame * trials + trial belongs to shard "
                  "g % N); `camreloc merge` joins the shards' summary.json files");
  AddReportOptions(cmd, &args->report, &args->report_options, /*with_samples=*/true);
  cmd->callback([args, cmd, &global] {
    // An explicit --lateral-hypotheses (also "0") replaces the protocol's.
    args->options.lateral_from_protocol = cmd->get_option("--lateral-hypotheses")->count() == 0;
    Run(*args, global);
  });
}

namespace {

// Reads every shard, merges them, writes `path` (its folder created) and prints the one-line
// summary.
template <typename Run, typename Read, typename Merge, typename Write, typename Line>
void MergeInto(const std::vector<std::string>& inputs, const std::string& path, Read read,
               Merge merge, Write write, Line line) {
  std::vector<Run> shards;
  for (const std::string& input : inputs) shards.push_back(read(input));
  const Run merged = merge(shards);
  std::filesystem::create_directories(std::filesystem::path(path).parent_path());
  write(merged, path);
  std::cout << line(merged) << std::endl;
}

}  // namespace

void AddMergeCommand(CLI::App& app, const GlobalOptions&) {
  struct MergeArgs {
    std::vector<std::string> inputs;
    std::string out;
  };
  auto args = std::make_shared<MergeArgs>();
  CLI::App* cmd = app.add_subcommand(
      "merge",
      "Join the summary.json files of `eval --shard I/N` runs (the localize_list.json files of "
      "`localize --frames/--all-frames --shard I/N`, the survey_eval.json files of "
      "`survey --trials --shard I/N`) into the run's");
  cmd->add_option("inputs", args->inputs,
                  "summary.json (localize_list.json, survey_eval.json) of every shard")
      ->required();
  cmd->add_option("--out", args->out,
                  "Output directory (summary.json and summary.md; or localize_list.json; or "
                  "survey_eval.json)")
      ->required();
  cmd->callback([args] {
    std::set<std::string> kinds;
    for (const std::string& path : args->inputs) kinds.insert(ResultFileKind(path));
    if (kinds.size() > 1)
      throw std::invalid_argument(
          "merge: the inputs are of different kinds (eval summary.json, survey_eval.json, "
          "localize_list.json)");
    if (*kinds.begin() == "survey_eval") {
      MergeInto<SurveyEval>(args->inputs, args->out + "/survey_eval.json", ReadSurveyEval,
                            MergeSurveyEvals, WriteSurveyEval, SurveyEvalLine);
      return;
    }
    if (*kinds.begin() == "localize_list") {
      MergeInto<LocalizeList>(args->inputs, args->out + "/localize_list.json", ReadLocalizeList,
                              MergeLocalizeLists, WriteLocalizeList, LocalizeListLine);
      return;
    }
    std::vector<EvalReport> shards;
    for (const std::string& path : args->inputs) shards.push_back(ReadEvalReport(path));
    std::cout << WriteEvalReport(MergeEvalReports(shards), args->out) << std::endl;
  });
}

}  // namespace camreloc::cli
