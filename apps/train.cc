// camreloc_train: trains the learned matcher on pair shards written by `camreloc pairs`; the logic
// is localize/learned/training.h. Links LibTorch and the shard reader only (no PCL, OpenCV), so it
// runs wherever LibTorch runs.
//
//   camreloc_train --train DIR [--train DIR2 ...] [--val DIR] --out DIR [options]   (training)
//   camreloc_train --bench 640x192 [--threads 2] [--config cpu]   (forward-pass timing)
//   camreloc_train --finalize IN.weights --val DIR --out OUT.weights   (shipping step: picks the
//                  coarse threshold on the validation pairs and records it with the metrics)
#include <torch/torch.h>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <iostream>
#include <stdexcept>
#include <string>

#include "apps/process_setup.h"
#include "localize/learned/training.h"

namespace camreloc {
namespace {

struct TrainArgs {
  TrainingOptions train;
  std::string bench, finalize;  // WxH; IN.weights
  bool no_fine = false;         // --finalize: the matcher skips the fine stage by default
  int threads = 1;
};

void ParseSize(const std::string& text, int* w, int* h) {
  if (std::sscanf(text.c_str(), "%dx%d", w, h) != 2 || *w % 8 || *h % 8 || *w < 16 || *h < 16) {
    throw std::invalid_argument("size '" + text + "': expected WxH, multiples of 8");
  }
}

void AddOptions(CLI::App& app, TrainArgs* a) {
  TrainingOptions& t = a->train;
  CropOptions& crop = t.crop;
  app.option_defaults()->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);  // last one wins
  app.add_option("--train", t.train_dirs, "Training shard folder (repeatable)")
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  app.add_option("--val", t.val_dir, "Validation shard folder");
  app.add_option("--out", t.out_dir, "Run folder (training) or output weights (--finalize)");
  app.add_option("--steps", t.steps, "Optimizer steps of this run")->capture_default_str();
  app.add_option("--threads", a->threads, "LibTorch threads")
      ->capture_default_str()
      ->check(CLI::Range(1, 1024));
  app.add_option("--config", t.config, "Model sizes: cpu, cpu-pe, paper or tiny")
      ->capture_default_str();
  app.add_option("--lr", t.lr, "Adam learning rate")->capture_default_str();
  app.add_option_function<std::string>(
         "--crop", [&crop](const std::string& s) { ParseSize(s, &crop.width, &crop.height); },
         "Crop WxH (multiples of 8)")
      ->default_str("512x160");
  app.add_option("--max-shift-px", crop.max_shift_px, "Largest camera crop shift")
      ->capture_default_str();
  app.add_option("--min-shift-px", crop.min_shift_px, "Smallest camera crop shift")
      ->capture_default_str();
  app.add_option_function<std::string>(
         "--augment",
         [&t](const std::string& name) {
           t.augment = AugmentOptions::Preset(name);
           t.augment_name = name;
         },
         "Training augmentation: jitter (camera gain/bias/gamma) or strong (+ mirror, LiDAR "
         "intensity remap, point and row dropout, camera noise and blur)")
      ->default_str("jitter");
  app.add_option("--real-fraction", t.real_fraction, "Share of real pairs")->capture_default_str();
  SelfSupervisionOptions& ss = t.self_supervision;
  app.add_option("--self-camera", ss.camera_fraction,
                 "Share of steps matching a camera image with a homography-warped copy of itself "
                 "(camera branch on both sides)")
      ->capture_default_str();
  app.add_option("--self-lidar", ss.lidar_fraction,
                 "Share of steps matching a LiDAR render with a warped copy (LiDAR branch on "
                 "both sides)")
      ->capture_default_str();
  app.add_option("--self-rotation-deg", ss.max_rotation_deg, "Self-supervision: largest rotation")
      ->capture_default_str();
  app.add_option("--self-log-scale", ss.max_log_scale, "Self-supervision: largest |log scale|")
      ->capture_default_str();
  app.add_option("--self-perspective", ss.max_perspective,
                 "Self-supervision: largest projective term (1/px)")
      ->capture_default_str();
  app.add_option("--curriculum-steps", t.curriculum_steps, "Steps to the full prior range")
      ->capture_default_str();
  app.add_option("--curriculum-start-deg", t.curriculum_start_deg, "First prior rotation limit")
      ->capture_default_str();
  app.add_option("--val-every", t.val_every, "Steps between validations")->capture_default_str();
  app.add_option("--save-every", t.save_every, "Steps between saves")->capture_default_str();
  app.add_option("--log-every", t.log_every, "Steps between log lines")->capture_default_str();
  app.add_option("--max-fine", t.max_fine, "Fine-loss matches per step")->capture_default_str();
  app.add_option("--fine-after", t.fine_after, "Coarse-only steps first")->capture_default_str();
  app.add_option("--threshold", t.threshold, "Validation coarse threshold")->capture_default_str();
  app.add_flag("--resume", t.resume, "Continue from OUT/latest.weights");
  app.add_option("--seed", t.seed, "Seed")->capture_default_str();
  app.add_option("--device", t.device, "cpu or cuda")->capture_default_str();
  app.add_option("--init", t.init, "Warm start from these weights");
  app.add_option("--pretrained", t.pretrained,
                 "alike-n / alike-t configs: both backbones from this ALIKE checkpoint "
                 "(../shared/weights/alike_n.pt)");
  app.add_option("--bench", a->bench, "Time the forward pass at WxH");
  app.add_option("--finalize", a->finalize, "Pick the coarse threshold of IN.weights on --val");
  app.add_flag("--no-fine", a->no_fine, "--finalize: record use_fine = false");
}

void Bench(const TrainArgs& a) {
  BenchOptions options;
  options.config = a.train.config;
  options.seed = a.train.seed;
  ParseSize(a.bench, &options.width, &options.height);
  const BenchResult r = BenchForward(options);
  std::printf(
      "config %s, %dx%d, %d threads, %lld parameters: coarse %.1f ms + fine (%lld matches) %.1f ms "
      "= %.1f ms; per render without the fine stage (camera encoded once) %.1f ms\n",
      options.config.c_str(), options.width, options.height, r.num_threads,
      static_cast<long long>(r.num_parameters), r.coarse_ms,
      static_cast<long long>(r.num_fine_matches), r.fine_ms, r.coarse_ms + r.fine_ms,
      r.per_render_coarse_only_ms);
}

void Finalize(const TrainArgs& a) {
  if (a.train.val_dir.empty() || a.train.out_dir.empty())
    throw std::invalid_argument("--finalize needs --val DIR and --out FILE");
  FinalizeOptions options;
  options.weights_in = a.finalize;
  options.val_dir = a.train.val_dir;
  options.weights_out = a.train.out_dir;
  options.crop = a.train.crop;
  options.use_fine = !a.no_fine;
  std::cout << FinalizeWeights(options).dump(2) << std::endl;
}

void Run(const TrainArgs& a) {
  at::set_num_threads(a.threads);
  if (!a.finalize.empty()) return Finalize(a);
  if (!a.bench.empty()) return Bench(a);
  if (a.train.train_dirs.empty() || a.train.out_dir.empty())
    throw std::invalid_argument("--train DIR and --out DIR are required (or --bench WxH)");
  RunTraining(a.train, &std::cout);
}

}  // namespace
}  // namespace camreloc

int main(int argc, char** argv) {
  camreloc::cli::KeepFreedMemory();  // as camreloc does: the bench's figures are the matcher's
  CLI::App app{"camreloc_train: train the learned matcher from pair shards (camreloc pairs)"};
  app.footer(
      "modes: --train DIR [--train DIR ...] --out DIR (training; --resume continues it)\n"
      "       --bench WxH [--threads N] [--config NAME] (forward-pass timing)\n"
      "       --finalize IN.weights --val DIR --out OUT.weights [--no-fine] (coarse threshold)");
  camreloc::TrainArgs args;
  camreloc::AddOptions(app, &args);
  try {
    app.parse(argc, argv);
    camreloc::Run(args);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const std::exception& e) {  // CLI::ParseError included: one line, exit 1
    std::cerr << "camreloc_train: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
