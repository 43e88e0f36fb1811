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

CorrelationImage::CorrelationImage(const cv::Mat& image) {
  if (image.depth() != CV_32F || image.channels() > 4 || image.empty())
    throw std::invalid_argument(
        "CorrelationImage: the image must be a non-empty CV_32F matrix with 1-4 channels");
  // One spare row: the kernel reads up to 7 floats past a window's last row (times the
  // template's zero padding).
  cv::Mat padded(image.rows + 1, image.cols, image.type(), cv::Scalar::all(0.0));
  image_ = padded.rowRange(0, image.rows);
  const int row_floats = image.cols * image.channels();
  for (int y = 0; y < image.rows; ++y) {
    const float* src = image.ptr<float>(y);
    float* dst = image_.ptr<float>(y);
    for (int k = 0; k < row_floats; ++k) dst[k] = std::isfinite(src[k]) ? src[k] : 0.0f;
  }
  cv::integral(image_, sum_, sq_sum_, CV_64F, CV_64F);
}

void CorrelationCoefficientNormed(const CorrelationImage& image, const cv::Rect& window,
                                  const cv::Mat& templ, cv::Mat* result) {
  const cv::Mat& full = image.image();
  const int channels = full.channels();
  if (templ.type() != full.type())
    throw std::invalid_argument(
        "CorrelationCoefficientNormed: the template's type differs from the image's");
  if ((window & cv::Rect(0, 0, full.cols, full.rows)) != window)
    throw std::invalid_argument("CorrelationCoefficientNormed: the window leaves the image");
  if (templ.empty() || templ.rows > window.height || templ.cols > window.width)
    throw std::invalid_argument("CorrelationCoefficientNormed: template " +
                                std::to_string(templ.cols) + "x" + std::to_string(templ.rows) +
                                " does not fit the image " + std::to_string(window.width) + "x" +
                                std::to_string(window.height));
  const int th = templ.rows, tw = templ.cols, row_len = tw * channels;
  const int padded_len = (row_len + 7) / 8 * 8;
  const int out_rows = window.height - th + 1, out_cols = window.width - tw + 1;
  result->create(out_rows, out_cols, CV_32F);

  // The template with its per-channel means removed (the window means then drop out of the
  // numerator), each row zero-padded to padded_len.
  double mean[4] = {0.0, 0.0, 0.0, 0.0};
  for (int y = 0; y < th; ++y) {
    const float* row = templ.ptr<float>(y);
    for (int k = 0; k < row_len; ++k) mean[k % channels] += row[k];
  }
  for (int c = 0; c < channels; ++c) mean[c] /= static_cast<double>(th) * tw;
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
  if (!(templ_norm >= DBL_EPSILON)) {  // OpenCV's convention for a constant template
    result->setTo(1.0);
    return;
  }
  CorrelateRows(t.data(), th, padded_len, full.ptr<float>(window.y) + window.x * channels,
                full.step1(), channels, out_rows, out_cols, result->ptr<float>(), result->step1());

  const double n = static_cast<double>(th) * tw;
  for (int v = 0; v < out_rows; ++v) {
    float* out = result->ptr<float>(v);
    for (int u = 0; u < out_cols; ++u) {
      double variance = 0.0;  // the window's, summed over channels, times n
      for (int c = 0; c < channels; ++c) {
        const int y = window.y + v, x = window.x + u;
        const double s = BoxSum(image.sum(), channels, c, y, x, th, tw);
        variance += BoxSum(image.sq_sum(), channels, c, y, x, th, tw) - s * s / n;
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

void CorrelationCoefficientNormed(const cv::Mat& image, const cv::Mat& templ, cv::Mat* result) {
  // CorrelationImage checks the image, the windowed call the template against it.
  CorrelationCoefficientNormed(CorrelationImage(image), cv::Rect(0, 0, image.cols, image.rows),
                               templ, result);
}

}  // namespace camreloc
