// Training of the learned matcher (localize/learned/learned_model.h) on pair shards written by
// `camreloc pairs` (localize/learned/pair_shard.h): sample making, losses, validation, the training
// loop with resume, the shipping step (coarse threshold sweep) and a forward-pass benchmark.
// PRIVATE header (it includes LibTorch); the library links LibTorch and the shard reader only (no
// PCL, OpenCV), so the trainer runs wherever LibTorch runs. Nothing here prints: progress lines go
// to the std::ostream the caller gives (nullptr: silent).
//
// Shortcut breaking: the LiDAR crop and the camera crop of each training pair are taken at
// independent offsets (at least min_shift_px apart on one axis), so the answer is never "the same
// position". Validation uses aligned centre crops (as at inference) and reports the fraction of
// predicted matches at the LiDAR cell's own position ("own cell"), next to coarse precision.
//
// Files in TrainingOptions::out_dir (formats fixed: runs resume across versions):
//   log.csv         every log_every steps: step,loss,coarse,fine,rep,mnn_precision,
//                   mnn_own_cell_fraction,mnn_same_position,mnn_matches,sec_per_step
//   val.csv         every val_every steps: step,precision,matches_per_pair,own_cell_fraction,
//                   gt_own_cell_fraction,coarse_loss,mnn_precision,mnn_matches_per_pair,
//                   mnn_own_cell_fraction
//   latest.weights  every save_every steps and at the end; its metadata "steps" is the resume point
//   best.weights    at the best validation MNN precision of the run
//   optimizer.pt    Adam state for resume (LibTorch-specific)
// A resumed run appends to the CSV files without repeating their header rows.
#pragma once

#include <torch/torch.h>

#include <array>
#include <cstddef>
#include <cstdint>
#include <iosfwd>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "localize/learned/learned_model.h"
#include "localize/learned/pair_shard.h"

namespace camreloc {

// Crop size of the network inputs and, for training, the camera crop's shift from the LiDAR crop.
struct CropOptions {
  int width = 512, height = 160;  // px, multiples of 8, >= 16; clipped to the pair's size
  int max_shift_px = 48;          // camera crop offset per axis in [-max_shift_px, max_shift_px]
  int min_shift_px = 8;           // ... and at least this on one axis (best effort after 50 tries)
  void Check() const;             // throws std::invalid_argument "CropOptions.<field>: ..."
};

// Training-time augmentation of a sample (lever 2 of issue 11). "jitter" (the default, what every
// run before session 11 used): gain, bias and gamma on the camera crop. "strong" adds, each drawn
// per sample:
//   - a horizontal mirror of both crops together (with probability flip_probability); the mirror
//     maps pixel x to (w - cell) - x, so that cell anchors (top-left pixels) map onto cell anchors
//     and the ground truth stays exact;
//   - LiDAR intensity remapping: gain and gamma on the rendered intensity (other sensors
//     calibrate intensity differently);
//   - LiDAR point dropout: a fraction in [0, lidar_dropout_max] of the lit pixels set to 0, and
//     with probability row_dropout_probability every other (or every fourth) band of rows, as a
//     32/16-beam sensor would leave them;
//   - camera noise (Gaussian, sigma in [0, camera_noise_max]) and a 3x3 blur with probability
//     blur_probability.
struct AugmentOptions {
  double flip_probability = 0.0;
  bool lidar_remap = false;
  double lidar_dropout_max = 0.0;
  double row_dropout_probability = 0.0;
  double camera_noise_max = 0.0;
  double blur_probability = 0.0;
  static AugmentOptions Preset(const std::string& name);  // jitter | strong; else invalid_argument
  void Check() const;  // throws std::invalid_argument "AugmentOptions.<field>: ..."
};

// Self-supervised samples (lever 2 of issue 11), drawn on the fly from the training pairs: the
// camera image of a pair matched against a copy of itself warped by a random homography, both
// through the camera branch ("camera" samples), and the pair's LiDAR render matched against a
// warped copy of the render, both through the LiDAR branch ("lidar" samples). The ground truth
// is exact: cell anchor a of the first crop matches pixel H(a) of the second. A homography is
// exactly what a rotating camera sees (any depth), so the LiDAR samples are renders of one scan
// at two poses up to resampling (nearest pixel, so unlit pixels stay 0 = no point). The
// homography: rotation about the crop centre within +-max_rotation_deg, scale exp(+-max_log_scale)
// per axis (anisotropy within a tenth of it), projective terms within +-max_perspective per
// pixel, shift within CropOptions::max_shift_px; each side gets its own photometric jitter (and
// LiDAR remap and point dropout under --augment strong). Their matches are logged apart (the
// "self" part of a log line), not in log.csv's cross-modal columns.
struct SelfSupervisionOptions {
  double camera_fraction = 0.0;  // share of steps that are camera-camera samples
  double lidar_fraction = 0.0;   // share of steps that are LiDAR-LiDAR samples
  double max_rotation_deg = 12.0;
  double max_log_scale = 0.2;
  double max_perspective = 4e-4;  // 1 / px
  void Check() const;  // throws std::invalid_argument "SelfSupervisionOptions.<field>: ..."
};

struct TrainingOptions {
  std::vector<std::string> train_dirs;  // shard folders; pairs with source "real" form one pool
  std::string val_dir;                  // optional validation shards
  std::string out_dir;                  // the run's files (see above), made when absent
  std::string config = "cpu";           // model sizes of a fresh run: TrainingModelConfig(config)
  std::string device = "cpu";           // cpu | cuda (a LibTorch built with CUDA)
  std::string init;                     // fresh runs: warm start from these weights
  // Fresh runs of an alike config: both backbones from this ALIKE checkpoint (InitFromAlike),
  // before `init` (if any) is applied.
  std::string pretrained;
  int steps = 1000;  // optimizer steps of this run (a resumed run adds them)
  CropOptions crop;
  AugmentOptions augment;  // on training crops only; validation crops are never augmented
  std::string augment_name = "jitter";  // recorded in the weights' metadata
  double real_fraction = 0.5;  // probability of drawing from the real pool (when both exist)
  SelfSupervisionOptions self_supervision;  // none by default
  // Curriculum: pairs whose prior rotation is within a limit growing linearly from
  // curriculum_start_deg to 10 deg (the paper's range) over curriculum_steps, then any pair.
  int curriculum_steps = 4000;
  double curriculum_start_deg = 3.0;
  int val_every = 250, save_every = 250, log_every = 10;  // steps
  int max_fine = 256;      // ground-truth matches drawn for the fine loss per step
  int fine_after = 0;      // steps of coarse-only training before the fine loss joins
  double lr = 3e-4;        // Adam; on a resumed run it replaces the saved one
  double threshold = 0.2;  // coarse confidence of the validation's thresholded MNN
  bool resume = false;     // continue from out_dir/latest.weights (+ optimizer.pt) when present
  std::uint64_t seed = 1;  // torch and sampling seed: one seed, one run
  void Check() const;      // throws std::invalid_argument "TrainingOptions.<field>: ..."
};

struct TrainingResult {
  int first_step = 0;                                        // > 0: resumed from latest.weights
  int last_step = 0;                                         // first_step + steps
  std::size_t num_real = 0, num_synthetic = 0, num_val = 0;  // pairs
  int init_tensors = -1;  // tensors copied from TrainingOptions::init (-1: no warm start)
  nlohmann::json last_validation = nlohmann::json::object();  // Validate() at last_step, if any
  double best_mnn_precision = -1.0;  // best validation MNN precision of this run (-1: none)
};

// Trains (or resumes) into options.out_dir. Progress lines ("train pairs: ...", "step N loss ...",
// "val step N: {...}") go to *progress when given. Throws std::invalid_argument for bad options,
// std::runtime_error for missing pairs or unreadable files (naming them).
TrainingResult RunTraining(const TrainingOptions& options, std::ostream* progress = nullptr);

// ---- Shipping step: the coarse threshold for inference, picked on validation pairs.
struct FinalizeOptions {
  std::string weights_in, val_dir, weights_out;
  CropOptions crop;      // validation crop size (width, height)
  bool use_fine = true;  // recorded in the metadata: whether the matcher runs the fine stage
  std::vector<double> thresholds = {0.0, 1e-4, 3e-4, 1e-3, 3e-3, 0.01, 0.03, 0.1, 0.2, 0.3, 0.5};
  void Check() const;  // throws std::invalid_argument "FinalizeOptions.<field>: ..."
};

struct ThresholdSweep {
  std::size_t best = 0;  // index into the thresholds
  double threshold = 0.0;
  // Per threshold: threshold, precision, matches_per_pair, correct_per_pair, own_cell_fraction.
  nlohmann::json sweep = nlohmann::json::array();
};

// Of `thresholds`, the one that maximizes correct^2 / verified over the centre crops of `val` (many
// correct matches at a good ratio, what RANSAC needs; the first on ties). No gradients; the model's
// train/eval mode is restored.
ThresholdSweep SweepThresholds(LearnedModel& model, const std::vector<TrainingPair>& val,
                               const CropOptions& crop, const std::vector<double>& thresholds);

// Loads weights_in, sweeps the thresholds on val_dir and writes weights_out with metadata
// "inference": {coarse_threshold, use_fine, chosen_on, rule, sweep}; returns that object.
nlohmann::json FinalizeWeights(const FinalizeOptions& options);

// ---- Forward-pass timing of a freshly initialized model on random inputs.
struct BenchOptions {
  std::string config = "cpu";     // TrainingModelConfig(config)
  int width = 640, height = 192;  // input size, multiples of 8, >= 16
  int runs = 5;                   // timed runs after one warm-up
  int max_fine_matches = 500;     // fine stage on min(this, cells) random matches
  std::uint64_t seed = 1;
  void Check() const;  // throws std::invalid_argument "BenchOptions.<field>: ..."
};

struct BenchResult {
  double coarse_ms = 0.0, fine_ms = 0.0;  // mean per run; coarse includes the MNN
  // Per render as the matcher runs without the fine stage: the camera side prepared once
  // beforehand (its coarse map and first attention layer: PrepareCamera), the LiDAR side's coarse
  // map, the rest of the coarse stage and the MNN (mean per run).
  double per_render_coarse_only_ms = 0.0;
  std::int64_t num_parameters = 0, num_fine_matches = 0;
  int num_threads = 0;  // LibTorch intra-op threads at the time (the caller sets them)
};

BenchResult BenchForward(const BenchOptions& options);

// ---- Pieces with their own contracts (exposed for tests).

// cpu, cpu-pe (the CPU sizes with LoFTR's positional encoding), paper, tiny; else
// std::invalid_argument.
LearnedModelConfig TrainingModelConfig(const std::string& name);
// Every pair of every shard of the folders, in folder then file order.
std::vector<TrainingPair> LoadTrainingPairs(const std::vector<std::string>& dirs);

// Where one sample is cut from its pair: a width x height LiDAR window at (lidar_x, lidar_y)
// (multiples of the pair's cell) and a camera window of the same size at (camera_x, camera_y).
struct CropWindow {
  int width = 0, height = 0, lidar_x = 0, lidar_y = 0, camera_x = 0, camera_y = 0;
};

// One cropped pair as network inputs with its ground truth on the crop's grids (cell c of the crop
// grid is cell (cx + lidar_x / cell, cy + lidar_y / cell) of the pair's grid).
struct Sample {
  CropWindow window;
  torch::Tensor lidar, camera;          // [1, 1, h, w] in [0, 1]
  torch::Tensor gt_i, gt_j, gt_offset;  // GT coarse matches and fine offsets (window units)
  torch::Tensor repeatable;             // [1, L] float
  std::vector<int> gt_cell;             // per LiDAR crop cell: GT camera cell or -1
  std::vector<int> own_cell;      // per LiDAR crop cell: the camera cell at the same map position
  std::vector<float> gt_u, gt_v;  // GT camera-crop pixel per LiDAR crop cell (NaN: no point)

  Sample& To(const torch::Device& device);  // the tensors
};

// Cuts `window` from the pair. GT camera pixels are the pair's query_px minus the camera offset; a
// cell is a GT match when repeatable and its pixel lies inside the camera crop. jitter_rng (may be
// null): random gain, bias and gamma on the camera crop, and the rest of `augment` (when given).
Sample MakeSample(const TrainingPair& pair, const CropWindow& window, double fine_scale_px,
                  std::mt19937_64* jitter_rng, const AugmentOptions* augment = nullptr);
// Training crop: independent LiDAR / camera offsets (shortcut breaking), with jitter (and
// `augment` when given).
Sample RandomSample(const CropOptions& crop, const TrainingPair& pair, double fine_scale_px,
                    std::mt19937_64* rng, const AugmentOptions* augment = nullptr);
// The crop size of `pair`'s samples: the options' size, clipped to the pair's whole cells.
void CropSizeOf(const CropOptions& crop, const TrainingPair& pair, int* width, int* height);
// Validation crop: aligned, centred, no jitter (what inference sees).
Sample CentreSample(const CropOptions& crop, const TrainingPair& pair, double fine_scale_px);

// A 3 x 3 homography, row-major, mapping (x, y, 1) of one crop to the other's pixels.
using Homography = std::array<double, 9>;
// (u, v) = H (x, y); NaN when the point maps to infinity or behind.
void ApplyHomography(const Homography& h, double x, double y, double* u, double* v);
// A random homography as SelfSupervisionOptions describes for a w x h crop.
Homography RandomHomography(const SelfSupervisionOptions& options, int w, int h, int max_shift_px,
                            std::mt19937_64* rng);
// Which image of the pair a self-supervised sample is made of.
enum class SelfSide { kCamera, kLidar };
// Self-supervised sample of `pair` (SelfSupervisionOptions): `lidar` holds the unwarped crop and
// `camera` its warp by `h` (crop-to-crop), whichever image they are made of; GT cell i matches
// the camera-crop cell nearest H(anchor of i) when that lies inside the crop (and, for LiDAR
// samples, the cell's anchor pixel has a point). jitter_rng (may be null: no photometric change).
Sample HomographySample(const TrainingPair& pair, SelfSide side, const CropWindow& window,
                        const Homography& h, double fine_scale_px, std::mt19937_64* jitter_rng,
                        const AugmentOptions* augment = nullptr);

// Counts of predicted coarse matches against a sample's ground truth.
struct MatchStats {
  double matches = 0, verified = 0, correct = 0, own_cell = 0, gt_own_cell = 0, gt = 0;
  // verified: matches whose LiDAR cell has a GT pixel; correct: those within one cell of it;
  // own_cell: matches at the LiDAR cell's own position; gt / gt_own_cell: the same for the GT.
  void Add(const CoarseMatches& m, const Sample& s, int grid_w, int cell_px);
  double precision() const { return verified > 0 ? correct / verified : 0.0; }
  double own_fraction() const { return matches > 0 ? own_cell / matches : 0.0; }
};

struct StepLosses {
  torch::Tensor total, coarse, fine, rep;  // scalars; fine is 0 without the fine stage
};

// Coarse + repeatability (+ fine on at most max_fine GT matches drawn with torch's RNG) losses;
// without the repeatability loss (rep 0) when !with_repeatability (self-supervised camera samples:
// the head scores LiDAR cells).
StepLosses ComputeLosses(LearnedModel& model, const CoarseOutput& out, const Sample& s,
                         int max_fine, bool with_fine, bool with_repeatability = true);

// Centre crops of `val`, no gradients, the model's mode restored. Keys: pairs, precision,
// matches_per_pair, verified_per_pair, own_cell_fraction, gt_own_cell_fraction (thresholded MNN),
// mnn_precision, mnn_matches_per_pair, mnn_own_cell_fraction (every MNN), coarse_loss.
nlohmann::json Validate(LearnedModel& model, const std::vector<TrainingPair>& val,
                        const CropOptions& crop, double threshold);

// The curriculum's pick (TrainingOptions) from the real or synthetic pool (one may be empty).
const TrainingPair& PickPair(const TrainingOptions& options,
                             const std::vector<const TrainingPair*>& real,
                             const std::vector<const TrainingPair*>& synthetic, int step,
                             std::mt19937_64* rng);

// Copies every tensor of the weights at `path` whose name and shape the model shares (warm start
// of a changed configuration); returns how many.
int CopyMatchingTensors(const std::string& path, LearnedModel& model);

}  // namespace camreloc
