// Training library of the learned matcher: option checks, shortcut-breaking samples and their
// ground truth, losses, validation, the curriculum pick, short runs with resume, the threshold
// sweep of the shipping step, the forward benchmark. Tiny models and hand-made pairs only.
#include "localize/learned/training.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <set>
#include <sstream>

#include "test_support.h"

namespace camreloc {
namespace {

using nlohmann::json;

constexpr int kShiftX = 11, kShiftY = -13;  // camera pixel = LiDAR pixel + (kShiftX, kShiftY)

// A random-texture camera image and its "LiDAR" view: LiDAR pixel (x, y) shows camera pixel
// (x + kShiftX, y + kShiftY) (0, no point, outside the image), so the GT of cell (cx, cy) is camera
// pixel (8 cx + kShiftX, 8 cy + kShiftY), repeatable where inside.
TrainingPair ShiftedPair(unsigned seed, const std::string& source, double rotation_deg = 2.0) {
  std::mt19937 rng(seed);
  TrainingPair p;
  p.id = source + std::to_string(seed);
  p.source = source;
  p.width = 96;
  p.height = 64;
  p.prior_rotation_deg = rotation_deg;
  p.camera_gray.resize(p.width * p.height);
  for (auto& g : p.camera_gray) g = static_cast<std::uint8_t>(1 + rng() % 255);
  p.lidar_intensity.assign(p.camera_gray.size(), 0);
  for (int y = 0; y < p.height; ++y) {
    for (int x = 0; x < p.width; ++x) {
      const int u = x + kShiftX, v = y + kShiftY;
      if (u >= 0 && v >= 0 && u < p.width && v < p.height)
        p.lidar_intensity[y * p.width + x] = p.camera_gray[v * p.width + u];
    }
  }
  for (int cy = 0; cy < p.grid_h(); ++cy) {
    for (int cx = 0; cx < p.grid_w(); ++cx) {
      const int u = 8 * cx + kShiftX, v = 8 * cy + kShiftY;
      const bool inside = u >= 0 && v >= 0 && u < p.width && v < p.height;
      p.query_px.push_back(inside ? u : std::numeric_limits<float>::quiet_NaN());
      p.query_px.push_back(inside ? v : std::numeric_limits<float>::quiet_NaN());
      p.anchor_depth_m.push_back(inside ? 5.0f : 0.0f);
      p.repeatable.push_back(inside ? 1 : 0);
    }
  }
  p.Check();
  return p;
}

// 48 x 32 crops (6 x 4 cells), camera shifts of 8 to 16 px.
CropOptions SmallCrop() { return {48, 32, /*max_shift_px=*/16, /*min_shift_px=*/8}; }

// Options of a tiny run on the shards of MakeShards(dir).
TrainingOptions TinyRun(const std::string& dir) {
  TrainingOptions o;
  o.train_dirs = {dir + "/train"};
  o.val_dir = dir + "/val";
  o.out_dir = dir + "/run";
  o.config = "tiny";
  o.crop = SmallCrop();
  o.steps = o.val_every = o.save_every = 3;  // validated and saved at the end
  o.log_every = 1;
  o.seed = 5;
  return o;
}

void MakeShards(const std::string& dir) {
  std::filesystem::create_directories(dir + "/train");
  std::filesystem::create_directories(dir + "/val");
  WritePairShard(dir + "/train/a.shard", {ShiftedPair(1, "real"), ShiftedPair(2, "synthetic")});
  WritePairShard(dir + "/val/a.shard", {ShiftedPair(3, "synthetic")});
}

std::vector<std::string> Lines(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::string> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

std::string Bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

json MetadataOf(const std::string& weights) {
  std::string meta;
  LoadLearnedModel(weights, &meta);
  return json::parse(meta);
}

// `steps` Adam steps (lr 3e-3) on one sample's full loss.
void Fit(LearnedModel& model, const Sample& s, int steps) {
  torch::optim::Adam adam(model->parameters(), torch::optim::AdamOptions(3e-3));
  for (int step = 0; step < steps; ++step) {
    adam.zero_grad();
    ComputeLosses(model, model->ForwardCoarse(s.lidar, s.camera), s, 256, true).total.backward();
    adam.step();
  }
}

TEST(TrainingOptions, CheckNamesTheBadField) {
  TrainingOptions good;
  good.train_dirs = {"shards"};
  good.out_dir = "run";
  EXPECT_NO_THROW(good.Check());
  const std::vector<std::pair<std::string, std::function<void(TrainingOptions&)>>> bad = {
      {"TrainingOptions.train_dirs", [](TrainingOptions& o) { o.train_dirs.clear(); }},
      {"TrainingOptions.out_dir", [](TrainingOptions& o) { o.out_dir.clear(); }},
      {"TrainingOptions.config", [](TrainingOptions& o) { o.config = "huge"; }},
      {"TrainingOptions.device", [](TrainingOptions& o) { o.device = "tpu"; }},
      {"TrainingOptions.steps", [](TrainingOptions& o) { o.steps = 0; }},
      {"TrainingOptions.crop.width", [](TrainingOptions& o) { o.crop.width = 100; }},
      {"TrainingOptions.crop.height", [](TrainingOptions& o) { o.crop.height = 8; }},
      {"TrainingOptions.crop.min_shift_px", [](TrainingOptions& o) { o.crop.min_shift_px = -1; }},
      {"TrainingOptions.real_fraction", [](TrainingOptions& o) { o.real_fraction = 1.5; }},
      {"TrainingOptions.log_every", [](TrainingOptions& o) { o.log_every = 0; }},
      {"TrainingOptions.val_every", [](TrainingOptions& o) { o.val_every = 0; }},
      {"TrainingOptions.save_every", [](TrainingOptions& o) { o.save_every = 0; }},
      {"TrainingOptions.max_fine", [](TrainingOptions& o) { o.max_fine = 0; }},
      {"TrainingOptions.lr", [](TrainingOptions& o) { o.lr = 0.0; }},
      {"TrainingOptions.threshold", [](TrainingOptions& o) { o.threshold = -0.1; }},
  };
  for (const auto& [field, spoil] : bad) {
    TrainingOptions o = good;
    spoil(o);
    test::ExpectError([&] { o.Check(); }, {field + ":"});
    EXPECT_THROW(o.Check(), std::invalid_argument) << field;
  }
  CropOptions crop;
  crop.max_shift_px = -3;
  test::ExpectError([&] { crop.Check(); }, {"CropOptions.max_shift_px:"});
  FinalizeOptions finalize;
  test::ExpectError([&] { finalize.Check(); }, {"FinalizeOptions.weights_in:"});
  finalize.weights_in = finalize.val_dir = finalize.weights_out = "x";
  finalize.thresholds = {0.1, 2.0};
  test::ExpectError([&] { finalize.Check(); }, {"FinalizeOptions.thresholds:"});
  BenchOptions bench;
  bench.width = 60;
  test::ExpectError([&] { bench.Check(); }, {"BenchOptions.width:"});
}

TEST(TrainingOptions, ModelConfigsByName) {
  EXPECT_EQ(TrainingModelConfig("tiny"), LearnedModelConfig::Tiny());
  EXPECT_EQ(TrainingModelConfig("cpu"), LearnedModelConfig::Cpu());
  EXPECT_FALSE(TrainingModelConfig("cpu").positional_encoding);
  const LearnedModelConfig pe = TrainingModelConfig("cpu-pe");
  EXPECT_TRUE(pe.positional_encoding);
  EXPECT_EQ(pe.coarse_dim, LearnedModelConfig::Cpu().coarse_dim);
  test::ExpectError([] { TrainingModelConfig("big"); }, {"'big'", "cpu-pe"});
}

TEST(TrainingSamples, GroundTruthMovesWithTheCropOffsets) {
  const TrainingPair p = ShiftedPair(1, "real");
  const CropWindow window{48, 32, 16, 24, 21, 9};  // LiDAR at (16, 24), camera at (21, 9)
  const Sample s = MakeSample(p, window, 4.0, nullptr);
  ASSERT_EQ(s.lidar.sizes(), (std::vector<int64_t>{1, 1, 32, 48}));
  ASSERT_EQ(s.camera.sizes(), (std::vector<int64_t>{1, 1, 32, 48}));
  ASSERT_EQ(s.repeatable.sizes(), (std::vector<int64_t>{1, 24}));
  ASSERT_EQ(s.gt_cell.size(), 24u);
  EXPECT_EQ(s.gt_i.size(0), s.repeatable.sum().item<int64_t>());
  EXPECT_GT(s.gt_i.size(0), 10);
  const auto lidar = s.lidar.accessor<float, 4>(), camera = s.camera.accessor<float, 4>();
  const auto gt_i = s.gt_i.accessor<int64_t, 1>(), gt_j = s.gt_j.accessor<int64_t, 1>();
  const auto offset = s.gt_offset.accessor<float, 2>();
  for (int64_t k = 0; k < s.gt_i.size(0); ++k) {
    const int i = static_cast<int>(gt_i[k]), cx = i % 6, cy = i / 6;
    // Cell (cx, cy) of the LiDAR crop is pair pixel (8 cx + 16, 8 cy + 24): its GT camera pixel,
    // in the camera crop, is that plus the shift minus the camera offset.
    EXPECT_EQ(s.gt_u[i], 8 * cx + 16 + kShiftX - 21);
    EXPECT_EQ(s.gt_v[i], 8 * cy + 24 + kShiftY - 9);
    EXPECT_EQ(s.gt_cell[i], gt_j[k]);
    EXPECT_EQ(gt_j[k], QueryCellOf(s.gt_u[i], s.gt_v[i], 8, 6, 4));
    // The crops show the same content there, and the fine offset points from the cell anchor.
    EXPECT_FLOAT_EQ(lidar[0][0][8 * cy][8 * cx],
                    camera[0][0][static_cast<int>(s.gt_v[i])][static_cast<int>(s.gt_u[i])]);
    EXPECT_FLOAT_EQ(offset[k][0] * 4.0f, s.gt_u[i] - 8 * (gt_j[k] % 6));
    EXPECT_FLOAT_EQ(offset[k][1] * 4.0f, s.gt_v[i] - 8 * (gt_j[k] / 6));
  }
  // Own cell: the camera cell at the LiDAR cell's own pair position (16 - 21, 24 - 9) px away.
  EXPECT_EQ(s.own_cell[0], QueryCellOf(-5.0f, 15.0f, 8, 6, 4));
}

TEST(TrainingSamples, MirroredCropsKeepTheGroundTruthExact) {
  const TrainingPair p = ShiftedPair(6, "real");
  AugmentOptions mirror;
  mirror.flip_probability = 1.0;
  std::mt19937_64 rng(3);
  const CropWindow window{48, 32, 16, 24, 21, 9};
  const Sample s = MakeSample(p, window, 4.0, &rng, &mirror);
  const Sample plain = MakeSample(p, window, 4.0, nullptr);
  ASSERT_EQ(s.gt_i.size(0), plain.gt_i.size(0));  // the same cells, mirrored
  const auto lidar = s.lidar.accessor<float, 4>(), camera = s.camera.accessor<float, 4>();
  const auto gt_i = s.gt_i.accessor<int64_t, 1>(), gt_j = s.gt_j.accessor<int64_t, 1>();
  const auto offset = s.gt_offset.accessor<float, 2>();
  std::map<float, float> camera_of_lidar;  // the jitter is one monotone map of gray values
  for (int64_t k = 0; k < s.gt_i.size(0); ++k) {
    const int i = static_cast<int>(gt_i[k]), cx = i % 6, cy = i / 6;
    const int unmirrored = cy * 6 + (5 - cx);
    // Mirror about (48 - 8) / 2: cell anchors onto cell anchors.
    EXPECT_EQ(s.gt_u[i], 40.0f - plain.gt_u[unmirrored]);
    EXPECT_EQ(s.gt_v[i], plain.gt_v[unmirrored]);
    EXPECT_EQ(gt_j[k], QueryCellOf(s.gt_u[i], s.gt_v[i], 8, 6, 4));
    EXPECT_FLOAT_EQ(offset[k][0] * 4.0f, s.gt_u[i] - 8 * (gt_j[k] % 6));
    EXPECT_FLOAT_EQ(lidar[0][0][8 * cy][8 * cx],
                    plain.lidar[0][0][8 * cy][8 * (5 - cx)].item<float>());
    const int u = static_cast<int>(s.gt_u[i]), v = static_cast<int>(s.gt_v[i]);
    if (u < 0 || u >= 48 || v < 0 || v >= 32) continue;
    const auto [it, fresh] =
        camera_of_lidar.emplace(lidar[0][0][8 * cy][8 * cx], camera[0][0][v][u]);
    EXPECT_FLOAT_EQ(it->second, camera[0][0][v][u]);  // same LiDAR value, same camera value
  }
  ASSERT_GT(camera_of_lidar.size(), 5u);
  float last = -1.0f;
  for (const auto& [l, c] : camera_of_lidar) {
    EXPECT_GE(c, last) << "the camera at the GT pixel is not a monotone map of the LiDAR value "
                       << l;
    last = c;
  }
  EXPECT_EQ(s.own_cell[5], QueryCellOf(40.0f - (-5.0f), 15.0f, 8, 6, 4));  // (0, 0) mirrored
}

TEST(TrainingSelfSupervision, HomographySamplesHaveExactGroundTruth) {
  const TrainingPair p = ShiftedPair(8, "real");
  // A pure shift by (8, 16) px: the second crop is the first moved by one and two cells.
  const Homography shift{1, 0, 8, 0, 1, 16, 0, 0, 1};
  for (SelfSide side : {SelfSide::kCamera, SelfSide::kLidar}) {
    const Sample s = HomographySample(p, side, {48, 32, 24, 16, 24, 16}, shift, 4.0, nullptr);
    const auto a = s.lidar.accessor<float, 4>(), b = s.camera.accessor<float, 4>();
    const std::vector<std::uint8_t>& src =
        side == SelfSide::kCamera ? p.camera_gray : p.lidar_intensity;
    for (int y = 0; y < 32; ++y) {
      for (int x = 0; x < 48; ++x) {
        EXPECT_FLOAT_EQ(a[0][0][y][x], src[(y + 16) * p.width + x + 24] / 255.0f);
        // Pixel (x, y) of the second crop shows (x - 8, y - 16) of the first (pair pixel
        // (x + 16, y)).
        EXPECT_FLOAT_EQ(b[0][0][y][x], src[y * p.width + x + 16] / 255.0f);
      }
    }
    const auto gt_i = s.gt_i.accessor<int64_t, 1>(), gt_j = s.gt_j.accessor<int64_t, 1>();
    const auto offset = s.gt_offset.accessor<float, 2>();
    ASSERT_GT(s.gt_i.size(0), 3);
    for (int64_t k = 0; k < s.gt_i.size(0); ++k) {
      const int i = static_cast<int>(gt_i[k]);
      EXPECT_EQ(gt_j[k], i + 1 + 2 * 6);  // one cell right, two down
      EXPECT_FLOAT_EQ(offset[k][0], 0.0f);
      EXPECT_FLOAT_EQ(offset[k][1], 0.0f);
      EXPECT_EQ(s.own_cell[i], i);
      EXPECT_FLOAT_EQ(a[0][0][8 * (i / 6)][8 * (i % 6)],
                      b[0][0][8 * (gt_j[k] / 6)][8 * (gt_j[k] % 6)]);
    }
    // Cells that leave the crop (the last column, the last two rows) have no match; LiDAR cells
    // without a point (query_px NaN) have none either.
    for (int i = 0; i < 24; ++i) {
      const int cx = i % 6, cy = i / 6;
      const int src_cell = (cy + 2) * p.grid_w() + cx + 3;
      const bool point = std::isfinite(p.query_px[2 * src_cell]);
      const bool expected = cx < 5 && cy < 2 && (side == SelfSide::kCamera || point);
      EXPECT_EQ(s.gt_cell[i] >= 0, expected) << "cell " << i;
      EXPECT_EQ(s.repeatable[0][i].item<float>(), expected ? 1.0f : 0.0f);
    }
  }
}

TEST(TrainingSelfSupervision, RandomHomographiesStayWithinTheirOptions) {
  SelfSupervisionOptions o;
  o.max_rotation_deg = 10.0;
  o.max_log_scale = 0.2;
  o.max_perspective = 4e-4;
  std::mt19937_64 rng(11);
  for (int k = 0; k < 50; ++k) {
    const Homography h = RandomHomography(o, 96, 64, 16, &rng);
    EXPECT_DOUBLE_EQ(h[8], 1.0);
    // The centre moves by the shift only (within 16 px per axis, up to the projective terms).
    double u = 0.0, v = 0.0;
    ApplyHomography(h, 48.0, 32.0, &u, &v);
    EXPECT_LE(std::abs(u - 48.0), 16.0 + 1e-9);
    EXPECT_LE(std::abs(v - 32.0), 16.0 + 1e-9);
    // A 10 px step from the centre turns by at most the rotation and scales within exp(0.22)
    // (perspective adds a little).
    double u1 = 0.0, v1 = 0.0;
    ApplyHomography(h, 58.0, 32.0, &u1, &v1);
    const double len = std::hypot(u1 - u, v1 - v), turn = std::atan2(v1 - v, u1 - u) * 180 / M_PI;
    EXPECT_GT(len, 10.0 * std::exp(-0.22) * 0.97);
    EXPECT_LT(len, 10.0 * std::exp(0.22) * 1.03);
    EXPECT_LT(std::abs(turn), 10.0 + 1.5);
  }
  double u = 0.0, v = 0.0;
  ApplyHomography({1, 0, 0, 0, 1, 0, 0.01, 0, 1}, -200.0, 0.0, &u, &v);  // w = -1: behind
  EXPECT_TRUE(std::isnan(u) && std::isnan(v));
  o.camera_fraction = 0.7;
  o.lidar_fraction = 0.5;
  test::ExpectError([&] { o.Check(); }, {"SelfSupervisionOptions.camera_fraction", "<= 1"});
}

TEST(TrainingSelfSupervision, RunsLogTheSelfStepsApart) {
  const std::string dir = test::TempDir("training", "self", true);
  MakeShards(dir);
  TrainingOptions o = TinyRun(dir);
  o.steps = o.val_every = o.save_every = 6;
  o.self_supervision.camera_fraction = 0.4;
  o.self_supervision.lidar_fraction = 0.4;
  std::ostringstream progress;
  const TrainingResult r = RunTraining(o, &progress);
  EXPECT_EQ(r.last_step, 6);
  EXPECT_NE(progress.str().find("| self 1 steps: loss "), std::string::npos) << progress.str();
  // log.csv keeps its columns: a row per log line, cross-modal figures only.
  const std::vector<std::string> log = Lines(o.out_dir + "/log.csv");
  ASSERT_EQ(log.size(), 7u);
  const json meta = MetadataOf(o.out_dir + "/latest.weights");
  EXPECT_EQ(meta["self_supervision"]["camera_fraction"], 0.4);
  EXPECT_EQ(meta["self_supervision"]["lidar_fraction"], 0.4);
  std::filesystem::remove_all(dir);
}

TEST(TrainingSamples, StrongAugmentationDropsPointsAndStaysInRange) {
  const TrainingPair p = ShiftedPair(7, "real");
  const AugmentOptions strong = AugmentOptions::Preset("strong");
  EXPECT_GT(strong.flip_probability, 0.0);
  EXPECT_EQ(AugmentOptions::Preset("jitter").flip_probability, 0.0);
  test::ExpectError([] { AugmentOptions::Preset("wild"); }, {"'wild'", "strong"});
  AugmentOptions bad;
  bad.lidar_dropout_max = 2.0;
  test::ExpectError([&] { bad.Check(); }, {"AugmentOptions.lidar_dropout_max:"});
  std::mt19937_64 rng(11);
  const Sample plain = MakeSample(p, {48, 32, 16, 24, 21, 9}, 4.0, nullptr);
  const double plain_lit = (plain.lidar > 0).sum().item<double>();
  double fewest = plain_lit;
  std::set<bool> mirrored;
  for (int n = 0; n < 30; ++n) {
    const Sample s = MakeSample(p, {48, 32, 16, 24, 21, 9}, 4.0, &rng, &strong);
    EXPECT_TRUE((s.camera >= 0).all().item<bool>() && (s.camera <= 1).all().item<bool>());
    EXPECT_TRUE((s.lidar >= 0).all().item<bool>() && (s.lidar <= 1).all().item<bool>());
    EXPECT_LE((s.lidar > 0).sum().item<double>(), plain_lit);  // dropout never lights a pixel
    fewest = std::min(fewest, (s.lidar > 0).sum().item<double>());
    mirrored.insert(s.gt_u[0] != plain.gt_u[0] && !std::isnan(plain.gt_u[0]));
  }
  EXPECT_LT(fewest, 0.7 * plain_lit);
  EXPECT_EQ(mirrored.size(), 2u);  // some mirrored, some not
}

TEST(TrainingSamples, RandomCropsBreakTheShortcut) {
  const TrainingPair p = ShiftedPair(2, "synthetic");
  const CropOptions crop = SmallCrop();
  std::mt19937_64 rng(7);
  std::set<std::pair<int, int>> shifts;
  for (int n = 0; n < 40; ++n) {
    const Sample s = RandomSample(crop, p, 4.0, &rng);
    const CropWindow& w = s.window;
    ASSERT_EQ(s.lidar.sizes(), (std::vector<int64_t>{1, 1, 32, 48}));
    ASSERT_EQ(s.camera.sizes(), (std::vector<int64_t>{1, 1, 32, 48}));
    EXPECT_EQ(w.lidar_x % 8, 0);
    EXPECT_EQ(w.lidar_y % 8, 0);
    const int dx = w.camera_x - w.lidar_x, dy = w.camera_y - w.lidar_y;
    EXPECT_TRUE(std::abs(dx) >= crop.min_shift_px || std::abs(dy) >= crop.min_shift_px)
        << dx << ", " << dy;
    EXPECT_LE(std::max(std::abs(dx), std::abs(dy)), crop.max_shift_px);
    EXPECT_TRUE(w.camera_x >= 0 && w.camera_y >= 0 && w.camera_x + 48 <= 96 &&
                w.camera_y + 32 <= 64);
    // GT follows both offsets (cell (0, 2): pair pixel (lidar_x, lidar_y + 16)); NaN where the
    // point lies outside the camera image.
    EXPECT_EQ(s.gt_u[12], w.lidar_x + kShiftX - w.camera_x);
    EXPECT_EQ(s.gt_v[12], w.lidar_y + 16 + kShiftY - w.camera_y);
    EXPECT_EQ(std::isnan(s.gt_u[0]), w.lidar_y + kShiftY < 0);
    const float* l = s.lidar.data_ptr<float>();
    EXPECT_EQ(l[47], p.lidar_intensity[w.lidar_y * 96 + w.lidar_x + 47] / 255.0f);
    EXPECT_TRUE((s.camera >= 0).all().item<bool>() && (s.camera <= 1).all().item<bool>());
    shifts.insert({dx, dy});
  }
  EXPECT_GT(shifts.size(), 20u);  // the offsets vary: no fixed answer to learn
}

TEST(TrainingSamples, CentreCropsAreAlignedAndUnjittered) {
  const TrainingPair p = ShiftedPair(3, "real");
  const Sample s = CentreSample(SmallCrop(), p, 4.0);
  EXPECT_EQ(s.window.lidar_x, 24);
  EXPECT_EQ(s.window.lidar_y, 16);
  EXPECT_EQ(s.window.camera_x, 24);
  EXPECT_EQ(s.window.camera_y, 16);
  for (std::size_t i = 0; i < s.own_cell.size(); ++i) EXPECT_EQ(s.own_cell[i], static_cast<int>(i));
  EXPECT_FLOAT_EQ(s.camera[0][0][0][0].item<float>(), p.camera_gray[16 * 96 + 24] / 255.0f);
  // A crop larger than the pair is clipped to it.
  CropOptions big = SmallCrop();
  big.width = 512;
  EXPECT_EQ(CentreSample(big, p, 4.0).lidar.size(3), 96);
}

TEST(TrainingStats, CountsCorrectVerifiedAndOwnCellMatches) {
  const Sample s = CentreSample(SmallCrop(), ShiftedPair(4, "real"), 4.0);
  // Cells (1, 2) and (2, 2): GT (+1, -2) cells away, 4.2 px from that cell's anchor, 17 px from
  // the own cell's.
  const int a = 13, b = 14;
  ASSERT_GE(s.gt_cell[a], 0);
  ASSERT_GE(s.gt_cell[b], 0);
  CoarseMatches m;
  m.i = torch::tensor({a, b}, torch::kInt64);
  m.j = torch::tensor({s.gt_cell[a], s.own_cell[b]}, torch::kInt64);  // right; prior position
  MatchStats stats;
  stats.Add(m, s, 6, 8);
  EXPECT_EQ(stats.matches, 2);
  EXPECT_EQ(stats.verified, 2);
  EXPECT_EQ(stats.correct, 1);
  EXPECT_EQ(stats.own_cell, 1);
  EXPECT_EQ(stats.gt, s.gt_i.size(0));
  EXPECT_EQ(stats.gt_own_cell, 0);  // the GT is never at the own cell (shift 17 px)
  EXPECT_DOUBLE_EQ(stats.precision(), 0.5);
  EXPECT_DOUBLE_EQ(stats.own_fraction(), 0.5);
}

TEST(TrainingLosses, FiniteAndDecreasingOverAFewSteps) {
  torch::manual_seed(2);
  LearnedModel model(LearnedModelConfig::Tiny());
  const Sample s = MakeSample(ShiftedPair(5, "real"), {48, 32, 16, 24, 16, 24}, 4.0, nullptr);
  auto losses = [&](bool with_fine, int max_fine) {
    return ComputeLosses(model, model->ForwardCoarse(s.lidar, s.camera), s, max_fine, with_fine);
  };
  const StepLosses coarse_only = losses(false, 256);
  EXPECT_EQ(coarse_only.fine.item<double>(), 0.0);
  EXPECT_NEAR(coarse_only.total.item<double>(),
              coarse_only.coarse.item<double>() + coarse_only.rep.item<double>(), 1e-5);
  const StepLosses capped = losses(true, 3);
  EXPECT_TRUE(std::isfinite(capped.fine.item<double>()));
  const StepLosses initial = losses(true, 256);
  for (const torch::Tensor& t : {initial.total, initial.coarse, initial.fine, initial.rep}) {
    EXPECT_TRUE(std::isfinite(t.item<double>()));
    EXPECT_GT(t.item<double>(), 0.0);
  }
  Fit(model, s, 25);
  const double final_loss = losses(true, 256).total.item<double>();
  EXPECT_LT(final_loss, 0.8 * initial.total.item<double>());
}

TEST(TrainingValidation, ReturnsTheDocumentedKeysAndRestoresTheMode) {
  torch::manual_seed(3);
  LearnedModel model(LearnedModelConfig::Tiny());
  model->train();
  const json v =
      Validate(model, {ShiftedPair(6, "real"), ShiftedPair(7, "synthetic")}, SmallCrop(), 0.2);
  std::set<std::string> keys;
  for (const auto& item : v.items()) keys.insert(item.key());
  EXPECT_EQ(keys, (std::set<std::string>{
                      "pairs", "precision", "matches_per_pair", "verified_per_pair",
                      "own_cell_fraction", "gt_own_cell_fraction", "mnn_precision",
                      "mnn_matches_per_pair", "mnn_own_cell_fraction", "coarse_loss"}));
  EXPECT_EQ(v["pairs"], 2);
  EXPECT_EQ(v["gt_own_cell_fraction"], 0.0);
  EXPECT_GE(v["mnn_matches_per_pair"].get<double>(), v["matches_per_pair"].get<double>());
  EXPECT_GT(v["mnn_matches_per_pair"].get<double>(), 0.0);
  EXPECT_GT(v["coarse_loss"].get<double>(), 0.0);
  EXPECT_TRUE(model->is_training());
}

TEST(TrainingCurriculum, PicksFromThePoolsWithinTheRotationLimit) {
  const TrainingPair easy = ShiftedPair(1, "real", 2.0), hard = ShiftedPair(2, "real", 9.0);
  const TrainingPair synthetic = ShiftedPair(3, "synthetic", 9.0);
  TrainingOptions o;  // curriculum from 3 deg to 10 deg over 4000 steps
  std::mt19937_64 rng(1);
  for (int n = 0; n < 50; ++n) {
    EXPECT_EQ(&PickPair(o, {&easy, &hard}, {}, 0, &rng), &easy);  // real only; 9 deg > 3
    EXPECT_EQ(&PickPair(o, {}, {&synthetic}, 5000, &rng), &synthetic);
  }
  o.real_fraction = 1.0;
  std::set<const TrainingPair*> seen;
  for (int n = 0; n < 50; ++n) seen.insert(&PickPair(o, {&easy, &hard}, {&synthetic}, 4000, &rng));
  EXPECT_EQ(seen, (std::set<const TrainingPair*>{&easy, &hard}));  // all of the real pool
}

TEST(TrainingRun, WritesItsFilesAndResumes) {
  const std::string dir = test::TempDir("training", "run", true);
  MakeShards(dir);
  TrainingOptions o = TinyRun(dir);
  std::ostringstream progress;
  const TrainingResult first = RunTraining(o, &progress);
  EXPECT_EQ(first.first_step, 0);
  EXPECT_EQ(first.last_step, 3);
  EXPECT_EQ(first.num_real, 1u);
  EXPECT_EQ(first.num_synthetic, 1u);
  EXPECT_EQ(first.num_val, 1u);
  EXPECT_EQ(first.init_tensors, -1);
  EXPECT_EQ(first.last_validation["pairs"], 1);
  EXPECT_NE(progress.str().find("train pairs: 1 real, 1 synthetic; val pairs: 1\n"),
            std::string::npos);
  EXPECT_NE(progress.str().find("\nstep 3 loss "), std::string::npos);
  EXPECT_NE(progress.str().find("\nval step 3: {"), std::string::npos);
  const std::string run = o.out_dir;
  std::vector<std::string> log = Lines(run + "/log.csv"), val = Lines(run + "/val.csv");
  ASSERT_EQ(log.size(), 4u);
  EXPECT_EQ(log[0],
            "step,loss,coarse,fine,rep,mnn_precision,mnn_own_cell_fraction,mnn_same_position,"
            "mnn_matches,sec_per_step");
  EXPECT_EQ(log[3].substr(0, 2), "3,");
  ASSERT_EQ(val.size(), 2u);
  EXPECT_EQ(val[0],
            "step,precision,matches_per_pair,own_cell_fraction,gt_own_cell_fraction,coarse_loss,"
            "mnn_precision,mnn_matches_per_pair,mnn_own_cell_fraction");
  EXPECT_EQ(val[1].substr(0, 2), "3,");
  EXPECT_TRUE(std::filesystem::exists(run + "/best.weights"));
  EXPECT_TRUE(std::filesystem::exists(run + "/optimizer.pt"));
  const json meta = MetadataOf(run + "/latest.weights");
  EXPECT_EQ(meta["steps"], 3);
  EXPECT_EQ(meta["config_name"], "tiny");
  EXPECT_EQ(meta["input"]["crop_width"], 48);
  EXPECT_EQ(meta["seed"], 5);
  EXPECT_EQ(meta["validation"], first.last_validation);

  o.resume = true;
  o.steps = 2;
  const TrainingResult second = RunTraining(o);
  EXPECT_EQ(second.first_step, 3);
  EXPECT_EQ(second.last_step, 5);
  log = Lines(run + "/log.csv");
  ASSERT_EQ(log.size(), 6u);  // one header, steps 1..5
  for (int k = 1; k <= 5; ++k) EXPECT_EQ(log[k].substr(0, 2), std::to_string(k) + ",");
  EXPECT_EQ(Lines(run + "/val.csv").size(), 3u);  // validated at 3 and at the end (5)
  EXPECT_EQ(MetadataOf(run + "/latest.weights")["steps"], 5);
  std::filesystem::remove_all(dir);
}

TEST(TrainingRun, OneSeedGivesOneRun) {
  at::set_num_threads(1);
  const std::string dir = test::TempDir("training", "seed", true);
  MakeShards(dir);
  TrainingOptions a = TinyRun(dir);
  a.val_dir.clear();
  TrainingOptions b = a;
  b.out_dir = dir + "/run_b";
  RunTraining(a);
  RunTraining(b);
  EXPECT_EQ(Bytes(a.out_dir + "/latest.weights"), Bytes(b.out_dir + "/latest.weights"));
  EXPECT_FALSE(std::filesystem::exists(a.out_dir + "/best.weights"));  // no validation pairs
  EXPECT_EQ(Lines(a.out_dir + "/val.csv").size(), 1u);
  // A warm start from those weights copies every tensor.
  TrainingOptions c = a;
  c.out_dir = dir + "/run_c";
  c.init = a.out_dir + "/latest.weights";
  c.steps = 1;
  EXPECT_EQ(RunTraining(c).init_tensors,
            static_cast<int>(LearnedModel(LearnedModelConfig::Tiny())->parameters().size()));
  TrainingOptions empty = a;
  empty.train_dirs = {dir + "/val_missing"};
  std::filesystem::create_directories(empty.train_dirs[0]);
  test::ExpectError([&] { RunTraining(empty); }, {"no training pairs", "val_missing"});
  std::filesystem::remove_all(dir);
}

TEST(TrainingFinalize, RecordsTheChosenThresholdInTheMetadata) {
  const std::string dir = test::TempDir("training", "finalize", true);
  MakeShards(dir);
  torch::manual_seed(4);
  LearnedModel model(LearnedModelConfig::Tiny());
  Fit(model, CentreSample(SmallCrop(), LoadTrainingPairs({dir + "/val"})[0], 4.0), 40);
  SaveLearnedWeights(dir + "/in.weights", model, R"({"steps": 7})");
  FinalizeOptions o;
  o.weights_in = dir + "/in.weights";
  o.val_dir = dir + "/val";
  o.weights_out = dir + "/out.weights";
  o.crop = SmallCrop();
  o.use_fine = false;
  o.thresholds = {0.0, 0.01, 0.05, 0.9};
  const json inference = FinalizeWeights(o);
  const json meta = MetadataOf(o.weights_out);
  EXPECT_EQ(meta["steps"], 7);
  EXPECT_EQ(meta["inference"], inference);
  EXPECT_EQ(inference["use_fine"], false);
  EXPECT_EQ(inference["chosen_on"], o.val_dir);
  ASSERT_EQ(inference["sweep"].size(), 4u);
  // The choice maximizes correct^2 / verified = correct_per_pair * precision (per pair).
  double best_score = -1.0, best_threshold = -1.0, last_matches = 1e9;
  for (const json& row : inference["sweep"]) {
    const double score = row["correct_per_pair"].get<double>() * row["precision"].get<double>();
    if (score > best_score) {
      best_score = score;
      best_threshold = row["threshold"];
    }
    EXPECT_LE(row["matches_per_pair"].get<double>(), last_matches);  // fewer at higher thresholds
    last_matches = row["matches_per_pair"];
  }
  EXPECT_GT(best_score, 0.0);  // fitted to the validation pair: some thresholds do better
  EXPECT_EQ(inference["coarse_threshold"], best_threshold);
  // SweepThresholds alone agrees and leaves the model's mode as it was.
  model->train();
  const ThresholdSweep sweep =
      SweepThresholds(model, LoadTrainingPairs({o.val_dir}), o.crop, o.thresholds);
  EXPECT_EQ(sweep.threshold, best_threshold);
  EXPECT_EQ(sweep.sweep, inference["sweep"]);
  EXPECT_TRUE(model->is_training());
  std::filesystem::remove_all(dir);
}

TEST(TrainingBench, TimesTheForwardPassOfTheNamedConfig) {
  BenchOptions o;
  o.config = "tiny";
  o.width = 64;
  o.height = 32;
  o.runs = 1;
  const BenchResult r = BenchForward(o);
  int64_t params = 0;
  for (const auto& p : LearnedModel(LearnedModelConfig::Tiny())->parameters()) params += p.numel();
  EXPECT_EQ(r.num_parameters, params);
  EXPECT_EQ(r.num_fine_matches, 32);  // min(500, 8 x 4 cells)
  EXPECT_GT(r.coarse_ms, 0.0);
  EXPECT_GT(r.fine_ms, 0.0);
  EXPECT_GT(r.per_render_coarse_only_ms, 0.0);
  EXPECT_EQ(r.num_threads, at::get_num_threads());
}

}  // namespace
}  // namespace camreloc
