#include "localize/learned/learned_model.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

namespace camreloc {
namespace {

namespace nn = torch::nn;
using nlohmann::json;

constexpr char kWeightsMagic[8] = {'C', 'R', 'L', 'W', 'G', 'T', '0', '1'};

void Require(bool ok, const std::string& field, const std::string& problem) {
  if (!ok) throw std::invalid_argument("LearnedModelConfig." + field + ": " + problem);
}

nn::Conv2d Conv(int in, int out, int kernel, int stride = 1) {
  return nn::Conv2d(
      nn::Conv2dOptions(in, out, kernel).stride(stride).padding(kernel / 2).bias(false));
}

nn::GroupNorm Norm(int channels) {
  return nn::GroupNorm(nn::GroupNormOptions(std::min(8, channels), channels));
}

// ResNet basic block; a strided 1x1 projection when the shape changes.
class BasicBlockImpl : public nn::Module {
 public:
  BasicBlockImpl(int in, int out, int stride) {
    conv1_ = register_module("conv1", Conv(in, out, 3, stride));
    norm1_ = register_module("norm1", Norm(out));
    conv2_ = register_module("conv2", Conv(out, out, 3));
    norm2_ = register_module("norm2", Norm(out));
    if (stride != 1 || in != out) {
      down_ = register_module("down", nn::Sequential(Conv(in, out, 1, stride), Norm(out)));
    }
  }
  torch::Tensor forward(const torch::Tensor& x) {
    torch::Tensor y = torch::relu(norm1_(conv1_(x)));
    y = norm2_(conv2_(y));
    return torch::relu(y + (down_ ? down_->forward(x) : x));
  }

 private:
  nn::Conv2d conv1_{nullptr}, conv2_{nullptr};
  nn::GroupNorm norm1_{nullptr}, norm2_{nullptr};
  nn::Sequential down_{nullptr};
};
TORCH_MODULE(BasicBlock);

nn::Sequential Layer(int in, int out, int stride, int blocks) {
  nn::Sequential layer(BasicBlock(in, out, stride));
  for (int k = 1; k < blocks; ++k) layer->push_back(BasicBlock(out, out, 1));
  return layer;
}

nn::Sequential Smooth(int in, int mid, int out) {
  return nn::Sequential(Conv(in, mid, 3), Norm(mid), nn::LeakyReLU(), Conv(mid, out, 3));
}

torch::Tensor EluFeatureMap(const torch::Tensor& x) { return torch::elu(x) + 1.0; }

// Window features [M, w*w, C] of `fine` [N, C, H2, W2] around the cells `ids` of pairs `b`
// (cell k of a grid of width grid_w is centred on fine pixel (stride x, stride y)).
torch::Tensor CropWindows(const torch::Tensor& fine, const torch::Tensor& b,
                          const torch::Tensor& ids, int window, int stride) {
  const int64_t c = fine.size(1);
  torch::Tensor cols =
      torch::nn::functional::unfold(fine, torch::nn::functional::UnfoldFuncOptions({window, window})
                                              .stride(stride)
                                              .padding(window / 2));
  // cols: [N, C*w*w, L] -> [N, L, w*w, C]
  cols = cols.view({fine.size(0), c, window * window, -1}).permute({0, 3, 2, 1});
  return cols.index({b, ids});
}

}  // namespace

// ---------------------------------------------------------------- config

LearnedModelConfig LearnedModelConfig::Cpu() {
  LearnedModelConfig c;
  c.positional_encoding = false;
  return c;
}

LearnedModelConfig LearnedModelConfig::Paper() {
  LearnedModelConfig c;
  c.backbone_dims = {128, 196, 256};
  c.backbone_blocks = {2, 2, 2};
  c.stem_kernel = 7;
  c.light_fpn = false;
  c.coarse_dim = 256;
  c.fine_dim = 128;
  c.num_heads = 8;
  c.num_layers = 8;
  c.fine_layers = 2;
  c.fine_heads = 8;
  c.repeatability_hidden = 128;
  return c;
}

LearnedModelConfig LearnedModelConfig::Tiny() {
  LearnedModelConfig c;
  c.backbone_dims = {8, 8, 16};
  c.coarse_dim = 16;
  c.fine_dim = 8;
  c.num_heads = 2;
  c.num_layers = 2;
  c.fine_layers = 2;
  c.fine_heads = 2;
  c.repeatability_hidden = 8;
  return c;
}

LearnedModelConfig LearnedModelConfig::AlikeN() {
  LearnedModelConfig c;
  c.backbone = "alike";
  c.backbone_dims = {16, 32, 64, 128};
  c.coarse_dim = 128;
  c.fine_dim = 128;
  c.num_heads = 8;
  c.num_layers = 4;
  c.fine_heads = 4;
  c.positional_encoding = false;
  return c;
}

LearnedModelConfig LearnedModelConfig::AlikeT() {
  LearnedModelConfig c = AlikeN();
  c.backbone_dims = {8, 16, 32, 64};
  c.coarse_dim = 64;
  c.fine_dim = 64;
  return c;
}

void LearnedModelConfig::Check() const {
  Require(backbone == "resnet_fpn" || backbone == "alike", "backbone",
          "must be resnet_fpn or alike");
  for (int d : backbone_dims) Require(d > 0, "backbone_dims", "must be positive");
  if (backbone == "alike") {
    Require(backbone_dims.size() == 4, "backbone_dims", "alike needs 4 values (c1, c2, c3, c4)");
    Require(fine_dim == coarse_dim, "fine_dim", "alike: must equal coarse_dim (its descriptors)");
  } else {
    Require(backbone_dims.size() == 3, "backbone_dims", "needs 3 values (1/2, 1/4, 1/8)");
    Require(backbone_blocks.size() == 3, "backbone_blocks", "needs 3 values (1/2, 1/4, 1/8)");
    for (int b : backbone_blocks) Require(b > 0, "backbone_blocks", "must be positive");
    Require(stem_kernel > 0 && stem_kernel % 2 == 1, "stem_kernel", "must be odd and positive");
    Require(coarse_dim == backbone_dims[2], "coarse_dim", "must equal backbone_dims[2]");
  }
  Require(coarse_dim % 4 == 0, "coarse_dim", "must be a multiple of 4 (positional encoding)");
  Require(num_heads > 0 && coarse_dim % num_heads == 0, "num_heads", "must divide coarse_dim");
  Require(num_layers > 0, "num_layers", "must be positive");
  Require(fine_dim > 0, "fine_dim", "must be positive");
  Require(fine_window >= 3 && fine_window % 2 == 1, "fine_window", "must be odd and >= 3");
  Require(fine_layers >= 0, "fine_layers", "must be >= 0");
  Require(fine_heads > 0 && fine_dim % fine_heads == 0, "fine_heads", "must divide fine_dim");
  Require(repeatability_hidden > 0, "repeatability_hidden", "must be positive");
  Require(temperature > 0.0, "temperature", "must be positive");
}

std::string LearnedModelConfig::ToJson() const {
  json j = {{"backbone", backbone},
            {"backbone_dims", backbone_dims},
            {"backbone_blocks", backbone_blocks},
            {"stem_kernel", stem_kernel},
            {"light_fpn", light_fpn},
            {"coarse_dim", coarse_dim},
            {"fine_dim", fine_dim},
            {"num_heads", num_heads},
            {"num_layers", num_layers},
            {"fine_window", fine_window},
            {"fine_layers", fine_layers},
            {"fine_heads", fine_heads},
            {"repeatability_hidden", repeatability_hidden},
            {"temperature", temperature},
            {"positional_encoding", positional_encoding}};
  return j.dump();
}

LearnedModelConfig LearnedModelConfig::FromJson(const std::string& json_text,
                                                const std::string& source) {
  json j;
  try {
    j = json::parse(json_text);
  } catch (const json::exception& e) {
    throw std::invalid_argument(source + ": config: invalid JSON: " + e.what());
  }
  if (!j.is_object()) throw std::invalid_argument(source + ": config: not a JSON object");
  LearnedModelConfig c;
  for (const auto& [key, value] : j.items()) {
    try {
      if (key == "backbone")
        c.backbone = value.get<std::string>();
      else if (key == "backbone_dims")
        c.backbone_dims = value.get<std::vector<int>>();
      else if (key == "backbone_blocks")
        c.backbone_blocks = value.get<std::vector<int>>();
      else if (key == "stem_kernel")
        c.stem_kernel = value.get<int>();
      else if (key == "light_fpn")
        c.light_fpn = value.get<bool>();
      else if (key == "positional_encoding")
        c.positional_encoding = value.get<bool>();
      else if (key == "coarse_dim")
        c.coarse_dim = value.get<int>();
      else if (key == "fine_dim")
        c.fine_dim = value.get<int>();
      else if (key == "num_heads")
        c.num_heads = value.get<int>();
      else if (key == "num_layers")
        c.num_layers = value.get<int>();
      else if (key == "fine_window")
        c.fine_window = value.get<int>();
      else if (key == "fine_layers")
        c.fine_layers = value.get<int>();
      else if (key == "fine_heads")
        c.fine_heads = value.get<int>();
      else if (key == "repeatability_hidden")
        c.repeatability_hidden = value.get<int>();
      else if (key == "temperature")
        c.temperature = value.get<double>();
      else
        throw std::invalid_argument("unknown key");
    } catch (const std::exception& e) {
      throw std::invalid_argument(source + ": config." + key + ": " + e.what());
    }
  }
  try {
    c.Check();
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(source + ": " + e.what());
  }
  return c;
}

// ---------------------------------------------------------------- attention

LinearAttentionLayerImpl::LinearAttentionLayerImpl(int dim, int heads) : heads_(heads) {
  q_ = register_module("q", nn::Linear(nn::LinearOptions(dim, dim).bias(false)));
  k_ = register_module("k", nn::Linear(nn::LinearOptions(dim, dim).bias(false)));
  v_ = register_module("v", nn::Linear(nn::LinearOptions(dim, dim).bias(false)));
  merge_ = register_module("merge", nn::Linear(nn::LinearOptions(dim, dim).bias(false)));
  mlp_ = register_module(
      "mlp", nn::Sequential(nn::Linear(nn::LinearOptions(2 * dim, 2 * dim).bias(false)), nn::ReLU(),
                            nn::Linear(nn::LinearOptions(2 * dim, dim).bias(false))));
  norm1_ = register_module("norm1", nn::LayerNorm(nn::LayerNormOptions({dim})));
  norm2_ = register_module("norm2", nn::LayerNorm(nn::LayerNormOptions({dim})));
}

torch::Tensor LinearAttentionLayerImpl::forward(const torch::Tensor& x,
                                                const torch::Tensor& source) {
  const int64_t n = x.size(0), l = x.size(1), s = source.size(1), c = x.size(2), d = c / heads_;
  torch::Tensor q = EluFeatureMap(q_(x).view({n, l, heads_, d}));
  torch::Tensor k = EluFeatureMap(k_(source).view({n, s, heads_, d}));
  torch::Tensor v = v_(source).view({n, s, heads_, d}) / static_cast<double>(s);
  torch::Tensor kv = torch::einsum("nshd,nshv->nhdv", {k, v});
  torch::Tensor z = 1.0 / (torch::einsum("nlhd,nhd->nlh", {q, k.sum(1)}) + 1e-6);
  torch::Tensor message = torch::einsum("nlhd,nhdv,nlh->nlhv", {q, kv, z}) * static_cast<double>(s);
  message = norm1_(merge_(message.reshape({n, l, c})));
  message = norm2_(mlp_->forward(torch::cat({x, message}, 2)));
  return x + message;
}

AttentionEncoderImpl::AttentionEncoderImpl(int dim, int heads, int num_layers) {
  for (int k = 0; k < num_layers; ++k) {
    layers_.push_back(
        register_module("layer" + std::to_string(k), LinearAttentionLayer(dim, heads)));
  }
  for (auto& p : parameters()) {
    if (p.dim() > 1) torch::nn::init::xavier_uniform_(p);
  }
}

void AttentionEncoderImpl::forward(torch::Tensor* f0, torch::Tensor* f1) { Run(f0, f1, false); }

void AttentionEncoderImpl::ForwardAfterFirstSelf1(torch::Tensor* f0, torch::Tensor* f1) {
  Run(f0, f1, true);
}

void AttentionEncoderImpl::Run(torch::Tensor* f0, torch::Tensor* f1, bool first_self1_done) {
  for (std::size_t k = 0; k < layers_.size(); ++k) {
    if (k % 2 == 0) {  // self
      *f0 = layers_[k]->forward(*f0, *f0);
      if (k > 0 || !first_self1_done) *f1 = layers_[k]->forward(*f1, *f1);
    } else {  // cross (both directions with the same layer, as LoFTR)
      torch::Tensor new0 = layers_[k]->forward(*f0, *f1);
      *f1 = layers_[k]->forward(*f1, new0);
      *f0 = new0;
    }
  }
}

// ---------------------------------------------------------------- backbone

BackboneImpl::BackboneImpl(const LearnedModelConfig& config) {
  const int d0 = config.backbone_dims[0], d1 = config.backbone_dims[1],
            d2 = config.backbone_dims[2];
  const std::vector<int>& blocks = config.backbone_blocks;
  stem_ = register_module("stem",
                          nn::Sequential(Conv(1, d0, config.stem_kernel, 2), Norm(d0), nn::ReLU()));
  layer1_ = register_module("layer1", Layer(d0, d0, 1, blocks[0]));  // 1/2
  layer2_ = register_module("layer2", Layer(d0, d1, 2, blocks[1]));  // 1/4
  layer3_ = register_module("layer3", Layer(d1, d2, 2, blocks[2]));  // 1/8
  out3_ = register_module("out3", Conv(d2, d2, 1));
  out2_ = register_module("out2", Conv(d1, d2, 1));
  const bool light = config.light_fpn;
  smooth2_ = register_module("smooth2", Smooth(d2, light ? d1 : d2, d1));
  out1_ = register_module("out1", Conv(d0, d1, 1));
  smooth1_ = register_module(
      "smooth1", Smooth(d1, light ? std::min(d0, config.fine_dim) : d1, config.fine_dim));
}

std::pair<torch::Tensor, torch::Tensor> BackboneImpl::forward(const torch::Tensor& image,
                                                              bool with_fine) {
  namespace F = torch::nn::functional;
  const auto up = F::InterpolateFuncOptions()
                      .scale_factor(std::vector<double>{2.0, 2.0})
                      .mode(torch::kBilinear)
                      .align_corners(true);
  // Channels-last: LibTorch's oneDNN convolutions are several times faster in it on CPU.
  torch::Tensor x1 =
      layer1_->forward(stem_->forward(image.contiguous(at::MemoryFormat::ChannelsLast)));
  torch::Tensor x2 = layer2_->forward(x1);
  torch::Tensor x3 = layer3_->forward(x2);
  torch::Tensor c3 = out3_(x3);
  if (!with_fine) return {c3.contiguous(), torch::Tensor()};
  torch::Tensor c2 = smooth2_->forward(out2_(x2) + F::interpolate(c3, up));
  torch::Tensor c1 = smooth1_->forward(out1_(x1) + F::interpolate(c2, up));
  return {c3.contiguous(), c1.contiguous()};
}

// ---------------------------------------------------------------- ALIKE backbone

namespace {

nn::Conv2d ConvWithBias(int in, int out, int kernel) {
  return nn::Conv2d(nn::Conv2dOptions(in, out, kernel).padding(kernel / 2).bias(true));
}

}  // namespace

AlikeBlockImpl::AlikeBlockImpl(int in, int out, bool residual) {
  conv1_ = register_module("conv1", ConvWithBias(in, out, 3));
  conv2_ = register_module("conv2", ConvWithBias(out, out, 3));
  if (residual) downsample_ = register_module("downsample", ConvWithBias(in, out, 1));
}

torch::Tensor AlikeBlockImpl::forward(const torch::Tensor& x) {
  torch::Tensor y = conv2_(torch::relu(conv1_(x)));
  return torch::relu(downsample_ ? y + downsample_(x) : y);
}

AlikeBackboneImpl::AlikeBackboneImpl(const LearnedModelConfig& config) : dim_(config.coarse_dim) {
  const std::vector<int>& c = config.backbone_dims;
  const int quarter = dim_ / 4;
  block1_ = register_module("block1", AlikeBlock(1, c[0], false));
  block2_ = register_module("block2", AlikeBlock(c[0], c[1], true));
  block3_ = register_module("block3", AlikeBlock(c[1], c[2], true));
  block4_ = register_module("block4", AlikeBlock(c[2], c[3], true));
  const auto agg = [&](int in) {
    return nn::Conv2d(nn::Conv2dOptions(in, quarter, 1).bias(false));
  };
  agg1_ = register_module("agg1", agg(c[0]));
  agg2_ = register_module("agg2", agg(c[1]));
  agg3_ = register_module("agg3", agg(c[2]));
  agg4_ = register_module("agg4", agg(c[3]));
  head_ =
      register_module("head", nn::Conv2d(nn::Conv2dOptions(4 * quarter, dim_ + 1, 1).bias(false)));
}

std::pair<torch::Tensor, torch::Tensor> AlikeBackboneImpl::forward(const torch::Tensor& image,
                                                                   bool with_fine) {
  namespace F = torch::nn::functional;
  const auto resize = [](const torch::Tensor& x, const torch::Tensor& like) {
    return F::interpolate(x, F::InterpolateFuncOptions()
                                 .size(std::vector<int64_t>{like.size(2), like.size(3)})
                                 .mode(torch::kBilinear)
                                 .align_corners(true));
  };
  torch::Tensor x1 = block1_->forward(image.contiguous(at::MemoryFormat::ChannelsLast));
  torch::Tensor x2 = block2_->forward(F::max_pool2d(x1, F::MaxPool2dFuncOptions(2)));
  torch::Tensor x3 = block3_->forward(F::max_pool2d(x2, F::MaxPool2dFuncOptions(4)));
  torch::Tensor x4 = block4_->forward(F::max_pool2d(x3, F::MaxPool2dFuncOptions(4)));
  torch::Tensor a1 = torch::relu(agg1_(x1)), a2 = torch::relu(agg2_(x2));
  torch::Tensor a3 = torch::relu(agg3_(x3)), a4 = torch::relu(agg4_(x4));
  using torch::indexing::Slice;
  const auto descriptors = [&](const torch::Tensor& aggregated) {
    return head_(aggregated).index({Slice(), Slice(0, dim_)});
  };
  torch::Tensor coarse =
      descriptors(torch::cat({F::avg_pool2d(a1, F::AvgPool2dFuncOptions(8)),
                              F::avg_pool2d(a2, F::AvgPool2dFuncOptions(4)), a3, resize(a4, a3)},
                             1));
  coarse = F::normalize(coarse, F::NormalizeFuncOptions().dim(1));
  if (!with_fine) return {coarse.contiguous(), torch::Tensor()};
  torch::Tensor fine = descriptors(torch::cat(
      {F::avg_pool2d(a1, F::AvgPool2dFuncOptions(2)), a2, resize(a3, a2), resize(a4, a2)}, 1));
  return {coarse.contiguous(), fine.contiguous()};
}

// ---------------------------------------------------------------- pieces

torch::Tensor AddPositionalEncoding(const torch::Tensor& features) {
  const int64_t c = features.size(1), h = features.size(2), w = features.size(3);
  auto opts = features.options();
  torch::Tensor y = torch::arange(1, h + 1, opts).view({h, 1}).expand({h, w});
  torch::Tensor x = torch::arange(1, w + 1, opts).view({1, w}).expand({h, w});
  torch::Tensor div = torch::exp(torch::arange(0, c / 2, 2, opts) * (-std::log(10000.0) / (c / 2)));
  div = div.view({-1, 1, 1});
  torch::Tensor pe = torch::zeros({c, h, w}, opts);
  using torch::indexing::Slice;
  pe.index_put_({Slice(0, c, 4)}, torch::sin(x.unsqueeze(0) * div));
  pe.index_put_({Slice(1, c, 4)}, torch::cos(x.unsqueeze(0) * div));
  pe.index_put_({Slice(2, c, 4)}, torch::sin(y.unsqueeze(0) * div));
  pe.index_put_({Slice(3, c, 4)}, torch::cos(y.unsqueeze(0) * div));
  return features + pe.unsqueeze(0);
}

torch::Tensor DualSoftmax(const torch::Tensor& similarity) {
  torch::Tensor rows = torch::softmax(similarity, 2);
  // In place only without autograd (softmax saves its output for the backward pass).
  if (!torch::GradMode::is_enabled()) return rows.mul_(torch::softmax(similarity, 1));
  return rows * torch::softmax(similarity, 1);
}

torch::Tensor ScaleByRepeatability(const torch::Tensor& p_c, const torch::Tensor& repeatability) {
  return p_c * repeatability.unsqueeze(2);
}

CoarseMatches MutualNearestNeighbours(const torch::Tensor& confidence, double threshold) {
  torch::NoGradGuard no_grad;
  // Each row's maximum (the first on ties) is a match when it is also its column's maximum: two
  // reductions and a gather, no mask of the whole [N, L, S] matrix.
  const auto [row_max, row_arg] = confidence.max(2);  // [N, L]
  const torch::Tensor col_max = confidence.amax(1);   // [N, S]
  const torch::Tensor mutual = (row_max == col_max.gather(1, row_arg)) & (row_max >= threshold);
  const torch::Tensor idx = mutual.nonzero();  // [M, 2]: pair, row
  CoarseMatches m;
  m.b = idx.select(1, 0).contiguous();
  m.i = idx.select(1, 1).contiguous();
  m.j = row_arg.index({m.b, m.i});
  m.confidence = row_max.index({m.b, m.i});
  return m;
}

std::vector<int64_t> SelectByConfidence(const torch::Tensor& confidence,
                                        std::vector<int64_t> candidates, double threshold,
                                        int min_count) {
  const auto c = confidence.accessor<float, 1>();
  candidates.erase(
      std::remove_if(candidates.begin(), candidates.end(),
                     [&](int64_t k) { return !(c[k] > 0.0f) && !(c[k] >= threshold); }),
      candidates.end());
  std::stable_sort(candidates.begin(), candidates.end(),
                   [&](int64_t a, int64_t b) { return c[a] > c[b]; });
  std::size_t keep = 0;
  while (keep < candidates.size() && c[candidates[keep]] >= threshold) ++keep;
  std::size_t floor = 0;  // positive confidence only below the threshold
  while (floor < candidates.size() && c[candidates[floor]] > 0.0f) ++floor;
  keep = std::max(keep, std::min(floor, static_cast<std::size_t>(std::max(min_count, 0))));
  candidates.resize(keep);
  std::sort(candidates.begin(), candidates.end());
  return candidates;
}

FineOutput SoftArgmaxWithVariance(const torch::Tensor& logits) {
  const int64_t m = logits.size(0), w = logits.size(1);
  torch::Tensor heat = torch::softmax(logits.reshape({m, w * w}), 1).view({m, w, w});
  torch::Tensor g = torch::linspace(-1.0, 1.0, w, logits.options());
  torch::Tensor px = heat.sum(1), py = heat.sum(2);  // marginals over x (columns) and y (rows)
  torch::Tensor ex = (px * g).sum(1), ey = (py * g).sum(1);
  torch::Tensor vx = (px * g * g).sum(1) - ex * ex, vy = (py * g * g).sum(1) - ey * ey;
  FineOutput out;
  out.offset = torch::stack({ex, ey}, 1);
  out.variance = torch::clamp_min(vx + vy, 1e-10);
  return out;
}

// ---------------------------------------------------------------- model

LearnedModelImpl::LearnedModelImpl(const LearnedModelConfig& config) : config_(config) {
  config_.Check();
  if (config_.backbone == "alike") {
    alike0_ = register_module("backbone0", AlikeBackbone(config_));
    alike1_ = register_module("backbone1", AlikeBackbone(config_));
  } else {
    backbone0_ = register_module("backbone0", Backbone(config_));
    backbone1_ = register_module("backbone1", Backbone(config_));
  }
  coarse_encoder_ =
      register_module("coarse_encoder",
                      AttentionEncoder(config_.coarse_dim, config_.num_heads, config_.num_layers));
  repeatability_head_ =
      register_module("repeatability_head",
                      nn::Sequential(nn::Linear(config_.coarse_dim, config_.repeatability_hidden),
                                     nn::ReLU(), nn::Linear(config_.repeatability_hidden, 1)));
  fine_down_ = register_module("fine_down", nn::Linear(config_.coarse_dim, config_.fine_dim));
  fine_merge_ = register_module("fine_merge", nn::Linear(2 * config_.fine_dim, config_.fine_dim));
  if (config_.fine_layers > 0) {
    fine_encoder_ = register_module(
        "fine_encoder",
        AttentionEncoder(config_.fine_dim, config_.fine_heads, config_.fine_layers));
  }
}

namespace {

void CheckInput(const torch::Tensor& image) {
  if (image.dim() != 4 || image.size(1) != 1 || image.size(2) % 8 != 0 || image.size(3) % 8 != 0) {
    throw std::invalid_argument(
        "LearnedModel: inputs must both be [N, 1, H, W] with H, W multiples of 8");
  }
}

}  // namespace

std::pair<torch::Tensor, torch::Tensor> LearnedModelImpl::Encode(int branch,
                                                                 const torch::Tensor& image,
                                                                 bool with_fine) {
  if (config_.backbone == "alike")
    return (branch == 0 ? alike0_ : alike1_)->forward(image, with_fine);
  return (branch == 0 ? backbone0_ : backbone1_)->forward(image, with_fine);
}

std::pair<torch::Tensor, torch::Tensor> LearnedModelImpl::EncodeCamera(const torch::Tensor& camera,
                                                                       bool with_fine) {
  CheckInput(camera);
  if (config_.backbone == "alike" && (camera.size(2) < 32 || camera.size(3) < 32))
    throw std::invalid_argument("LearnedModel: alike backbones need inputs of at least 32 x 32");
  return Encode(1, camera, with_fine);
}

CoarseOutput LearnedModelImpl::ForwardCoarse(const torch::Tensor& lidar,
                                             const torch::Tensor& camera) {
  CheckInput(lidar);
  if (!lidar.sizes().equals(camera.sizes()))
    throw std::invalid_argument("LearnedModel: inputs must both be [N, 1, H, W] of one size");
  return ForwardCoarse(lidar, EncodeCamera(camera));
}

std::pair<torch::Tensor, torch::Tensor> LearnedModelImpl::EncodeLidar(const torch::Tensor& lidar,
                                                                      bool with_fine) {
  CheckInput(lidar);
  if (config_.backbone == "alike" && (lidar.size(2) < 32 || lidar.size(3) < 32))
    throw std::invalid_argument("LearnedModel: alike backbones need inputs of at least 32 x 32");
  return Encode(0, lidar, with_fine);
}

CoarseOutput LearnedModelImpl::ForwardCoarse(
    const torch::Tensor& lidar, const std::pair<torch::Tensor, torch::Tensor>& camera_features) {
  return ForwardCoarseFeatures(EncodeLidar(lidar, camera_features.second.defined()),
                               camera_features);
}

CoarseOutput LearnedModelImpl::ForwardCoarseFeatures(
    const std::pair<torch::Tensor, torch::Tensor>& features0,
    const std::pair<torch::Tensor, torch::Tensor>& features1) {
  return ForwardCoarseTokens(features0, features1, torch::Tensor());
}

torch::Tensor LearnedModelImpl::CoarseTokens(const torch::Tensor& coarse_map) const {
  const torch::Tensor c =
      config_.positional_encoding ? AddPositionalEncoding(coarse_map) : coarse_map;
  return c.flatten(2).transpose(1, 2);  // [N, L, C]
}

LearnedModelImpl::PreparedCamera LearnedModelImpl::PrepareCamera(
    const std::pair<torch::Tensor, torch::Tensor>& camera_features) {
  if (!camera_features.first.defined() || camera_features.first.dim() != 4)
    throw std::invalid_argument("LearnedModel: PrepareCamera needs [N, C, H, W] coarse maps");
  return {camera_features, coarse_encoder_->FirstSelf(CoarseTokens(camera_features.first))};
}

CoarseOutput LearnedModelImpl::ForwardCoarse(const torch::Tensor& lidar,
                                             const PreparedCamera& camera) {
  return ForwardCoarseTokens(EncodeLidar(lidar, camera.features.second.defined()), camera.features,
                             camera.tokens);
}

CoarseOutput LearnedModelImpl::ForwardCoarseTokens(
    const std::pair<torch::Tensor, torch::Tensor>& features0,
    const std::pair<torch::Tensor, torch::Tensor>& features1, const torch::Tensor& camera_tokens) {
  CoarseOutput out;
  torch::Tensor c0 = features0.first, f0 = features0.second;
  torch::Tensor c1 = features1.first, f1 = features1.second;
  if (f0.defined() != f1.defined())  // one side without its fine map: coarse only
    f0 = f1 = torch::Tensor();
  if (!c0.sizes().equals(c1.sizes()) || (f0.defined() && !f0.sizes().equals(f1.sizes())))
    throw std::invalid_argument("LearnedModel: camera features of another input size");
  out.grid_h = static_cast<int>(c0.size(2));
  out.grid_w = static_cast<int>(c0.size(3));
  out.feat_f0 = f0;
  out.feat_f1 = f1;
  torch::Tensor t0 = CoarseTokens(c0), t1;
  if (camera_tokens.defined()) {
    if (!camera_tokens.sizes().equals({c1.size(0), c1.size(2) * c1.size(3), c1.size(1)}))
      throw std::invalid_argument("LearnedModel: prepared camera tokens of another input size");
    t1 = camera_tokens;
    coarse_encoder_->ForwardAfterFirstSelf1(&t0, &t1);
  } else {
    t1 = CoarseTokens(c1);
    coarse_encoder_->forward(&t0, &t1);
  }
  out.feat_c0 = t0;
  out.feat_c1 = t1;
  out.repeatability = torch::sigmoid(repeatability_head_->forward(t0)).squeeze(2);  // Eq. 1
  torch::Tensor n0 =
      torch::nn::functional::normalize(t0, torch::nn::functional::NormalizeFuncOptions().dim(2));
  torch::Tensor n1 =
      torch::nn::functional::normalize(t1, torch::nn::functional::NormalizeFuncOptions().dim(2));
  torch::Tensor sim = torch::bmm(n0, n1.transpose(1, 2)) / config_.temperature;
  out.confidence = ScaleByRepeatability(DualSoftmax(sim), out.repeatability);  // Eq. 2, 3
  return out;
}

FineOutput LearnedModelImpl::ForwardFine(const CoarseOutput& coarse, const torch::Tensor& b,
                                         const torch::Tensor& i, const torch::Tensor& j) {
  const int w = config_.fine_window, ww = w * w;
  if (!coarse.feat_f0.defined() || !coarse.feat_f1.defined())
    throw std::invalid_argument("LearnedModel: ForwardFine needs fine maps (encoded without them)");
  if (b.numel() == 0) {
    auto opts = coarse.feat_f0.options();
    return {torch::zeros({0, 2}, opts), torch::zeros({0}, opts)};
  }
  torch::Tensor w0 = CropWindows(coarse.feat_f0, b, i, w, 4);  // [M, ww, Cf]
  torch::Tensor w1 = CropWindows(coarse.feat_f1, b, j, w, 4);
  torch::Tensor d0 = fine_down_(coarse.feat_c0.index({b, i})).unsqueeze(1).expand({-1, ww, -1});
  torch::Tensor d1 = fine_down_(coarse.feat_c1.index({b, j})).unsqueeze(1).expand({-1, ww, -1});
  w0 = fine_merge_(torch::cat({w0, d0}, 2));
  w1 = fine_merge_(torch::cat({w1, d1}, 2));
  if (fine_encoder_) fine_encoder_->forward(&w0, &w1);
  torch::Tensor centre = w0.select(1, ww / 2);  // [M, Cf]
  torch::Tensor logits =
      torch::einsum("mc,mrc->mr", {centre, w1}) / std::sqrt(static_cast<double>(config_.fine_dim));
  return SoftArgmaxWithVariance(logits.view({-1, w, w}));
}

// ---------------------------------------------------------------- losses

torch::Tensor CoarseLoss(const torch::Tensor& confidence, const torch::Tensor& b,
                         const torch::Tensor& i, const torch::Tensor& j) {
  if (b.numel() == 0) return confidence.sum() * 0.0;
  return -torch::log(torch::clamp_min(confidence.index({b, i, j}), 1e-6)).mean();
}

torch::Tensor FineLoss(const FineOutput& fine, const torch::Tensor& gt_offset) {
  if (gt_offset.size(0) == 0) return fine.offset.sum() * 0.0;
  torch::Tensor inside = std::get<0>(gt_offset.abs().max(1)) <= 1.0;
  if (!inside.any().item<bool>()) return fine.offset.sum() * 0.0;
  torch::Tensor weight = (1.0 / fine.variance.index({inside})).detach();
  torch::Tensor err = (fine.offset.index({inside}) - gt_offset.index({inside})).norm(2, 1);
  return (weight * err).sum() / weight.sum();
}

torch::Tensor RepeatabilityLoss(const torch::Tensor& repeatability, const torch::Tensor& gt) {
  return torch::binary_cross_entropy(torch::clamp(repeatability, 1e-6, 1.0 - 1e-6),
                                     gt.to(repeatability.dtype()));
}

// ---------------------------------------------------------------- weights file

void SaveLearnedWeights(const std::string& path, LearnedModel& model,
                        const std::string& metadata_json) {
  static_assert(sizeof(float) == 4, "float32 expected");
  const uint32_t probe = 1;
  if (*reinterpret_cast<const uint8_t*>(&probe) != 1)
    throw std::runtime_error(path + ": big-endian host unsupported");
  json tensors = json::array();
  std::vector<torch::Tensor> data;
  uint64_t offset = 0;
  for (const auto& item : model->named_parameters()) {
    torch::Tensor t = item.value().detach().to(torch::kCPU, torch::kFloat32).contiguous();
    const uint64_t bytes = static_cast<uint64_t>(t.numel()) * 4;
    tensors.push_back({{"name", item.key()},
                       {"dtype", "float32"},
                       {"shape", t.sizes().vec()},
                       {"offset", offset},
                       {"bytes", bytes}});
    data.push_back(t);
    offset += bytes;
  }
  json meta;
  try {
    meta = json::parse(metadata_json);
  } catch (const json::exception& e) {
    throw std::invalid_argument(path + ": metadata is not valid JSON: " + e.what());
  }
  json header = {{"format", "camreloc-learned-weights"},
                 {"version", 1},
                 {"config", json::parse(model->config().ToJson())},
                 {"metadata", meta},
                 {"blob_bytes", offset},
                 {"tensors", tensors}};
  const std::string text = header.dump();
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw std::runtime_error(tmp + ": cannot open for writing");
    const uint64_t n = text.size();
    out.write(kWeightsMagic, 8);
    out.write(reinterpret_cast<const char*>(&n), 8);
    out.write(text.data(), static_cast<std::streamsize>(n));
    for (const auto& t : data) out.write(static_cast<const char*>(t.data_ptr()), t.numel() * 4);
    if (!out) throw std::runtime_error(tmp + ": write failed");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0)
    throw std::runtime_error(path + ": cannot rename " + tmp);
}

namespace {

struct WeightsFile {
  json header;
  std::string blob;
};

WeightsFile ReadWeightsFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open weights file");
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (bytes.size() < 16 || std::memcmp(bytes.data(), kWeightsMagic, 8) != 0) {
    throw std::runtime_error(path + ": not a camreloc weights file (magic CRLWGT01 missing)");
  }
  uint64_t n = 0;
  std::memcpy(&n, bytes.data() + 8, 8);
  if (n > bytes.size() - 16)
    throw std::runtime_error(path + ": truncated: JSON header of " + std::to_string(n) +
                             " bytes does not fit");
  WeightsFile f;
  try {
    f.header = json::parse(bytes.substr(16, n));
    const uint64_t blob_bytes = f.header.at("blob_bytes").get<uint64_t>();
    if (f.header.at("format").get<std::string>() != "camreloc-learned-weights" ||
        f.header.at("version").get<int>() != 1) {
      throw std::runtime_error("unsupported format or version");
    }
    if (bytes.size() != 16 + n + blob_bytes) {
      throw std::runtime_error(
          (bytes.size() < 16 + n + blob_bytes ? "truncated" : "trailing bytes") +
          std::string(": expected ") + std::to_string(16 + n + blob_bytes) + " bytes, found " +
          std::to_string(bytes.size()));
    }
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": " + e.what());
  }
  f.blob = bytes.substr(16 + n);
  return f;
}

std::string ShapeText(const std::vector<int64_t>& s) {
  std::ostringstream o;
  o << "[";
  for (std::size_t k = 0; k < s.size(); ++k) o << (k ? ", " : "") << s[k];
  o << "]";
  return o.str();
}

void CopyTensors(const std::string& path, const WeightsFile& file, LearnedModel& model) {
  std::map<std::string, json> entries;
  for (const auto& t : file.header.at("tensors")) entries[t.at("name").get<std::string>()] = t;
  torch::NoGradGuard no_grad;
  auto params = model->named_parameters();
  for (const auto& item : params) {
    auto it = entries.find(item.key());
    if (it == entries.end())
      throw std::runtime_error(path + ": missing tensor '" + item.key() + "'");
    const json& e = it->second;
    const std::string where = path + ": tensor '" + item.key() + "': ";
    if (e.at("dtype").get<std::string>() != "float32")
      throw std::runtime_error(where + "dtype must be float32");
    const auto shape = e.at("shape").get<std::vector<int64_t>>();
    if (shape != item.value().sizes().vec()) {
      throw std::runtime_error(where + "shape " + ShapeText(shape) + " in the file, " +
                               ShapeText(item.value().sizes().vec()) + " in the model");
    }
    const uint64_t offset = e.at("offset").get<uint64_t>(), bytes = e.at("bytes").get<uint64_t>();
    if (bytes != static_cast<uint64_t>(item.value().numel()) * 4 || offset > file.blob.size() ||
        bytes > file.blob.size() - offset) {
      throw std::runtime_error(where +
                               "byte range outside the blob or inconsistent with the shape");
    }
    torch::Tensor src =
        torch::from_blob(const_cast<char*>(file.blob.data() + offset), shape, torch::kFloat32);
    item.value().copy_(src);
    entries.erase(it);
  }
  if (!entries.empty())
    throw std::runtime_error(path + ": unexpected tensor '" + entries.begin()->first +
                             "' (not in the model)");
}

}  // namespace

LearnedModel LoadLearnedModel(const std::string& path, std::string* metadata_json) {
  WeightsFile file = ReadWeightsFile(path);
  LearnedModelConfig config;
  try {
    config = LearnedModelConfig::FromJson(file.header.at("config").dump(), path);
  } catch (const std::exception& e) {
    throw std::runtime_error(e.what());
  }
  LearnedModel model(config);
  try {
    CopyTensors(path, file, model);
  } catch (const json::exception& e) {
    throw std::runtime_error(path + ": malformed tensor entry: " + e.what());
  }
  if (metadata_json) *metadata_json = file.header.value("metadata", json::object()).dump();
  return model;
}

void LoadLearnedWeights(const std::string& path, LearnedModel& model) {
  WeightsFile file = ReadWeightsFile(path);
  const LearnedModelConfig config =
      LearnedModelConfig::FromJson(file.header.at("config").dump(), path);
  if (!(config == model->config())) {
    throw std::runtime_error(path + ": config " + config.ToJson() + " differs from the model's " +
                             model->config().ToJson());
  }
  try {
    CopyTensors(path, file, model);
  } catch (const json::exception& e) {
    throw std::runtime_error(path + ": malformed tensor entry: " + e.what());
  }
}

}  // namespace camreloc

// ---------------------------------------------------------------- pretrained start

namespace camreloc {
namespace {

using TensorDict = std::map<std::string, torch::Tensor>;

TensorDict ReadTensorDict(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open pretrained weights");
  std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  TensorDict dict;
  try {
    const c10::Dict<c10::IValue, c10::IValue> generic = torch::pickle_load(bytes).toGenericDict();
    for (const auto& item : generic) {
      if (item.key().isString() && item.value().isTensor())
        dict[item.key().toStringRef()] = item.value().toTensor().to(torch::kFloat32);
    }
  } catch (const c10::Error& e) {
    throw std::runtime_error(path + ": not a readable {name: tensor} dict (" +
                             std::string(e.what_without_backtrace()) + ")");
  }
  if (dict.empty()) throw std::runtime_error(path + ": no tensors");
  return dict;
}

const torch::Tensor& Get(const TensorDict& dict, const std::string& path, const std::string& name) {
  const auto it = dict.find(name);
  if (it == dict.end()) throw std::runtime_error(path + ": missing tensor '" + name + "'");
  return it->second;
}

// Copies `value` into the parameter `name` of `params`, checking the shape.
void Assign(torch::OrderedDict<std::string, torch::Tensor>& params, const std::string& name,
            const torch::Tensor& value, const std::string& path, const std::string& source) {
  torch::Tensor* target = params.find(name);
  if (target == nullptr) throw std::invalid_argument("InitFromAlike: model lacks '" + name + "'");
  if (!target->sizes().equals(value.sizes())) {
    throw std::runtime_error(path + ": tensor '" + source + "': shape " +
                             ShapeText(value.sizes().vec()) + ", the model's '" + name + "' " +
                             ShapeText(target->sizes().vec()));
  }
  target->copy_(value);
}

}  // namespace

int InitFromAlike(const std::string& path, LearnedModel& model) {
  if (model->config().backbone != "alike")
    throw std::invalid_argument("InitFromAlike: the model's backbone is not alike");
  const TensorDict dict = ReadTensorDict(path);
  torch::NoGradGuard no_grad;
  auto params = model->named_parameters();
  int read = 0;
  // A convolution followed by BatchNorm: folded into weight and bias.
  const auto folded = [&](const std::string& conv, const std::string& bn, torch::Tensor* w,
                          torch::Tensor* b) {
    const torch::Tensor& weight = Get(dict, path, conv + ".weight");
    const torch::Tensor& gamma = Get(dict, path, bn + ".weight");
    const torch::Tensor& beta = Get(dict, path, bn + ".bias");
    const torch::Tensor& mean = Get(dict, path, bn + ".running_mean");
    const torch::Tensor& var = Get(dict, path, bn + ".running_var");
    if (gamma.numel() != weight.size(0) || beta.numel() != weight.size(0) ||
        mean.numel() != weight.size(0) || var.numel() != weight.size(0))
      throw std::runtime_error(path + ": tensor '" + bn + "': size differs from " + conv);
    const torch::Tensor scale = gamma / torch::sqrt(var + 1e-5);
    *w = weight * scale.view({-1, 1, 1, 1});
    *b = beta - mean * scale;
    read += 5;
  };
  for (const std::string branch : {"backbone0.", "backbone1."}) {
    for (const std::string blk : {"block1", "block2", "block3", "block4"}) {
      for (const std::string k : {"1", "2"}) {
        torch::Tensor w, b;
        folded(blk + ".conv" + k, blk + ".bn" + k, &w, &b);
        if (blk == "block1" && k == "1") w = w.sum(1, /*keepdim=*/true);  // RGB -> gray
        Assign(params, branch + blk + ".conv" + k + ".weight", w, path, blk + ".conv" + k);
        Assign(params, branch + blk + ".conv" + k + ".bias", b, path, blk + ".bn" + k);
      }
      if (blk != "block1") {
        for (const std::string p : {".weight", ".bias"}) {
          Assign(params, branch + blk + ".downsample" + p, Get(dict, path, blk + ".downsample" + p),
                 path, blk + ".downsample" + p);
          ++read;
        }
      }
    }
    for (const std::string k : {"1", "2", "3", "4"}) {
      Assign(params, branch + "agg" + k + ".weight", Get(dict, path, "conv" + k + ".weight"), path,
             "conv" + k + ".weight");
      ++read;
    }
    Assign(params, branch + "head.weight", Get(dict, path, "convhead2.weight"), path,
           "convhead2.weight");
    ++read;
  }
  // The coarse encoder starts as the identity: each layer returns x + norm2(...) with norm2 = 0.
  for (auto& item : params) {
    if (item.key().rfind("coarse_encoder.", 0) == 0 &&
        item.key().find(".norm2.") != std::string::npos)
      item.value().zero_();
  }
  return read / 2;  // per branch
}

}  // namespace camreloc
