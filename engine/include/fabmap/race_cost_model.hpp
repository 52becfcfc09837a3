#pragma once
// Whether the bail-out's race pays on this map, learned from the races it has run.
//
// The race saves postings only, and pays for it with its passes over the hypotheses (set-up,
// checks, drops). Each race reports its cost in postings (SearchStatistics::raceCost: what it
// walked, finishing its survivors counted in postings, and its passes), which is set against
// every posting of the active words, what the exact pass walks. How much the race skips is a
// property of the map and its words, not of one query's volume: on the bench's synthetic
// revisits it walks 15-20% of the postings and runs in about half the exact time, while on real
// images (rtabmap-samples, the default model, 1,400 hypotheses) it walks 99% of them and takes
// twice the exact time, with less exact answers (docs/BENCHMARKS.md, "When the race pays").
//
// So that ratio is measured on every race and smoothed; the race runs while it stays at most
// `maxCostShare`, and the exact pass runs otherwise, racing one query in `exploreEvery` still
// so that the share follows a map whose queries change (a robot leaving explored ground). It
// is learned afresh (a probe: races until their mean is clear, RaceCostSettings) at the start
// and when the hypotheses have grown by `reprobeGrowth` since the last probe: a map changes
// what the race can skip as it grows. The decisions depend only on the queries seen, not on
// timings, so a sequence gives the same answers on every run.
//
// The bar is above 1 because the cost is a model: fitted to the time ratio, it predicts it
// within 15% on the bench's revisits and unseen places up to 100,000 places, but at a million
// it puts the mean race at 0.89 of the exact pass where it takes 1.13 (the unseen places'
// postings walks fall out of cache), while the median race is still 1.4 times faster.

#include <cstddef>
#include <cstdint>

namespace fabmap {

struct RaceCostSettings {
  double maxCostShare = 1.2;
  // A probe is a run of races long enough to tell whether their mean cost share is above or
  // below maxCostShare: it ends once the mean is two standard errors from it (after at least
  // minProbe races), after maxProbe races, or after two races that both cost at least
  // hopelessShare (on a map where the race skips nothing, each costs about twice an exact
  // query). A map of revisits and unseen places mixed (the bench's) gives races of 0.5 and
  // 1.3 times the exact cost, a mean of about 0.85 that takes some 20 races to tell.
  std::size_t minProbe = 4;
  std::size_t maxProbe = 32;
  double hopelessShare = 1.5;
  double reprobeGrowth = 2.0;
  // Where the exact pass is cheaper, one query in this many (at least 1) still races (about 1% more
  // time on a map where each race costs 1.7 times the exact pass).
  std::size_t exploreEvery = 64;
  double smoothing = 1.0 / 32.0;  // weight of the latest race in the running share
};

// One query's part in the model, as a search reports it (SearchStatistics::costModel) and a
// place database stores it with the query's result, so that a reopened map, replaying its
// stored queries in order, decides as the map that never closed would have.
struct RaceCostEntry {
  bool asked = false;            // the model decided this query (it had postings enough to race)
  bool raced = false;            // what it decided
  double costShare = 0.0;        // SearchStatistics::raceCost / postingsWork (when raced)
  std::uint64_t hypotheses = 0;  // as passed to shouldRace
  bool operator==(const RaceCostEntry&) const = default;
};

class RaceCostModel {
 public:
  explicit RaceCostModel(RaceCostSettings settings = {}) : settings_(settings) {}
  const RaceCostSettings& settings() const { return settings_; }

  // Asked once for each query the race could take (enough postings to pay for its set-up):
  // true to race it. `hypotheses` is the query's number of hypotheses.
  bool shouldRace(std::size_t hypotheses);
  // After each race asked for: its cost in postings over the exact pass's postings.
  void recordRace(double costShare, std::size_t hypotheses);

  // A stored query's entry applied as the search applied it. False, and nothing changed
  // beyond that query, when the model now decides otherwise than the entry says (it was
  // stored with other settings): the entries after it are then better not replayed.
  bool replay(const RaceCostEntry& entry);
  // While true, decisions are not logged (a reopened map replaying its history).
  void setQuiet(bool quiet) { quiet_ = quiet; }

  // The running ratio (negative before the first probe has ended).
  double costShare() const { return share_; }
  bool probing() const { return probing_; }

 private:
  void startProbe();

  RaceCostSettings settings_;
  double share_ = -1.0;
  bool probing_ = false;
  bool started_ = false;
  double probeSum_ = 0.0, probeSquares_ = 0.0;
  double probeMin_ = 1e300;
  std::size_t probeCount_ = 0;
  std::size_t probedHypotheses_ = 0;  // at the end of the last probe
  std::size_t exactInARow_ = 0;
  bool quiet_ = false;
};

}  // namespace fabmap
