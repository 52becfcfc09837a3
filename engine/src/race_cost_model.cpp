#include "fabmap/race_cost_model.hpp"

#include <spdlog/spdlog.h>
#include <algorithm>
#include <cmath>

namespace fabmap {

void RaceCostModel::startProbe() {
  probing_ = true;
  probeSum_ = probeSquares_ = 0.0;
  probeMin_ = 1e300;
  probeCount_ = 0;
  exactInARow_ = 0;
}

bool RaceCostModel::shouldRace(std::size_t hypotheses) {
  if (!started_) {
    started_ = true;
    startProbe();
  }
  if (probing_) return true;
  if (share_ <= settings_.maxCostShare) {
    exactInARow_ = 0;
    return true;
  }
  ++exactInARow_;
  const bool grown = static_cast<double>(hypotheses) >=
                     settings_.reprobeGrowth * static_cast<double>(probedHypotheses_);
  if (grown || exactInARow_ >= settings_.reprobeQueries) {
    spdlog::debug("bail-out: the race cost {:.0f}% of the exact pass; probing again ({})",
                  100.0 * share_, grown ? "the hypotheses have grown" : "many exact queries");
    startProbe();
    return true;
  }
  return false;
}

bool RaceCostModel::replay(const RaceCostEntry& entry) {
  if (!entry.asked) return true;
  if (shouldRace(entry.hypotheses) != entry.raced) return false;
  if (entry.raced) recordRace(entry.costShare, entry.hypotheses);
  return true;
}

void RaceCostModel::recordRace(double costShare, std::size_t hypotheses) {
  if (probing_) {
    probeSum_ += costShare;
    probeSquares_ += costShare * costShare;
    probeMin_ = std::min(probeMin_, costShare);
    ++probeCount_;
    const double n = static_cast<double>(probeCount_);
    const double mean = probeSum_ / n;
    const double variance =
        std::max(0.0, probeSquares_ / n - mean * mean) * n / std::max(1.0, n - 1);
    const bool clear = probeCount_ >= settings_.minProbe &&
                       std::abs(mean - settings_.maxCostShare) > 2.0 * std::sqrt(variance / n);
    if (clear || probeCount_ >= settings_.maxProbe ||
        (probeCount_ >= 2 && probeMin_ >= settings_.hopelessShare)) {
      probing_ = false;
      share_ = mean;
      probedHypotheses_ = hypotheses;
      spdlog::debug("bail-out: the race cost {:.0f}% of the exact pass over {} probe queries: {}",
                    100.0 * share_, probeCount_,
                    share_ <= settings_.maxCostShare ? "racing" : "the exact pass is cheaper");
    }
    return;
  }
  share_ += settings_.smoothing * (costShare - share_);
}

}  // namespace fabmap
