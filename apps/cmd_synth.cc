// camreloc synth: generate a synthetic KITTI-layout sequence with exact ground truth.
#include <fstream>
#include <memory>
#include <optional>
#include <sstream>
#include <stdexcept>

#include "apps/cli_common.h"
#include "map/synthetic/synthetic_dataset.h"

namespace camreloc::cli {

namespace {

struct SynthArgs {
  std::string out_dir;
  std::string config_path;
  std::optional<std::uint64_t> seed;
};

SyntheticDatasetOptions LoadOptions(const SynthArgs& args) {
  if (args.config_path.empty()) return {};
  std::ifstream in(args.config_path);
  if (!in) throw std::runtime_error(args.config_path + ": cannot open");
  std::stringstream text;
  text << in.rdbuf();
  return ParseSyntheticDatasetOptions(text.str(), args.config_path);
}

void RunSynth(const SynthArgs& args, const GlobalOptions& global) {
  SyntheticDatasetOptions options = LoadOptions(args);
  if (args.seed) options.seed = *args.seed;
  options.num_threads = global.num_threads;
  Progress progress("synth", options.trajectory.num_scans + options.queries.size(), global);
  const SyntheticDatasetSummary s =
      WriteSyntheticDataset(options, args.out_dir, progress.Callback());
  WriteJson({{"out_dir", s.out_dir},
             {"seed", options.seed},
             {"num_frames", s.num_frames},
             {"num_queries", s.num_queries},
             {"num_points", s.num_points},
             {"num_primitives", s.num_primitives},
             {"path_length_m", s.path_length_m},
             {"bytes_written", s.bytes_written},
             {"threads", options.num_threads},
             {"time_s",
              {{"scene", s.scene_s},
               {"lidar", s.lidar_s},
               {"camera", s.camera_s},
               {"write", s.write_s},
               {"total", s.total_s}}}},
            "-");
}

}  // namespace

void AddSynthCommand(CLI::App& app, const GlobalOptions& global) {
  auto args = std::make_shared<SynthArgs>();
  CLI::App* cmd = app.add_subcommand(
      "synth", "Generate a synthetic street sequence (KITTI odometry layout, exact ground truth)");
  cmd->add_option("--out", args->out_dir,
                  "Output folder (created; an earlier synth output is replaced)")
      ->required();
  cmd->add_option("--config", args->config_path,
                  "Config JSON (see data/README.md); default: built-in")
      ->check(CLI::ExistingFile);
  cmd->add_option("--seed", args->seed, "Override the config's seed");
  cmd->callback([args, &global] { RunSynth(*args, global); });
}

}  // namespace camreloc::cli
