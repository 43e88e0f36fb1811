// Small statistics over samples, shared by the eval, calibration and tracking summaries.
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

namespace camreloc {

// The median (the mean of the middle two for an even count); NaN for no samples.
inline double Median(std::vector<double> v) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// The mean; NaN for no samples.
inline double Mean(const std::vector<double>& v) {
  if (v.empty()) return NAN;
  double s = 0.0;
  for (const double x : v) s += x;
  return s / v.size();
}

// The root mean square; NaN for no samples.
inline double Rms(const std::vector<double>& v) {
  if (v.empty()) return NAN;
  double s = 0.0;
  for (const double x : v) s += x * x;
  return std::sqrt(s / v.size());
}

}  // namespace camreloc
