// camreloc eval: the benchmark harness (see localize/evaluation.h).
#include <iostream>

#include "apps/build_info.h"
#include "apps/cli_common.h"
#include "localize/eval/evaluation.h"

namespace camreloc::cli {
namespace {

struct EvalArgs {
  std::string dataset, out, protocol = "paper";
  EvalOptions options;
};

void Run(EvalArgs& args, const GlobalOptions& global) {
  args.options.perturbation.protocol = PerturbationProtocolFromString(args.protocol);
  Warnings warnings;
  const std::vector<Frame> frames = LoadFrames(args.dataset, warnings.Sink());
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
}

}  // namespace

void AddEvalCommand(CLI::App& app, const GlobalOptions& global) {
  auto args = std::make_shared<EvalArgs>();
  CLI::App* cmd =
      app.add_subcommand("eval", "Localize perturbed priors of every frame and score the results");
  cmd->add_option("--dataset", args->dataset, "Dataset (any layout LoadFrames reads)")->required();
  cmd->add_option("--out", args->out, "Output directory (summary.json, summary.md)")->required();
  cmd->add_option("--protocol", args->protocol, "Prior perturbation: paper or cmrnet")
      ->check(CLI::IsMember({"paper", "cmrnet"}))
      ->capture_default_str();
  cmd->add_option("--trials", args->options.trials, "Priors per frame")->capture_default_str();
  cmd->add_option("--seed", args->options.seed, "Seed of the priors")->capture_default_str();
  AddLocalizerOptions(cmd, &args->options.localizer);
  cmd->add_option("--map", args->options.map_dir,
                  "Tiled map (map mode); default: each frame's own scan");
  cmd->add_option("--frames", args->options.frame_ids, "Only these frame ids")->delimiter(',');
  cmd->add_option("--priors", args->options.priors_file,
                  "Rerun the priors of an earlier summary.json");
  cmd->add_option("--max-yaw", args->options.perturbation.max_yaw_deg,
                  "Yaw range of the priors (deg)")
      ->capture_default_str();
  cmd->add_option("--shift", args->options.perturbation.translation_m,
                  "Paper protocol: ground shift of the priors (m)")
      ->capture_default_str();
  cmd->callback([args, &global] { Run(*args, global); });
}

}  // namespace camreloc::cli
