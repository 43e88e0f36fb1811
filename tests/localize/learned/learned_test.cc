// Learned matcher: network shapes, Eq. 2-4 on toy matrices, fine soft-argmax, losses, weights
// file, geometric ground truth, pair shards, a few training steps, the Matcher wrapper.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <random>

#include "localize/learned/learned_ground_truth.h"
#include "localize/learned/learned_matcher.h"
#include "localize/learned/learned_model.h"
#include "localize/learned/pair_generator.h"
#include "localize/learned/pair_shard.h"
#include "localize/localizer.h"
#include "localize/matcher.h"
#include "map/io/frames_io.h"
#include "map/io/scan_io.h"
#include "map/render/renderer.h"
#include "map/synthetic/synthetic_dataset.h"
#include "test_support.h"

namespace camreloc {
namespace {

std::string TempPath(const std::string& name) { return test::TempPath("learned", name); }

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

void WriteAll(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// Splits a weights file into its JSON header and blob, and joins them back.
nlohmann::json WeightsHeader(const std::string& bytes, std::string* blob) {
  uint64_t n = 0;
  std::memcpy(&n, bytes.data() + 8, 8);
  *blob = bytes.substr(16 + n);
  return nlohmann::json::parse(bytes.substr(16, n));
}
std::string WeightsBytes(const nlohmann::json& header, const std::string& blob) {
  const std::string text = header.dump();
  const uint64_t n = text.size();
  return std::string("CRLWGT01") + std::string(reinterpret_cast<const char*>(&n), 8) + text + blob;
}

// The 2 x 2 toy of the tests below: sim = [[0, ln 2], [0, 0]], S_rep = [0.5, 1].
torch::Tensor ToySimilarity() {
  return torch::tensor({0.0, std::log(2.0), 0.0, 0.0}, torch::kFloat32).view({1, 2, 2});
}
torch::Tensor ToyRepeatability() { return torch::tensor({0.5, 1.0}, torch::kFloat32).view({1, 2}); }

TEST(LearnedModel, ForwardShapes) {
  torch::manual_seed(3);
  LearnedModel model(LearnedModelConfig::Tiny());
  const torch::Tensor lidar = torch::rand({1, 1, 32, 64}), camera = torch::rand({1, 1, 32, 64});
  const CoarseOutput out = model->ForwardCoarse(lidar, camera);
  EXPECT_EQ(out.grid_h, 4);
  EXPECT_EQ(out.grid_w, 8);
  EXPECT_EQ(out.confidence.sizes(), (std::vector<int64_t>{1, 32, 32}));
  EXPECT_EQ(out.repeatability.sizes(), (std::vector<int64_t>{1, 32}));
  EXPECT_EQ(out.feat_f0.sizes(), (std::vector<int64_t>{1, 8, 16, 32}));
  EXPECT_TRUE((out.repeatability > 0).all().item<bool>() &&
              (out.repeatability < 1).all().item<bool>());
  // S <= S_rep row-wise (P_c <= 1).
  EXPECT_TRUE((out.confidence <= out.repeatability.unsqueeze(2) + 1e-6).all().item<bool>());
  const torch::Tensor b = torch::zeros({3}, torch::kInt64), i = torch::tensor({0, 9, 31}),
                      j = torch::tensor({1, 9, 30});
  const FineOutput fine = model->ForwardFine(out, b, i, j);
  EXPECT_EQ(fine.offset.sizes(), (std::vector<int64_t>{3, 2}));
  EXPECT_TRUE((fine.offset.abs() <= 1.0).all().item<bool>());
  EXPECT_THROW(model->ForwardCoarse(torch::rand({1, 1, 30, 64}), torch::rand({1, 1, 30, 64})),
               std::invalid_argument);
}

TEST(LearnedModel, CoarseOnlyEncodingGivesTheSameCoarseOutput) {
  for (const LearnedModelConfig& config :
       {LearnedModelConfig::Tiny(), LearnedModelConfig::AlikeT()}) {
    SCOPED_TRACE(config.backbone);
    torch::manual_seed(4);
    LearnedModel model(config);
    model->eval();
    torch::NoGradGuard no_grad;
    const torch::Tensor lidar = torch::rand({1, 1, 32, 64}), camera = torch::rand({1, 1, 32, 64});
    const auto full = model->EncodeCamera(camera);
    const auto coarse_only = model->EncodeCamera(camera, /*with_fine=*/false);
    EXPECT_TRUE(full.second.defined());
    EXPECT_FALSE(coarse_only.second.defined());
    EXPECT_TRUE(torch::equal(full.first, coarse_only.first));
    const CoarseOutput a = model->ForwardCoarse(lidar, full);
    const CoarseOutput b = model->ForwardCoarse(lidar, coarse_only);
    EXPECT_TRUE(torch::equal(a.confidence, b.confidence));
    EXPECT_TRUE(a.feat_f0.defined());
    EXPECT_FALSE(b.feat_f0.defined() || b.feat_f1.defined());
    const torch::Tensor idx = torch::zeros({1}, torch::kInt64);
    EXPECT_THROW(model->ForwardFine(b, idx, idx, idx), std::invalid_argument);
    // One side without its fine map: the coarse stage still runs, without fine maps.
    const CoarseOutput c = model->ForwardCoarseFeatures(model->EncodeLidar(lidar), coarse_only);
    EXPECT_TRUE(torch::equal(a.confidence, c.confidence));
    EXPECT_FALSE(c.feat_f0.defined());
  }
}

TEST(LearnedModel, PreparedCameraGivesTheSameCoarseOutput) {
  LearnedModelConfig no_pe = LearnedModelConfig::Tiny();
  no_pe.positional_encoding = false;
  for (const LearnedModelConfig& config :
       {LearnedModelConfig::Tiny(), no_pe, LearnedModelConfig::AlikeT()}) {
    SCOPED_TRACE(config.ToJson());
    torch::manual_seed(5);
    LearnedModel model(config);
    model->eval();
    torch::NoGradGuard no_grad;
    const torch::Tensor camera = torch::rand({1, 1, 32, 64});
    for (const bool with_fine : {true, false}) {
      const auto features = model->EncodeCamera(camera, with_fine);
      const auto prepared = model->PrepareCamera(features);
      EXPECT_EQ(prepared.tokens.sizes(), (std::vector<int64_t>{1, 4 * 8, config.coarse_dim}));
      for (int render = 0; render < 2; ++render) {  // the prepared side is reused unchanged
        const torch::Tensor lidar = torch::rand({1, 1, 32, 64});
        const CoarseOutput a = model->ForwardCoarse(lidar, features);
        const CoarseOutput b = model->ForwardCoarse(lidar, prepared);
        EXPECT_TRUE(torch::equal(a.confidence, b.confidence));
        EXPECT_TRUE(torch::equal(a.feat_c0, b.feat_c0));
        EXPECT_TRUE(torch::equal(a.feat_c1, b.feat_c1));
        EXPECT_TRUE(torch::equal(a.repeatability, b.repeatability));
        EXPECT_EQ(b.feat_f0.defined(), with_fine);
      }
    }
    // Tokens of another input size are refused, as the maps are.
    const auto other = model->PrepareCamera(model->EncodeCamera(torch::rand({1, 1, 32, 32})));
    EXPECT_THROW(model->ForwardCoarse(torch::rand({1, 1, 32, 64}), other), std::invalid_argument);
    EXPECT_THROW(model->PrepareCamera({torch::Tensor(), torch::Tensor()}), std::invalid_argument);
  }
}

TEST(LearnedModel, DualSoftmaxAndRepeatabilityScaling) {
  // Row softmax [[1/3, 2/3], [1/2, 1/2]], column softmax [[1/2, 2/3], [1/2, 1/3]].
  const torch::Tensor p = DualSoftmax(ToySimilarity());
  EXPECT_NEAR(p[0][0][0].item<float>(), 1.0 / 6.0, 1e-6);
  EXPECT_NEAR(p[0][0][1].item<float>(), 4.0 / 9.0, 1e-6);
  EXPECT_NEAR(p[0][1][0].item<float>(), 1.0 / 4.0, 1e-6);
  EXPECT_NEAR(p[0][1][1].item<float>(), 1.0 / 6.0, 1e-6);
  const torch::Tensor s = ScaleByRepeatability(p, ToyRepeatability());  // Eq. 3: row 0 halved
  EXPECT_NEAR(s[0][0][0].item<float>(), 1.0 / 12.0, 1e-6);
  EXPECT_NEAR(s[0][0][1].item<float>(), 2.0 / 9.0, 1e-6);
  EXPECT_NEAR(s[0][1][0].item<float>(), 1.0 / 4.0, 1e-6);
}

TEST(LearnedModel, MutualNearestNeighboursAndThreshold) {
  const torch::Tensor s = ScaleByRepeatability(DualSoftmax(ToySimilarity()), ToyRepeatability());
  CoarseMatches m = MutualNearestNeighbours(s, 0.0);
  ASSERT_EQ(m.i.size(0), 2);  // (0, 1) and (1, 0), sorted by row
  EXPECT_EQ(m.i[0].item<int64_t>(), 0);
  EXPECT_EQ(m.j[0].item<int64_t>(), 1);
  EXPECT_EQ(m.i[1].item<int64_t>(), 1);
  EXPECT_EQ(m.j[1].item<int64_t>(), 0);
  m = MutualNearestNeighbours(s, 0.23);  // 2/9 < 0.23 <= 1/4
  ASSERT_EQ(m.i.size(0), 1);
  EXPECT_EQ(m.i[0].item<int64_t>(), 1);
  EXPECT_NEAR(m.confidence[0].item<float>(), 0.25, 1e-6);
  // A row maximum that is not its column's maximum is no match.
  const torch::Tensor t = torch::tensor({0.5, 0.1, 0.6, 0.2}, torch::kFloat32).view({1, 2, 2});
  m = MutualNearestNeighbours(t, 0.0);
  ASSERT_EQ(m.i.size(0), 1);
  EXPECT_EQ(m.i[0].item<int64_t>(), 1);
  EXPECT_EQ(m.j[0].item<int64_t>(), 0);
  // A row whose maximum is tied between two columns, each its column's maximum: one match, the
  // first of them.
  const torch::Tensor tie = torch::tensor({0.4, 0.4, 0.1, 0.1}, torch::kFloat32).view({1, 2, 2});
  m = MutualNearestNeighbours(tie, 0.0);
  ASSERT_EQ(m.i.size(0), 1);
  EXPECT_EQ(m.i[0].item<int64_t>(), 0);
  EXPECT_EQ(m.j[0].item<int64_t>(), 0);
}

TEST(LearnedModel, SelectByConfidenceKeepsAMinimumBelowTheThreshold) {
  const torch::Tensor c = torch::tensor({0.30, 0.002, 0.0, 0.05, 0.004, 0.25}, torch::kFloat32);
  const std::vector<int64_t> all{0, 1, 2, 3, 4, 5};
  // Enough reach the threshold: those alone, in index order.
  EXPECT_EQ(SelectByConfidence(c, all, 0.1, 2), (std::vector<int64_t>{0, 5}));
  EXPECT_EQ(SelectByConfidence(c, all, 0.1, 0), (std::vector<int64_t>{0, 5}));
  // Too few: the most confident ones below it make up the count.
  EXPECT_EQ(SelectByConfidence(c, all, 0.1, 4), (std::vector<int64_t>{0, 3, 4, 5}));
  // Never one of zero confidence, and only candidates.
  EXPECT_EQ(SelectByConfidence(c, all, 0.1, 10), (std::vector<int64_t>{0, 1, 3, 4, 5}));
  EXPECT_EQ(SelectByConfidence(c, {1, 2, 4}, 0.1, 2), (std::vector<int64_t>{1, 4}));
  EXPECT_TRUE(SelectByConfidence(c, {}, 0.1, 3).empty());
}

TEST(LearnedModel, SoftArgmaxRecoversSubPixelPeak) {
  // Two equal peaks at x = -1 and x = 1 (row y = 0.5): mean 0, variance 1 in x, 0 in y.
  torch::Tensor logits = torch::full({1, 5, 5}, -1e4);
  logits[0][3][0] = 0.0;
  logits[0][3][4] = 0.0;
  FineOutput f = SoftArgmaxWithVariance(logits);
  EXPECT_NEAR(f.offset[0][0].item<float>(), 0.0, 1e-5);
  EXPECT_NEAR(f.offset[0][1].item<float>(), 0.5, 1e-5);
  EXPECT_NEAR(f.variance[0].item<float>(), 1.0, 1e-5);
  // A peak between grid points: weights 1:3 on x = 0 and x = 0.5 give x = 0.375.
  logits = torch::full({1, 5, 5}, -1e4);
  logits[0][2][2] = 0.0;
  logits[0][2][3] = std::log(3.0);
  f = SoftArgmaxWithVariance(logits);
  EXPECT_NEAR(f.offset[0][0].item<float>(), 0.375, 1e-5);
  EXPECT_NEAR(f.offset[0][1].item<float>(), 0.0, 1e-5);
  EXPECT_NEAR(f.variance[0].item<float>(), 3.0 / 16.0 * 0.25, 1e-5);  // p (1 - p) d^2
}

TEST(LearnedModel, LossesOnHandMadeInputs) {
  const torch::Tensor s = ScaleByRepeatability(DualSoftmax(ToySimilarity()), ToyRepeatability());
  const torch::Tensor b = torch::zeros({2}, torch::kInt64);
  const double lc = CoarseLoss(s, b, torch::tensor({0, 1}), torch::tensor({1, 0})).item<double>();
  EXPECT_NEAR(lc, -(std::log(2.0 / 9.0) + std::log(0.25)) / 2.0, 1e-5);
  const double lr =
      RepeatabilityLoss(torch::tensor({0.5f, 0.8f}), torch::tensor({1.0f, 0.0f})).item<double>();
  EXPECT_NEAR(lr, -(std::log(0.5) + std::log(0.2)) / 2.0, 1e-5);
  FineOutput fine;
  fine.offset = torch::tensor({0.0f, 0.0f, 0.5f, 0.0f, 0.0f, 0.0f}).view({3, 2});
  fine.variance = torch::tensor({1.0f, 0.5f, 0.1f});
  const torch::Tensor gt =
      torch::tensor({0.3f, 0.4f, 0.5f, 0.0f, 2.0f, 0.0f}).view({3, 2});  // row 2 outside
  // weights 1 and 2, errors 0.5 and 0: (1 * 0.5 + 2 * 0) / 3.
  EXPECT_NEAR(FineLoss(fine, gt).item<double>(), 0.5 / 3.0, 1e-6);
  EXPECT_EQ(CoarseLoss(s, torch::zeros({0}, torch::kInt64), torch::zeros({0}, torch::kInt64),
                       torch::zeros({0}, torch::kInt64))
                .item<double>(),
            0.0);
}

TEST(LearnedModel, ConfigJsonRoundTripAndErrors) {
  const LearnedModelConfig paper = LearnedModelConfig::Paper();
  EXPECT_TRUE(LearnedModelConfig::FromJson(paper.ToJson(), "x") == paper);
  EXPECT_THROW(LearnedModelConfig::FromJson("{\"bogus\": 1}", "x"), std::invalid_argument);
  EXPECT_THROW(LearnedModelConfig::FromJson("{\"num_heads\": 7}", "x"), std::invalid_argument);
}

TEST(LearnedWeights, SaveLoadRoundTripIsBitExact) {
  torch::manual_seed(5);
  LearnedModel model(LearnedModelConfig::Tiny());
  const std::string path = TempPath("roundtrip.weights");
  SaveLearnedWeights(path, model, "{\"steps\": 12}");
  std::string meta;
  LearnedModel loaded = LoadLearnedModel(path, &meta);
  EXPECT_EQ(nlohmann::json::parse(meta).at("steps").get<int>(), 12);
  const auto a = model->named_parameters(), b = loaded->named_parameters();
  ASSERT_EQ(a.size(), b.size());
  for (const auto& item : a) {
    const torch::Tensor& other = b[item.key()];
    ASSERT_TRUE(item.value().sizes() == other.sizes()) << item.key();
    EXPECT_EQ(std::memcmp(item.value().data_ptr(), other.data_ptr(), item.value().numel() * 4), 0)
        << item.key();
  }
  torch::NoGradGuard no_grad;
  const torch::Tensor x = torch::rand({1, 1, 32, 32});
  EXPECT_TRUE(
      torch::equal(model->ForwardCoarse(x, x).confidence, loaded->ForwardCoarse(x, x).confidence));
  LearnedModel other(LearnedModelConfig::Cpu());
  test::ExpectError([&] { LoadLearnedWeights(path, other); }, {path, "config"});
  std::filesystem::remove(path);
}

TEST(LearnedWeights, LoaderRejectsBadFiles) {
  torch::manual_seed(5);
  LearnedModel model(LearnedModelConfig::Tiny());
  const std::string path = TempPath("bad.weights");
  SaveLearnedWeights(path, model);
  const std::string good = ReadAll(path);
  std::string blob;
  const nlohmann::json header = WeightsHeader(good, &blob);
  const std::string first = header["tensors"][0]["name"].get<std::string>();

  nlohmann::json wrong_shape = header;
  wrong_shape["tensors"][0]["shape"] = {1, 2};
  WriteAll(path, WeightsBytes(wrong_shape, blob));
  test::ExpectError([&] { LoadLearnedModel(path); }, {path, first, "shape"});

  nlohmann::json missing = header;
  missing["tensors"].erase(missing["tensors"].begin());
  WriteAll(path, WeightsBytes(missing, blob));
  test::ExpectError([&] { LoadLearnedModel(path); }, {path, "missing tensor", first});

  WriteAll(path, good.substr(0, good.size() - 10));
  test::ExpectError([&] { LoadLearnedModel(path); }, {path, "truncated"});
  WriteAll(path, good.substr(0, 40));
  test::ExpectError([&] { LoadLearnedModel(path); }, {path, "truncated"});

  WriteAll(path, "XXXXXXXX" + good.substr(8));
  test::ExpectError([&] { LoadLearnedModel(path); }, {path, "magic"});
  test::ExpectError([&] { LoadLearnedModel(path + ".absent"); }, {path + ".absent"});
  std::filesystem::remove(path);
}

// A wall of points at z = 10 m (map = frame of the true camera) with a small occluder at z = 4 m.
std::shared_ptr<PointCloud> WallWithOccluder() {
  auto cloud = std::make_shared<PointCloud>();
  for (double x = -12.0; x <= 12.0; x += 0.05) {
    for (double y = -6.0; y <= 6.0; y += 0.05) cloud->Add(Eigen::Vector3f(x, y, 10.0), 0.5f);
  }
  for (double x = 0.0; x <= 0.6; x += 0.02) {
    for (double y = -0.3; y <= 0.3; y += 0.02) cloud->Add(Eigen::Vector3f(x, y, 4.0), 0.9f);
  }
  return cloud;
}

TEST(LearnedGroundTruth, CorrespondencesFollowTheGeometry) {
  const Camera camera = Camera::Pinhole(160, 80, 80.0, 80.0, 80.0, 40.0);
  const auto cloud = WallWithOccluder();
  RenderOptions render;
  render.surface_spacing_m = 0.05;
  const Eigen::Isometry3d true_pose = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d prior = Eigen::Isometry3d::Identity();
  prior.translation() = Eigen::Vector3d(-1.0, 0.0, 0.0);  // prior camera centre at x = +1 m
  const RenderedView prior_view = Render(render, camera, prior, {cloud});
  const RenderedView true_view = Render(render, camera, true_pose, {cloud});
  const CoarseGroundTruth gt =
      ComputeCoarseGroundTruth(CoarseGroundTruthOptions(), prior_view, true_view);
  ASSERT_EQ(gt.grid_w, 20);
  ASSERT_EQ(gt.grid_h, 10);
  // Occluder in the true image: x in [0, 0.6] m at 4 m -> u in [80, 92], v in [34, 46].
  int wall_cells = 0, occluded = 0;
  for (int cy = 0; cy < gt.grid_h; ++cy) {
    for (int cx = 0; cx < gt.grid_w; ++cx) {
      const int k = cy * gt.grid_w + cx;
      if (!std::isfinite(gt.query_px[k].x()) || gt.anchor_depth_m[k] < 9.0f)
        continue;  // wall cells only
      ++wall_cells;
      // Wall at 10 m, camera 1 m to the left of the prior: u_true = u_prior + 80 * 1 / 10 = u + 8.
      EXPECT_NEAR(gt.query_px[k].x(), 8.0 * cx + 8.0, 1.0) << cx << "," << cy;
      EXPECT_NEAR(gt.query_px[k].y(), 8.0 * cy, 1.0);
      const bool behind_occluder = gt.query_px[k].x() > 81.0f && gt.query_px[k].x() < 91.0f &&
                                   gt.query_px[k].y() > 35.0f && gt.query_px[k].y() < 45.0f;
      const bool outside = gt.query_px[k].x() > camera.width - 0.5f;
      if (behind_occluder) {
        ++occluded;
        EXPECT_EQ(gt.repeatable[k], 0) << "occluded cell " << cx << "," << cy;
      } else if (!outside) {
        EXPECT_EQ(gt.repeatable[k], 1) << cx << "," << cy;
      } else {
        EXPECT_EQ(gt.repeatable[k], 0) << "out of view " << cx << "," << cy;
      }
    }
  }
  EXPECT_GT(wall_cells, 150);
  EXPECT_GE(occluded, 1);
  EXPECT_EQ(QueryCellOf(15.9f, 3.9f, 8, 20, 10), 2);
  EXPECT_EQ(QueryCellOf(-5.0f, 0.0f, 8, 20, 10), -1);
  EXPECT_EQ(QueryCellOf(std::nanf(""), 0.0f, 8, 20, 10), -1);
}

TrainingPair RandomPair(int seed) {
  std::mt19937 rng(seed);
  TrainingPair p;
  p.id = "pair" + std::to_string(seed);
  p.source = seed % 2 ? "real" : "synthetic";
  p.width = 40;
  p.height = 24;
  p.prior_rotation_deg = 3.5;
  p.prior_translation_m = 0.7;
  for (int k = 0; k < p.width * p.height; ++k) {
    p.lidar_intensity.push_back(rng() % 256);
    p.camera_gray.push_back(rng() % 256);
  }
  for (std::size_t k = 0; k < p.num_cells(); ++k) {
    p.query_px.push_back(k % 3 ? static_cast<float>(rng() % 1000) / 7.0f
                               : std::numeric_limits<float>::quiet_NaN());
    p.query_px.push_back(static_cast<float>(rng() % 1000) / 9.0f);
    p.anchor_depth_m.push_back(static_cast<float>(rng() % 100) / 3.0f);
    p.repeatable.push_back(rng() % 2);
  }
  return p;
}

TEST(PairShard, WriteReadRoundTripAndErrors) {
  const std::string dir = TempPath("shards");
  std::filesystem::create_directories(dir);
  const std::string path = dir + "/a.shard";
  const std::vector<TrainingPair> pairs = {RandomPair(1), RandomPair(2)};
  WritePairShard(path, pairs);
  const std::vector<TrainingPair> back = ReadPairShard(path);
  ASSERT_EQ(back.size(), 2u);
  for (int k = 0; k < 2; ++k) {
    EXPECT_EQ(back[k].id, pairs[k].id);
    EXPECT_EQ(back[k].source, pairs[k].source);
    EXPECT_EQ(back[k].width, 40);
    EXPECT_EQ(back[k].prior_rotation_deg, 3.5);
    EXPECT_EQ(back[k].lidar_intensity, pairs[k].lidar_intensity);
    EXPECT_EQ(back[k].camera_gray, pairs[k].camera_gray);
    EXPECT_EQ(back[k].repeatable, pairs[k].repeatable);
    ASSERT_EQ(back[k].query_px.size(), pairs[k].query_px.size());
    EXPECT_EQ(std::memcmp(back[k].query_px.data(), pairs[k].query_px.data(),
                          4 * pairs[k].query_px.size()),
              0);
    EXPECT_EQ(back[k].anchor_depth_m, pairs[k].anchor_depth_m);
  }
  EXPECT_EQ(ListPairShards(dir), std::vector<std::string>{path});
  const std::string bytes = ReadAll(path);
  WriteAll(path, bytes.substr(0, bytes.size() - 5));
  test::ExpectError([&] { ReadPairShard(path); }, {path, "record 1", "truncated"});
  TrainingPair bad = RandomPair(3);
  bad.repeatable.pop_back();
  EXPECT_THROW(WritePairShard(path, {bad}), std::invalid_argument);
  std::filesystem::remove_all(dir);
}

// As the localizer: a camera three times KITTI's focal length gives pairs at the reference's
// pixels per degree (a third of the scale), and a sensor read 20 times darker than KITTI reaches
// the pair with KITTI-like intensities.
TEST(PairGenerator, PairsKeepTheReferenceResolutionAndIntensities) {
  PairSource source;
  source.id = "dark wall";
  const auto dark = WallWithOccluder();
  for (float& i : dark->intensity) i *= 0.05f;  // 0.025 and 0.045
  source.cloud = dark;
  source.camera = Camera::Pinhole(960, 480, 2160.0, 2160.0, 480.0, 240.0);
  source.gray = cv::Mat(480, 960, CV_8U, cv::Scalar(90));
  PairGeneratorOptions options;
  options.render.surface_spacing_m = 0.02;
  options.beams16_probability = options.beams32_probability = 0.0;
  std::mt19937_64 rng(9);
  const TrainingPair pair = MakeTrainingPair(options, source, &rng);
  EXPECT_EQ(pair.width, 160);  // 960 * 0.5 / 3
  EXPECT_EQ(pair.height, 80);
  std::vector<int> measured;
  for (const std::uint8_t v : pair.lidar_intensity)
    if (v > 0) measured.push_back(v);
  ASSERT_GT(measured.size(), 1000u);
  std::nth_element(measured.begin(), measured.begin() + measured.size() / 2, measured.end());
  EXPECT_GT(measured[measured.size() / 2], 40);  // raw: 6 or 11 of 255
  options.intensity_normalization.enabled = false;
  rng.seed(9);
  const TrainingPair raw = MakeTrainingPair(options, source, &rng);
  EXPECT_LE(*std::max_element(raw.lidar_intensity.begin(), raw.lidar_intensity.end()), 12);
}

TEST(PairGenerator, PairsCarryConsistentGroundTruthAndShardsReadBack) {
  PairSource source;
  source.id = "wall";
  source.cloud = WallWithOccluder();  // in the camera frame: cam_from_lidar = identity
  source.camera.width = 320;
  source.camera.height = 160;
  source.camera.fx = source.camera.fy = 160.0;
  source.camera.cx = 160.0;
  source.camera.cy = 80.0;
  source.gray = cv::Mat(160, 320, CV_8U, cv::Scalar(90));
  PairGeneratorOptions options;
  options.render.surface_spacing_m = 0.05;
  options.beams16_probability = options.beams32_probability = 0.0;
  options.reference_focal_px = 0.0;  // the nominal scale (a toy camera, 160 px focal length)
  std::mt19937_64 rng(9);
  const TrainingPair pair = MakeTrainingPair(options, source, &rng);
  EXPECT_EQ(pair.width, 160);
  EXPECT_EQ(pair.height, 80);
  EXPECT_GE(pair.prior_rotation_deg, options.min_yaw_deg - 1e-9);
  EXPECT_LE(pair.prior_rotation_deg, 12.0);
  int repeatable = 0;
  for (std::size_t k = 0; k < pair.num_cells(); ++k) {
    if (!pair.repeatable[k]) continue;
    ++repeatable;
    EXPECT_TRUE(std::isfinite(pair.query_px[2 * k]));
    EXPECT_GE(pair.query_px[2 * k], -0.5f);
    EXPECT_LT(pair.query_px[2 * k], 159.5f);
  }
  EXPECT_GT(repeatable, 20);
  const std::string dir = TempPath("generated");
  std::filesystem::remove_all(dir);
  const PairShardSummary summary = WritePairShards(options, {source}, dir, 3, 1, 2);
  EXPECT_EQ(summary.num_shards, 2);
  EXPECT_EQ(ReadPairShard(summary.files[0]).size(), 2u);
  EXPECT_EQ(ReadPairShard(summary.files[1]).size(), 1u);
  std::filesystem::remove_all(dir);
}

TEST(PairGenerator, MapModeSourcesUseTheNeighboursScansInTheFramesLidarFrame) {
  // Three posed frames 2 m apart along x, each scan one point 10 m ahead of its LiDAR.
  const std::string dir = test::TempDir("learned", "map_mode", /*fresh=*/true);
  std::vector<Frame> frames;
  for (int k = 0; k < 3; ++k) {
    PointCloud scan;
    scan.points.push_back(Eigen::Vector3f(10.0f, 0.0f, static_cast<float>(k)));
    scan.intensity.push_back(0.5f);
    Frame f;
    f.id = "seq/00000" + std::to_string(k);
    f.scan_path = dir + "/" + std::to_string(k) + ".pcd";
    WritePcdBinary(f.scan_path, scan);
    f.image_path = dir + "/" + std::to_string(k) + ".png";
    cv::imwrite(f.image_path, cv::Mat(40, 60, CV_8U, cv::Scalar(k)));
    f.camera = Camera::Pinhole(60, 40, 50.0, 50.0, 30.0, 20.0);
    Eigen::Isometry3d map_from_lidar = Eigen::Isometry3d::Identity();
    map_from_lidar.translation() = Eigen::Vector3d(2.0 * k, 0.0, 0.0);
    f.map_from_lidar = map_from_lidar;
    frames.push_back(f);
  }
  const std::vector<PairSource> sources = MapModePairSourcesFromFrames(frames, 1);
  ASSERT_EQ(sources.size(), 3u);
  EXPECT_EQ(sources[0].id, "seq/000000@map");
  // Frame 0's map: frame 1's point (12 m ahead of frame 0's LiDAR), never its own.
  ASSERT_EQ(sources[0].cloud->size(), 1u);
  EXPECT_NEAR(sources[0].cloud->points[0].x(), 12.0f, 1e-5);
  EXPECT_NEAR(sources[0].cloud->points[0].z(), 1.0f, 1e-5);
  // Frame 1's map: frames 0 and 2 (8 m and 12 m ahead); its image is its own.
  ASSERT_EQ(sources[1].cloud->size(), 2u);
  EXPECT_NEAR(sources[1].cloud->points[0].x(), 8.0f, 1e-5);
  EXPECT_NEAR(sources[1].cloud->points[1].x(), 12.0f, 1e-5);
  EXPECT_EQ(sources[1].gray.at<uint8_t>(0, 0), 1);
  frames[2].map_from_lidar.reset();
  test::ExpectError([&] { MapModePairSourcesFromFrames(frames, 1); }, {"seq/000002"});
  EXPECT_THROW(MapModePairSourcesFromFrames(frames, 0), std::invalid_argument);
}

// A textured image, and a sparse "LiDAR" copy of it shifted by (dx, dy) cells, with exact GT.
struct ToyPair {
  torch::Tensor lidar, camera, gt_i, gt_j, gt_offset, rep;
};
ToyPair MakeToyPair(int h, int w, int dx, int dy) {
  torch::manual_seed(11);
  ToyPair t;
  t.camera = torch::nn::functional::avg_pool2d(
      torch::rand({1, 1, h + 2, w + 2}), torch::nn::functional::AvgPool2dFuncOptions(3).stride(1));
  t.lidar = torch::roll(t.camera, {-8 * dy, -8 * dx}, {2, 3}) * (torch::rand({1, 1, h, w}) > 0.5);
  const int gw = w / 8, gh = h / 8;
  std::vector<int64_t> gi, gj;
  std::vector<float> rep(gw * gh, 0.0f);
  for (int y = 0; y < gh; ++y) {
    for (int x = 0; x < gw; ++x) {
      if (x + dx >= gw || y + dy >= gh) continue;
      gi.push_back(y * gw + x);
      gj.push_back((y + dy) * gw + x + dx);
      rep[y * gw + x] = 1.0f;
    }
  }
  t.gt_i = torch::tensor(gi);
  t.gt_j = torch::tensor(gj);
  t.gt_offset = torch::zeros({static_cast<int64_t>(gi.size()), 2});
  t.rep = torch::tensor(rep).view({1, -1});
  return t;
}

TEST(LearnedTraining, FewStepsLowerTheLoss) {
  torch::manual_seed(2);
  LearnedModel model(LearnedModelConfig::Tiny());
  torch::optim::Adam adam(model->parameters(), torch::optim::AdamOptions(3e-3));
  const ToyPair t = MakeToyPair(32, 64, 1, 1);
  auto loss_of = [&] {
    const CoarseOutput out = model->ForwardCoarse(t.lidar, t.camera);
    const torch::Tensor b = torch::zeros_like(t.gt_i);
    return CoarseLoss(out.confidence, b, t.gt_i, t.gt_j) +
           RepeatabilityLoss(out.repeatability, t.rep) +
           FineLoss(model->ForwardFine(out, b, t.gt_i, t.gt_j), t.gt_offset);
  };
  const double initial = loss_of().item<double>();
  for (int step = 0; step < 30; ++step) {
    adam.zero_grad();
    torch::Tensor l = loss_of();
    l.backward();
    adam.step();
  }
  const double final_loss = loss_of().item<double>();
  EXPECT_LT(final_loss, 0.8 * initial) << initial << " -> " << final_loss;
}

// A 128 x 64 view of random intensity and a random gray query of the same size.
std::pair<RenderedView, cv::Mat> RandomViewAndQuery() {
  RenderedView view;
  view.camera.width = 128;
  view.camera.height = 64;
  view.intensity = cv::Mat(64, 128, CV_32F);
  cv::randu(view.intensity, 0.0f, 1.0f);
  cv::Mat query(64, 128, CV_8U);
  cv::randu(query, 0, 255);
  return {view, query};
}

TEST(LearnedMatcher, LoadsWeightsAndReturnsMatchesInsideTheImages) {
  torch::manual_seed(4);
  LearnedModel model(LearnedModelConfig::Tiny());
  const std::string path = TempPath("matcher.weights");
  SaveLearnedWeights(path, model);
  LearnedMatcherOptions options;
  options.model_path = path;
  options.input_width = 64;
  options.coarse_threshold = 0.0;
  const auto matcher = CreateLearnedMatcher(options);
  EXPECT_EQ(matcher->name(), "learned");
  const auto [view, query] = RandomViewAndQuery();
  MatchRequest request;
  request.search_radius_px = 1e9;
  const std::vector<Match> matches = matcher->FindMatches(view, query, request);
  EXPECT_GT(matches.size(), 0u);
  for (const Match& m : matches) {
    EXPECT_GE(m.render_px.x(), 0.0);
    EXPECT_LT(m.render_px.x(), 128.0);
    EXPECT_GE(m.query_px.x(), -8.0);
    EXPECT_LT(m.query_px.y(), 72.0);
    EXPECT_GE(m.confidence, 0.0);
    EXPECT_LE(m.confidence, 1.0);
  }
  options.model_path = path + ".absent";
  test::ExpectError([&] { CreateLearnedMatcher(options); }, {options.model_path});
  std::filesystem::remove(path);
}

// A verdict calibrated for the weights travels in their metadata: attached to a weights file, it
// comes back as the matcher's calibrated verdict, field for field, the fit record kept.
TEST(LearnedMatcher, VerdictCalibrationRoundTripsThroughTheWeightsFile) {
  torch::manual_seed(6);
  LearnedModel model(LearnedModelConfig::Tiny());
  const std::string plain = TempPath("verdict_plain.weights");
  const std::string calibrated = TempPath("verdict_calibrated.weights");
  SaveLearnedWeights(plain, model, R"({"steps": 3})");
  VerdictOptions verdict;
  verdict.min_inliers = 17;
  verdict.min_inlier_ratio = 0.25;
  verdict.min_spread = 0.125;
  verdict.max_sigma_rotation_deg = 0.5;
  verdict.max_sigma_translation_m = std::numeric_limits<double>::infinity();  // an open gate
  verdict.max_step_deg = 0.75;
  verdict.max_step_m = 0.3;
  verdict.verify_tolerance_deg = 0.4;
  verdict.verify_tolerance_m = 0.15;
  nlohmann::json file = nlohmann::json::parse(VerdictToJson(verdict));
  file["fit"] = {{"n", 60}};
  AttachVerdict(plain, file.dump(), "fit.json", calibrated);
  RegisterLearnedMatcher();
  MatcherOptions options;
  options.type = "learned";
  options.Of<LearnedMatcherOptions>().model_path = plain;
  EXPECT_FALSE(CreateMatcher(options)->CalibratedVerdict().has_value());
  options.Of<LearnedMatcherOptions>().model_path = calibrated;
  const std::optional<VerdictOptions> back = CreateMatcher(options)->CalibratedVerdict();
  ASSERT_TRUE(back.has_value());
  EXPECT_EQ(VerdictToJson(*back), VerdictToJson(verdict));
  EXPECT_TRUE(std::isinf(back->max_sigma_translation_m));
  EXPECT_NE(back->source.find(calibrated), std::string::npos) << back->source;
  std::string metadata;
  LoadLearnedModel(calibrated, &metadata);
  const nlohmann::json meta = nlohmann::json::parse(metadata);
  EXPECT_EQ(meta["steps"], 3);
  EXPECT_EQ(meta["verdict"]["fit"]["n"], 60);
  // A verdict for the estimates the dense matcher finishes: kept apart, and it makes the weights
  // recommend dense as the finishing matcher (LocalizerOptions::finish_matcher "auto").
  const std::string cascade = TempPath("verdict_cascade.weights");
  VerdictOptions finished = verdict;
  finished.min_inliers = 41;
  AttachVerdict(calibrated, VerdictToJson(finished), "fit_dense.json", cascade, "dense");
  options.Of<LearnedMatcherOptions>().model_path = cascade;
  const auto matcher = CreateMatcher(options);
  EXPECT_EQ(matcher->RecommendedFinish(), "dense");
  ASSERT_TRUE(matcher->CalibratedVerdict("dense").has_value());
  EXPECT_EQ(matcher->CalibratedVerdict("dense")->min_inliers, 41);
  EXPECT_EQ(matcher->CalibratedVerdict()->min_inliers, 17);
  EXPECT_FALSE(matcher->CalibratedVerdict("sift").has_value());
  LocalizerOptions localizer;
  localizer.matcher = options;
  EXPECT_EQ(Localizer(localizer).finish_matcher(), "dense");
  // A second dense verdict for queries with known prior tilt and height: used for those only.
  const std::string with_prior = TempPath("verdict_with_prior.weights");
  VerdictOptions prior_verdict = verdict;
  prior_verdict.min_inliers = 23;
  AttachVerdict(cascade, VerdictToJson(prior_verdict), "fit_prior.json", with_prior, "dense+prior");
  localizer.matcher.Of<LearnedMatcherOptions>().model_path = with_prior;
  EXPECT_EQ(Localizer(localizer).finish_matcher(), "dense");
  EXPECT_EQ(Localizer(localizer).finish_verdict().min_inliers, 41);
  localizer.prior_tilt_sigma_deg = 0.1;
  EXPECT_EQ(Localizer(localizer).finish_verdict().min_inliers, 23);
  EXPECT_NE(Localizer(localizer).finish_verdict().source.find("dense+prior"), std::string::npos);
  localizer.prior_tilt_sigma_deg = 5.0;  // a loose tilt (cmrnet's priors): the plain verdict
  localizer.prior_height_sigma_m = 0.5;
  EXPECT_EQ(Localizer(localizer).finish_verdict().min_inliers, 41);
  localizer.prior_tilt_sigma_deg = 0.1;
  localizer.matcher.Of<LearnedMatcherOptions>().model_path = cascade;  // no "+prior" verdict
  EXPECT_EQ(Localizer(localizer).finish_verdict().min_inliers, 41);
  localizer.prior_tilt_sigma_deg = 0.0;
  localizer.prior_height_sigma_m = 0.0;
  const std::string bad_key = TempPath("verdict_bad_key.weights");
  for (const std::string key : {"dense+imu", "dense+map+prior", "dense+map+sparse", "+prior"}) {
    test::ExpectError(
        [&] { AttachVerdict(cascade, VerdictToJson(prior_verdict), "fit_x.json", bad_key, key); },
        {"fit_x.json", key});
    EXPECT_FALSE(std::filesystem::exists(bad_key)) << key;
  }
  // A third one for queries in maps from other scans (map mode) with known tilt: used for those
  // only; without tilt (no "dense+map" attached) they get the plain one.
  // `base` with `verdict` at min_inliers attached for `key`, written to a temporary file.
  const auto attached = [&](const std::string& base, int min_inliers, const std::string& key) {
    VerdictOptions v = verdict;
    v.min_inliers = min_inliers;
    const std::string out = TempPath("verdict_" + key + ".weights");
    AttachVerdict(base, VerdictToJson(v), "fit_" + key + ".json", out, key);
    return out;
  };
  const std::string with_map = attached(with_prior, 29, "dense+prior+map");
  localizer.matcher.Of<LearnedMatcherOptions>().model_path = with_map;
  localizer.prior_tilt_sigma_deg = 0.1;
  EXPECT_EQ(Localizer(localizer).finish_verdict().min_inliers, 23);
  EXPECT_EQ(Localizer(localizer).finish_verdict(/*from_other_scans=*/true).min_inliers, 29);
  EXPECT_NE(Localizer(localizer).finish_verdict(true).source.find("dense+prior+map"),
            std::string::npos);
  localizer.prior_tilt_sigma_deg = 0.0;
  EXPECT_EQ(Localizer(localizer).finish_verdict(true).min_inliers, 41);
  // A fourth for a sparse LiDAR's own scan with known tilt: used for sparse scans only (not in
  // maps from other scans, not without tilt when no "dense+sparse" is attached).
  const std::string with_sparse = attached(with_map, 17, "dense+prior+sparse");
  localizer.matcher.Of<LearnedMatcherOptions>().model_path = with_sparse;
  localizer.prior_tilt_sigma_deg = 0.1;
  {
    const Localizer l(localizer);
    EXPECT_EQ(l.finish_verdict(/*from_other_scans=*/false, /*sparse=*/true).min_inliers, 17);
    EXPECT_NE(l.finish_verdict(false, true).source.find("dense+prior+sparse"), std::string::npos);
    EXPECT_EQ(l.finish_verdict(false, false).min_inliers, 23);
    EXPECT_EQ(l.finish_verdict(true, false).min_inliers, 29);
    MapSource scan;
    scan.ring_spacing_deg = 0.8;  // every second ring of an HDL-64E
    EXPECT_TRUE(l.IsSparse(scan));
    scan.ring_spacing_deg = 0.4;
    EXPECT_FALSE(l.IsSparse(scan));
    scan.ring_spacing_deg = std::numeric_limits<double>::quiet_NaN();  // unknown: not sparse
    EXPECT_FALSE(l.IsSparse(scan));
    scan.ring_spacing_deg = 0.8;
    scan.from_other_scans = true;  // a map's spacing is not the sensor's
    EXPECT_FALSE(l.IsSparse(scan));
  }
  localizer.sparse_ring_spacing_deg = 0.0;  // no scan is sparse
  {
    MapSource scan;
    scan.ring_spacing_deg = 2.0;
    EXPECT_FALSE(Localizer(localizer).IsSparse(scan));
  }
  localizer.sparse_ring_spacing_deg = -1.0;
  test::ExpectError([&] { Localizer{localizer}; }, {"sparse_ring_spacing_deg"});
  localizer.sparse_ring_spacing_deg = LocalizerOptions{}.sparse_ring_spacing_deg;
  localizer.prior_tilt_sigma_deg = 0.0;
  EXPECT_EQ(Localizer(localizer).finish_verdict(false, true).min_inliers, 41);
  localizer.matcher.Of<LearnedMatcherOptions>().model_path = with_map;
  std::filesystem::remove(with_sparse);
  localizer.finish_verdict = VerdictOptions{};  // an explicit verdict judges both kinds of map
  localizer.finish_verdict->min_inliers = 11;
  localizer.prior_tilt_sigma_deg = 0.1;
  EXPECT_EQ(Localizer(localizer).finish_verdict(true).min_inliers, 11);
  localizer.finish_verdict.reset();
  localizer.prior_tilt_sigma_deg = 0.0;
  localizer.matcher.Of<LearnedMatcherOptions>().model_path = cascade;
  std::filesystem::remove(with_map);
  std::filesystem::remove(with_prior);
  localizer.finish_matcher = "none";
  EXPECT_EQ(Localizer(localizer).finish_matcher(), "");
  EXPECT_EQ(CreateMatcher(MatcherOptions{})->RecommendedFinish(), "");  // dense: no finish
  std::filesystem::remove(cascade);
  // A malformed verdict is refused before anything is written.
  const std::string refused = TempPath("verdict_refused.weights");
  test::ExpectError(
      [&] { AttachVerdict(plain, R"({"min_inliers": "many"})", "bad.json", refused); },
      {"bad.json", "min_inliers"});
  EXPECT_FALSE(std::filesystem::exists(refused));
  std::filesystem::remove(plain);
  std::filesystem::remove(calibrated);
}

TEST(LearnedMatcher, JoinsTheMatcherFactoryOnceRegistered) {
  torch::manual_seed(5);
  LearnedModel model(LearnedModelConfig::Tiny());
  const std::string path = TempPath("factory.weights");
  // The weights recommend a threshold no match can reach: the matcher must use it.
  SaveLearnedWeights(path, model, R"({"inference": {"coarse_threshold": 1.0}})");
  MatcherOptions options;
  options.type = "learned";
  options.Of<LearnedMatcherOptions>().model_path = path;
  options.Of<LearnedMatcherOptions>().input_width = 64;
  RegisterLearnedMatcher();
  ASSERT_TRUE(IsMatcherTypeAvailable("learned"));
  const auto [view, query] = RandomViewAndQuery();
  MatchRequest request;
  request.search_radius_px = 1e9;
  options.Of<LearnedMatcherOptions>().min_coarse_matches = 0;  // the threshold alone
  const auto strict = CreateMatcher(options);
  EXPECT_EQ(strict->name(), "learned");
  EXPECT_TRUE(strict->FindMatches(view, query, request).empty());
  EXPECT_GT(strict->LiftRadiusPx(view, MatchRequest{}), 0.0);
  options.Of<LearnedMatcherOptions>().coarse_threshold =
      0.0;  // explicit option wins over the weights' value
  const auto loose = CreateMatcher(options);
  const std::vector<Match> direct = loose->FindMatches(view, query, request);
  ASSERT_GE(direct.size(), 3u);
  // With a minimum, the most confident matches below the unreachable threshold make up the count.
  options.Of<LearnedMatcherOptions>().coarse_threshold = -1.0;
  options.Of<LearnedMatcherOptions>().min_coarse_matches = 3;
  const std::vector<Match> topped = CreateMatcher(options)->FindMatches(view, query, request);
  ASSERT_EQ(topped.size(), 3u);
  std::vector<double> confidences;
  for (const Match& m : direct) confidences.push_back(m.confidence);
  std::sort(confidences.rbegin(), confidences.rend());
  for (const Match& m : topped) EXPECT_GE(m.confidence, confidences[2] - 1e-6);
  options.Of<LearnedMatcherOptions>().coarse_threshold = 0.0;
  // A prepared query (camera branch run once) gives the same matches.
  const std::vector<Match> prepared =
      loose->FindMatchesPrepared(view, *loose->Prepare(query), request);
  ASSERT_EQ(prepared.size(), direct.size());
  for (std::size_t k = 0; k < direct.size(); ++k)
    EXPECT_LT((prepared[k].query_px - direct[k].query_px).norm(), 1e-4);
  options.Of<LearnedMatcherOptions>().model_path.clear();
  test::ExpectError([&] { CreateMatcher(options); }, {"model_path"});
  options.type = "nonsense";
  test::ExpectError([&] { CreateMatcher(options); }, {"nonsense"});
  std::filesystem::remove(path);
}

// The shipped weights on a synthetic world none of the training scenes came from (the default
// scene's seed; training used other seeds): from a prior 4 deg / 0.4 m off, the matches must
// point at the true positions of their points far better than the prior does.
#ifdef CAMRELOC_SHIPPED_MODEL
// Fraction of matches within 8 px (one network cell at the training scale) of the truth.
constexpr double kShippedWithin8px = 0.55;  // measured 0.68 (median 4.2 px vs 41.7 px)

// ---------------------------------------------------------------- pretrained start (ALIKE)

const std::string kWeights = std::string(CAMRELOC_SHARED_DIR) + "/weights";

// Fraction of the mutual nearest neighbours between the coarse camera-branch features of a real
// image crop and of the same image cropped 16 px right and 8 px down that land on the cell the
// shift predicts (2 cells right, 1 down).
double ShiftedCropAccuracy(LearnedModel& model, const cv::Mat& gray) {
  torch::NoGradGuard no_grad;
  model->eval();
  const int w = 320, h = 128, x0 = (gray.cols - w) / 2 - 8, y0 = (gray.rows - h) / 2 - 4;
  const auto features = [&](int x, int y) {
    cv::Mat crop;
    gray(cv::Rect(x, y, w, h)).convertTo(crop, CV_32F, 1.0 / 255.0);
    torch::Tensor t = torch::from_blob(crop.data, {1, 1, h, w}, torch::kFloat32).clone();
    torch::Tensor c = model->EncodeCamera(t).first;  // [1, C, h/8, w/8]
    return torch::nn::functional::normalize(c.flatten(2).squeeze(0).t(),
                                            torch::nn::functional::NormalizeFuncOptions().dim(1));
  };
  const torch::Tensor a = features(x0, y0), b = features(x0 + 16, y0 + 8);
  const torch::Tensor sim = torch::mm(a, b.t()).unsqueeze(0);
  const CoarseMatches m = MutualNearestNeighbours(sim, -1.0);
  const int gw = w / 8;
  int right = 0;
  for (int64_t k = 0; k < m.i.size(0); ++k) {
    const int64_t i = m.i[k].item<int64_t>(), j = m.j[k].item<int64_t>();
    right += (i % gw - 2 == j % gw && i / gw - 1 == j / gw) ? 1 : 0;
  }
  return m.i.size(0) ? static_cast<double>(right) / m.i.size(0) : 0.0;
}

TEST(PretrainedStart, AlikeCheckpointsLoadIntoTheirConfigsWithTheirShapes) {
  if (!std::filesystem::exists(kWeights)) GTEST_SKIP() << kWeights << " absent";
  const std::pair<const char*, LearnedModelConfig> files[] = {
      {"alike_n.pt", LearnedModelConfig::AlikeN()}, {"alike_t.pt", LearnedModelConfig::AlikeT()}};
  for (const auto& [name, config] : files) {
    SCOPED_TRACE(name);
    torch::manual_seed(1);
    LearnedModel model(config);
    const std::string path = kWeights + "/" + name;
    // 4 blocks x 2 convolutions (each with its BatchNorm: 5 tensors), 3 projections (2 tensors),
    // 4 aggregation convolutions and the head: 52 tensors per branch.
    EXPECT_EQ(InitFromAlike(path, model), 4 * 2 * 5 + 3 * 2 + 4 + 1);
    auto params = model->named_parameters();
    // Both branches start from the same network; block1 takes one (gray) channel.
    EXPECT_TRUE(torch::equal(params["backbone0.head.weight"], params["backbone1.head.weight"]));
    EXPECT_EQ(params["backbone0.block1.conv1.weight"].size(1), 1);
    EXPECT_EQ(params["backbone0.head.weight"].size(0), config.coarse_dim + 1);
    EXPECT_EQ(params["coarse_encoder.layer0.norm2.weight"].abs().sum().item<double>(), 0.0);
    const CoarseOutput out =
        model->ForwardCoarse(torch::rand({1, 1, 64, 96}), torch::rand({1, 1, 64, 96}));
    EXPECT_EQ(out.confidence.sizes(), (std::vector<int64_t>{1, 8 * 12, 8 * 12}));
    EXPECT_EQ(out.feat_f0.sizes(), (std::vector<int64_t>{1, config.fine_dim, 32, 48}));
    EXPECT_TRUE(out.confidence.isfinite().all().item<bool>());
    // The weights file keeps the alike config and its tensors.
    const std::string saved = TempPath(std::string(name) + ".weights");
    SaveLearnedWeights(saved, model);
    LearnedModel back = LoadLearnedModel(saved);
    EXPECT_TRUE(back->config() == config);
    EXPECT_TRUE(torch::equal(back->named_parameters()["backbone1.block3.conv2.bias"],
                             params["backbone1.block3.conv2.bias"]));
    std::filesystem::remove(saved);
  }
  // Wrong model or file: errors name them.
  LearnedModel resnet(LearnedModelConfig::Tiny());
  EXPECT_THROW(InitFromAlike(kWeights + "/alike_n.pt", resnet), std::invalid_argument);
  LearnedModel small(LearnedModelConfig::AlikeT());
  test::ExpectError([&] { InitFromAlike(kWeights + "/alike_n.pt", small); },
                    {"alike_n.pt", "shape"});
  test::ExpectError([&] { InitFromAlike(kWeights + "/absent.pt", small); }, {"absent.pt"});
  const std::string junk = TempPath("junk.pt");
  test::WriteText(junk, "not a pickle");
  test::ExpectError([&] { InitFromAlike(junk, small); }, {"junk.pt"});
}

TEST(PretrainedStart, AlikeFeaturesFindAShiftedRealCropWhereRandomOnesDoNot) {
  const std::string image = std::string(CAMRELOC_SHARED_DIR) +
                            "/data/real/kitti_object_kuixu3/training/image_2/000000.png";
  if (!std::filesystem::exists(image)) GTEST_SKIP() << image << " absent";
  const cv::Mat gray = cv::imread(image, cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(gray.empty());
  torch::manual_seed(2);
  LearnedModel random(LearnedModelConfig::AlikeN());
  LearnedModel pretrained(LearnedModelConfig::AlikeN());
  InitFromAlike(kWeights + "/alike_n.pt", pretrained);
  const double random_accuracy = ShiftedCropAccuracy(random, gray);
  const double pretrained_accuracy = ShiftedCropAccuracy(pretrained, gray);
  RecordProperty("random_accuracy", std::to_string(random_accuracy));
  RecordProperty("pretrained_accuracy", std::to_string(pretrained_accuracy));
  EXPECT_GT(pretrained_accuracy, 0.5);
  EXPECT_GT(pretrained_accuracy, random_accuracy + 0.2);
}

// Match errors of `matcher` on frames 1, 4, 7, 10 of the unseen synthetic world `world` seen by
// `camera` (the world's camera with pad_rows added above and below, resized), from priors
// 4 deg / 0.4 m off: each match's distance (px) from where its point truly appears, the same for
// the prior (the render pixel), and the render pixels' rows.
struct MatchErrorStats {
  std::vector<double> errors, prior_errors, rows;
  int matches = 0;
};
MatchErrorStats MatchErrors(const Matcher& matcher, const SyntheticWorld& world,
                            const Camera& camera, int pad_rows = 0) {
  const Eigen::Isometry3d cam_from_lidar = world.cam_from_lidar();
  MatchErrorStats out;
  for (int frame : {1, 4, 7, 10}) {
    cv::Mat gray = world.Image(frame).image;
    if (gray.channels() == 3) cv::cvtColor(gray, gray, cv::COLOR_BGR2GRAY);
    if (pad_rows > 0)
      cv::copyMakeBorder(gray, gray, pad_rows, pad_rows, 0, 0, cv::BORDER_REPLICATE);
    cv::resize(gray, gray, cv::Size(camera.width, camera.height), 0, 0, cv::INTER_AREA);
    const auto cloud = std::make_shared<PointCloud>(world.Scan(frame).cloud);
    Eigen::Isometry3d lidar_from_prior = cam_from_lidar.inverse();
    const double yaw = (frame % 2 ? 4.0 : -4.0) * M_PI / 180.0;
    lidar_from_prior.linear() =
        Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) * lidar_from_prior.linear();
    lidar_from_prior.translation() += Eigen::Vector3d(0.0, frame % 2 ? 0.4 : -0.4, 0.0);
    const Eigen::Isometry3d prior = lidar_from_prior.inverse();
    RenderOptions render;
    render.fill_holes = false;
    const RenderedView view = Render(render, camera, prior, {cloud});
    MatchRequest request;
    request.search_radius_px = 1e9;
    const double lift = matcher.LiftRadiusPx(view, MatchRequest{});
    for (const Match& m : matcher.FindMatches(view, gray, request)) {
      ++out.matches;
      // The point nearest the match's render pixel, and where it appears at the prior and truly.
      Eigen::Vector3f p = Eigen::Vector3f::Zero();
      bool found = false;
      double best = lift * lift + 1e-9;
      for (int dy = -static_cast<int>(lift); dy <= static_cast<int>(lift); ++dy) {
        for (int dx = -static_cast<int>(lift); dx <= static_cast<int>(lift); ++dx) {
          Eigen::Vector3f q;
          const int u = static_cast<int>(std::lround(m.render_px.x())) + dx,
                    v = static_cast<int>(std::lround(m.render_px.y())) + dy;
          if (dx * dx + dy * dy < best && view.PointAt(u, v, false, &q, nullptr)) {
            best = dx * dx + dy * dy;
            p = q;
            found = true;
          }
        }
      }
      if (!found) continue;
      Eigen::Vector2d at_prior, at_truth;
      if (!camera.Project(prior * p.cast<double>(), &at_prior) ||
          !camera.Project(cam_from_lidar * p.cast<double>(), &at_truth))
        continue;
      const Eigen::Vector2d target = at_truth + (m.render_px - at_prior);
      out.errors.push_back((m.query_px - target).norm());
      out.prior_errors.push_back((m.render_px - target).norm());
      out.rows.push_back(m.render_px.y());
    }
  }
  return out;
}

double Median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

SyntheticWorld UnseenWorld() {
  SyntheticDatasetOptions o;
  o.seed = 7;
  o.trajectory.num_scans = 12;
  o.trajectory.turns = "L";
  return SyntheticWorld(o);
}

TEST(ShippedWeights, MatchUnseenSyntheticFramesFarBetterThanThePrior) {
  const SyntheticWorld world = UnseenWorld();
  LearnedMatcherOptions lo;
  lo.model_path = CAMRELOC_SHIPPED_MODEL;
  const auto matcher = CreateLearnedMatcher(lo);
  const Camera camera = world.options().camera.Scaled(0.5);  // the training scale
  const MatchErrorStats s = MatchErrors(*matcher, world, camera);
  ASSERT_GE(s.errors.size(), 40u) << s.matches << " matches";
  const double within =
      std::count_if(s.errors.begin(), s.errors.end(), [](double e) { return e <= 8.0; }) /
      static_cast<double>(s.errors.size());
  // The measured figures, for the weights' documentation (ctest --verbose shows them).
  RecordProperty("matches", static_cast<int>(s.errors.size()));
  RecordProperty("within_8px_percent", static_cast<int>(std::lround(100.0 * within)));
  RecordProperty("median_error_px_x10", static_cast<int>(std::lround(10.0 * Median(s.errors))));
  RecordProperty("prior_median_px_x10",
                 static_cast<int>(std::lround(10.0 * Median(s.prior_errors))));
  EXPECT_GE(within, kShippedWithin8px) << "median error " << Median(s.errors) << " px";
  EXPECT_LT(Median(s.errors), 0.25 * Median(s.prior_errors))
      << "matches " << Median(s.errors) << " px, prior " << Median(s.prior_errors) << " px";
}

// The shipped weights judge each kind of query by the verdict file committed for it: map mode
// with the tilt known by data/models/verdict_learned_dense_prior_map.json, which accepts
// estimates (refitted on carved maps), single frame by verdict_learned_dense_prior.json (a
// sparse LiDAR's scan by verdict_learned_dense_prior_sparse.json), without a known tilt by
// verdict_learned_dense.json.
TEST(ShippedWeights, JudgeEachKindOfQueryByItsCommittedVerdictFile) {
  RegisterLearnedMatcher();
  LocalizerOptions localizer;
  localizer.matcher.type = "learned";
  localizer.matcher.Of<LearnedMatcherOptions>().model_path = CAMRELOC_SHIPPED_MODEL;
  localizer.prior_tilt_sigma_deg = 0.1;
  localizer.prior_height_sigma_m = 0.025;
  const std::string models = std::string(CAMRELOC_SOURCE_DIR) + "/data/models/";
  const Localizer shipped(localizer);
  const VerdictOptions map_mode = shipped.finish_verdict(/*from_other_scans=*/true);
  EXPECT_EQ(VerdictToJson(map_mode),
            VerdictToJson(ReadVerdictFile(models + "verdict_learned_dense_prior_map.json")));
  EXPECT_LT(map_mode.min_inliers, 100);  // not the verdict that accepts nothing
  EXPECT_EQ(VerdictToJson(shipped.finish_verdict(false)),
            VerdictToJson(ReadVerdictFile(models + "verdict_learned_dense_prior.json")));
  // A sparse LiDAR's own scan (single frame): verdict_learned_dense_prior_sparse.json, which
  // asks fewer inliers than the one for dense scans.
  const VerdictOptions sparse = shipped.finish_verdict(false, /*sparse=*/true);
  EXPECT_EQ(VerdictToJson(sparse),
            VerdictToJson(ReadVerdictFile(models + "verdict_learned_dense_prior_sparse.json")));
  EXPECT_LT(sparse.min_inliers, shipped.finish_verdict(false).min_inliers);
  // The tilt not known (no prior sigmas): verdict_learned_dense.json, with its sideways starts.
  LocalizerOptions untilted = localizer;
  untilted.prior_tilt_sigma_deg = untilted.prior_height_sigma_m = 0.0;
  const VerdictOptions dense = Localizer(untilted).finish_verdict(false);
  EXPECT_EQ(VerdictToJson(dense),
            VerdictToJson(ReadVerdictFile(models + "verdict_learned_dense.json")));
  EXPECT_GT(dense.verify_lateral_m, 0.0);
}

// A 4:3-like camera (KITTI's focal length, 2.5 times as tall): the LiDAR covers a band, which
// the matcher crops at KITTI's aspect; matches land in that band and keep their accuracy (a wrong
// row offset would put them a band's position off).
TEST(ShippedWeights, ATallViewIsMatchedOnItsLidarBand) {
  const SyntheticWorld world = UnseenWorld();
  Camera tall = world.options().camera;
  const int pad = tall.height * 3 / 4;  // rows added above and below (375 -> 937)
  tall.height += 2 * pad;
  tall.cy += pad;
  const Camera camera = tall.Scaled(0.5);
  LearnedMatcherOptions lo;
  lo.model_path = CAMRELOC_SHIPPED_MODEL;
  const MatchErrorStats band = MatchErrors(*CreateLearnedMatcher(lo), world, camera, pad);
  ASSERT_GE(band.errors.size(), 40u) << band.matches << " matches";
  EXPECT_LT(Median(band.errors), 0.25 * Median(band.prior_errors))
      << "matches " << Median(band.errors) << " px, prior " << Median(band.prior_errors) << " px";
  // The band is KITTI's aspect: at most 640 / 3.31 input rows (~0.3 of this view's height).
  const auto [lo_row, hi_row] = std::minmax_element(band.rows.begin(), band.rows.end());
  EXPECT_LT(*hi_row - *lo_row, 0.45 * camera.height);
}
#endif

}  // namespace
}  // namespace camreloc
