#pragma once
// Order statistics of timings, shared by the commands that report them.

#include <algorithm>
#include <cmath>
#include <vector>

namespace fabmap::cli {

// The q-quantile with linear interpolation between order statistics; NaN when empty.
inline double quantile(std::vector<double> v, double q) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const auto i = static_cast<std::size_t>(pos);
  return i + 1 < v.size() ? v[i] + (pos - static_cast<double>(i)) * (v[i + 1] - v[i]) : v[i];
}

// The median; 0 when empty (reports print it as a number).
inline double median(const std::vector<double>& v) {
  return v.empty() ? 0.0 : quantile(v, 0.5);
}

}  // namespace fabmap::cli
