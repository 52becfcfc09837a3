#pragma once
// An upper bound on ln sum_i exp(x_i) for values below a known ceiling, without an exp per
// value: the bail-out's bound on the mass it discards (SearchStatistics::discardedLogGap)
// sums one term per dropped hypothesis, up to a million of them at one check, and an exp and
// a log1p each cost a fifth of a query.

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

namespace fabmap {

class BinnedLogSum {
 public:
  // Values are expected at or below `ceiling`. Those more than kNegligible nats below the
  // largest value seen so far (or the floor raised by raiseFloor) are only counted (the bound takes
  // each at that distance below the largest: one compare per value, as most of a check's drops are
  // hundreds of nats down); the others within kRange nats below the ceiling are counted in bins of
  // 1 / kBinsPerNat nat, each at its bin's upper edge; the rest (further down, or above the
  // ceiling) together at the largest of them times their count.
  explicit BinnedLogSum(double ceiling) : ceiling_(ceiling), bins_(kBins, 0) {}

  static constexpr std::size_t kBinsPerNat = 32;
  static constexpr std::size_t kRange = 200;
  static constexpr std::size_t kBins = kRange * kBinsPerNat;
  static constexpr double kNegligible = 40.0;

  // Adds values through locals: a check's drop loop also clears bytes (alive flags), which
  // may alias any member, so that members updated per value would be reloaded and stored
  // for every one. The batch writes them back when it ends; while it lives, nothing else may
  // add to the sum, raise its floor or take it (asserted).
  class Batch {
   public:
    explicit Batch(BinnedLogSum& sum)
        : sum_(sum),
          bins_(sum.bins_.data()),
          ceiling_(sum.ceiling_),
          top_(sum.top_),
          floor_(sum.floor_) {
      assert(!sum.batchOpen_);
      sum.batchOpen_ = true;
    }
    Batch(const Batch&) = delete;
    Batch& operator=(const Batch&) = delete;
    ~Batch() {
      sum_.skipped_ += skipped_;
      sum_.binned_ += binned_;
      sum_.others_ += others_;
      sum_.othersMax_ = std::max(sum_.othersMax_, othersMax_);
      if (top_ > sum_.top_) {  // never lower the sum's largest (the skipped counts rely on it)
        sum_.top_ = top_;
        sum_.floor_ = floor_;
      }
      sum_.batchOpen_ = false;
    }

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
        // In locals too: the exact-leader cut's drops lie mostly beyond the bins, where a
        // member update per value cost a few ms of a million-place check.
        ++others_;
        othersMax_ = std::max(othersMax_, x);
      }
    }

   private:
    BinnedLogSum& sum_;
    std::uint32_t* bins_;
    double ceiling_, top_, floor_;
    std::size_t skipped_ = 0, binned_ = 0, others_ = 0;
    double othersMax_ = -std::numeric_limits<double>::infinity();
  };

  // Values added from now on that are more than kNegligible nats below x are only counted,
  // at that distance below the largest: a bound whatever x is, the tightest when x is the
  // largest value to come. A check raises it to the best of its drops that it knows before
  // adding them (those of the best bounds), so that the compare in add() is nearly always
  // true from the first drop: with the floor rising as the drops came, it was mispredicted
  // for a large share of them (0.4 ms of a 100,000-place revisit's 0.6 ms check).
  void raiseFloor(double x) {
    assert(!batchOpen_);
    if (x > top_) {
      top_ = x;
      floor_ = x - kNegligible;
    }
  }

  void add(double x) { Batch(*this).add(x); }
  // Values below floor() are only counted: a caller that compares values with it beforehand
  // (without a branch) counts those with countBelowFloor(n) and adds only the others, in order,
  // which leaves the sum as adding them all would (the floor only ever rises).
  double floor() const { return floor_; }
  void countBelowFloor(std::size_t n) {
    assert(!batchOpen_);
    skipped_ += n;
  }

  // ln of an upper bound on sum_i exp(x_i) over the values added since the last take(). For
  // values within kRange nats below the ceiling it is above the exact sum by at most
  // 1 / kBinsPerNat nat (3%), plus e^-40 of the largest value (or the raised floor's value)
  // per value skipped or per value in a bin more than 40 nats below the highest bin. Values further
  // down (or above the ceiling) are counted at the largest of them: up to ln(their count) nats too
  // high, which only matters where they are the whole sum, i.e. when every value is over kRange
  // nats below the ceiling (then the bound is that far below it too). -inf when there were none;
  // +inf after a NaN. Empties it.
  double take() {
    assert(!batchOpen_);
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
  bool batchOpen_ = false;  // a Batch holds the running values
  std::vector<std::uint32_t> bins_;
  std::size_t binned_ = 0, others_ = 0, skipped_ = 0;
  double othersMax_ = -std::numeric_limits<double>::infinity();
  double top_ = -std::numeric_limits<double>::infinity();    // the largest value added
  double floor_ = -std::numeric_limits<double>::infinity();  // top_ - kNegligible
};

}  // namespace fabmap
