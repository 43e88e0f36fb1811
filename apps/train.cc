// camreloc_train: trains the learned matcher (localize/learned_model.h) on pair shards written by
// `camreloc pairs` (localize/pair_shard.h). Links LibTorch and the shard reader only (no PCL,
// OpenCV), so it runs wherever LibTorch runs.
//
//   camreloc_train --train DIR [--train DIR2 ...] [--val DIR] --out DIR [--steps N] [--threads T]
//                  [--config cpu|cpu-pe|paper|tiny] [--lr 3e-4] [--crop 512x160] [--max-shift-px
//                  48]
//                  [--real-fraction 0.5] [--curriculum-steps 4000] [--val-every 250]
//                  [--save-every 250] [--resume] [--seed S] [--device cpu|cuda]
//   camreloc_train --bench 640x192 [--threads 2] [--config cpu]   (forward-pass timing)
//   camreloc_train --finalize IN.weights --val DIR --out OUT.weights   (shipping step: picks the
//                  coarse threshold on the validation pairs and records it with the metrics)
//
// Shortcut breaking: the LiDAR crop and the camera crop of each training pair are taken at
// independent offsets (at least min-shift-px apart), so the answer is never "the same position".
// Validation uses aligned centre crops (as at inference) and logs the fraction of predicted
// matches at the LiDAR cell's own position ("prior cell"), next to coarse precision.
// Outputs in --out: log.csv (training), val.csv (validation), latest.weights (+ best.weights by
// validation precision), optimizer.pt (Adam state for --resume; LibTorch-specific).
#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "localize/learned_model.h"
#include "localize/pair_shard.h"

namespace camreloc {
namespace {

using nlohmann::json;

struct TrainArgs {
  std::vector<std::string> train_dirs;
  std::string val_dir, out_dir, config = "cpu", device = "cpu", bench, finalize, init;
  int steps = 1000, threads = 1, crop_w = 512, crop_h = 160, max_shift_px = 48, min_shift_px = 8;
  int curriculum_steps = 4000, val_every = 250, save_every = 250, log_every = 10, max_fine = 256;
  int fine_after = 0;  // steps of coarse-only training before the fine loss joins
  double lr = 3e-4, real_fraction = 0.5, curriculum_start_deg = 3.0, threshold = 0.2;
  bool resume = false, help = false, no_fine = false;
  uint64_t seed = 1;
};

constexpr const char* kUsage =
    R"(camreloc_train: train the learned matcher from pair shards (camreloc pairs)
usage: camreloc_train --train DIR [--train DIR ...] --out DIR [options]
       camreloc_train --bench WxH [--threads N] [--config cpu|cpu-pe|paper|tiny]
       camreloc_train --finalize IN.weights --val DIR --out OUT.weights [--no-fine]
options: --val DIR  --config cpu|cpu-pe|paper|tiny  --init WEIGHTS  --device cpu|cuda  --steps N  --threads N
         --crop WxH
         --max-shift-px N  --min-shift-px N  --curriculum-steps N  --curriculum-start-deg X
         --val-every N  --save-every N  --log-every N  --max-fine N  --fine-after N  --lr X
         --real-fraction X
         --threshold X  --seed N  --resume  --help
)";

void ParseSize(const std::string& text, int* w, int* h) {
  if (std::sscanf(text.c_str(), "%dx%d", w, h) != 2 || *w % 8 || *h % 8 || *w < 16 || *h < 16) {
    throw std::invalid_argument("size '" + text + "': expected WxH, multiples of 8");
  }
}

TrainArgs ParseArgs(int argc, char** argv) {
  TrainArgs a;
  std::map<std::string, std::string*> strings = {
      {"--val", &a.val_dir},   {"--out", &a.out_dir}, {"--config", &a.config},
      {"--device", &a.device}, {"--bench", &a.bench}, {"--finalize", &a.finalize},
      {"--init", &a.init}};
  std::map<std::string, int*> ints = {{"--steps", &a.steps},
                                      {"--threads", &a.threads},
                                      {"--max-shift-px", &a.max_shift_px},
                                      {"--min-shift-px", &a.min_shift_px},
                                      {"--curriculum-steps", &a.curriculum_steps},
                                      {"--val-every", &a.val_every},
                                      {"--save-every", &a.save_every},
                                      {"--log-every", &a.log_every},
                                      {"--max-fine", &a.max_fine},
                                      {"--fine-after", &a.fine_after}};
  std::map<std::string, double*> doubles = {{"--lr", &a.lr},
                                            {"--real-fraction", &a.real_fraction},
                                            {"--curriculum-start-deg", &a.curriculum_start_deg},
                                            {"--threshold", &a.threshold}};
  for (int k = 1; k < argc; ++k) {
    const std::string key = argv[k];
    if (key == "--resume") {
      a.resume = true;
      continue;
    }
    if (key == "--no-fine") {  // --finalize: the matcher skips the fine stage by default
      a.no_fine = true;
      continue;
    }
    if (key == "--help" || key == "-h") {
      a.help = true;
      return a;
    }
    if (k + 1 >= argc) throw std::invalid_argument(key + ": missing value");
    const std::string value = argv[++k];
    if (key == "--train")
      a.train_dirs.push_back(value);
    else if (key == "--crop")
      ParseSize(value, &a.crop_w, &a.crop_h);
    else if (key == "--seed")
      a.seed = std::stoull(value);
    else if (strings.count(key))
      *strings[key] = value;
    else if (ints.count(key))
      *ints[key] = std::stoi(value);
    else if (doubles.count(key))
      *doubles[key] = std::stod(value);
    else
      throw std::invalid_argument("unknown option " + key);
  }
  if (!a.finalize.empty() && (a.val_dir.empty() || a.out_dir.empty()))
    throw std::invalid_argument("--finalize needs --val DIR and --out FILE");
  if (a.bench.empty() && a.finalize.empty() && (a.train_dirs.empty() || a.out_dir.empty())) {
    throw std::invalid_argument("--train DIR and --out DIR are required (or --bench WxH)");
  }
  return a;
}

LearnedModelConfig ConfigByName(const std::string& name) {
  if (name == "cpu") return LearnedModelConfig::Cpu();
  if (name == "paper") return LearnedModelConfig::Paper();
  if (name == "tiny") return LearnedModelConfig::Tiny();
  if (name == "cpu-pe") {  // the CPU sizes with LoFTR's positional encoding (first training phase)
    LearnedModelConfig c = LearnedModelConfig::Cpu();
    c.positional_encoding = true;
    return c;
  }
  throw std::invalid_argument("--config: expected cpu, cpu-pe, paper or tiny, got '" + name + "'");
}

std::vector<TrainingPair> LoadPairs(const std::vector<std::string>& dirs) {
  std::vector<TrainingPair> pairs;
  for (const auto& dir : dirs) {
    for (const auto& file : ListPairShards(dir)) {
      for (auto& p : ReadPairShard(file)) pairs.push_back(std::move(p));
    }
  }
  return pairs;
}

// One cropped pair as network inputs with its ground truth on the crop's grids.
struct Sample {
  torch::Tensor lidar, camera;          // [1, 1, h, w]
  torch::Tensor gt_i, gt_j, gt_offset;  // GT coarse matches and fine offsets (window units)
  torch::Tensor repeatable;             // [1, L] float
  std::vector<int> gt_cell;             // per LiDAR crop cell: GT camera cell or -1
  std::vector<int> own_cell;      // per LiDAR crop cell: the camera cell at the same map position
  std::vector<float> gt_u, gt_v;  // GT camera-crop pixel per LiDAR crop cell (NaN: no point)

  Sample& To(const torch::Device& device) {
    lidar = lidar.to(device);
    camera = camera.to(device);
    gt_i = gt_i.to(device);
    gt_j = gt_j.to(device);
    gt_offset = gt_offset.to(device);
    repeatable = repeatable.to(device);
    return *this;
  }
};

// --device cpu|cuda; cuda needs a LibTorch built with CUDA (e.g. a PyTorch install's).
torch::Device DeviceOf(const TrainArgs& a) {
  if (a.device == "cpu") return torch::kCPU;
  if (a.device != "cuda") throw std::invalid_argument("--device: expected cpu or cuda");
  if (!torch::cuda::is_available())
    throw std::invalid_argument("--device cuda: this LibTorch has no usable CUDA device");
  return torch::kCUDA;
}

torch::Device DeviceOf(LearnedModel& model) { return model->parameters().front().device(); }

// Crops the pair: LiDAR window at (lx, ly) (multiples of the cell), camera window at (qx, qy).
Sample MakeSample(const TrainingPair& p, int w, int h, int lx, int ly, int qx, int qy,
                  double fine_scale_px, std::mt19937_64* jitter_rng) {
  const int c = p.cell_px, gw = w / c, gh = h / c;
  Sample s;
  std::vector<float> lidar(static_cast<std::size_t>(w) * h), camera(lidar.size());
  std::uniform_real_distribution<double> gain(0.7, 1.3), bias(-0.1, 0.1), gamma(0.8, 1.25);
  const double g = jitter_rng ? gain(*jitter_rng) : 1.0, b = jitter_rng ? bias(*jitter_rng) : 0.0;
  const double gm = jitter_rng ? gamma(*jitter_rng) : 1.0;
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      lidar[y * w + x] = p.lidar_intensity[(y + ly) * p.width + x + lx] / 255.0f;
      const double v = std::pow(p.camera_gray[(y + qy) * p.width + x + qx] / 255.0, gm) * g + b;
      camera[y * w + x] = static_cast<float>(std::clamp(v, 0.0, 1.0));
    }
  }
  s.lidar = torch::from_blob(lidar.data(), {1, 1, h, w}, torch::kFloat32).clone();
  s.camera = torch::from_blob(camera.data(), {1, 1, h, w}, torch::kFloat32).clone();
  std::vector<int64_t> gi, gj;
  std::vector<float> offsets, rep(static_cast<std::size_t>(gw) * gh, 0.0f);
  s.gt_cell.assign(rep.size(), -1);
  s.own_cell.assign(rep.size(), -1);
  s.gt_u.assign(rep.size(), NAN);
  s.gt_v.assign(rep.size(), NAN);
  for (int cy = 0; cy < gh; ++cy) {
    for (int cx = 0; cx < gw; ++cx) {
      const int i = cy * gw + cx;
      const int src = (cy + ly / c) * p.grid_w() + cx + lx / c;
      const float u = p.query_px[2 * src] - qx, v = p.query_px[2 * src + 1] - qy;
      s.gt_u[i] = u;
      s.gt_v[i] = v;
      s.own_cell[i] = QueryCellOf(static_cast<float>(cx * c + lx - qx),
                                  static_cast<float>(cy * c + ly - qy), c, gw, gh);
      const int j = QueryCellOf(u, v, c, gw, gh);
      if (!p.repeatable[src] || j < 0 || u < -0.5f || v < -0.5f || u > w - 0.5f || v > h - 0.5f)
        continue;
      rep[i] = 1.0f;
      s.gt_cell[i] = j;
      gi.push_back(i);
      gj.push_back(j);
      offsets.push_back(static_cast<float>((u - c * (j % gw)) / fine_scale_px));
      offsets.push_back(static_cast<float>((v - c * (j / gw)) / fine_scale_px));
    }
  }
  s.repeatable =
      torch::from_blob(rep.data(), {1, static_cast<int64_t>(rep.size())}, torch::kFloat32).clone();
  s.gt_i = torch::tensor(gi, torch::kInt64);
  s.gt_j = torch::tensor(gj, torch::kInt64);
  s.gt_offset =
      torch::from_blob(offsets.data(), {static_cast<int64_t>(gi.size()), 2}, torch::kFloat32)
          .clone();
  return s;
}

// Training crop: independent LiDAR / camera offsets at least min_shift_px apart.
Sample RandomSample(const TrainArgs& a, const TrainingPair& p, double fine_scale_px,
                    std::mt19937_64* rng) {
  const int c = p.cell_px;
  const int w = std::min(a.crop_w, p.width / c * c), h = std::min(a.crop_h, p.height / c * c);
  std::uniform_int_distribution<int> lxd(0, (p.width - w) / c), lyd(0, (p.height - h) / c);
  std::uniform_int_distribution<int> shift(-a.max_shift_px, a.max_shift_px);
  for (int attempt = 0;; ++attempt) {
    const int lx = lxd(*rng) * c, ly = lyd(*rng) * c;
    const int qx = lx + shift(*rng), qy = ly + shift(*rng);
    const bool shifted = std::abs(qx - lx) >= a.min_shift_px || std::abs(qy - ly) >= a.min_shift_px;
    const bool inside = qx >= 0 && qy >= 0 && qx + w <= p.width && qy + h <= p.height;
    if ((shifted || attempt > 50) && inside)
      return MakeSample(p, w, h, lx, ly, qx, qy, fine_scale_px, rng);
  }
}

// Validation crop: aligned, centred, no jitter (what inference sees).
Sample CentreSample(const TrainArgs& a, const TrainingPair& p, double fine_scale_px) {
  const int c = p.cell_px;
  const int w = std::min(a.crop_w, p.width / c * c), h = std::min(a.crop_h, p.height / c * c);
  const int lx = (p.width - w) / 2 / c * c, ly = (p.height - h) / 2 / c * c;
  return MakeSample(p, w, h, lx, ly, lx, ly, fine_scale_px, nullptr);
}

struct MatchStats {
  double matches = 0, verified = 0, correct = 0, own_cell = 0, gt_own_cell = 0, gt = 0;
  void Add(const CoarseMatches& m, const Sample& s, int grid_w, int cell_px) {
    const torch::Tensor ic = m.i.cpu(), jc = m.j.cpu();
    const auto i = ic.accessor<int64_t, 1>();
    const auto j = jc.accessor<int64_t, 1>();
    for (int64_t k = 0; k < m.i.size(0); ++k) {
      ++matches;
      if (j[k] == s.own_cell[i[k]]) ++own_cell;
      if (!std::isfinite(s.gt_u[i[k]])) continue;
      ++verified;
      const double du = cell_px * (j[k] % grid_w) - s.gt_u[i[k]],
                   dv = cell_px * (j[k] / grid_w) - s.gt_v[i[k]];
      if (std::hypot(du, dv) <= cell_px) ++correct;
    }
    for (std::size_t c = 0; c < s.gt_cell.size(); ++c) {
      if (s.gt_cell[c] < 0) continue;
      ++gt;
      if (s.gt_cell[c] == s.own_cell[c]) ++gt_own_cell;
    }
  }
  double precision() const { return verified > 0 ? correct / verified : 0.0; }
  double own_fraction() const { return matches > 0 ? own_cell / matches : 0.0; }
};

struct StepLosses {
  torch::Tensor total, coarse, fine, rep;
};

StepLosses ComputeLosses(LearnedModel& model, const CoarseOutput& out, const Sample& s,
                         int max_fine, bool with_fine) {
  StepLosses l;
  const torch::Tensor b = torch::zeros_like(s.gt_i);
  l.coarse = CoarseLoss(out.confidence, b, s.gt_i, s.gt_j);
  l.rep = RepeatabilityLoss(out.repeatability, s.repeatable);
  if (!with_fine) {
    l.fine = torch::zeros({}, l.coarse.options());
    l.total = l.coarse + l.rep;
    return l;
  }
  torch::Tensor fi = s.gt_i, fj = s.gt_j, fo = s.gt_offset;
  if (fi.size(0) > max_fine) {
    torch::Tensor pick = torch::randperm(fi.size(0), fi.options()).slice(0, 0, max_fine);
    fi = fi.index({pick});
    fj = fj.index({pick});
    fo = fo.index({pick});
  }
  l.fine = FineLoss(model->ForwardFine(out, torch::zeros_like(fi), fi, fj), fo);
  l.total = l.coarse + l.fine + l.rep;
  return l;
}

json Validate(const TrainArgs& a, LearnedModel& model, const std::vector<TrainingPair>& val) {
  torch::NoGradGuard no_grad;
  model->eval();
  MatchStats stats, all;  // MNN with S >= threshold, and every mutual nearest neighbour
  double coarse_loss = 0.0;
  const torch::Device device = DeviceOf(model);
  for (const auto& p : val) {
    Sample s = CentreSample(a, p, model->FineOffsetScalePx());
    s.To(device);
    const CoarseOutput out = model->ForwardCoarse(s.lidar, s.camera);
    stats.Add(MutualNearestNeighbours(out.confidence, a.threshold), s, out.grid_w, p.cell_px);
    all.Add(MutualNearestNeighbours(out.confidence, 0.0), s, out.grid_w, p.cell_px);
    coarse_loss +=
        CoarseLoss(out.confidence, torch::zeros_like(s.gt_i), s.gt_i, s.gt_j).item<double>();
  }
  model->train();
  const double n = std::max<std::size_t>(1, val.size());
  return {{"pairs", val.size()},
          {"precision", stats.precision()},
          {"matches_per_pair", stats.matches / n},
          {"verified_per_pair", stats.verified / n},
          {"own_cell_fraction", stats.own_fraction()},
          {"gt_own_cell_fraction", stats.gt > 0 ? stats.gt_own_cell / stats.gt : 0.0},
          {"mnn_precision", all.precision()},
          {"mnn_matches_per_pair", all.matches / n},
          {"mnn_own_cell_fraction", all.own_fraction()},
          {"coarse_loss", coarse_loss / n}};
}

// Curriculum: pairs whose prior rotation is within a limit growing linearly from
// curriculum_start_deg to 10 deg (the paper's range) over curriculum_steps, then any pair.
const TrainingPair& PickPair(const TrainArgs& a, const std::vector<const TrainingPair*>& real,
                             const std::vector<const TrainingPair*>& synthetic, int step,
                             std::mt19937_64* rng) {
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const auto& pool =
      (real.empty() || (!synthetic.empty() && u01(*rng) >= a.real_fraction)) ? synthetic : real;
  const double t =
      a.curriculum_steps > 0 ? std::min(1.0, static_cast<double>(step) / a.curriculum_steps) : 1.0;
  const double limit =
      t >= 1.0 ? 1e9 : a.curriculum_start_deg + t * (10.0 - a.curriculum_start_deg);
  std::uniform_int_distribution<std::size_t> pick(0, pool.size() - 1);
  for (int attempt = 0; attempt < 20; ++attempt) {
    const TrainingPair& p = *pool[pick(*rng)];
    if (p.prior_rotation_deg <= limit) return p;
  }
  return *pool[pick(*rng)];
}

json Metadata(const TrainArgs& a, const LearnedModelConfig& config, int step, const json& val) {
  return {{"input", {{"crop_width", a.crop_w}, {"crop_height", a.crop_h}, {"cell_px", 8}}},
          {"normalization", "lidar: intensity in [0, 1] (0 = no point); camera: gray / 255"},
          {"steps", step},
          {"train_dirs", a.train_dirs},
          {"init", a.init},
          {"val_dir", a.val_dir},
          {"lr", a.lr},
          {"real_fraction", a.real_fraction},
          {"seed", a.seed},
          {"validation", val},
          {"config_name", a.config}};
}

int RunBench(const TrainArgs& a) {
  int w = 0, h = 0;
  ParseSize(a.bench, &w, &h);
  torch::manual_seed(a.seed);
  LearnedModel model(ConfigByName(a.config));
  model->eval();
  torch::NoGradGuard no_grad;
  const torch::Tensor lidar = torch::rand({1, 1, h, w}), camera = torch::rand({1, 1, h, w});
  const int64_t l = (w / 8) * (h / 8), m = std::min<int64_t>(500, l);
  const torch::Tensor idx = torch::randperm(l).slice(0, 0, m);
  double coarse_ms = 0.0, fine_ms = 0.0;
  const int runs = 5;
  for (int r = -1; r < runs; ++r) {  // r = -1: warm-up
    const auto t0 = std::chrono::steady_clock::now();
    const CoarseOutput out = model->ForwardCoarse(lidar, camera);
    const CoarseMatches mm = MutualNearestNeighbours(out.confidence, 0.0);
    const auto t1 = std::chrono::steady_clock::now();
    model->ForwardFine(out, torch::zeros_like(idx), idx, idx);
    const auto t2 = std::chrono::steady_clock::now();
    if (r < 0) continue;
    coarse_ms += std::chrono::duration<double, std::milli>(t1 - t0).count() / runs;
    fine_ms += std::chrono::duration<double, std::milli>(t2 - t1).count() / runs;
  }
  int64_t params = 0;
  for (const auto& p : model->parameters()) params += p.numel();
  std::printf(
      "config %s, %dx%d, %d threads, %lld parameters: coarse %.1f ms + fine (%lld matches) %.1f ms "
      "= %.1f ms\n",
      a.config.c_str(), w, h, at::get_num_threads(), static_cast<long long>(params), coarse_ms,
      static_cast<long long>(m), fine_ms, coarse_ms + fine_ms);
  return 0;
}

// Coarse threshold for inference: of the thresholds tried, the one that maximizes
// correct^2 / verified over the validation pairs (many correct matches at a good ratio, what
// RANSAC needs), with the precision and counts of every threshold in the metadata.
int RunFinalize(const TrainArgs& a) {
  std::string meta_text;
  LearnedModel model = LoadLearnedModel(a.finalize, &meta_text);
  const std::vector<TrainingPair> val = LoadPairs({a.val_dir});
  if (val.empty()) throw std::runtime_error(a.val_dir + ": no validation pairs");
  torch::NoGradGuard no_grad;
  model->eval();
  const std::vector<double> thresholds = {0.0,  1e-4, 3e-4, 1e-3, 3e-3, 0.01,
                                          0.03, 0.1,  0.2,  0.3,  0.5};
  std::vector<MatchStats> stats(thresholds.size());
  for (const auto& p : val) {
    const Sample s = CentreSample(a, p, model->FineOffsetScalePx());
    const CoarseOutput out = model->ForwardCoarse(s.lidar, s.camera);
    for (std::size_t k = 0; k < thresholds.size(); ++k)
      stats[k].Add(MutualNearestNeighbours(out.confidence, thresholds[k]), s, out.grid_w,
                   p.cell_px);
  }
  json sweep = json::array();
  std::size_t best = 0;
  double best_score = -1.0;
  for (std::size_t k = 0; k < thresholds.size(); ++k) {
    const MatchStats& m = stats[k];
    const double score = m.verified > 0 ? m.correct * m.correct / m.verified : 0.0;
    sweep.push_back({{"threshold", thresholds[k]},
                     {"precision", m.precision()},
                     {"matches_per_pair", m.matches / val.size()},
                     {"correct_per_pair", m.correct / val.size()},
                     {"own_cell_fraction", m.own_fraction()}});
    if (score > best_score) {
      best_score = score;
      best = k;
    }
  }
  json meta = json::parse(meta_text.empty() ? "{}" : meta_text);
  meta["inference"] = {{"coarse_threshold", thresholds[best]},
                       {"use_fine", !a.no_fine},
                       {"chosen_on", a.val_dir},
                       {"rule", "max correct^2 / verified over validation pairs"},
                       {"sweep", sweep}};
  SaveLearnedWeights(a.out_dir, model, meta.dump());
  std::printf("%s\n", meta["inference"].dump(2).c_str());
  return 0;
}

// Copies every tensor of `path` whose name and shape the model shares (warm start of a changed
// configuration); returns how many.
int InitFrom(const std::string& path, LearnedModel& model) {
  LearnedModel source = LoadLearnedModel(path);
  const auto from = source->named_parameters();
  torch::NoGradGuard no_grad;
  int copied = 0;
  for (auto& item : model->named_parameters()) {
    const torch::Tensor* t = from.find(item.key());
    if (t && t->sizes().equals(item.value().sizes())) {
      item.value().copy_(*t);
      ++copied;
    }
  }
  return copied;
}

int RunTraining(const TrainArgs& a) {
  torch::manual_seed(a.seed);
  std::mt19937_64 rng(a.seed);
  const torch::Device device = DeviceOf(a);
  std::filesystem::create_directories(a.out_dir);
  const std::string latest = a.out_dir + "/latest.weights", best = a.out_dir + "/best.weights";
  const std::string optimizer_path = a.out_dir + "/optimizer.pt";
  const std::vector<TrainingPair> train = LoadPairs(a.train_dirs);
  const std::vector<TrainingPair> val =
      a.val_dir.empty() ? std::vector<TrainingPair>{} : LoadPairs({a.val_dir});
  if (train.empty()) throw std::runtime_error("no training pairs in the --train folders");
  std::vector<const TrainingPair*> real, synthetic;
  for (const auto& p : train) (p.source == "real" ? real : synthetic).push_back(&p);
  std::printf("train pairs: %zu real, %zu synthetic; val pairs: %zu\n", real.size(),
              synthetic.size(), val.size());

  int step = 0;
  std::string meta_text;
  LearnedModel model = (a.resume && std::filesystem::exists(latest))
                           ? LoadLearnedModel(latest, &meta_text)
                           : LearnedModel(ConfigByName(a.config));
  if (!meta_text.empty()) step = json::parse(meta_text).value("steps", 0);
  if (step == 0 && !a.init.empty()) {
    const int copied = InitFrom(a.init, model);
    std::printf("init: %d of %zu tensors from %s\n", copied, model->parameters().size(),
                a.init.c_str());
  }
  model->to(device);
  model->train();
  torch::optim::Adam adam(model->parameters(), torch::optim::AdamOptions(a.lr));
  if (step > 0 && std::filesystem::exists(optimizer_path)) {
    torch::load(adam, optimizer_path, device);
    // The saved state carries its learning rate; --lr on a resumed run takes precedence.
    for (auto& group : adam.param_groups())
      static_cast<torch::optim::AdamOptions&>(group.options()).lr(a.lr);
  }
  std::ofstream log(a.out_dir + "/log.csv", std::ios::app),
      val_log(a.out_dir + "/val.csv", std::ios::app);
  if (step == 0) {
    log << "step,loss,coarse,fine,rep,mnn_precision,mnn_own_cell_fraction,mnn_same_position,mnn_"
           "matches,sec_per_step\n";
    val_log << "step,precision,matches_per_pair,own_cell_fraction,gt_own_cell_fraction,coarse_loss,"
               "mnn_precision,mnn_matches_per_pair,mnn_own_cell_fraction\n";
  }
  double best_precision = -1.0, acc_loss = 0, acc_c = 0, acc_f = 0, acc_r = 0;
  MatchStats acc;
  double same_position = 0;
  auto t_log = std::chrono::steady_clock::now();
  json last_val = json::object();
  const int first = step;
  while (step < first + a.steps) {
    const TrainingPair& p = PickPair(a, real, synthetic, step, &rng);
    Sample s = RandomSample(a, p, model->FineOffsetScalePx(), &rng);
    s.To(device);
    const CoarseOutput out = model->ForwardCoarse(s.lidar, s.camera);
    StepLosses l = ComputeLosses(model, out, s, a.max_fine, step >= a.fine_after);
    adam.zero_grad();
    l.total.backward();
    adam.step();
    ++step;
    acc_loss += l.total.item<double>();
    acc_c += l.coarse.item<double>();
    acc_f += l.fine.item<double>();
    acc_r += l.rep.item<double>();
    {
      // Every mutual nearest neighbour (no threshold): informative from the first steps.
      const CoarseMatches m = MutualNearestNeighbours(out.confidence.detach(), 0.0);
      acc.Add(m, s, out.grid_w, p.cell_px);
      same_position += (m.i == m.j).sum().item<double>();
    }
    if (step % a.log_every == 0) {
      const auto now = std::chrono::steady_clock::now();
      const double sec = std::chrono::duration<double>(now - t_log).count() / a.log_every;
      const double n = a.log_every;
      log << step << "," << acc_loss / n << "," << acc_c / n << "," << acc_f / n << "," << acc_r / n
          << "," << acc.precision() << "," << acc.own_fraction() << ","
          << (acc.matches > 0 ? same_position / acc.matches : 0.0) << "," << acc.matches / n << ","
          << sec << std::endl;
      std::printf(
          "step %d loss %.3f (c %.3f f %.3f r %.3f) mnn precision %.3f own-cell %.3f same-pos %.3f "
          "matches %.0f %.2f s/step\n",
          step, acc_loss / n, acc_c / n, acc_f / n, acc_r / n, acc.precision(), acc.own_fraction(),
          acc.matches > 0 ? same_position / acc.matches : 0.0, acc.matches / n, sec);
      std::fflush(stdout);
      acc_loss = acc_c = acc_f = acc_r = same_position = 0;
      acc = MatchStats();
      t_log = now;
    }
    if (!val.empty() && (step % a.val_every == 0 || step == first + a.steps)) {
      last_val = Validate(a, model, val);
      val_log << step << "," << last_val["precision"] << "," << last_val["matches_per_pair"] << ","
              << last_val["own_cell_fraction"] << "," << last_val["gt_own_cell_fraction"] << ","
              << last_val["coarse_loss"] << "," << last_val["mnn_precision"] << ","
              << last_val["mnn_matches_per_pair"] << "," << last_val["mnn_own_cell_fraction"]
              << std::endl;
      std::printf("val step %d: %s\n", step, last_val.dump().c_str());
      if (last_val["mnn_precision"].get<double>() > best_precision) {  // best by MNN precision
        best_precision = last_val["mnn_precision"].get<double>();
        SaveLearnedWeights(best, model, Metadata(a, model->config(), step, last_val).dump());
      }
    }
    if (step % a.save_every == 0 || step == first + a.steps) {
      SaveLearnedWeights(latest, model, Metadata(a, model->config(), step, last_val).dump());
      torch::save(adam, optimizer_path);
    }
  }
  return 0;
}

}  // namespace
}  // namespace camreloc

int main(int argc, char** argv) {
  try {
    const camreloc::TrainArgs args = camreloc::ParseArgs(argc, argv);
    if (args.help) {
      std::cout << camreloc::kUsage;
      return 0;
    }
    at::set_num_threads(args.threads);
    if (!args.finalize.empty()) return camreloc::RunFinalize(args);
    return args.bench.empty() ? camreloc::RunTraining(args) : camreloc::RunBench(args);
  } catch (const std::exception& e) {
    std::cerr << "camreloc_train: error: " << e.what() << "\n";
    return 1;
  }
}
