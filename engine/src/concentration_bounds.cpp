#include "fabmap/concentration_bounds.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace fabmap {

double bennettG(double u) {
  return std::sqrt(1.0 + u * u) - 1.0 - u * std::asinh(u);
}

double inverseBennettG(double target) {
  if (!(target < 0.0)) return 0.0;
  // Bracket the root on the right: g(u) <= -u^2/2 + u^4/24 near 0 and ~ -u ln(2u) far out,
  // so doubling from sqrt(-2 target) reaches g(hi) <= target quickly.
  double hi = std::max(1.0, std::sqrt(-2.0 * target));
  while (bennettG(hi) > target) hi *= 2.0;
  // Newton from the right converges monotonically down to the root (g concave, g' = -asinh).
  double u = hi;
  for (int i = 0; i < 100; ++i) {
    const double step = (bennettG(u) - target) / std::asinh(u);  // g(u) - t <= 0, so step <= 0
    u += step;
    if (std::abs(step) <= 1e-12 * u) break;
  }
  return u;
}

double bennettTailBound(double delta, double maxAbs, double variance) {
  if (delta <= 0.0) return 1.0;
  if (maxAbs <= 0.0 || variance <= 0.0) return 0.0;
  const double u = delta * maxAbs / variance;
  return std::exp(variance / (maxAbs * maxAbs) * bennettG(u));
}

double bennettThreshold(double epsilon, double maxAbs, double variance) {
  if (maxAbs <= 0.0 || variance <= 0.0) return 0.0;
  if (epsilon >= 1.0) return 0.0;
  const double target = std::log(epsilon) * maxAbs * maxAbs / variance;
  return inverseBennettG(target) * variance / maxAbs;
}

double hoeffdingTailBound(double delta, double sumSquaredRanges) {
  if (delta <= 0.0) return 1.0;
  if (sumSquaredRanges <= 0.0) return 0.0;
  return std::exp(-delta * delta / (2.0 * sumSquaredRanges));
}

double hoeffdingThreshold(double epsilon, double sumSquaredRanges) {
  if (sumSquaredRanges <= 0.0 || epsilon >= 1.0) return 0.0;
  return std::sqrt(2.0 * sumSquaredRanges * -std::log(epsilon));
}

}  // namespace fabmap
