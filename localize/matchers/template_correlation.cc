#include "localize/matchers/template_correlation.h"

#include <cfloat>
#include <cmath>
#include <cstring>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace camreloc {
namespace {

// Sum over a window of an integral image (CV_64F, `channels` interleaved) for channel c.
inline double BoxSum(const cv::Mat& integral, int channels, int c, int y, int x, int h, int w) {
  const double* top = integral.ptr<double>(y);
  const double* bottom = integral.ptr<double>(y + h);
  return bottom[(x + w) * channels + c] - bottom[x * channels + c] - top[(x + w) * channels + c] +
         top[x * channels + c];
}

using Floats4 = float __attribute__((vector_size(16)));
using Floats8 = float __attribute__((vector_size(32)));

// out(v, u) = sum over the template's rows y of dot(t row y, image row v + y from float u *
// channels), rows of `row_len` floats (a multiple of 8: the template is zero-padded, the image
// has that many floats past each window). Four placements at a time share the template's loads
// and keep four independent sums in flight. `Floats` is the vector type (4 or 8 lanes); always
// inlined, so that each caller below compiles it for its own instruction set.
template <typename Floats>
__attribute__((always_inline)) inline void CorrelateRowsWith(const float* t, int t_rows,
                                                             int row_len, const float* image,
                                                             std::size_t image_step, int channels,
                                                             int out_rows, int out_cols, float* out,
                                                             std::size_t out_step) {
  constexpr int kLanes = sizeof(Floats) / sizeof(float);
  // Unaligned loads; the vector goes out through a reference (a vector return value would be
  // compiled for the baseline ABI).
  const auto load = [](const float* p, Floats* v) { std::memcpy(v, p, sizeof(*v)); };
  const auto sum = [](const Floats& v) {
    float total = 0.0f;
    for (int i = 0; i < kLanes; ++i) total += v[i];
    return total;
  };
  for (int v = 0; v < out_rows; ++v) {
    int u = 0;
    for (; u + 4 <= out_cols; u += 4) {
      Floats s0 = {}, s1 = {}, s2 = {}, s3 = {};
      for (int y = 0; y < t_rows; ++y) {
        const float* a = t + static_cast<std::size_t>(y) * row_len;
        const float* b = image + (v + y) * image_step + static_cast<std::size_t>(u) * channels;
        for (int k = 0; k < row_len; k += kLanes) {
          Floats ta, b0, b1, b2, b3;
          load(a + k, &ta);
          load(b + k, &b0);
          load(b + channels + k, &b1);
          load(b + 2 * channels + k, &b2);
          load(b + 3 * channels + k, &b3);
          s0 += ta * b0;
          s1 += ta * b1;
          s2 += ta * b2;
          s3 += ta * b3;
        }
      }
      float* o = out + v * out_step + u;
      o[0] = sum(s0);
      o[1] = sum(s1);
      o[2] = sum(s2);
      o[3] = sum(s3);
    }
    for (; u < out_cols; ++u) {
      Floats s0 = {};
      for (int y = 0; y < t_rows; ++y) {
        const float* a = t + static_cast<std::size_t>(y) * row_len;
        const float* b = image + (v + y) * image_step + static_cast<std::size_t>(u) * channels;
        for (int k = 0; k < row_len; k += kLanes) {
          Floats ta, b0;
          load(a + k, &ta);
          load(b + k, &b0);
          s0 += ta * b0;
        }
      }
      out[v * out_step + u] = sum(s0);
    }
  }
}

void CorrelateRowsBaseline(const float* t, int t_rows, int row_len, const float* image,
                           std::size_t image_step, int channels, int out_rows, int out_cols,
                           float* out, std::size_t out_step) {
  CorrelateRowsWith<Floats4>(t, t_rows, row_len, image, image_step, channels, out_rows, out_cols,
                             out, out_step);
}

#if defined(__GNUC__) && defined(__x86_64__)
#define CAMRELOC_HAVE_AVX2_KERNEL 1
__attribute__((target("avx2,fma"))) void CorrelateRowsAvx2(const float* t, int t_rows, int row_len,
                                                           const float* image,
                                                           std::size_t image_step, int channels,
                                                           int out_rows, int out_cols, float* out,
                                                           std::size_t out_step) {
  CorrelateRowsWith<Floats8>(t, t_rows, row_len, image, image_step, channels, out_rows, out_cols,
                             out, out_step);
}
#endif

// The 8-lane kernel where the CPU has AVX2 and FMA (checked once), the 4-lane one elsewhere.
void CorrelateRows(const float* t, int t_rows, int row_len, const float* image,
                   std::size_t image_step, int channels, int out_rows, int out_cols, float* out,
                   std::size_t out_step) {
#ifdef CAMRELOC_HAVE_AVX2_KERNEL
  static const bool avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  if (avx2) {
    CorrelateRowsAvx2(t, t_rows, row_len, image, image_step, channels, out_rows, out_cols, out,
                      out_step);
    return;
  }
#endif
  CorrelateRowsBaseline(t, t_rows, row_len, image, image_step, channels, out_rows, out_cols, out,
                        out_step);
}

}  // namespace

void CorrelationCoefficientNormed(const cv::Mat& image, const cv::Mat& templ, cv::Mat* result) {
  const int channels = image.channels();
  if (image.depth() != CV_32F || templ.type() != image.type() || channels > 4)
    throw std::invalid_argument(
        "CorrelationCoefficientNormed: image and template must be CV_32F with 1-4 channels, of "
        "the same type");
  if (templ.empty() || templ.rows > image.rows || templ.cols > image.cols)
    throw std::invalid_argument("CorrelationCoefficientNormed: template " +
                                std::to_string(templ.cols) + "x" + std::to_string(templ.rows) +
                                " does not fit the image " + std::to_string(image.cols) + "x" +
                                std::to_string(image.rows));
  const int th = templ.rows, tw = templ.cols, row_len = tw * channels;
  const int padded_len = (row_len + 7) / 8 * 8;
  const int out_rows = image.rows - th + 1, out_cols = image.cols - tw + 1;
  result->create(out_rows, out_cols, CV_32F);

  // The template with its per-channel means removed: the window means then drop out of the
  // numerator.
  const cv::Scalar mean = cv::mean(templ);
  std::vector<float> t(static_cast<std::size_t>(th) * padded_len, 0.0f);
  double templ_sq = 0.0;
  for (int y = 0; y < th; ++y) {
    const float* row = templ.ptr<float>(y);
    for (int k = 0; k < row_len; ++k) {
      const float value = row[k] - static_cast<float>(mean[k % channels]);
      t[static_cast<std::size_t>(y) * padded_len + k] = value;
      templ_sq += static_cast<double>(value) * value;
    }
  }
  const double templ_norm = std::sqrt(templ_sq);
  if (templ_norm < DBL_EPSILON) {  // OpenCV's convention for a constant template
    result->setTo(1.0);
    return;
  }
  // The image, each row followed by the template's padding (zeros), non-finite values zeroed.
  const std::size_t image_step =
      static_cast<std::size_t>(image.cols) * channels + (padded_len - row_len);
  std::vector<float> padded(image_step * image.rows, 0.0f);
  for (int y = 0; y < image.rows; ++y) {
    const float* row = image.ptr<float>(y);
    float* dst = padded.data() + y * image_step;
    for (int k = 0; k < image.cols * channels; ++k) dst[k] = std::isfinite(row[k]) ? row[k] : 0.0f;
  }
  CorrelateRows(t.data(), th, padded_len, padded.data(), image_step, channels, out_rows, out_cols,
                result->ptr<float>(), result->step1());

  cv::Mat sum, sq_sum;
  cv::integral(image, sum, sq_sum, CV_64F, CV_64F);
  const double n = static_cast<double>(th) * tw;
  for (int v = 0; v < out_rows; ++v) {
    float* out = result->ptr<float>(v);
    for (int u = 0; u < out_cols; ++u) {
      double variance = 0.0;  // the window's, summed over channels, times n
      for (int c = 0; c < channels; ++c) {
        const double s = BoxSum(sum, channels, c, v, u, th, tw);
        variance += BoxSum(sq_sum, channels, c, v, u, th, tw) - s * s / n;
      }
      const double num = out[u], denom = std::sqrt(std::max(variance, 0.0)) * templ_norm;
      // OpenCV's guard against windows without variance (rounding can put |num| above denom).
      if (std::abs(num) < denom)
        out[u] = static_cast<float>(num / denom);
      else if (std::abs(num) < denom * 1.125)
        out[u] = num > 0 ? 1.0f : -1.0f;
      else
        out[u] = 0.0f;
    }
  }
}

}  // namespace camreloc
