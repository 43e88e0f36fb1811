// The learned cross-modal matcher's network (paper Sec. "Methodology"), its losses and its weights
// file. PRIVATE header: it includes LibTorch; code outside camreloc_learned and the trainer uses
// localize/learned_matcher.h instead.
//
// Network (one definition for training and inference), for a LiDAR intensity image I0 and a gray
// camera image I1 of the same size H x W (multiples of 8), both [N, 1, H, W] normalized floats:
//   - dual non-shared ResNet-FPN backbones -> coarse features at 1/8 (coarse_dim) and fine
//     features at 1/2 (fine_dim);
//   - sinusoidal 2D positional encoding, LoFTR encoder of interleaved self / cross linear-attention
//     layers (elu + 1 feature map);
//   - repeatability head: MLP + sigmoid on the enhanced LiDAR coarse features (Eq. 1);
//   - coarse matching: cosine similarity / temperature -> dual-softmax P_c (Eq. 2) ->
//     S = P_c * S_rep row-wise (Eq. 3) -> mutual nearest neighbours with S >= theta_c (Eq. 4);
//   - fine stage: w x w windows of the fine maps around each coarse match, a small self/cross
//     transformer, correlation of the LiDAR window centre with the camera window, soft-argmax
//     with variance.
// Normalization uses GroupNorm, not BatchNorm: no running statistics, so training with batch 1
// and inference agree, and the weights are parameters only.
//
// Coarse cell anchors: cell (x, y) of a 1/8 grid stands for pixel (8x, 8y) (its top-left pixel,
// as in the paper's depth-consistency check), pixel centres at integers. The fine window of a cell
// is centred on fine pixel (4x, 4y) (full-resolution pixels 8x..8x+1), so the fine offset is
// measured from the anchor; the half-pixel between the two is below the fine stage's accuracy.
//
// Weights file format ("camreloc learned weights", version 1), independent of the LibTorch version:
//   bytes [0, 8)        ASCII magic "CRLWGT01"
//   bytes [8, 16)       uint64 little-endian N: length of the JSON header
//   bytes [16, 16 + N)  UTF-8 JSON object:
//       {"format": "camreloc-learned-weights", "version": 1,
//        "config": {LearnedModelConfig fields, see ToJson()},
//        "metadata": {free-form: input size, normalization, steps, data, validation metrics},
//        "blob_bytes": B,
//        "tensors": [{"name": "backbone0.stem.weight", "dtype": "float32",
//                     "shape": [32, 1, 7, 7], "offset": 0, "bytes": 6272}, ...]}
//   bytes [16 + N, 16 + N + B)  blob: each tensor's values, float32 little-endian, row-major
//       (C order), at its "offset" (bytes from the blob start). The file ends with the blob.
// Tensor names are the module's named_parameters() names. The loader rejects a wrong magic, bad
// JSON, a file whose size is not 16 + N + B (truncated or padded), a dtype other than float32, a
// missing, extra or wrongly shaped tensor, and ranges outside the blob; the message names the file
// and the tensor.
#pragma once

#include <torch/torch.h>

#include <string>
#include <vector>

namespace camreloc {

struct LearnedModelConfig {
  // "resnet_fpn": the LoFTR-like ResNet-FPN below, trained from scratch. "alike": the ALIKE
  // network (Zhao et al., TMM 2022; see AlikeBackboneImpl), which pretrained weights can start
  // (InitFromAlike): backbone_dims are then its four widths c1..c4 (full, 1/2, 1/8, 1/32), and
  // coarse_dim == fine_dim is its descriptor width.
  std::string backbone = "resnet_fpn";
  std::vector<int> backbone_dims = {32, 64, 128};  // channels at 1/2, 1/4, 1/8
  std::vector<int> backbone_blocks = {1, 2, 2};    // ResNet basic blocks at 1/2, 1/4, 1/8
  int stem_kernel = 3;                             // first (stride-2) convolution; LoFTR: 7
  // FPN smoothing convolutions at 1/4 and 1/2 with the narrower of their two widths in between
  // (about half the cost of LoFTR's, which keep the wider one).
  bool light_fpn = true;
  int coarse_dim = 128;  // coarse features and attention width (== backbone_dims[2])
  int fine_dim = 64;     // fine features at 1/2
  int num_heads = 8;     // coarse attention heads (coarse_dim % num_heads == 0)
  int num_layers = 4;    // coarse encoder layers, alternating self, cross, self, cross, ...
  int fine_window = 5;   // w, odd, in fine (1/2) pixels
  int fine_layers = 2;   // fine encoder layers (self, cross, ...)
  int fine_heads = 4;
  int repeatability_hidden = 64;
  double temperature = 0.1;  // cosine similarity / temperature before the dual-softmax
  // LoFTR's absolute sinusoidal encoding before the coarse encoder. With it, a model trained from
  // scratch on aligned LiDAR/camera pairs learns to match cells by position ("same cell as the
  // prior") long before content; without it the coarse stage (convolutions + attention) cannot
  // see absolute position, so it must match by content. Files without the key: true.
  bool positional_encoding = true;

  static LearnedModelConfig Cpu();    // coarse 128 / fine 64, 4 layers, no positional encoding
  static LearnedModelConfig Paper();  // LoFTR sizes: 128/196/256, fine 128, 8 layers
  static LearnedModelConfig Tiny();   // for unit tests
  // ALIKE-N (c 16/32/64/128, descriptors 128) or ALIKE-T (8/16/32/64, 64) backbones, 4 coarse
  // attention layers, no positional encoding: the pretrained start (InitFromAlike).
  static LearnedModelConfig AlikeN();
  static LearnedModelConfig AlikeT();
  void Check() const;  // throws std::invalid_argument naming the field
  std::string ToJson() const;
  // Throws std::invalid_argument "source: field: problem" (unknown keys are errors).
  static LearnedModelConfig FromJson(const std::string& json_text, const std::string& source);
  bool operator==(const LearnedModelConfig& other) const { return ToJson() == other.ToJson(); }
};

// Linear attention layer of LoFTR: message = merge(attention(q(x), k(src), v(src))), then
// x + norm2(mlp([x, norm1(message)])).
class LinearAttentionLayerImpl : public torch::nn::Module {
 public:
  LinearAttentionLayerImpl(int dim, int heads);
  torch::Tensor forward(const torch::Tensor& x,
                        const torch::Tensor& source);  // [N, L, C], [N, S, C]

 private:
  int heads_;
  torch::nn::Linear q_{nullptr}, k_{nullptr}, v_{nullptr}, merge_{nullptr};
  torch::nn::Sequential mlp_{nullptr};
  torch::nn::LayerNorm norm1_{nullptr}, norm2_{nullptr};
};
TORCH_MODULE(LinearAttentionLayer);

// Interleaved self / cross layers ("self" on even indices, "cross" on odd ones).
class AttentionEncoderImpl : public torch::nn::Module {
 public:
  AttentionEncoderImpl(int dim, int heads, int num_layers);
  void forward(torch::Tensor* f0, torch::Tensor* f1);  // in place, [N, L, C] and [N, S, C]
  // The first (self) layer on one side: it depends on that side alone (f itself without layers).
  torch::Tensor FirstSelf(const torch::Tensor& f) {
    return layers_.empty() ? f : layers_[0]->forward(f, f);
  }
  // forward() for an f1 that FirstSelf already went through (f0 has not): the same result.
  void ForwardAfterFirstSelf1(torch::Tensor* f0, torch::Tensor* f1);

 private:
  void Run(torch::Tensor* f0, torch::Tensor* f1, bool first_self1_done);
  std::vector<LinearAttentionLayer> layers_;
};
TORCH_MODULE(AttentionEncoder);

// Single-channel ResNet-FPN: returns {coarse [N, coarse_dim, H/8, W/8], fine [N, fine_dim, H/2,
// W/2]}.
class BackboneImpl : public torch::nn::Module {
 public:
  explicit BackboneImpl(const LearnedModelConfig& config);
  // {coarse 1/8, fine 1/2} maps; with_fine false: the fine map is left undefined (the FPN's
  // 1/4 and 1/2 levels are not computed: the coarse map does not depend on them).
  std::pair<torch::Tensor, torch::Tensor> forward(const torch::Tensor& image,
                                                  bool with_fine = true);

 private:
  torch::nn::Sequential stem_{nullptr}, layer1_{nullptr}, layer2_{nullptr}, layer3_{nullptr};
  torch::nn::Conv2d out3_{nullptr}, out2_{nullptr}, out1_{nullptr};
  torch::nn::Sequential smooth2_{nullptr}, smooth1_{nullptr};
};
TORCH_MODULE(Backbone);

// The ALIKE network for one channel: block1 (two 3x3 conv + ReLU, c1, full resolution), max-pool
// 2, block2 (ResNet basic block c1 -> c2 with a 1x1 projection, 1/2), max-pool 4, block3 (c3,
// 1/8), max-pool 4, block4 (c4, 1/32); aggregation conv1..conv4 (1x1 to dim / 4 each, ReLU) and
// the descriptor head convhead2 (1x1, dim / 4 * 4 -> dim + 1; the last channel is ALIKE's score
// map, unused). Where ALIKE upsamples the four maps to full resolution, this evaluates the head
// at the two resolutions the matcher needs: coarse = the head on the four maps brought to 1/8
// (average pooling of the finer, bilinear upsampling of the coarser), L2-normalized as ALIKE's
// descriptors; fine = the head at 1/2. BatchNorm is folded into the convolutions' biases, so the
// weights are parameters only. Returns {coarse [N, dim, H/8, W/8], fine [N, dim, H/2, W/2]}.
// ALIKE's ConvBlock (residual = false: conv-ReLU-conv-ReLU) or ResBlock (conv-ReLU-conv, plus the
// 1x1 projection "downsample" of the input, ReLU); 3x3 convolutions with biases (folded BN).
class AlikeBlockImpl : public torch::nn::Module {
 public:
  AlikeBlockImpl(int in, int out, bool residual);
  torch::Tensor forward(const torch::Tensor& x);

 private:
  torch::nn::Conv2d conv1_{nullptr}, conv2_{nullptr}, downsample_{nullptr};
};
TORCH_MODULE(AlikeBlock);

class AlikeBackboneImpl : public torch::nn::Module {
 public:
  explicit AlikeBackboneImpl(const LearnedModelConfig& config);
  // with_fine false: the fine descriptors are left undefined (as BackboneImpl::forward).
  std::pair<torch::Tensor, torch::Tensor> forward(const torch::Tensor& image,
                                                  bool with_fine = true);

 private:
  AlikeBlock block1_{nullptr}, block2_{nullptr}, block3_{nullptr}, block4_{nullptr};
  torch::nn::Conv2d agg1_{nullptr}, agg2_{nullptr}, agg3_{nullptr}, agg4_{nullptr};
  torch::nn::Conv2d head_{nullptr};
  int dim_ = 0;
};
TORCH_MODULE(AlikeBackbone);

// Coarse stage output for a batch of N pairs, L = (H/8)(W/8) LiDAR cells, S camera cells.
struct CoarseOutput {
  int grid_h = 0, grid_w = 0;      // both inputs have the same size
  torch::Tensor feat_c0, feat_c1;  // enhanced coarse features [N, L, C], [N, S, C]
  torch::Tensor feat_f0, feat_f1;  // fine maps [N, Cf, H/2, W/2] (undefined: coarse only)
  torch::Tensor repeatability;     // S_rep [N, L] in (0, 1)
  torch::Tensor confidence;        // S = P_c * S_rep row-wise [N, L, S] (Eq. 3)
};

struct CoarseMatches {
  torch::Tensor b, i, j;     // int64 [M]: pair, LiDAR cell, camera cell
  torch::Tensor confidence;  // float [M], S(i, j)
};

struct FineOutput {
  torch::Tensor offset;    // [M, 2] soft-argmax (x, y) in [-1, 1] of the w x w camera window
  torch::Tensor variance;  // [M] summed variance of the heatmap (x and y), normalized units
};

class LearnedModelImpl : public torch::nn::Module {
 public:
  explicit LearnedModelImpl(const LearnedModelConfig& config);
  const LearnedModelConfig& config() const { return config_; }

  CoarseOutput ForwardCoarse(const torch::Tensor& lidar, const torch::Tensor& camera);
  // The camera branch alone ({coarse, fine} backbone maps), and the coarse stage from it: a query
  // matched against several renders runs its backbone once. with_fine false: the fine map is
  // undefined (not computed; a matcher without the fine stage needs only the coarse one), and
  // ForwardCoarse from such features encodes the LiDAR side without its fine map too
  // (CoarseOutput::feat_f0 / feat_f1 undefined; ForwardFine then throws). The coarse output is
  // the same either way.
  std::pair<torch::Tensor, torch::Tensor> EncodeCamera(const torch::Tensor& camera,
                                                       bool with_fine = true);
  CoarseOutput ForwardCoarse(const torch::Tensor& lidar,
                             const std::pair<torch::Tensor, torch::Tensor>& camera_features);
  // The LiDAR branch alone, and the coarse stage from the two sides' backbone maps whichever
  // branch made them: self-supervised training matches a camera image with a warped copy of
  // itself through the camera branch on both sides (and a render with a warped render through the
  // LiDAR branch); the repeatability head reads side 0.
  std::pair<torch::Tensor, torch::Tensor> EncodeLidar(const torch::Tensor& lidar,
                                                      bool with_fine = true);
  CoarseOutput ForwardCoarseFeatures(const std::pair<torch::Tensor, torch::Tensor>& features0,
                                     const std::pair<torch::Tensor, torch::Tensor>& features1);
  // The camera side of the coarse stage as far as it depends on the camera alone: its backbone
  // maps and its coarse tokens after the encoder's first (self) layer. A query matched against
  // many renders prepares it once per input size (and band); ForwardCoarse from it gives the
  // same output as from the maps, without that layer's camera-side pass per render.
  struct PreparedCamera {
    std::pair<torch::Tensor, torch::Tensor> features;  // EncodeCamera's {coarse, fine} maps
    torch::Tensor tokens;                              // [N, S, C] after the first self layer
  };
  PreparedCamera PrepareCamera(const std::pair<torch::Tensor, torch::Tensor>& camera_features);
  CoarseOutput ForwardCoarse(const torch::Tensor& lidar, const PreparedCamera& camera);
  // Fine refinement of the given matches (b, i, j index the coarse grids of `coarse`).
  FineOutput ForwardFine(const CoarseOutput& coarse, const torch::Tensor& b, const torch::Tensor& i,
                         const torch::Tensor& j);
  // Full-resolution pixels per unit of FineOutput::offset: (w / 2) fine pixels of 2 px.
  double FineOffsetScalePx() const { return 2.0 * (config_.fine_window / 2); }

 private:
  std::pair<torch::Tensor, torch::Tensor> Encode(int branch, const torch::Tensor& image,
                                                 bool with_fine);
  // [N, C, H, W] coarse map -> [N, H W, C] encoder tokens (with the positional encoding when the
  // config has it).
  torch::Tensor CoarseTokens(const torch::Tensor& coarse_map) const;
  // The coarse stage from both sides' maps; camera_tokens (may be undefined): side 1's tokens
  // after the encoder's first layer (PrepareCamera).
  CoarseOutput ForwardCoarseTokens(const std::pair<torch::Tensor, torch::Tensor>& features0,
                                   const std::pair<torch::Tensor, torch::Tensor>& features1,
                                   const torch::Tensor& camera_tokens);

  LearnedModelConfig config_;
  Backbone backbone0_{nullptr}, backbone1_{nullptr};  // LiDAR intensity, gray camera
  AlikeBackbone alike0_{nullptr}, alike1_{nullptr};   // the same, config.backbone == "alike"
  AttentionEncoder coarse_encoder_{nullptr}, fine_encoder_{nullptr};
  torch::nn::Sequential repeatability_head_{nullptr};
  torch::nn::Linear fine_down_{nullptr}, fine_merge_{nullptr};
};
TORCH_MODULE(LearnedModel);

// ---- Pieces with their own contracts (exposed for tests).

// LoFTR's sinusoidal 2D encoding added to [N, C, H, W] features (C % 4 == 0).
torch::Tensor AddPositionalEncoding(const torch::Tensor& features);
// Eq. 2: P_c(i, j) = softmax_j(sim(i, .)) * softmax_i(sim(., j)) of sim [N, L, S].
torch::Tensor DualSoftmax(const torch::Tensor& similarity);
// Eq. 3: S(i, j) = P_c(i, j) * S_rep(i), P_c [N, L, S], S_rep [N, L].
torch::Tensor ScaleByRepeatability(const torch::Tensor& p_c, const torch::Tensor& repeatability);
// Eq. 4: (i, j) with S(i, j) the maximum of its row and of its column and S(i, j) >= threshold
// (at most one per row: its first maximum on ties).
CoarseMatches MutualNearestNeighbours(const torch::Tensor& confidence, double threshold);
// Of the candidates (indices into `confidence`, float [M]), those with confidence >= threshold;
// when fewer than min_count reach it, the min_count most confident candidates of positive
// confidence (a render unlike the training data, e.g. of a sparser or another LiDAR, scores
// lower everywhere, and a fixed threshold then leaves no match at all). Ascending indices.
std::vector<int64_t> SelectByConfidence(const torch::Tensor& confidence,
                                        std::vector<int64_t> candidates, double threshold,
                                        int min_count);
// Soft-argmax of heatmap logits [M, w, w] over the grid [-1, 1]^2: offset (x, y) and the summed
// variance var_x + var_y.
FineOutput SoftArgmaxWithVariance(const torch::Tensor& logits);

// ---- Losses (paper Sec. "Supervision"); all return scalars.
// L_c = -mean log S(b, i, j) over the ground-truth matches (S clamped to >= 1e-6). 0 when empty.
torch::Tensor CoarseLoss(const torch::Tensor& confidence, const torch::Tensor& b,
                         const torch::Tensor& i, const torch::Tensor& j);
// L_f = sum_k w_k ||pred_k - gt_k||_2 / sum_k w_k with w_k = 1 / variance_k (detached), i.e. the
// paper's 1/tau^2 weighting normalized to mean 1. Rows with |gt| > 1 (outside the window) are
// ignored; 0 when none is left.
torch::Tensor FineLoss(const FineOutput& fine, const torch::Tensor& gt_offset);
// L_r = BCE(S_rep, S_rep^gt), mean over all cells (probabilities clamped to [1e-6, 1 - 1e-6]).
torch::Tensor RepeatabilityLoss(const torch::Tensor& repeatability, const torch::Tensor& gt);

// ---- Weights file (format above).
// Writes `model`'s parameters atomically (temporary file + rename). metadata_json: a JSON object.
void SaveLearnedWeights(const std::string& path, LearnedModel& model,
                        const std::string& metadata_json = "{}");
// Builds the model from the file's config and loads its tensors. *metadata_json (may be null)
// receives the metadata object. Throws std::runtime_error naming the file (and the tensor).
LearnedModel LoadLearnedModel(const std::string& path, std::string* metadata_json = nullptr);
// Loads into an existing model; the file's config must equal model->config().
void LoadLearnedWeights(const std::string& path, LearnedModel& model);

// ---- Pretrained start.
// Loads an ALIKE checkpoint (../shared/weights/alike_{n,t}.pt: a plain {name: tensor} dict saved
// by torch.save, read with torch::pickle_load) into both backbones of an "alike" model, as the
// paper starts both branches from one pretrained network. Name mapping (ALIKE -> ours, in
// backbone0 and backbone1): blockK.convM + blockK.bnM -> blockK.convM (BatchNorm folded into
// weight and bias: w * g / sqrt(v + 1e-5), b' = beta - mean * g / sqrt(v + 1e-5)),
// blockK.downsample
// -> blockK.downsample, convK -> aggK, convhead2 -> head; block1.conv1's RGB weights are summed
// over the input channels (a gray image replicated to RGB). The coarse encoder's layers start as
// the identity (their output norm's gain and bias zeroed), so the pretrained descriptors reach
// the dual-softmax unchanged at step 0. Throws std::runtime_error naming the file and the tensor
// (missing, wrong shape, unreadable file) and std::invalid_argument for a model of another
// backbone or widths. Returns the number of tensors read.
int InitFromAlike(const std::string& path, LearnedModel& model);

}  // namespace camreloc
