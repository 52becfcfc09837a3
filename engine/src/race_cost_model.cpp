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
  if (static_cast<double>(hypotheses) >=
      settings_.reprobeGrowth * static_cast<double>(probedHypotheses_)) {
    if (!quiet_)
      spdlog::debug(
          "bail-out: {} hypotheses, {} at the last probe of whether racing pays: probing again",
          hypotheses, probedHypotheses_);
    startProbe();
    return true;
  }
  ++exactInARow_;
  return exactInARow_ % std::max<std::size_t>(1, settings_.exploreEvery) ==
         0;  // a race now and then keeps learning
}

bool RaceCostModel::replay(const RaceCostEntry& entry) {
  if (!entry.asked) return true;
  if (shouldRace(entry.hypotheses) != entry.raced) return false;
  if (entry.raced) recordRace(entry.costShare, entry.hypotheses);
  return true;
}

void RaceCostModel::recordRace(double costShare, std::size_t hypotheses) {
  if (!started_) return;  // a race the model did not decide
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
    if (!clear && probeCount_ < settings_.maxProbe &&
        (probeCount_ < 2 || probeMin_ < settings_.hopelessShare))
      return;
    probing_ = false;
    share_ = mean;
    probedHypotheses_ = hypotheses;
    if (!quiet_)
      spdlog::debug(
          "bail-out: {} probe races cost {:.0f}% of the exact pass on average ({} "
          "hypotheses): {}",
          probeCount_, 100.0 * share_, hypotheses,
          share_ <= settings_.maxCostShare ? "racing" : "the exact pass from now on");
    return;
  }
  const bool racing = share_ <= settings_.maxCostShare;
  share_ += settings_.smoothing * (costShare - share_);
  const bool nowRacing = share_ <= settings_.maxCostShare;
  if (nowRacing != racing && !quiet_)
    spdlog::debug("bail-out: the races' smoothed cost is now {:.0f}% of the exact pass: {}",
                  100.0 * share_, nowRacing ? "racing again" : "the exact pass from now on");
}

}  // namespace fabmap
