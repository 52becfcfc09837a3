#pragma once
// The probabilistic bail-out (ICRA 2008; ALGORITHM.md section 6): all hypotheses race
// feature by feature, and one is dropped as soon as it trails the leader by more than
// Delta_n + C, Delta_n the lead that the remaining features overturn with probability at
// most epsilon (Bennett's inequality for sums of symmetric variables, or Hoeffding's).
//
// How it sits on the exact sparse calculation (PlaceIndex):
// - The race runs over the active words of the observation (present words and the absent
//   children of present words) in information-gain order, Eq. 13. Every other word has its
//   all-absent factor, whose sum per hypothesis is known in closed form (A(m) + C_i minus
//   the active words' all-absent terms), so survivors are finished exactly in O(1) and the
//   inactive words only enter the race as part of the remainder bound. This places all
//   active words before the inactive ones; an inactive word's information gain,
//   -ln p(z_q=0 | z_p=0), is small, so only low-information features move, and the bound
//   holds for any order fixed before the hypotheses' values are seen.
// - Per active word, places that saw it get a correction: through its postings list while
//   many hypotheses are alive, by looking the word up in each survivor once few are.
// - M and v over the remaining features come from the per-word (m, n) histograms of the
//   indexes (exact distribution of d_q over the hypotheses) for the active words, and from
//   per-index sums kept up to date as places change for the inactive ones (upper bounds:
//   the variance is bounded by the mean squared deviation from b_q(1), which is tight when
//   most places have one observation). Over-estimating M or v only makes the search more
//   cautious.
// - Each hypothesis starts with its log prior, so the race is for the posterior.
// - When the postings of the active words are too few to pay for the race's set-up (its
//   per-word statistics and per-hypothesis state), the exact sparse calculation runs
//   instead: the answer is then exact and SearchStatistics::raced is false.
// - Discarded hypotheses get likelihood 0 (log -inf): with probability >= 1 - epsilon each
//   would have ended more than C nats below the leader, so each discarded mass is at most
//   e^-C of the leader's. The PDF is normalised over the survivors.

#include <cstdint>
#include <limits>
#include <span>
#include <string>
#include <vector>

#include "fabmap/place_index.hpp"

namespace fabmap {

enum class BoundPolicy {
  Bennett,    // Eq. 11-12, M and v of the remaining features
  Hoeffding,  // ranges only
  Auto,       // Bennett with at least 32 hypotheses (a meaningful variance), else Hoeffding
};
BoundPolicy parseBoundPolicy(const std::string& name);  // "bennett" | "hoeffding" | "auto"
std::string toString(BoundPolicy policy);

enum class FeatureOrder { InformationGain, Random };
FeatureOrder parseFeatureOrder(const std::string& name);  // "information-gain" | "random"
std::string toString(FeatureOrder order);

struct BailoutOptions {
  double epsilon = 1e-5;  // P(discarding a hypothesis that would have won), the paper's
  double margin = 15.0;   // C, nats: keep all that may end within C of the best
  BoundPolicy policy = BoundPolicy::Auto;
  FeatureOrder order = FeatureOrder::InformationGain;
  std::uint64_t seed = 1;   // of the random order
  bool alwaysRace = false;  // race even when the exact path would be cheaper (tests, studies)
  void validate() const;    // throws Error
};

// A set of hypotheses: the places of an index, each with its log prior (-inf: not a
// hypothesis for this query, e.g. a recent place of the same robot).
struct HypothesisSet {
  const PlaceIndex* index;
  std::span<const double> logPrior;
};

struct SearchStatistics {
  std::size_t hypotheses = 0;       // with a finite prior
  std::size_t survivors = 0;        // not discarded
  double meanFeatures = 0.0;        // features evaluated per hypothesis (survivors count V)
  double meanActiveFeatures = 0.0;  // of the active words, evaluated per hypothesis
  std::size_t activeWords = 0;
  bool raced = false;  // false: the race could not pay for itself, the exact path ran
  double milliseconds = 0.0;
};

struct SearchResult {
  // Per set, per place: ln p(Z | L) for survivors (exact), -inf for discarded or excluded.
  std::vector<std::vector<double>> logLikelihood;
  SearchStatistics statistics;
};

// The threshold Delta for the remaining features under `policy`.
double bailoutThreshold(BoundPolicy policy, double epsilon, std::size_t hypotheses, double maxAbs,
                        double variance, double sumSquaredRanges);

class BailoutSearch {
 public:
  BailoutSearch(const ObservationModel& model, BailoutOptions options);

  const BailoutOptions& options() const { return options_; }

  // Not safe to call concurrently on one object: it reuses its scratch buffers.
  SearchResult search(const std::vector<ActiveWord>& active,
                      std::span<const HypothesisSet> sets) const;

 private:
  struct SetState {
    std::vector<double> partial;  // log prior + C_i + corrections of the place's own words
    std::vector<std::uint32_t> group;
    std::vector<std::uint8_t> alive;
    std::vector<PlaceId> aliveList;
  };

  const ObservationModel& model_;
  BailoutOptions options_;
  mutable std::uint64_t queries_ = 0;      // varies the random order between queries
  mutable std::vector<SetState> scratch_;  // per set, reused so large maps do not page-fault
};

}  // namespace fabmap
