#include "localize/learned/learned_matcher.h"

#include <torch/version.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "localize/learned/learned_model.h"
#include "localize/matcher.h"
#include "map/render/intensity_normalization.h"
#include "map/render/renderer.h"

namespace camreloc {
namespace {

int RoundTo8(double v) { return std::max(8, static_cast<int>(std::lround(v / 8.0)) * 8); }

// Width (px at scale 1) of the reference camera (LocalizerOptions::reference_focal_px 720: KITTI's
// 1242 px wide cameras), whose views the network sees at input_width.
constexpr double kReferenceWidthPx = 1242.0;
constexpr double kReferenceAspect = 1242.0 / 375.0;  // its width / height

// [1, 1, H, W] float tensor of a CV_32F image (copied).
torch::Tensor ToTensor(const cv::Mat& image32f) {
  cv::Mat c = image32f.isContinuous() ? image32f : image32f.clone();
  return torch::from_blob(c.data, {1, 1, c.rows, c.cols}, torch::kFloat32).clone();
}

class LearnedMatcher : public Matcher {
 public:
  explicit LearnedMatcher(const LearnedMatcherOptions& options) : options_(options) {
    std::string metadata;
    model_ = LoadLearnedModel(options.model_path, &metadata);
    model_->eval();
    threshold_ = options.coarse_threshold >= 0.0 ? options.coarse_threshold
                                                 : RecommendedThreshold(metadata, 0.2);
    use_fine_ = options.use_fine >= 0 ? options.use_fine > 0 : RecommendedUseFine(metadata);
    const nlohmann::json j = nlohmann::json::parse(metadata, nullptr, false);
    if (j.is_discarded() || !j.is_object()) return;
    if (j.contains("verdict"))
      verdict_ = VerdictFromJson(j["verdict"].dump(), options.model_path + ": metadata.verdict");
    if (j.contains("finish_verdicts") && j["finish_verdicts"].is_object()) {
      for (const auto& [type, v] : j["finish_verdicts"].items()) {
        finish_verdicts_[type] =
            VerdictFromJson(v.dump(), options.model_path + ": metadata.finish_verdicts." + type);
      }
    }
    const nlohmann::json inference = Inference(metadata);
    if (inference.contains("finish_matcher") && inference["finish_matcher"].is_string())
      finish_ = inference["finish_matcher"].get<std::string>();
  }
  // metadata.verdict of the weights file (the verdict calibrated for these weights), or
  // metadata.finish_verdicts.<type> for estimates finished by that matcher.
  std::optional<VerdictOptions> CalibratedVerdict(const std::string& finished_by) const override {
    if (finished_by.empty()) return verdict_;
    const auto it = finish_verdicts_.find(finished_by);
    if (it == finish_verdicts_.end()) return std::nullopt;
    return it->second;
  }
  // metadata.inference.finish_matcher.
  std::string RecommendedFinish() const override { return finish_; }
  std::string name() const override { return "learned"; }
  // Half a coarse cell of the network input, in view pixels: a cell anchor on an empty pixel
  // lifts through the cell's nearest point.
  double LiftRadiusPx(const RenderedView& view, const MatchRequest& request) const override {
    return 4.0 * view.camera.width / InputWidth(view.camera.width, request);
  }
  // In network input pixels: the fine stage ~1; the 3 x 3 expectation ~2; a bare cell anchor is
  // uniform over the 8 px cell (8 / sqrt(12)).
  double MatchNoisePx(const RenderedView& view, const MatchRequest& request) const override {
    const double input_px = use_fine_ ? 1.0 : options_.coarse_subcell ? 2.0 : 2.3;
    return input_px * view.camera.width / InputWidth(view.camera.width, request);
  }

  std::vector<Match> FindMatches(const RenderedView& view, const cv::Mat& query_gray,
                                 const MatchRequest& request) const override {
    return MatchEncoded(view, *Encode(query_gray), request);
  }
  std::shared_ptr<const PreparedQuery> Prepare(const cv::Mat& query_gray) const override {
    return Encode(query_gray);
  }
  std::vector<Match> FindMatchesPrepared(const RenderedView& view, const PreparedQuery& query,
                                         const MatchRequest& request) const override {
    const auto* prepared = dynamic_cast<const EncodedQuery*>(&query);
    if (!prepared) return FindMatches(view, query.gray, request);
    return MatchEncoded(view, *prepared, request);
  }

 private:
  // The query and its camera side, prepared once per network input size and band of rows on
  // first use (the size follows the request: MatchRequest::focal_factor, scale; the band the
  // view: BandRows).
  struct EncodedQuery : PreparedQuery {
    int width = 0, height = 0;  // the query image's size
    mutable std::mutex mutex;
    // {w, h} -> the camera branch's maps of the whole input
    mutable std::map<std::pair<int, int>, std::pair<torch::Tensor, torch::Tensor>> features;
    // {w, h, y0, rows} -> the maps of that band and its tokens after the first attention layer
    mutable std::map<std::array<int, 4>, LearnedModelImpl::PreparedCamera> cameras;
  };
  // Network input width of a view `width` pixels wide: input_width for a camera like the
  // reference (request.focal_factor 1); else the view keeps the reference camera's pixels per
  // degree at the network input (input_width over the reference width at request.scale).
  int InputWidth(int width, const MatchRequest& request) const {
    if (request.focal_factor == 1.0 || !(request.scale > 0.0))
      return RoundTo8(options_.input_width);
    const double w = width * options_.input_width / (kReferenceWidthPx * request.scale);
    return RoundTo8(std::clamp(w, 64.0, 4096.0));
  }
  std::pair<int, int> InputSize(int width, int height, const MatchRequest& request) const {
    const int w = InputWidth(width, request);
    return {w, RoundTo8(static_cast<double>(height) * w / width)};
  }
  static std::shared_ptr<const EncodedQuery> Encode(const cv::Mat& query_gray) {
    if (query_gray.channels() != 1)
      throw std::invalid_argument("LearnedMatcher: query must be single channel");
    auto q = std::make_shared<EncodedQuery>();
    q->gray = query_gray;
    q->width = query_gray.cols;
    q->height = query_gray.rows;
    return q;
  }
  // The query's camera side at input size w x h, input rows [y0, y0 + rows) (prepared on the
  // first request of that size and band; the backbone runs once per size).
  LearnedModelImpl::PreparedCamera Camera(const EncodedQuery& query, int w, int h, int y0,
                                          int rows) const {
    std::lock_guard<std::mutex> lock(query.mutex);
    const std::array<int, 4> key{w, h, y0, rows};
    const auto found = query.cameras.find(key);
    if (found != query.cameras.end()) return found->second;
    torch::NoGradGuard no_grad;
    auto it = query.features.find({w, h});
    if (it == query.features.end()) {
      // Without the fine stage only the coarse maps are computed, on both sides (the LiDAR side
      // follows the camera's features in ForwardCoarse).
      it = query.features
               .emplace(std::make_pair(w, h),
                        model_->EncodeCamera(QueryInput(query.gray, w, h), use_fine_))
               .first;
    }
    std::pair<torch::Tensor, torch::Tensor> band = it->second;
    if (rows < h) {
      band = {band.first.narrow(2, y0 / 8, rows / 8).contiguous(),
              band.second.defined() ? band.second.narrow(2, y0 / 2, rows / 2).contiguous()
                                    : torch::Tensor()};
    }
    return query.cameras.emplace(key, model_->PrepareCamera(band)).first->second;
  }
  std::vector<Match> MatchEncoded(const RenderedView& view, const EncodedQuery& query,
                                  const MatchRequest& request) const {
    if (query.width != view.camera.width || query.height != view.camera.height)
      throw std::invalid_argument("LearnedMatcher: query and view differ in size");
    const auto [w, h] = InputSize(view.camera.width, view.camera.height, request);
    const double sx = static_cast<double>(w) / view.camera.width,
                 sy = static_cast<double>(h) / view.camera.height;
    torch::NoGradGuard no_grad;
    cv::Mat measured;
    if (!view.depth.empty()) measured = view.depth > 0.0f;
    torch::Tensor lidar = LidarInput(view, measured, w, h, options_.intensity_normalization);
    // A view taller than the reference's aspect: the rows the LiDAR covers best, at that aspect.
    const auto [y0, rows] = BandRows(measured, w, h);
    if (rows < h) lidar = lidar.narrow(2, y0, rows).contiguous();
    const CoarseOutput coarse = model_->ForwardCoarse(lidar, Camera(query, w, h, y0, rows));
    const CoarseMatches m =
        SelectMatches(MutualNearestNeighbours(coarse.confidence,
                                              options_.min_coarse_matches > 0 ? 0.0 : threshold_),
                      coarse.grid_w, sx, sy, y0, request);
    torch::Tensor offset = torch::zeros({m.b.size(0), 2});
    if (use_fine_ && m.b.size(0) > 0)
      offset = model_->ForwardFine(coarse, m.b, m.i, m.j).offset;
    else if (options_.coarse_subcell && m.b.size(0) > 0)
      offset = CoarseExpectation(coarse, m) / model_->FineOffsetScalePx();
    return ToMatches(m, offset, coarse.grid_w, sx, sy, y0, request);
  }
  // View pixel of the anchor of coarse cell `cell` (input rows from y0, input scale sx, sy).
  static Eigen::Vector2d CellAnchor(int64_t cell, int grid_w, double sx, double sy, int y0) {
    return {8.0 * (cell % grid_w) / sx, (8.0 * (cell / grid_w) + y0) / sy};
  }
  // The mutual nearest neighbours `all` (of any confidence) whose cells lie within the request's
  // window (one cell of slack) and reach theta_c; when fewer than min_coarse_matches do, the
  // min_coarse_matches most confident ones in the window (positive confidence).
  CoarseMatches SelectMatches(const CoarseMatches& all, int grid_w, double sx, double sy, int y0,
                              const MatchRequest& request) const {
    const auto i = all.i.accessor<int64_t, 1>();
    const auto j = all.j.accessor<int64_t, 1>();
    std::vector<int64_t> in_window;  // indices into `all`
    const double slack = 8.0 / std::min(sx, sy);
    for (int64_t k = 0; k < all.i.size(0); ++k) {
      if (request.search_radius_px > 0.0 &&
          (CellAnchor(j[k], grid_w, sx, sy, y0) - CellAnchor(i[k], grid_w, sx, sy, y0)).norm() >
              request.search_radius_px + slack)
        continue;
      in_window.push_back(k);
    }
    const std::vector<int64_t> kept =
        SelectByConfidence(all.confidence, in_window, threshold_, options_.min_coarse_matches);
    const torch::Tensor index = torch::tensor(kept, torch::kInt64);
    CoarseMatches out;
    out.b = all.b.index_select(0, index);
    out.i = all.i.index_select(0, index);
    out.j = all.j.index_select(0, index);
    out.confidence = all.confidence.index_select(0, index);
    return out;
  }
  // Network input rows [y0, y0 + rows) the coarse stage sees (multiples of 8): all of them for a
  // view as wide as the reference (aspect >= kReferenceAspect); else a band of the reference's
  // aspect placed where the view has the most measured pixels (a LiDAR that covers a band of a
  // 4:3 image, with sky and ground the network never saw in training).
  std::pair<int, int> BandRows(const cv::Mat& measured, int w, int h) const {
    if (!options_.crop_to_band || h * kReferenceAspect <= w * 1.1 || measured.empty())
      return {0, h};
    const int rows = std::max(64, RoundTo8(w / kReferenceAspect));
    if (rows >= h) return {0, h};
    std::vector<double> count(h + 1, 0.0);  // prefix sums of measured pixels per input row
    const double sy = static_cast<double>(measured.rows) / h;
    for (int y = 0; y < h; ++y) {
      const int row = std::min(measured.rows - 1, static_cast<int>((y + 0.5) * sy));
      count[y + 1] = count[y] + cv::countNonZero(measured.row(row));
    }
    int best = 0;
    for (int y = 0; y + rows <= h; y += 8) {
      if (count[y + rows] - count[y] > count[best + rows] - count[best]) best = y;
    }
    return {best, rows};
  }
  // measured: the view's measured pixels (CV_8U), or empty.
  static torch::Tensor LidarInput(const RenderedView& view, const cv::Mat& measured, int w, int h,
                                  const IntensityNormalizationOptions& normalization) {
    cv::Mat resized;
    cv::resize(NormalizeViewIntensity(normalization, view.intensity, measured), resized,
               cv::Size(w, h), 0, 0, cv::INTER_NEAREST);
    return ToTensor(resized);
  }
  static torch::Tensor QueryInput(const cv::Mat& gray, int w, int h) {  // gray: single channel
    cv::Mat f, resized;
    gray.convertTo(f, CV_32F, gray.depth() == CV_8U ? 1.0 / 255.0 : 1.0);
    cv::resize(f, resized, cv::Size(w, h), 0, 0, cv::INTER_AREA);
    return ToTensor(resized);
  }
  // Sub-cell position of each coarse match without the fine stage: the mean camera-cell position
  // over the 3 x 3 cells around j, weighted by S(i, .), as an offset from j's anchor (input px).
  static torch::Tensor CoarseExpectation(const CoarseOutput& coarse, const CoarseMatches& m) {
    const auto conf = coarse.confidence.accessor<float, 3>();
    const auto b = m.b.accessor<int64_t, 1>();
    const auto i = m.i.accessor<int64_t, 1>();
    const auto j = m.j.accessor<int64_t, 1>();
    const int gw = coarse.grid_w, gh = coarse.grid_h;
    torch::Tensor out = torch::zeros({m.i.size(0), 2});
    auto o = out.accessor<float, 2>();
    for (int64_t k = 0; k < m.i.size(0); ++k) {
      const int jx = static_cast<int>(j[k] % gw), jy = static_cast<int>(j[k] / gw);
      double sw = 0.0, sx = 0.0, sy = 0.0;
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
          const int x = jx + dx, y = jy + dy;
          if (x < 0 || y < 0 || x >= gw || y >= gh) continue;
          const double w = conf[b[k]][i[k]][y * gw + x];
          sw += w;
          sx += w * dx;
          sy += w * dy;
        }
      }
      if (sw > 0.0) {
        o[k][0] = static_cast<float>(8.0 * sx / sw);
        o[k][1] = static_cast<float>(8.0 * sy / sw);
      }
    }
    return out;
  }

  std::vector<Match> ToMatches(const CoarseMatches& m, const torch::Tensor& offset, int grid_w,
                               double sx, double sy, int y0, const MatchRequest& request) const {
    const auto i = m.i.accessor<int64_t, 1>();
    const auto j = m.j.accessor<int64_t, 1>();
    const auto c = m.confidence.accessor<float, 1>();
    const auto o = offset.accessor<float, 2>();
    const double fine_px = model_->FineOffsetScalePx();
    std::vector<Match> matches;
    for (int64_t k = 0; k < m.i.size(0); ++k) {
      Match match;
      match.render_px = CellAnchor(i[k], grid_w, sx, sy, y0);
      match.query_px = CellAnchor(j[k], grid_w, sx, sy, y0) +
                       Eigen::Vector2d(fine_px * o[k][0] / sx, fine_px * o[k][1] / sy);
      match.confidence = std::clamp(static_cast<double>(c[k]), 0.0, 1.0);
      if (request.search_radius_px > 0.0 &&
          (match.query_px - match.render_px).norm() > request.search_radius_px)
        continue;
      matches.push_back(match);
    }
    return matches;
  }

  // metadata.inference of the weights file (an empty object when absent or malformed).
  static nlohmann::json Inference(const std::string& metadata) {
    const nlohmann::json j = nlohmann::json::parse(metadata, nullptr, false);
    if (j.is_discarded() || !j.is_object() || !j.contains("inference") ||
        !j["inference"].is_object())
      return nlohmann::json::object();
    return j["inference"];
  }
  // inference.coarse_threshold, if it is a number in [0, 1].
  static double RecommendedThreshold(const std::string& metadata, double fallback) {
    const nlohmann::json inference = Inference(metadata);
    if (!inference.contains("coarse_threshold") || !inference["coarse_threshold"].is_number())
      return fallback;
    const double t = inference["coarse_threshold"].get<double>();
    return t >= 0.0 && t <= 1.0 ? t : fallback;
  }
  // inference.use_fine, if it is a boolean; else true.
  static bool RecommendedUseFine(const std::string& metadata) {
    const nlohmann::json inference = Inference(metadata);
    return !inference.contains("use_fine") || !inference["use_fine"].is_boolean() ||
           inference["use_fine"].get<bool>();
  }

  LearnedMatcherOptions options_;
  mutable LearnedModel model_{nullptr};
  double threshold_ = 0.2;
  bool use_fine_ = true;
  std::optional<VerdictOptions> verdict_;
  std::map<std::string, VerdictOptions> finish_verdicts_;
  std::string finish_;
};

}  // namespace

std::unique_ptr<Matcher> CreateLearnedMatcher(const LearnedMatcherOptions& options) {
  options.Check();
  return std::make_unique<LearnedMatcher>(options);
}

void LearnedMatcherOptions::Check() const {
  if (model_path.empty())
    throw std::invalid_argument("LearnedMatcherOptions.model_path: empty (give the weights file)");
  if (!std::isfinite(coarse_threshold) || coarse_threshold > 1.0) {
    throw std::invalid_argument(
        "LearnedMatcherOptions.coarse_threshold: must be <= 1 (negative: the weights' own)");
  }
  if (min_coarse_matches < 0)
    throw std::invalid_argument("LearnedMatcherOptions.min_coarse_matches: must be >= 0");
  if (input_width < 64 || input_width > 4096)
    throw std::invalid_argument("LearnedMatcherOptions.input_width: must be in [64, 4096]");
}

void RegisterLearnedMatcher() {
  RegisterMatcherType(
      LearnedMatcherOptions::kType,
      [](const MatcherOptions& options) {
        return CreateLearnedMatcher(options.Get<LearnedMatcherOptions>());
      },
      [](const MatcherOptions& options) { options.Get<LearnedMatcherOptions>().Check(); });
}

void AttachVerdict(const std::string& weights_in, const std::string& verdict_json,
                   const std::string& verdict_origin, const std::string& weights_out,
                   const std::string& finished_by) {
  VerdictFromJson(verdict_json, verdict_origin);  // throws naming the origin and the field
  std::string metadata;
  LearnedModel model = LoadLearnedModel(weights_in, &metadata);
  nlohmann::json meta = nlohmann::json::parse(metadata, nullptr, false);
  if (meta.is_discarded() || !meta.is_object()) meta = nlohmann::json::object();
  nlohmann::json verdict = nlohmann::json::parse(verdict_json);
  verdict["attached_from"] = verdict_origin;
  if (finished_by.empty()) {
    meta["verdict"] = verdict;
  } else {
    // "dense+prior": the verdict for dense-finished estimates of queries whose prior tilt and
    // height are known (LocalizerOptions::prior_*_sigma_*); "+map" last: of queries in maps from
    // other scans (MapSource::from_other_scans); "+sparse" last: of queries in a sparse LiDAR's
    // own scan (LocalizerOptions::sparse_ring_spacing_deg). The weights recommend dense.
    const std::size_t plus = finished_by.find('+');
    const std::string suffix = plus == std::string::npos ? "" : finished_by.substr(plus);
    const std::string with_prior = kWithPriorVerdictSuffix, from_map = kFromOtherScansVerdictSuffix,
                      sparse = kSparseScanVerdictSuffix;
    const std::vector<std::string> known = {with_prior, from_map, with_prior + from_map, sparse,
                                            with_prior + sparse};
    if (plus == 0 ||
        (!suffix.empty() && std::find(known.begin(), known.end(), suffix) == known.end())) {
      std::string list;
      for (const std::string& k : known) list += (list.empty() ? "'" : ", '") + k + "'";
      throw std::runtime_error(verdict_origin + ": finished_by '" + finished_by +
                               "': expected a matcher type, optionally with one of " + list);
    }
    meta["finish_verdicts"][finished_by] = verdict;
    if (!meta.contains("inference") || !meta["inference"].is_object())
      meta["inference"] = nlohmann::json::object();
    meta["inference"]["finish_matcher"] = finished_by.substr(0, plus);
  }
  SaveLearnedWeights(weights_out, model, meta.dump());
}

void SetLearnedMatcherThreads(int num_threads) {
  if (num_threads < 1) throw std::invalid_argument("SetLearnedMatcherThreads: must be >= 1");
  at::set_num_threads(num_threads);
}

const char* LibTorchVersion() { return TORCH_VERSION; }

}  // namespace camreloc
