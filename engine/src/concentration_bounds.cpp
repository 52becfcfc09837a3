#include "fabmap/concentration_bounds.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace fabmap {

double bennettG(double u) {
  const double root = std::sqrt(1.0 + u * u);
  return u * u / (root + 1.0) - u * std::asinh(u);  // sqrt(1+u^2) - 1 without cancellation
}

double inverseBennettG(double target) {
  if (!(target < 0.0)) return 0.0;
  if (!std::isfinite(target)) return std::numeric_limits<double>::infinity();
  // Bracket the root on the right: g(u) ~ -u^2/2 near 0 (the root lies above sqrt(-2t))
  // and ~ -u ln(2u) far out, so doubling from 2 sqrt(-2t) reaches g(hi) <= t quickly.
  double hi = 2.0 * std::sqrt(-2.0 * target);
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
  if (!std::isfinite(maxAbs) || !std::isfinite(variance))
    return std::numeric_limits<double>::infinity();
  const double target = std::log(epsilon) * maxAbs * maxAbs / variance;
  if (!std::isfinite(target)) return std::numeric_limits<double>::infinity();  // keep everyone
  return inverseBennettG(target) * variance / maxAbs;
}

double bennettH(double u) {
  return (1.0 + u) * std::log1p(u) - u;
}

double oneSidedBennettTailBound(double delta, double maxUp, double variance) {
  if (delta <= 0.0) return 1.0;
  if (maxUp <= 0.0 || variance <= 0.0) return 0.0;
  return std::exp(-variance / (maxUp * maxUp) * bennettH(delta * maxUp / variance));
}

double oneSidedBennettThreshold(double epsilon, double maxUp, double variance) {
  if (maxUp <= 0.0 || variance <= 0.0) return 0.0;
  if (epsilon >= 1.0) return 0.0;
  const double inf = std::numeric_limits<double>::infinity();
  if (!std::isfinite(maxUp) || !std::isfinite(variance)) return inf;
  const double target = -std::log(epsilon) * maxUp * maxUp / variance;  // h(u) = target > 0
  if (!std::isfinite(target)) return inf;                               // keep everyone
  // h(u) <= u^2 / 2, so the root lies above sqrt(2 target): doubling from there brackets it.
  double u = std::max(1.0, 2.0 * std::sqrt(2.0 * target));
  while (bennettH(u) < target) u *= 2.0;
  // Newton from the right converges monotonically down to the root (h convex, h' = ln(1 + u)).
  for (int i = 0; i < 100; ++i) {
    const double step = (bennettH(u) - target) / std::log1p(u);  // >= 0
    u -= step;
    if (std::abs(step) <= 1e-12 * u) break;
  }
  return u * variance / maxUp;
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
