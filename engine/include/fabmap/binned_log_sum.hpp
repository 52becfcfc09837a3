#pragma once
// An upper bound on ln sum_i exp(x_i) for values below a known ceiling, without an exp per
// value: the bail-out's bound on the mass it discards (SearchStatistics::discardedLogGap)
// sums one term per dropped hypothesis, up to a million of them at one check, and an exp and
// a log1p each cost a fifth of a query.

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

namespace fabmap {

class BinnedLogSum {
 public:
  // Values are expected at or below `ceiling`. Those more than kNegligible nats below the
  // largest value seen so far are only counted (the bound takes each at that distance below
  // the largest: one compare per value, as most of a check's drops are hundreds of nats
  // down); the others within kRange nats below the ceiling are counted in bins of
  // 1 / kBinsPerNat nat, each at its bin's upper edge; the rest (further down, or above the
  // ceiling) together at the largest of them times their count.
  explicit BinnedLogSum(double ceiling) : ceiling_(ceiling), bins_(kBins, 0) {}

  static constexpr std::size_t kBinsPerNat = 32;
  static constexpr std::size_t kRange = 200;
  static constexpr std::size_t kBins = kRange * kBinsPerNat;
  static constexpr double kNegligible = 40.0;

  void add(double x) {
    if (x < floor_) {
      ++skipped_;
      return;
    }
    if (x > top_) {
      top_ = x;
      floor_ = x - kNegligible;
    }
    const double below = (ceiling_ - x) * static_cast<double>(kBinsPerNat);
    if (below >= 0.0 && below < static_cast<double>(kBins)) {
      ++bins_[static_cast<std::size_t>(below)];
      ++binned_;
    } else if (std::isnan(x)) {
      ++others_;  // no bound is known: the sum becomes +inf, never a silent 0
      othersMax_ = std::numeric_limits<double>::infinity();
    } else if (x > -std::numeric_limits<double>::infinity()) {
      ++others_;
      othersMax_ = std::max(othersMax_, x);
    }
  }

  // ln of an upper bound on sum_i exp(x_i) over the values added since the last take(). For
  // values within kRange nats below the ceiling it is above the exact sum by at most
  // 1 / kBinsPerNat nat (3%), plus e^-40 of the largest value per value skipped or per value
  // in a bin more than 40 nats below the highest bin. Values further down (or above the
  // ceiling) are counted at the largest of them: up to ln(their count) nats too high, which
  // only matters where they are the whole sum, i.e. when every value is over kRange nats
  // below the ceiling (then the bound is that far below it too). -inf when there were none;
  // +inf after a NaN. Empties it.
  double take() {
    const double inf = std::numeric_limits<double>::infinity();
    double result = -inf;
    if (binned_ > 0) {
      std::size_t lo = 0;
      while (bins_[lo] == 0) ++lo;
      // Relative to the highest bin's edge; bins more than 40 nats below it are counted at
      // e^-40 of it each (an exp per bin, not per value, and none for those).
      const std::size_t exact = lo + static_cast<std::size_t>(kNegligible) * kBinsPerNat;
      double sum = 0.0, further = 0.0;
      for (std::size_t b = lo; b < kBins; ++b) {
        if (bins_[b] == 0) continue;
        if (b <= exact)
          sum += bins_[b] * std::exp(-static_cast<double>(b - lo) / kBinsPerNat);
        else
          further += bins_[b];
        bins_[b] = 0;
      }
      sum += further * std::exp(-kNegligible);
      result = ceiling_ - static_cast<double>(lo) / kBinsPerNat + std::log(sum);
    }
    if (others_ > 0) result = logAdd(result, othersMax_ + std::log(static_cast<double>(others_)));
    if (skipped_ > 0)
      result = logAdd(result, top_ - kNegligible + std::log(static_cast<double>(skipped_)));
    binned_ = others_ = skipped_ = 0;
    othersMax_ = top_ = floor_ = -inf;
    return result;
  }

  static double logAdd(double a, double b) {
    if (a < b) std::swap(a, b);
    if (b == -std::numeric_limits<double>::infinity()) return a;
    return a + std::log1p(std::exp(b - a));
  }

 private:
  double ceiling_;
  std::vector<std::uint32_t> bins_;
  std::size_t binned_ = 0, others_ = 0, skipped_ = 0;
  double othersMax_ = -std::numeric_limits<double>::infinity();
  double top_ = -std::numeric_limits<double>::infinity();    // the largest value added
  double floor_ = -std::numeric_limits<double>::infinity();  // top_ - kNegligible
};

}  // namespace fabmap
