#include "localize/learned/training.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <ostream>
#include <stdexcept>

namespace camreloc {
namespace {

using nlohmann::json;

const char* const kConfigNames = "cpu, cpu-pe, paper, tiny, alike-n or alike-t";

void Require(bool ok, const std::string& owner, const std::string& field,
             const std::string& problem) {
  if (!ok) throw std::invalid_argument(owner + "." + field + ": " + problem);
}

bool IsConfigName(const std::string& name) {
  return name == "cpu" || name == "cpu-pe" || name == "paper" || name == "tiny" ||
         name == "alike-n" || name == "alike-t";
}

void RequireConfigName(const std::string& name, const std::string& owner) {
  Require(IsConfigName(name), owner, "config",
          std::string("expected ") + kConfigNames + ", got '" + name + "'");
}

void RequireInputSize(int width, int height, const std::string& owner, const std::string& prefix) {
  Require(width >= 16 && width % 8 == 0, owner, prefix + "width", "must be a multiple of 8, >= 16");
  Require(height >= 16 && height % 8 == 0, owner, prefix + "height",
          "must be a multiple of 8, >= 16");
}

void CheckCrop(const CropOptions& c, const std::string& owner, const std::string& prefix) {
  RequireInputSize(c.width, c.height, owner, prefix);
  Require(c.max_shift_px >= 0, owner, prefix + "max_shift_px", "must be >= 0");
  Require(c.min_shift_px >= 0, owner, prefix + "min_shift_px", "must be >= 0");
}

// printf-style formatting of one progress line.
std::string Format(const char* format, ...) __attribute__((format(printf, 1, 2)));
std::string Format(const char* format, ...) {
  va_list args;
  va_start(args, format);
  va_list copy;
  va_copy(copy, args);
  const int n = std::vsnprintf(nullptr, 0, format, copy);
  va_end(copy);
  std::string text(static_cast<std::size_t>(std::max(n, 0)) + 1, '\0');
  std::vsnprintf(text.data(), text.size(), format, args);
  va_end(args);
  text.resize(text.size() - 1);
  return text;
}

// TrainingOptions::device; cuda needs a LibTorch built with CUDA (e.g. a PyTorch install's).
torch::Device DeviceOf(const std::string& device) {
  if (device == "cpu") return torch::kCPU;
  if (!torch::cuda::is_available())
    throw std::invalid_argument(
        "TrainingOptions.device: cuda: this LibTorch has no usable CUDA device");
  return torch::kCUDA;
}

torch::Device DeviceOf(LearnedModel& model) { return model->parameters().front().device(); }

// Runs the coarse stage on the centre crop of every pair (no gradients, eval mode; the model's mode
// is restored): fn(pair, sample, output).
template <typename Fn>
void ForEachCentreCrop(LearnedModel& model, const std::vector<TrainingPair>& pairs,
                       const CropOptions& crop, Fn fn) {
  torch::NoGradGuard no_grad;
  const bool was_training = model->is_training();
  model->eval();
  const torch::Device device = DeviceOf(model);
  for (const auto& p : pairs) {
    Sample s = CentreSample(crop, p, model->FineOffsetScalePx());
    s.To(device);
    fn(p, s, model->ForwardCoarse(s.lidar, s.camera));
  }
  model->train(was_training);
}

json Metadata(const TrainingOptions& o, int step, const json& val) {
  return {{"input", {{"crop_width", o.crop.width}, {"crop_height", o.crop.height}, {"cell_px", 8}}},
          {"normalization", "lidar: intensity in [0, 1] (0 = no point); camera: gray / 255"},
          {"steps", step},
          {"train_dirs", o.train_dirs},
          {"init", o.init},
          {"pretrained", o.pretrained},
          {"val_dir", o.val_dir},
          {"lr", o.lr},
          {"real_fraction", o.real_fraction},
          {"augment", o.augment_name},
          {"self_supervision",
           {{"camera_fraction", o.self_supervision.camera_fraction},
            {"lidar_fraction", o.self_supervision.lidar_fraction},
            {"max_rotation_deg", o.self_supervision.max_rotation_deg},
            {"max_log_scale", o.self_supervision.max_log_scale},
            {"max_perspective", o.self_supervision.max_perspective}}},
          {"seed", o.seed},
          {"validation", val},
          {"config_name", o.config}};
}

// Sums over the steps between two log lines.
struct LogWindow {
  double steps = 0, loss = 0, coarse = 0, fine = 0, rep = 0, same_position = 0;
  MatchStats
      mnn;  // every mutual nearest neighbour (no threshold): informative from the first steps

  void Add(const StepLosses& l, const CoarseOutput& out, const Sample& s, int cell_px) {
    ++steps;
    loss += l.total.item<double>();
    coarse += l.coarse.item<double>();
    fine += l.fine.item<double>();
    rep += l.rep.item<double>();
    const CoarseMatches m = MutualNearestNeighbours(out.confidence.detach(), 0.0);
    mnn.Add(m, s, out.grid_w, cell_px);
    same_position += (m.i == m.j).sum().item<double>();
  }
  double same_position_fraction() const {
    return mnn.matches > 0 ? same_position / mnn.matches : 0.0;
  }
  // The self-supervised samples' part of a log line.
  std::string SelfPart() const {
    if (steps == 0) return "";
    return Format(" | self %.0f steps: loss %.3f mnn precision %.3f matches %.0f", steps,
                  loss / steps, mnn.precision(), mnn.matches / steps);
  }
  void WriteCsvRow(std::ostream& log, int step, double n, double sec) const {
    log << step << "," << loss / n << "," << coarse / n << "," << fine / n << "," << rep / n << ","
        << mnn.precision() << "," << mnn.own_fraction() << "," << same_position_fraction() << ","
        << mnn.matches / n << "," << sec << std::endl;
  }
  std::string Line(int step, double n, double sec) const {
    return Format(
        "step %d loss %.3f (c %.3f f %.3f r %.3f) mnn precision %.3f own-cell %.3f same-pos %.3f "
        "matches %.0f %.2f s/step",
        step, loss / n, coarse / n, fine / n, rep / n, mnn.precision(), mnn.own_fraction(),
        same_position_fraction(), mnn.matches / n, sec);
  }
};

void WriteValidationRow(std::ostream& val_log, int step, const json& v) {
  val_log << step << "," << v["precision"] << "," << v["matches_per_pair"] << ","
          << v["own_cell_fraction"] << "," << v["gt_own_cell_fraction"] << "," << v["coarse_loss"]
          << "," << v["mnn_precision"] << "," << v["mnn_matches_per_pair"] << ","
          << v["mnn_own_cell_fraction"] << std::endl;
}

// One training run. The constructor's steps keep the order of the RNG draws (torch seed, model
// initialization, sampling), so one seed gives one run.
class Trainer {
 public:
  Trainer(const TrainingOptions& options, std::ostream* progress)
      : o_(options), progress_(progress), rng_(options.seed), device_(DeviceOf(options.device)) {
    torch::manual_seed(o_.seed);
    std::filesystem::create_directories(o_.out_dir);
    LoadData();
    StartModel();
    OpenLogs();
  }

  TrainingResult Run() {
    result_.first_step = step_;
    t_log_ = std::chrono::steady_clock::now();
    const int last = step_ + o_.steps;
    while (step_ < last) {
      Step();
      if (step_ % o_.log_every == 0) Log();
      if (!val_.empty() && (step_ % o_.val_every == 0 || step_ == last)) ValidateAndKeepBest();
      if (step_ % o_.save_every == 0 || step_ == last) Save();
    }
    result_.last_step = step_;
    return result_;
  }

 private:
  void Say(const std::string& line) const {
    if (progress_) *progress_ << line << std::endl;
  }
  std::string OutPath(const char* name) const { return o_.out_dir + "/" + name; }

  void LoadData() {
    train_ = LoadTrainingPairs(o_.train_dirs);
    if (!o_.val_dir.empty()) val_ = LoadTrainingPairs({o_.val_dir});
    if (train_.empty()) {
      std::string dirs;
      for (const auto& d : o_.train_dirs) dirs += (dirs.empty() ? "" : ", ") + d;
      throw std::runtime_error("TrainingOptions.train_dirs: no training pairs in " + dirs);
    }
    for (const auto& p : train_) (p.source == "real" ? real_ : synthetic_).push_back(&p);
    result_.num_real = real_.size();
    result_.num_synthetic = synthetic_.size();
    result_.num_val = val_.size();
    Say(Format("train pairs: %zu real, %zu synthetic; val pairs: %zu", real_.size(),
               synthetic_.size(), val_.size()));
  }

  // A fresh model (optionally warm-started), or latest.weights and optimizer.pt on resume.
  void StartModel() {
    const std::string latest = OutPath("latest.weights");
    std::string meta_text;
    model_ = (o_.resume && std::filesystem::exists(latest))
                 ? LoadLearnedModel(latest, &meta_text)
                 : LearnedModel(TrainingModelConfig(o_.config));
    if (!meta_text.empty()) step_ = json::parse(meta_text).value("steps", 0);
    if (step_ == 0 && !o_.pretrained.empty()) {
      const int read = InitFromAlike(o_.pretrained, model_);
      Say(Format("pretrained: both backbones from %s (%d tensors each)", o_.pretrained.c_str(),
                 read));
    }
    if (step_ == 0 && !o_.init.empty()) {
      result_.init_tensors = CopyMatchingTensors(o_.init, model_);
      Say(Format("init: %d of %zu tensors from %s", result_.init_tensors,
                 model_->parameters().size(), o_.init.c_str()));
    }
    // A resumed run keeps the best it had: best.weights is replaced only by a better validation.
    const std::string best = OutPath("best.weights");
    if (step_ > 0 && std::filesystem::exists(best)) {
      std::string best_meta;
      LoadLearnedModel(best, &best_meta);
      const json validation = json::parse(best_meta).value("validation", json::object());
      result_.best_mnn_precision = validation.value("mnn_precision", -1.0);
    }
    model_->to(device_);
    model_->train();
    adam_ = std::make_unique<torch::optim::Adam>(model_->parameters(),
                                                 torch::optim::AdamOptions(o_.lr));
    const std::string optimizer_path = OutPath("optimizer.pt");
    if (step_ > 0 && std::filesystem::exists(optimizer_path)) {
      torch::load(*adam_, optimizer_path, device_);
      // The saved state carries its learning rate; the options' lr on a resumed run takes
      // precedence.
      for (auto& group : adam_->param_groups())
        static_cast<torch::optim::AdamOptions&>(group.options()).lr(o_.lr);
    }
  }

  void OpenLogs() {
    log_.open(OutPath("log.csv"), std::ios::app);
    val_log_.open(OutPath("val.csv"), std::ios::app);
    if (!log_ || !val_log_)
      throw std::runtime_error(o_.out_dir + ": cannot open log.csv / val.csv");
    if (step_ > 0) return;  // resumed: the header rows are there
    log_ << "step,loss,coarse,fine,rep,mnn_precision,mnn_own_cell_fraction,mnn_same_position,mnn_"
            "matches,sec_per_step\n";
    val_log_
        << "step,precision,matches_per_pair,own_cell_fraction,gt_own_cell_fraction,coarse_loss,"
           "mnn_precision,mnn_matches_per_pair,mnn_own_cell_fraction\n";
  }

  void Step() {
    const TrainingPair& p = PickPair(o_, real_, synthetic_, step_, &rng_);
    const SelfSupervisionOptions& ss = o_.self_supervision;
    double draw = 1.0;  // drawn only when self-supervision is on: runs without it stay as they were
    if (ss.camera_fraction + ss.lidar_fraction > 0.0)
      draw = std::uniform_real_distribution<double>(0.0, 1.0)(rng_);
    if (draw < ss.camera_fraction + ss.lidar_fraction)
      return SelfStep(p, draw < ss.camera_fraction ? SelfSide::kCamera : SelfSide::kLidar);
    Sample s = RandomSample(o_.crop, p, model_->FineOffsetScalePx(), &rng_, &o_.augment);
    s.To(device_);
    const CoarseOutput out = model_->ForwardCoarse(s.lidar, s.camera);
    StepLosses l = ComputeLosses(model_, out, s, o_.max_fine, step_ >= o_.fine_after);
    Optimize(l);
    window_.Add(l, out, s, p.cell_px);
  }

  // A self-supervised step: one branch on both sides of a homography pair. Camera samples leave
  // the repeatability head out of the loss (it scores LiDAR cells).
  void SelfStep(const TrainingPair& p, SelfSide side) {
    const int c = p.cell_px;
    int w = 0, h = 0;
    CropSizeOf(o_.crop, p, &w, &h);
    std::uniform_int_distribution<int> xd(0, (p.width - w) / c), yd(0, (p.height - h) / c);
    const int x = xd(rng_) * c, y = yd(rng_) * c;
    const Homography hom = RandomHomography(o_.self_supervision, w, h, o_.crop.max_shift_px, &rng_);
    Sample s = HomographySample(p, side, {w, h, x, y, x, y}, hom, model_->FineOffsetScalePx(),
                                &rng_, &o_.augment);
    s.To(device_);
    const bool camera = side == SelfSide::kCamera;
    const CoarseOutput out = model_->ForwardCoarseFeatures(
        camera ? model_->EncodeCamera(s.lidar) : model_->EncodeLidar(s.lidar),
        camera ? model_->EncodeCamera(s.camera) : model_->EncodeLidar(s.camera));
    const StepLosses l = ComputeLosses(model_, out, s, o_.max_fine, step_ >= o_.fine_after,
                                       /*with_repeatability=*/!camera);
    Optimize(l);
    self_window_.Add(l, out, s, c);
  }

  void Optimize(const StepLosses& l) {
    adam_->zero_grad();
    l.total.backward();
    adam_->step();
    ++step_;
  }

  void Log() {
    const auto now = std::chrono::steady_clock::now();
    const double sec = std::chrono::duration<double>(now - t_log_).count() / o_.log_every;
    const double n = std::max(1.0, window_.steps);
    window_.WriteCsvRow(log_, step_, n, sec);
    Say(window_.Line(step_, n, sec) + self_window_.SelfPart());
    window_ = LogWindow();
    self_window_ = LogWindow();
    t_log_ = now;
  }

  void ValidateAndKeepBest() {
    result_.last_validation = Validate(model_, val_, o_.crop, o_.threshold);
    const json& v = result_.last_validation;
    WriteValidationRow(val_log_, step_, v);
    Say(Format("val step %d: %s", step_, v.dump().c_str()));
    if (v["mnn_precision"].get<double>() > result_.best_mnn_precision) {  // best by MNN precision
      result_.best_mnn_precision = v["mnn_precision"].get<double>();
      SaveLearnedWeights(OutPath("best.weights"), model_, Metadata(o_, step_, v).dump());
    }
  }

  void Save() {
    SaveLearnedWeights(OutPath("latest.weights"), model_,
                       Metadata(o_, step_, result_.last_validation).dump());
    torch::save(*adam_, OutPath("optimizer.pt"));
  }

  const TrainingOptions& o_;
  std::ostream* progress_;
  std::mt19937_64 rng_;
  torch::Device device_;
  std::vector<TrainingPair> train_, val_;
  std::vector<const TrainingPair*> real_, synthetic_;  // into train_
  LearnedModel model_{nullptr};
  std::unique_ptr<torch::optim::Adam> adam_;
  std::ofstream log_, val_log_;
  int step_ = 0;
  LogWindow window_, self_window_;  // cross-modal and self-supervised steps
  std::chrono::steady_clock::time_point t_log_;
  TrainingResult result_;
};

}  // namespace

// ---------------------------------------------------------------- options

void CropOptions::Check() const { CheckCrop(*this, "CropOptions", ""); }

AugmentOptions AugmentOptions::Preset(const std::string& name) {
  AugmentOptions a;
  if (name == "jitter") return a;
  if (name != "strong")
    throw std::invalid_argument("AugmentOptions: expected preset jitter or strong, got '" + name +
                                "'");
  a.flip_probability = 0.5;
  a.lidar_remap = true;
  a.lidar_dropout_max = 0.5;
  a.row_dropout_probability = 0.3;
  a.camera_noise_max = 0.03;
  a.blur_probability = 0.3;
  return a;
}

void AugmentOptions::Check() const {
  const std::string me = "AugmentOptions";
  auto probability = [&](double v, const char* field) {
    Require(v >= 0.0 && v <= 1.0, me, field, "must be in [0, 1]");
  };
  probability(flip_probability, "flip_probability");
  probability(lidar_dropout_max, "lidar_dropout_max");
  probability(row_dropout_probability, "row_dropout_probability");
  probability(blur_probability, "blur_probability");
  Require(camera_noise_max >= 0.0 && camera_noise_max <= 0.5, me, "camera_noise_max",
          "must be in [0, 0.5]");
}

void SelfSupervisionOptions::Check() const {
  const std::string me = "SelfSupervisionOptions";
  Require(camera_fraction >= 0.0 && camera_fraction <= 1.0, me, "camera_fraction",
          "must be in [0, 1]");
  Require(lidar_fraction >= 0.0 && lidar_fraction <= 1.0, me, "lidar_fraction",
          "must be in [0, 1]");
  Require(camera_fraction + lidar_fraction <= 1.0, me, "camera_fraction",
          "camera_fraction + lidar_fraction must be <= 1");
  Require(max_rotation_deg >= 0.0 && max_rotation_deg <= 45.0, me, "max_rotation_deg",
          "must be in [0, 45]");
  Require(max_log_scale >= 0.0 && max_log_scale <= 1.0, me, "max_log_scale", "must be in [0, 1]");
  Require(max_perspective >= 0.0 && max_perspective <= 2e-3, me, "max_perspective",
          "must be in [0, 0.002]");
}

void TrainingOptions::Check() const {
  const std::string me = "TrainingOptions";
  Require(!train_dirs.empty(), me, "train_dirs", "no training shard folder given");
  for (const auto& d : train_dirs) Require(!d.empty(), me, "train_dirs", "empty folder name");
  Require(!out_dir.empty(), me, "out_dir", "empty (give the run's folder)");
  RequireConfigName(config, me);
  Require(device == "cpu" || device == "cuda", me, "device",
          "expected cpu or cuda, got '" + device + "'");
  Require(steps >= 1, me, "steps", "must be >= 1");
  CheckCrop(crop, me, "crop.");
  augment.Check();
  self_supervision.Check();
  Require(real_fraction >= 0.0 && real_fraction <= 1.0, me, "real_fraction", "must be in [0, 1]");
  Require(curriculum_steps >= 0, me, "curriculum_steps", "must be >= 0");
  Require(curriculum_start_deg >= 0.0, me, "curriculum_start_deg", "must be >= 0");
  Require(val_every >= 1, me, "val_every", "must be >= 1");
  Require(save_every >= 1, me, "save_every", "must be >= 1");
  Require(log_every >= 1, me, "log_every", "must be >= 1");
  Require(max_fine >= 1, me, "max_fine", "must be >= 1");
  Require(fine_after >= 0, me, "fine_after", "must be >= 0");
  Require(lr > 0.0 && std::isfinite(lr), me, "lr", "must be positive");
  Require(threshold >= 0.0 && threshold <= 1.0, me, "threshold", "must be in [0, 1]");
  Require(pretrained.empty() || TrainingModelConfig(config).backbone == "alike", me, "pretrained",
          "needs an alike config (alike-n, alike-t), not '" + config + "'");
}

void FinalizeOptions::Check() const {
  const std::string me = "FinalizeOptions";
  Require(!weights_in.empty(), me, "weights_in", "empty (give the trained weights)");
  Require(!val_dir.empty(), me, "val_dir", "empty (give the validation shards)");
  Require(!weights_out.empty(), me, "weights_out", "empty (give the output file)");
  RequireInputSize(crop.width, crop.height, me, "crop.");
  Require(!thresholds.empty(), me, "thresholds", "empty");
  for (double t : thresholds) Require(t >= 0.0 && t <= 1.0, me, "thresholds", "must be in [0, 1]");
}

void BenchOptions::Check() const {
  const std::string me = "BenchOptions";
  RequireConfigName(config, me);
  RequireInputSize(width, height, me, "");
  Require(runs >= 1, me, "runs", "must be >= 1");
  Require(max_fine_matches >= 1, me, "max_fine_matches", "must be >= 1");
}

LearnedModelConfig TrainingModelConfig(const std::string& name) {
  if (name == "cpu") return LearnedModelConfig::Cpu();
  if (name == "paper") return LearnedModelConfig::Paper();
  if (name == "tiny") return LearnedModelConfig::Tiny();
  if (name == "alike-n") return LearnedModelConfig::AlikeN();
  if (name == "alike-t") return LearnedModelConfig::AlikeT();
  if (name == "cpu-pe") {  // the CPU sizes with LoFTR's positional encoding (first training phase)
    LearnedModelConfig c = LearnedModelConfig::Cpu();
    c.positional_encoding = true;
    return c;
  }
  throw std::invalid_argument("model config: expected " + std::string(kConfigNames) + ", got '" +
                              name + "'");
}

std::vector<TrainingPair> LoadTrainingPairs(const std::vector<std::string>& dirs) {
  std::vector<TrainingPair> pairs;
  for (const auto& dir : dirs) {
    for (const auto& file : ListPairShards(dir)) {
      for (auto& p : ReadPairShard(file)) pairs.push_back(std::move(p));
    }
  }
  return pairs;
}

// ---------------------------------------------------------------- samples

Sample& Sample::To(const torch::Device& device) {
  lidar = lidar.to(device);
  camera = camera.to(device);
  gt_i = gt_i.to(device);
  gt_j = gt_j.to(device);
  gt_offset = gt_offset.to(device);
  repeatable = repeatable.to(device);
  return *this;
}

namespace {

// The camera crop's photometric jitter: gain, bias and gamma (the identity without an RNG).
struct CameraJitter {
  double gain = 1.0, bias = 0.0, gamma = 1.0;
  static CameraJitter Draw(std::mt19937_64* rng) {
    CameraJitter j;
    if (!rng) return j;
    j.gain = std::uniform_real_distribution<double>(0.7, 1.3)(*rng);
    j.bias = std::uniform_real_distribution<double>(-0.1, 0.1)(*rng);
    j.gamma = std::uniform_real_distribution<double>(0.8, 1.25)(*rng);
    return j;
  }
  double Apply(double v) const { return std::pow(v, gamma) * gain + bias; }  // v in [0, 1]
};

// LiDAR intensity remapping of lit pixels (AugmentOptions::lidar_remap): gain and gamma, drawn
// when `on` (else the identity, nothing drawn).
struct LidarRemap {
  double gain = 1.0, gamma = 1.0;
  static LidarRemap Draw(bool on, std::mt19937_64* rng) {
    LidarRemap r;
    if (!on) return r;
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    r.gain = 0.6 + 0.8 * unit(*rng);
    r.gamma = std::exp((unit(*rng) - 0.5) * 1.2);
    return r;
  }
  double Apply(double l) const { return std::clamp(std::pow(l, gamma) * gain, 1.0 / 255.0, 1.0); }
};

// Makes a sample's tensors and collects its ground-truth matches (LiDAR cell i, camera cell j at
// crop pixel (u, v)) and fills its tensors.
class GroundTruthBuilder {
 public:
  // Sets the sample's input tensors (w x h images) and its per-cell ground truth to "none".
  GroundTruthBuilder(Sample* s, std::vector<float>* lidar, std::vector<float>* camera, int w, int h,
                     int cells)
      : rep_(static_cast<std::size_t>(cells), 0.0f) {
    s->lidar = torch::from_blob(lidar->data(), {1, 1, h, w}, torch::kFloat32).clone();
    s->camera = torch::from_blob(camera->data(), {1, 1, h, w}, torch::kFloat32).clone();
    s->gt_cell.assign(rep_.size(), -1);
    s->own_cell.assign(rep_.size(), -1);
    s->gt_u.assign(rep_.size(), NAN);
    s->gt_v.assign(rep_.size(), NAN);
  }
  void Add(Sample* s, int i, int j, double u, double v, int cell_px, int grid_w,
           double fine_scale_px) {
    rep_[i] = 1.0f;
    s->gt_cell[i] = j;
    gi_.push_back(i);
    gj_.push_back(j);
    offsets_.push_back(static_cast<float>((u - cell_px * (j % grid_w)) / fine_scale_px));
    offsets_.push_back(static_cast<float>((v - cell_px * (j / grid_w)) / fine_scale_px));
  }
  void Finish(Sample* s) {
    s->repeatable =
        torch::from_blob(rep_.data(), {1, static_cast<int64_t>(rep_.size())}, torch::kFloat32)
            .clone();
    s->gt_i = torch::tensor(gi_, torch::kInt64);
    s->gt_j = torch::tensor(gj_, torch::kInt64);
    s->gt_offset =
        torch::from_blob(offsets_.data(), {static_cast<int64_t>(gi_.size()), 2}, torch::kFloat32)
            .clone();
  }

 private:
  std::vector<float> rep_, offsets_;
  std::vector<int64_t> gi_, gj_;
};

}  // namespace

Sample MakeSample(const TrainingPair& p, const CropWindow& window, double fine_scale_px,
                  std::mt19937_64* jitter_rng, const AugmentOptions* augment) {
  const int w = window.width, h = window.height, lx = window.lidar_x, ly = window.lidar_y;
  const int qx = window.camera_x, qy = window.camera_y;
  const int c = p.cell_px, gw = w / c, gh = h / c;
  Sample s;
  s.window = window;
  std::vector<float> lidar(static_cast<std::size_t>(w) * h), camera(lidar.size());
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const CameraJitter jitter = CameraJitter::Draw(jitter_rng);
  const AugmentOptions none;
  const AugmentOptions& a = (jitter_rng && augment) ? *augment : none;
  auto chance = [&](double probability) {
    return probability > 0.0 && unit(*jitter_rng) < probability;
  };
  const bool flip = chance(a.flip_probability);
  const LidarRemap remap = LidarRemap::Draw(a.lidar_remap, jitter_rng);
  const double dropout = a.lidar_dropout_max > 0.0 ? a.lidar_dropout_max * unit(*jitter_rng) : 0.0;
  const int row_period = chance(a.row_dropout_probability) ? (unit(*jitter_rng) < 0.5 ? 2 : 4) : 0;
  const int row_band = row_period ? 1 + static_cast<int>(unit(*jitter_rng) * 2.0) : 1;  // rows
  const int row_phase = row_period ? static_cast<int>(unit(*jitter_rng) * row_period) : 0;
  const double noise_sigma =
      a.camera_noise_max > 0.0 ? a.camera_noise_max * unit(*jitter_rng) : 0.0;
  const bool blur = chance(a.blur_probability);
  std::normal_distribution<double> noise(0.0, 1.0);
  // Source column of crop column x: the mirror maps anchors c * k onto anchors c * (gw - 1 - k).
  auto source_x = [&](int origin, int x) {
    return std::clamp(origin + (flip ? w - c - x : x), 0, p.width - 1);
  };
  for (int y = 0; y < h; ++y) {
    // Rows dropped in bands of row_band, one band kept of every row_period.
    const bool row_dropped = row_period && ((y / row_band + row_phase) % row_period) != 0;
    for (int x = 0; x < w; ++x) {
      double l = p.lidar_intensity[(y + ly) * p.width + source_x(lx, x)] / 255.0;
      if (l > 0.0) {
        if (row_dropped || (dropout > 0.0 && unit(*jitter_rng) < dropout))
          l = 0.0;
        else if (a.lidar_remap)
          l = remap.Apply(l);
      }
      lidar[y * w + x] = static_cast<float>(l);
      camera[y * w + x] = static_cast<float>(
          jitter.Apply(p.camera_gray[(y + qy) * p.width + source_x(qx, x)] / 255.0));
    }
  }
  if (blur) {
    const std::vector<float> sharp = camera;
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        double sum = 0.0;
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx)
            sum += sharp[std::clamp(y + dy, 0, h - 1) * w + std::clamp(x + dx, 0, w - 1)];
        camera[y * w + x] = static_cast<float>(sum / 9.0);
      }
    }
  }
  for (float& v : camera) {
    const double n = noise_sigma > 0.0 ? noise_sigma * noise(*jitter_rng) : 0.0;
    v = static_cast<float>(std::clamp(v + n, 0.0, 1.0));
  }
  GroundTruthBuilder gt(&s, &lidar, &camera, w, h, gw * gh);
  for (int cy = 0; cy < gh; ++cy) {
    for (int cx = 0; cx < gw; ++cx) {
      const int i = cy * gw + cx;
      const int scx = flip ? gw - 1 - cx : cx;  // the cell's column before the mirror
      const int src = (cy + ly / c) * p.grid_w() + scx + lx / c;
      const float mirror = static_cast<float>(w - c);
      float u = p.query_px[2 * src] - qx;
      const float v = p.query_px[2 * src + 1] - qy;
      if (flip) u = mirror - u;
      s.gt_u[i] = u;
      s.gt_v[i] = v;
      const float own_u = static_cast<float>(scx * c + lx - qx);
      s.own_cell[i] = QueryCellOf(flip ? mirror - own_u : own_u,
                                  static_cast<float>(cy * c + ly - qy), c, gw, gh);
      const int j = QueryCellOf(u, v, c, gw, gh);
      if (!p.repeatable[src] || j < 0 || u < -0.5f || v < -0.5f || u > w - 0.5f || v > h - 0.5f)
        continue;
      gt.Add(&s, i, j, u, v, c, gw, fine_scale_px);
    }
  }
  gt.Finish(&s);
  return s;
}

void CropSizeOf(const CropOptions& crop, const TrainingPair& p, int* width, int* height) {
  *width = std::min(crop.width, p.width / p.cell_px * p.cell_px);
  *height = std::min(crop.height, p.height / p.cell_px * p.cell_px);
}

Sample RandomSample(const CropOptions& crop, const TrainingPair& p, double fine_scale_px,
                    std::mt19937_64* rng, const AugmentOptions* augment) {
  const int c = p.cell_px;
  int w = 0, h = 0;
  CropSizeOf(crop, p, &w, &h);
  std::uniform_int_distribution<int> lxd(0, (p.width - w) / c), lyd(0, (p.height - h) / c);
  std::uniform_int_distribution<int> shift(-crop.max_shift_px, crop.max_shift_px);
  for (int attempt = 0;; ++attempt) {
    const int lx = lxd(*rng) * c, ly = lyd(*rng) * c;
    const int qx = lx + shift(*rng), qy = ly + shift(*rng);
    const bool shifted =
        std::abs(qx - lx) >= crop.min_shift_px || std::abs(qy - ly) >= crop.min_shift_px;
    const bool inside = qx >= 0 && qy >= 0 && qx + w <= p.width && qy + h <= p.height;
    if ((shifted || attempt > 50) && inside)
      return MakeSample(p, {w, h, lx, ly, qx, qy}, fine_scale_px, rng, augment);
  }
}

Sample CentreSample(const CropOptions& crop, const TrainingPair& p, double fine_scale_px) {
  const int c = p.cell_px;
  int w = 0, h = 0;
  CropSizeOf(crop, p, &w, &h);
  const int lx = (p.width - w) / 2 / c * c, ly = (p.height - h) / 2 / c * c;
  return MakeSample(p, {w, h, lx, ly, lx, ly}, fine_scale_px, nullptr);
}

void ApplyHomography(const Homography& h, double x, double y, double* u, double* v) {
  const double z = h[6] * x + h[7] * y + h[8];
  if (!(z > 1e-9)) {
    *u = *v = NAN;
    return;
  }
  *u = (h[0] * x + h[1] * y + h[2]) / z;
  *v = (h[3] * x + h[4] * y + h[5]) / z;
}

Homography RandomHomography(const SelfSupervisionOptions& o, int w, int h, int max_shift_px,
                            std::mt19937_64* rng) {
  std::uniform_real_distribution<double> sym(-1.0, 1.0);
  const double angle = o.max_rotation_deg * M_PI / 180.0 * sym(*rng);
  const double scale = std::exp(o.max_log_scale * sym(*rng));
  const double aspect = std::exp(0.1 * o.max_log_scale * sym(*rng));
  const double sx = scale * aspect, sy = scale / aspect;
  const double px = o.max_perspective * sym(*rng), py = o.max_perspective * sym(*rng);
  const double tx = max_shift_px * sym(*rng), ty = max_shift_px * sym(*rng);
  const double cx = 0.5 * w, cy = 0.5 * h, ca = std::cos(angle), sa = std::sin(angle);
  // H = T(c + t) * [R diag(sx, sy), 0; px py 1] * T(-c)
  const double a[9] = {ca * sx, -sa * sy, 0.0, sa * sx, ca * sy, 0.0, px, py, 1.0};
  const double right[9] = {1, 0, -cx, 0, 1, -cy, 0, 0, 1};
  const double left[9] = {1, 0, cx + tx, 0, 1, cy + ty, 0, 0, 1};
  double m[9] = {}, out[9] = {};
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k)
      for (int j = 0; j < 3; ++j) m[3 * r + k] += a[3 * r + j] * right[3 * j + k];
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k)
      for (int j = 0; j < 3; ++j) out[3 * r + k] += left[3 * r + j] * m[3 * j + k];
  Homography result;
  for (int k = 0; k < 9; ++k) result[k] = out[k] / out[8];
  return result;
}

namespace {

Homography InverseHomography(const Homography& m) {
  const double det = m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6]) +
                     m[2] * (m[3] * m[7] - m[4] * m[6]);
  if (std::abs(det) < 1e-12) throw std::invalid_argument("homography: singular");
  return {(m[4] * m[8] - m[5] * m[7]) / det, (m[2] * m[7] - m[1] * m[8]) / det,
          (m[1] * m[5] - m[2] * m[4]) / det, (m[5] * m[6] - m[3] * m[8]) / det,
          (m[0] * m[8] - m[2] * m[6]) / det, (m[2] * m[3] - m[0] * m[5]) / det,
          (m[3] * m[7] - m[4] * m[6]) / det, (m[1] * m[6] - m[0] * m[7]) / det,
          (m[0] * m[4] - m[1] * m[3]) / det};
}

// Photometric change of one side of a self-supervised sample (values in [0, 1]; LiDAR 0 = no
// point stays 0).
void JitterSide(std::vector<float>* image, SelfSide side, std::mt19937_64* rng,
                const AugmentOptions& a) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  if (side == SelfSide::kCamera) {
    const CameraJitter jitter = CameraJitter::Draw(rng);
    const double sigma = a.camera_noise_max * unit(*rng);
    std::normal_distribution<double> noise(0.0, 1.0);
    for (float& v : *image) {
      const double n = sigma > 0.0 ? sigma * noise(*rng) : 0.0;
      v = static_cast<float>(std::clamp(jitter.Apply(v) + n, 0.0, 1.0));
    }
    return;
  }
  const LidarRemap remap = LidarRemap::Draw(a.lidar_remap, rng);
  const double dropout = a.lidar_dropout_max * unit(*rng);
  for (float& v : *image) {
    if (v <= 0.0f) continue;
    if (dropout > 0.0 && unit(*rng) < dropout)
      v = 0.0f;
    else if (a.lidar_remap)
      v = static_cast<float>(remap.Apply(v));
  }
}

}  // namespace

Sample HomographySample(const TrainingPair& p, SelfSide side, const CropWindow& window,
                        const Homography& hom, double fine_scale_px, std::mt19937_64* jitter_rng,
                        const AugmentOptions* augment) {
  const int w = window.width, h = window.height, ox = window.lidar_x, oy = window.lidar_y;
  const int c = p.cell_px, gw = w / c, gh = h / c;
  const std::vector<std::uint8_t>& src =
      side == SelfSide::kCamera ? p.camera_gray : p.lidar_intensity;
  auto at = [&](int x, int y) {  // the pair's image at (x, y) of the first crop; 0 outside
    const int sx = ox + x, sy = oy + y;
    if (sx < 0 || sy < 0 || sx >= p.width || sy >= p.height) return 0.0f;
    return src[static_cast<std::size_t>(sy) * p.width + sx] / 255.0f;
  };
  std::vector<float> first(static_cast<std::size_t>(w) * h), second(first.size(), 0.0f);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) first[y * w + x] = at(x, y);
  const Homography inverse = InverseHomography(hom);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      double sx = 0.0, sy = 0.0;
      ApplyHomography(inverse, x, y, &sx, &sy);
      // Outside the first crop the pair's image continues (0 beyond it).
      if (!std::isfinite(sx) || !std::isfinite(sy) || std::abs(sx) > 1e4 || std::abs(sy) > 1e4)
        continue;
      if (side == SelfSide::kLidar) {  // nearest pixel: points stay points
        second[y * w + x] =
            at(static_cast<int>(std::lround(sx)), static_cast<int>(std::lround(sy)));
        continue;
      }
      const int x0 = static_cast<int>(std::floor(sx)), y0 = static_cast<int>(std::floor(sy));
      const float fx = static_cast<float>(sx - x0), fy = static_cast<float>(sy - y0);
      second[y * w + x] = (1 - fy) * ((1 - fx) * at(x0, y0) + fx * at(x0 + 1, y0)) +
                          fy * ((1 - fx) * at(x0, y0 + 1) + fx * at(x0 + 1, y0 + 1));
    }
  }
  if (jitter_rng) {
    const AugmentOptions none;
    const AugmentOptions& a = augment ? *augment : none;
    JitterSide(&first, side, jitter_rng, a);
    JitterSide(&second, side, jitter_rng, a);
  }
  Sample s;
  s.window = window;
  GroundTruthBuilder gt(&s, &first, &second, w, h, gw * gh);
  for (int cy = 0; cy < gh; ++cy) {
    for (int cx = 0; cx < gw; ++cx) {
      const int i = cy * gw + cx;
      s.own_cell[i] = i;
      const int src_cell = (cy + oy / c) * p.grid_w() + cx + ox / c;
      if (side == SelfSide::kLidar && !std::isfinite(p.query_px[2 * src_cell])) continue;
      double u = 0.0, v = 0.0;
      ApplyHomography(hom, c * cx, c * cy, &u, &v);
      if (!std::isfinite(u) || u < -0.5 || v < -0.5 || u > w - 0.5 || v > h - 0.5) continue;
      s.gt_u[i] = static_cast<float>(u);
      s.gt_v[i] = static_cast<float>(v);
      const int j = QueryCellOf(s.gt_u[i], s.gt_v[i], c, gw, gh);
      if (j < 0) continue;
      gt.Add(&s, i, j, u, v, c, gw, fine_scale_px);
    }
  }
  gt.Finish(&s);
  return s;
}

// ---------------------------------------------------------------- losses and validation

void MatchStats::Add(const CoarseMatches& m, const Sample& s, int grid_w, int cell_px) {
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

StepLosses ComputeLosses(LearnedModel& model, const CoarseOutput& out, const Sample& s,
                         int max_fine, bool with_fine, bool with_repeatability) {
  StepLosses l;
  const torch::Tensor b = torch::zeros_like(s.gt_i);
  l.coarse = CoarseLoss(out.confidence, b, s.gt_i, s.gt_j);
  l.rep = with_repeatability ? RepeatabilityLoss(out.repeatability, s.repeatable)
                             : torch::zeros({}, l.coarse.options());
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

json Validate(LearnedModel& model, const std::vector<TrainingPair>& val, const CropOptions& crop,
              double threshold) {
  MatchStats stats, all;  // MNN with S >= threshold, and every mutual nearest neighbour
  double coarse_loss = 0.0;
  ForEachCentreCrop(
      model, val, crop, [&](const TrainingPair& p, const Sample& s, const CoarseOutput& out) {
        stats.Add(MutualNearestNeighbours(out.confidence, threshold), s, out.grid_w, p.cell_px);
        all.Add(MutualNearestNeighbours(out.confidence, 0.0), s, out.grid_w, p.cell_px);
        coarse_loss +=
            CoarseLoss(out.confidence, torch::zeros_like(s.gt_i), s.gt_i, s.gt_j).item<double>();
      });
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

const TrainingPair& PickPair(const TrainingOptions& o, const std::vector<const TrainingPair*>& real,
                             const std::vector<const TrainingPair*>& synthetic, int step,
                             std::mt19937_64* rng) {
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const auto& pool =
      (real.empty() || (!synthetic.empty() && u01(*rng) >= o.real_fraction)) ? synthetic : real;
  const double t =
      o.curriculum_steps > 0 ? std::min(1.0, static_cast<double>(step) / o.curriculum_steps) : 1.0;
  const double limit =
      t >= 1.0 ? 1e9 : o.curriculum_start_deg + t * (10.0 - o.curriculum_start_deg);
  std::uniform_int_distribution<std::size_t> pick(0, pool.size() - 1);
  for (int attempt = 0; attempt < 20; ++attempt) {
    const TrainingPair& p = *pool[pick(*rng)];
    if (p.prior_rotation_deg <= limit) return p;
  }
  return *pool[pick(*rng)];
}

int CopyMatchingTensors(const std::string& path, LearnedModel& model) {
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

// ---------------------------------------------------------------- entry points

TrainingResult RunTraining(const TrainingOptions& options, std::ostream* progress) {
  options.Check();
  return Trainer(options, progress).Run();
}

ThresholdSweep SweepThresholds(LearnedModel& model, const std::vector<TrainingPair>& val,
                               const CropOptions& crop, const std::vector<double>& thresholds) {
  std::vector<MatchStats> stats(thresholds.size());
  ForEachCentreCrop(model, val, crop,
                    [&](const TrainingPair& p, const Sample& s, const CoarseOutput& out) {
                      for (std::size_t k = 0; k < thresholds.size(); ++k)
                        stats[k].Add(MutualNearestNeighbours(out.confidence, thresholds[k]), s,
                                     out.grid_w, p.cell_px);
                    });
  ThresholdSweep result;
  double best_score = -1.0;
  for (std::size_t k = 0; k < thresholds.size(); ++k) {
    const MatchStats& m = stats[k];
    const double score = m.verified > 0 ? m.correct * m.correct / m.verified : 0.0;
    result.sweep.push_back({{"threshold", thresholds[k]},
                            {"precision", m.precision()},
                            {"matches_per_pair", m.matches / val.size()},
                            {"correct_per_pair", m.correct / val.size()},
                            {"own_cell_fraction", m.own_fraction()}});
    if (score > best_score) {
      best_score = score;
      result.best = k;
    }
  }
  result.threshold = thresholds.empty() ? 0.0 : thresholds[result.best];
  return result;
}

json FinalizeWeights(const FinalizeOptions& options) {
  options.Check();
  std::string meta_text;
  LearnedModel model = LoadLearnedModel(options.weights_in, &meta_text);
  const std::vector<TrainingPair> val = LoadTrainingPairs({options.val_dir});
  if (val.empty()) throw std::runtime_error(options.val_dir + ": no validation pairs");
  const ThresholdSweep sweep = SweepThresholds(model, val, options.crop, options.thresholds);
  json meta = json::parse(meta_text.empty() ? "{}" : meta_text);
  meta["inference"] = {{"coarse_threshold", sweep.threshold},
                       {"use_fine", options.use_fine},
                       {"chosen_on", options.val_dir},
                       {"rule", "max correct^2 / verified over validation pairs"},
                       {"sweep", sweep.sweep}};
  SaveLearnedWeights(options.weights_out, model, meta.dump());
  return meta["inference"];
}

BenchResult BenchForward(const BenchOptions& options) {
  options.Check();
  const int w = options.width, h = options.height, runs = options.runs;
  torch::manual_seed(options.seed);
  LearnedModel model(TrainingModelConfig(options.config));
  model->eval();
  torch::NoGradGuard no_grad;
  const torch::Tensor lidar = torch::rand({1, 1, h, w}), camera = torch::rand({1, 1, h, w});
  const int64_t l = (w / 8) * (h / 8), m = std::min<int64_t>(options.max_fine_matches, l);
  const torch::Tensor idx = torch::randperm(l).slice(0, 0, m);
  BenchResult result;
  for (int r = -1; r < runs; ++r) {  // r = -1: warm-up
    const auto t0 = std::chrono::steady_clock::now();
    const CoarseOutput out = model->ForwardCoarse(lidar, camera);
    MutualNearestNeighbours(out.confidence, 0.0);
    const auto t1 = std::chrono::steady_clock::now();
    model->ForwardFine(out, torch::zeros_like(idx), idx, idx);
    const auto t2 = std::chrono::steady_clock::now();
    const auto prepared = model->PrepareCamera(model->EncodeCamera(camera, /*with_fine=*/false));
    const auto t3 = std::chrono::steady_clock::now();
    MutualNearestNeighbours(model->ForwardCoarse(lidar, prepared).confidence, 0.0);
    const auto t4 = std::chrono::steady_clock::now();
    if (r < 0) continue;
    result.coarse_ms += std::chrono::duration<double, std::milli>(t1 - t0).count() / runs;
    result.fine_ms += std::chrono::duration<double, std::milli>(t2 - t1).count() / runs;
    result.per_render_coarse_only_ms +=
        std::chrono::duration<double, std::milli>(t4 - t3).count() / runs;
  }
  for (const auto& p : model->parameters()) result.num_parameters += p.numel();
  result.num_fine_matches = m;
  result.num_threads = at::get_num_threads();
  return result;
}

}  // namespace camreloc
