// camreloc pairs: training pairs of the learned matcher into shard files
// (localize/learned/pair_shard.h).
#include <fstream>
#include <iostream>
#include <sstream>

#include "apps/cli_common.h"
#include "localize/learned/pair_generator.h"
#include "map/io/frames_io.h"
#include "map/synthetic/synthetic_dataset.h"

namespace camreloc::cli {
namespace {

struct PairsArgs {
  std::string dataset, synthetic, out;
  std::vector<std::string> include, exclude;  // frame id substrings
  int count = 100, per_shard = 32;
  int map_neighbours = 0;  // > 0: map-mode pairs (the neighbours' scans as the map)
  std::uint64_t seed = 1;
  PairGeneratorOptions options;
};

bool Selected(const std::string& id, const PairsArgs& args) {
  auto any = [&](const std::vector<std::string>& parts) {
    for (const auto& p : parts)
      if (id.find(p) != std::string::npos) return true;
    return false;
  };
  return (args.include.empty() || any(args.include)) && !any(args.exclude);
}

std::vector<PairSource> LoadSources(const PairsArgs& args, Warnings& warnings) {
  std::vector<PairSource> sources;
  if (!args.dataset.empty()) {
    std::vector<Frame> frames;
    for (const Frame& f : LoadFrames(args.dataset, warnings.Sink()))
      if (Selected(f.id, args)) frames.push_back(f);
    sources = args.map_neighbours > 0 ? MapModePairSourcesFromFrames(frames, args.map_neighbours)
                                      : PairSourcesFromFrames(frames);
  }
  if (!args.synthetic.empty()) {
    std::ifstream in(args.synthetic);
    if (!in) throw std::runtime_error(args.synthetic + ": cannot open synthetic config");
    std::stringstream text;
    text << in.rdbuf();
    const SyntheticWorld world(ParseSyntheticDatasetOptions(text.str(), args.synthetic));
    for (auto& s : PairSourcesFromSynthetic(world)) sources.push_back(std::move(s));
  }
  if (sources.empty())
    throw std::runtime_error("pairs: no frames selected (--dataset / --synthetic / --include)");
  return sources;
}

void Run(const PairsArgs& args, const GlobalOptions& global) {
  Warnings warnings;
  const std::vector<PairSource> sources = LoadSources(args, warnings);
  Info(global, "pairs: " + std::to_string(sources.size()) + " source frames");
  Progress progress("pairs", static_cast<std::size_t>(args.count), global);
  const PairShardSummary s = WritePairShards(args.options, sources, args.out, args.count, args.seed,
                                             args.per_shard, progress.Callback());
  nlohmann::json j = {{"out", args.out},
                      {"sources", sources.size()},
                      {"pairs", s.num_pairs},
                      {"shards", s.num_shards},
                      {"mean_repeatable_fraction", s.mean_repeatable_fraction},
                      {"warnings", warnings.Json()}};
  std::cout << j.dump(2) << std::endl;
}

}  // namespace

void AddPairsCommand(CLI::App& app, const GlobalOptions& global) {
  auto args = std::make_shared<PairsArgs>();
  CLI::App* cmd =
      app.add_subcommand("pairs", "Render training pairs of the learned matcher into shard files");
  cmd->add_option("--dataset", args->dataset, "Real frames (any layout LoadFrames reads)");
  cmd->add_option("--synthetic", args->synthetic,
                  "Synthetic world config (JSON, e.g. data/default_scene.json)");
  cmd->add_option("--out", args->out, "Output folder for pairs_NNNNN.shard")->required();
  cmd->add_option("--count", args->count, "Number of pairs")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  cmd->add_option("--seed", args->seed, "Seed of the priors and dropout")->capture_default_str();
  cmd->add_option("--per-shard", args->per_shard, "Pairs per shard file")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  cmd->add_option("--include", args->include, "Only frames whose id contains one of these")
      ->delimiter(',');
  cmd->add_option("--exclude", args->exclude, "Skip frames whose id contains one of these")
      ->delimiter(',');
  cmd->add_option("--map-neighbours", args->map_neighbours,
                  "Map mode: the map is the scans of up to K frames before and after each frame "
                  "(not its own); 0: each frame's own scan")
      ->check(CLI::Range(0, 50))
      ->capture_default_str();
  cmd->add_option("--scale", args->options.scale, "Image scale")->capture_default_str();
  cmd->add_option("--max-yaw", args->options.max_yaw_deg, "Largest prior yaw (deg)")
      ->capture_default_str();
  cmd->add_option("--max-shift", args->options.max_translation_m,
                  "Largest prior shift on the ground (m)")
      ->capture_default_str();
  cmd->add_option("--max-tilt", args->options.max_roll_pitch_deg,
                  "Largest prior roll and pitch (deg)")
      ->capture_default_str();
  cmd->add_option("--beams32", args->options.beams32_probability,
                  "Probability of a pair's scan thinned to every 2nd ring (a 32-beam sensor)")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  cmd->add_option("--beams16", args->options.beams16_probability,
                  "Probability of a pair's scan thinned to every 4th ring (a 16-beam sensor)")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  cmd->add_option("--max-z", args->options.max_z_m, "Largest prior height offset (m)")
      ->capture_default_str();
  cmd->callback([args, &global] { Run(*args, global); });
}

}  // namespace camreloc::cli
