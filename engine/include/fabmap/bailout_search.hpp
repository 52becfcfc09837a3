#pragma once
// The probabilistic bail-out (ICRA 2008; ALGORITHM.md section 6): all hypotheses race
// feature by feature, and one is dropped as soon as it trails the leader by more than
// Delta_n + C, Delta_n the lead that the remaining features overturn with probability at
// most epsilon (Bennett's inequality for sums of symmetric variables, or Hoeffding's).
//
// How it sits on the exact sparse calculation (PlaceIndex):
// - The inactive words (absent, with an absent parent) come first in the order, and are
//   evaluated exactly and for free: per hypothesis their sum is A(m) minus the active
//   words' all-absent terms, plus C_i minus the all-absent corrections of the active words
//   the place holds (folded into each active word's correction). On real images the tail of
//   absent words moves together with how many words a place holds, which breaks the
//   independence Bennett's bound assumes when that tail is still to come (docs/RESULTS.md,
//   Fig. 2); summing it exactly first removes it from the race.
// - The active words (present words and the absent children of present words) then race
//   in information-gain order (Eq. 13), or random order for the ablation. The bound holds
//   for any order fixed before the hypotheses' values are seen.
// - Per active word, places that saw it get a correction through its postings list,
//   skipping discarded places. The words between two checks are walked together a tile of
//   places at a time, so that a large map's per-place sums stay in cache (each place still
//   sums its words in race order; with a worker pool the tiles are shared between threads).
//   Once so few survive that finishing each from its own word list is cheaper than the
//   remaining postings, they are finished that way, exactly, with no further checks.
//   A first check that leaves more than half of the hypotheses standing (no clear leader: an
//   unseen place) ends the race instead: the rest of the words are walked for all kept, with
//   no further checks, so that such a query costs about an exact pass and its answer is exact.
//   When a sample of the hypotheses shows beforehand that the check would, it drops none.
// - At each check a second, certain cut (MaxScore's bound from text retrieval): a place can
//   gain at most, from each remaining word, that word's largest correction over its (m, n)
//   bins (0 without the word). The few places with the best such bound are finished exactly;
//   a place whose bound is more than C below the best exact score found is dropped, with no
//   epsilon spent (SearchStatistics::surelyDiscarded).
// - M and v over the remaining active words come from the per-word (m, n) histograms of the
//   indexes: the exact distribution of d_q over all places of the indexes (including the
//   few a robot's exclusion window takes out of this query), computed once per query and
//   not narrowed as hypotheses are dropped.
// - Each hypothesis starts with its log prior, so the race is for the posterior.
// - When the postings of the active words are too few to pay for the race's set-up (its
//   per-word statistics and per-hypothesis state), the exact sparse calculation runs
//   instead: the answer is then exact and SearchStatistics::raced is false. The same when
//   the races on this map have been walking most postings anyway (RaceCostModel: on real
//   images' words at a few thousand hypotheses they walk 99% of them at twice the exact time).
// - Discarded hypotheses get likelihood 0 (log -inf): with probability >= 1 - epsilon each
//   would have ended more than C nats below the leader, so each discarded mass is at most
//   e^-C of the leader's. The PDF is normalised over the survivors. Discarded sampling-set
//   places count as 0 in the new-place mean, which lowers p(Z | L_new) by at most
//   n_s e^-C of the leader's likelihood (4e-4 relative for 2,000 samples at C = 15).

#include <cstdint>
#include <limits>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "fabmap/binned_log_sum.hpp"
#include "fabmap/place_index.hpp"
#include "fabmap/race_cost_model.hpp"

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
  // Race only while the races run on this map skip enough postings to pay (RaceCostModel);
  // false: race whenever the query's postings volume would pay for the set-up.
  bool learnWhenToRace = true;
  // Give up the race, and walk the rest of the words for every hypothesis kept, after a
  // first check that leaves more than giveUpShare of them standing (a query with no clear
  // leader). The first check's share is far from one half either way: on the bench's million
  // places (200 queries, docs/BENCHMARKS.md) it kept at most 0.1% of the hypotheses on 107
  // queries and at least 96% on the other 93. At a bar of 99% the three between 96% and 99%
  // raced on, their thousands of survivors checked again and again and finished one by one, at
  // 1.14-1.56 times the exact pass's time. Giving up only makes an answer more exact.
  bool giveUp = true;
  double giveUpShare = 0.5;  // in [0, 1)
  // Before a check's drop pass, this many hypotheses (spread evenly) are judged first; when they
  // say the check would give up, it drops none and gives up at once (an unseen place then skips
  // the pass and is answered exactly). Only with four times as many hypotheses alive; 0 = never
  // (the drop pass decides).
  std::size_t giveUpSample = 2048;
  // Also drop, with certainty, places whose score plus the most the remaining words can add
  // falls more than C below the exact score of a place finished early (MaxScore's bound).
  bool prune = true;
  // Also drop, by Bennett's one-sided bound, places whose score plus the remaining words' mean
  // and the bound's deviation falls more than C below the exact final score of the best place
  // finished at a check so far (the sure leader of `prune`'s bound): the leader's own remaining
  // words, a revisit's gains, are then known instead of bounded. With Bennett's policy only. Each
  // cut is given epsilon / 2 under the model both rest on (a hypothesis' remaining words a draw
  // from all places'); the places plainly not such draws, those finished within C of the sure
  // leader and those within 2C of the leader's score, are never dropped by it.
  bool exactLeaderCut = true;
  // The first check comes once the race has walked this many postings per hypothesis (later
  // checks after four per survivor). With the exact-leader cut a revisit's first check drops
  // nearly every place after one posting each (a twentieth of its postings at ~300 words per
  // place); without it, four (about a fifth) were needed, and an earlier check only cost a pass.
  double firstCheckPostings = 1.0;  // > 0
  // A race lists its survivors (SearchResult::survivors) when they are at most this share of a
  // set's places, so that the filter's update reads only them instead of every place; 0 =
  // never. Results do not depend on it, to the bit.
  double survivorListShare = 0.25;
  void validate() const;  // throws Error
};

// A set of hypotheses: the places of an index, each with its log prior (-inf: not a
// hypothesis for this query, e.g. a recent place of the same robot).
struct HypothesisSet {
  const PlaceIndex* index;
  std::span<const double> logPrior;
  // How many of the first min(logPrior.size(), index->size()) priors are finite, where the caller
  // knows it (the filter counts them as it makes the prior): the race then plans its first check
  // from it instead of a pass over the priors, and counts them itself while its first words are
  // walked. Only the race's schedule depends on it (and so which places it drops), never the
  // value of a likelihood it returns; a wrong count costs time (0: every hypothesis finished from
  // its own words after the first word).
  std::optional<std::size_t> hypotheses = std::nullopt;
};

struct SearchStatistics {
  std::size_t hypotheses = 0;       // with a finite prior
  std::size_t survivors = 0;        // not discarded
  double meanFeatures = 0.0;        // features evaluated per hypothesis (survivors count V)
  double meanActiveFeatures = 0.0;  // of the active words, evaluated per hypothesis
  std::size_t activeWords = 0;
  bool raced = false;  // false: the race could not pay for itself, the exact path ran
  // Postings of the active words (what the exact pass walks); what the race walked of them,
  // finishing its survivors from their own word lists counted in postings; and the race's
  // whole cost in postings, its passes over the hypotheses included (RaceCostModel compares
  // it with postingsWork). Both postingsWork when the exact path ran.
  std::size_t postingsWork = 0;
  double postingsWalked = 0.0;
  double raceCost = 0.0;
  std::size_t checkedHypotheses = 0;  // summed over the race's checks: the survivors each visits
  // This query's part in the search's RaceCostModel of stored queries (`asked` false for
  // the others, and where the race could not pay for its set-up).
  RaceCostEntry costModel;
  // The first check left more than BailoutOptions::giveUpShare standing (later ones cannot:
  // the drops are counted from the start), so the rest of the words were walked for all kept,
  // with no checks.
  bool gaveUp = false;
  // It gave up before its drop pass, a sample of the hypotheses showing that the pass would
  // leave more than BailoutOptions::giveUpShare standing: nothing was dropped, and every
  // likelihood is exact.
  bool gaveUpBeforeDropping = false;
  std::size_t surelyDiscarded = 0;  // dropped by the sure bound, not by Bennett's
  std::size_t sharedWalks = 0;      // batches of the race whose tiles the worker pool shared
  double milliseconds = 0.0;
  // ln of the sum over discarded hypotheses of exp(g_i), g_i the bound on its final gap to
  // the leader when it was discarded (its score then, minus the leader's, plus Delta; below
  // -C): with probability 1 - epsilon each, the discarded hypotheses hold at most
  // exp(discardedLogGap) times the final leader's mass. Summed in bins (BinnedLogSum): at
  // most 1/32 nat above the exact sum of those bounds while the drops lie within 200 nats of
  // -C, looser (by up to ln of their count) only for a check whose drops all lie further
  // down. -inf when none was discarded.
  double discardedLogGap = -std::numeric_limits<double>::infinity();
};

struct SearchResult {
  // Per set, per place: ln p(Z | L) for survivors (exact), -inf for discarded or excluded.
  std::vector<std::vector<double>> logLikelihood;
  // Per set, when the race left at most BailoutOptions::survivorListShare of its places: the
  // survivors, ascending (the only entries of logLikelihood that may be finite), so that what
  // follows need not read every place.
  std::vector<std::optional<std::vector<PlaceId>>> survivors;
  SearchStatistics statistics;
};

// The threshold Delta for the remaining features under `policy`.
double bailoutThreshold(BoundPolicy policy, double epsilon, std::size_t hypotheses, double maxAbs,
                        double variance, double sumSquaredRanges);

class BailoutSearch {
 public:
  BailoutSearch(const ObservationModel& model, BailoutOptions options);

  const BailoutOptions& options() const { return options_; }
  // Threads for the exact pass taken where racing would not pay, and for the race's postings
  // walks (its tiles of places are shared out; the checks stay on the caller's thread).
  // nullptr: none. Results do not depend on it, to the bit.
  void setWorkerPool(WorkerPool* pool) { pool_ = pool; }

  // Not safe to call concurrently on one object: it reuses its scratch buffers. `learn`: the
  // query counts in the RaceCostModel of stored queries (false for queries a place database
  // does not store, which count in a model of their own, kept in memory only).
  SearchResult search(const std::vector<ActiveWord>& active, std::span<const HypothesisSet> sets,
                      bool learn = true) const;
  // A stored query's SearchStatistics::costModel, replayed in the order of the queries (a
  // reopened map): false when the model now decides otherwise (see RaceCostModel::replay).
  bool replayCostModel(const RaceCostEntry& entry) { return costModel_.replay(entry); }
  void setCostModelQuiet(bool quiet) { costModel_.setQuiet(quiet); }
  // Whether the next stored queries consult the model (a replay of stored queries follows
  // what each record says: records from before the model have none).
  void setCostModelUsed(bool used) { costModelUsed_ = used; }

 private:
  // A vector's allocator whose resize leaves new elements uninitialised: the race writes its
  // flags and lists before it reads them, and zeroing a million places' list at every query
  // (it shrinks to the survivors and grows again) was a pass of its own.
  template <typename T>
  struct Uninitialised : std::allocator<T> {
    template <typename U>
    struct rebind {
      using other = Uninitialised<U>;
    };
    Uninitialised() = default;
    template <typename U>
    explicit Uninitialised(const Uninitialised<U>&) noexcept {}
    template <typename U>
    void construct(U* p) noexcept {
      ::new (static_cast<void*>(p)) U;
    }
    template <typename U, typename... Args>
    void construct(U* p, Args&&... args) {
      ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
    }
  };
  struct SetState {
    // Log prior + C_i + corrections of the place's own words; meaningful only where alive
    // (-inf for the places below `priors` that are not hypotheses).
    std::vector<double> partial;
    std::vector<std::uint32_t> group;
    // Until the set's first drop pass (`listed` false) its hypotheses are implicit: the places
    // below `priors` of finite partial; `alive` and `aliveList` are not yet written. The pass
    // writes both for the hypotheses it keeps, which on a revisit of a large map are a few.
    std::vector<std::uint8_t, Uninitialised<std::uint8_t>> alive;
    std::vector<PlaceId, Uninitialised<PlaceId>> aliveList;
    std::size_t priors = 0;  // places with a prior (the others are no hypotheses)
    std::size_t count = 0;   // hypotheses alive
    bool listed = false;
    bool groupsZero = true;  // `group` holds only zeros
  };

  const ObservationModel& model_;
  BailoutOptions options_;
  WorkerPool* pool_ = nullptr;
  mutable std::uint64_t queries_ = 0;           // varies the random order between queries
  mutable std::vector<SetState> scratch_;       // per set, reused so large maps do not page-fault
  mutable std::vector<std::int32_t> position_;  // per word: its place in the race, or -1
  mutable BinnedLogSum dropGaps_;               // a check's drops (25 KB: not one per query)
  mutable std::vector<double, Uninitialised<double>> gapBuffer_;  // a drop pass's gaps
  // Whether racing pays on this map: learned from the queries a place database stores (and
  // replays on reopening), and apart from them from the others (a localizing robot's), which
  // must not move the first: a reopened map could not replay them.
  mutable RaceCostModel costModel_, unstoredCostModel_;
  bool costModelUsed_ = true;
};

}  // namespace fabmap
