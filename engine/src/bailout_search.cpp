#include "fabmap/bailout_search.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <algorithm>
#include <array>
#include <cassert>
#include <chrono>
#include <cmath>
#include <cstring>
#include <random>
#include <type_traits>

#include "fabmap/binned_log_sum.hpp"
#include "fabmap/concentration_bounds.hpp"
#include "fabmap/worker_pool.hpp"

namespace fabmap {

BoundPolicy parseBoundPolicy(const std::string& name) {
  if (name == "bennett") return BoundPolicy::Bennett;
  if (name == "hoeffding") return BoundPolicy::Hoeffding;
  if (name == "auto") return BoundPolicy::Auto;
  throw Error(fmt::format("unknown bound policy '{}' (expected bennett, hoeffding or auto)", name));
}

std::string toString(BoundPolicy policy) {
  switch (policy) {
    case BoundPolicy::Bennett:
      return "bennett";
    case BoundPolicy::Hoeffding:
      return "hoeffding";
    case BoundPolicy::Auto:
      return "auto";
  }
  return "?";
}

FeatureOrder parseFeatureOrder(const std::string& name) {
  if (name == "information-gain") return FeatureOrder::InformationGain;
  if (name == "random") return FeatureOrder::Random;
  throw Error(
      fmt::format("unknown feature order '{}' (expected information-gain or random)", name));
}

std::string toString(FeatureOrder order) {
  return order == FeatureOrder::InformationGain ? "information-gain" : "random";
}

void BailoutOptions::validate() const {
  if (!(epsilon > 0.0 && epsilon < 1.0)) {
    throw Error(fmt::format("bail-out epsilon must be in (0, 1) (got {})", epsilon));
  }
  if (!(margin >= 0.0) || !std::isfinite(margin)) {
    throw Error(fmt::format("bail-out margin C must be a finite number >= 0 (got {})", margin));
  }
  if (!(survivorListShare >= 0.0 && survivorListShare <= 1.0)) {
    throw Error(
        fmt::format("bail-out survivor list share must be in [0, 1] (got {})", survivorListShare));
  }
  if (!(giveUpShare >= 0.0 && giveUpShare < 1.0)) {
    throw Error(fmt::format("bail-out give-up share must be in [0, 1) (got {})", giveUpShare));
  }
  if (!(firstCheckPostings > 0.0) || !std::isfinite(firstCheckPostings)) {
    throw Error(fmt::format(
        "bail-out first check must come after a finite number > 0 of postings per hypothesis "
        "(got {})",
        firstCheckPostings));
  }
}

double bailoutThreshold(BoundPolicy policy, double epsilon, std::size_t hypotheses, double maxAbs,
                        double variance, double sumSquaredRanges) {
  const bool bennett =
      policy == BoundPolicy::Bennett || (policy == BoundPolicy::Auto && hypotheses >= 32);
  return bennett ? bennettThreshold(epsilon, maxAbs, variance)
                 : hoeffdingThreshold(epsilon, sumSquaredRanges);
}

BailoutSearch::BailoutSearch(const ObservationModel& model, BailoutOptions options)
    : model_(model), options_(options), dropGaps_(-options.margin) {
  options_.validate();
}

namespace {

struct BinValue {
  std::uint32_t m, n;
  double present;  // e: correction of d_q for a place with (m, n) over one without the word
  double absent;   // c: the same for the all-absent observation
};

// The share of the hypotheses alive that a check's drop pass would drop (below `cut` by value, or
// below `sureBelow` by bound), judged on a sample: an even spread of about `sample` of them. -1
// when there are too few for a sample to say it (the drop pass then decides).
// Kept out of line, so that the search's hot loops compile as they did before it was added
// (inlined, revisits at a million places ran 0.3 ms slower in one run of each).
template <typename States>
[[gnu::noinline]] double sampledDropShare(const States& state, const std::vector<double>& groupSum,
                                          const std::vector<double>& fullGroupSum, double cut,
                                          double sureBelow, std::size_t sample) {
  std::size_t alive = 0;
  for (const auto& st : state) alive += st.count;
  if (sample == 0 || alive < 4 * sample) return -1.0;
  const std::size_t stride = alive / sample;
  std::size_t sampled = 0, drops = 0;
  auto judge = [&](const auto& st, PlaceId i) {
    const double p = st.partial[i];
    const std::uint32_t g = st.group[i];
    drops += p + groupSum[g] < cut || p + fullGroupSum[g] < sureBelow;
    ++sampled;
  };
  const double inf = std::numeric_limits<double>::infinity();
  for (const auto& st : state) {
    if (st.listed) {
      for (std::size_t a = 0; a < st.count; a += stride) judge(st, st.aliveList[a]);
    } else {  // every stride-th place, skipping those that are not hypotheses (partial -inf)
      for (std::size_t i = 0; i < st.priors; i += stride)
        if (st.partial[i] > -inf) judge(st, static_cast<PlaceId>(i));
    }
  }
  if (sampled == 0) return -1.0;
  return static_cast<double>(drops) / static_cast<double>(sampled);
}

// Places [from, to)'s starting sums: every place with a finite prior is a hypothesis, its partial
// sum its log prior plus its own words' constant C_i (finite); the others' is -inf (a -inf prior),
// and stays so through the walks. A hypothesis' sum stays finite: every term is the log of a
// probability the model keeps inside (0, 1), so "partial > -inf" tells the hypotheses apart.
// Returns how many are hypotheses. Called for each tile of the first walk just before its
// postings, so that the sums are written while in cache. Out of line over raw pointers, so that
// the count stays in a register (inside the search it was kept on the stack).
[[gnu::noinline]] std::size_t startPartials(const double* prior, const double* correction,
                                            std::size_t from, std::size_t to, double* partial) {
  const double inf = std::numeric_limits<double>::infinity();
  std::size_t hypotheses = 0;
  for (std::size_t i = from; i < to; ++i) {
    hypotheses += prior[i] > -inf;
    partial[i] = prior[i] + correction[i];
  }
  return hypotheses;
}

// How many of the n priors are finite (where the caller did not say: HypothesisSet::hypotheses).
[[gnu::noinline]] std::size_t countHypotheses(const double* prior, std::size_t n) {
  const double inf = std::numeric_limits<double>::infinity();
  std::size_t hypotheses = 0;
  for (std::size_t i = 0; i < n; ++i) hypotheses += prior[i] > -inf;
  return hypotheses;
}

// A check's leader pass over some of the hypotheses: the best value (partial plus its group's sum
// so far), and the best four by their bound (partial plus its group's full sum), the highest
// first and of equal bounds the first offered, which the check finishes exactly. Kept per set
// (and per tile where the tiles are shared out) and merged in order, the four are those of one
// pass over every set's hypotheses in order: the rule keeps the four highest, ties by order.
struct Leading {
  static constexpr std::size_t kTop = 4;
  struct Entry {
    double bound;
    std::size_t set;
    PlaceId place;
  };
  double best = -std::numeric_limits<double>::infinity();
  std::array<Entry, kTop> top;
  Leading() { top.fill({-std::numeric_limits<double>::infinity(), 0, 0}); }
  double fourth() const { return top.back().bound; }
  void offer(double bound, std::size_t set, PlaceId place) {
    if (!(bound > top.back().bound)) return;
    top.back() = {bound, set, place};
    for (std::size_t t = kTop - 1; t > 0 && top[t].bound > top[t - 1].bound; --t)
      std::swap(top[t], top[t - 1]);
  }
  void merge(const Leading& other) {
    best = std::max(best, other.best);
    for (const Entry& e : other.top) offer(e.bound, e.set, e.place);
  }
};

// The leader pass over the places placeAt(0..n-1) of one set. Four maxima side by side, so that
// each max waits on the one four places back (the same maximum: max is exact); the places are
// still offered in order for the top four. A set still implicit visits every place below its
// priors: those that are not hypotheses have partial -inf, which neither leads nor enters the top
// four. `group` null: every place is in group 0.
template <typename PlaceAt>
FABMAP_INLINE_CALLBACK inline void visitLeading(PlaceAt placeAt, std::size_t n,
                                                const double* partial, const std::uint32_t* group,
                                                const double* sums, const double* fullSums,
                                                bool prune, std::size_t set, Leading& lead) {
  double fourth = lead.fourth();
  auto visit = [&](PlaceId i, double& best) FABMAP_INLINE_CALLBACK {
    const double p = partial[i];
    const std::uint32_t g = group != nullptr ? group[i] : 0;
    best = std::max(best, p + sums[g]);
    const double bound = p + fullSums[g];
    if (bound > fourth && prune) [[unlikely]] {
      lead.offer(bound, set, i);
      fourth = lead.fourth();
    }
  };
  double b0 = -std::numeric_limits<double>::infinity(), b1 = b0, b2 = b0, b3 = b0;
  std::size_t a = 0;
  for (; a + 4 <= n; a += 4) {
    visit(placeAt(a), b0);
    visit(placeAt(a + 1), b1);
    visit(placeAt(a + 2), b2);
    visit(placeAt(a + 3), b3);
  }
  for (; a < n; ++a) visit(placeAt(a), b0);
  lead.best = std::max(lead.best, std::max(std::max(b0, b1), std::max(b2, b3)));
}

// The leader pass over places [from, to) of a set still implicit, and over a set's list. Out of
// line over raw pointers and locals, as the drop pass. With one group (`group` null) the range's
// pass is in vector arithmetic, four places at a time in two pairs: the same sums and the same
// maxima (each lane's max is std::max's select), and a group of four any of whose bounds passes
// the fourth is offered place by place, in order (scalar, every place was 0.7 ns at a million).
[[gnu::noinline]] void leadingOfRange(PlaceId from, PlaceId to, const double* partial,
                                      const std::uint32_t* group, const double* sums,
                                      const double* fullSums, bool prune, std::size_t set,
                                      Leading& lead) {
  if (group != nullptr) {
    visitLeading([from](std::size_t a) { return static_cast<PlaceId>(from + a); }, to - from,
                 partial, group, sums, fullSums, prune, set, lead);
    return;
  }
  using Pair = double __attribute__((vector_size(16)));
  const double inf = std::numeric_limits<double>::infinity();
  const double sum0 = sums[0], fullSum0 = fullSums[0];
  const Pair vSum = {sum0, sum0}, vFull = {fullSum0, fullSum0};
  Pair best0 = {-inf, -inf}, best1 = best0;
  double fourth = lead.fourth();
  Pair vFourth = {fourth, fourth};
  PlaceId i = from;
  for (; i + 4 <= to; i += 4) {
    Pair p0, p1;
    std::memcpy(&p0, partial + i, sizeof p0);
    std::memcpy(&p1, partial + i + 2, sizeof p1);
    const Pair v0 = p0 + vSum, v1 = p1 + vSum;
    best0 = best0 < v0 ? v0 : best0;
    best1 = best1 < v1 ? v1 : best1;
    if (!prune) continue;
    const auto over = (p0 + vFull > vFourth) | (p1 + vFull > vFourth);
    if ((over[0] | over[1]) != 0) [[unlikely]] {  // the four offered in order, as the scalar pass
      visitLeading([i](std::size_t a) { return static_cast<PlaceId>(i + a); }, 4, partial, nullptr,
                   sums, fullSums, prune, set, lead);
      fourth = lead.fourth();
      vFourth = Pair{fourth, fourth};
    }
  }
  const double best = std::max(std::max(best0[0], best0[1]), std::max(best1[0], best1[1]));
  // The last places, as the scalar pass.
  visitLeading([i](std::size_t a) { return static_cast<PlaceId>(i + a); }, to - i, partial, nullptr,
               sums, fullSums, prune, set, lead);
  lead.best = std::max(lead.best, best);
}

[[gnu::noinline]] void leadingOfList(const PlaceId* list, std::size_t n, const double* partial,
                                     const std::uint32_t* group, const double* sums,
                                     const double* fullSums, bool prune, std::size_t set,
                                     Leading& lead) {
  visitLeading([list](std::size_t a) { return list[a]; }, n, partial, group, sums, fullSums, prune,
               set, lead);
}

// The hypotheses of a set still implicit, made explicit: alive flags for its k places (0 from
// `priors` on) and the list of those with a finite prior, ascending. Returns their number.
[[gnu::noinline]] std::size_t listHypotheses(const double* prior, std::size_t priors, std::size_t k,
                                             std::uint8_t* alive, PlaceId* list) {
  const double inf = std::numeric_limits<double>::infinity();
  std::size_t listed = 0;
  for (std::size_t i = 0; i < priors; ++i) {
    const bool hypothesis = prior[i] > -inf;
    alive[i] = hypothesis;
    list[listed] = static_cast<PlaceId>(i);
    listed += hypothesis;
  }
  std::fill(alive + priors, alive + k, std::uint8_t{0});
  return listed;
}

// The likelihoods of places [from, to) of a set whose every hypothesis survived (no drop pass
// listed them), appended to `out` (which holds those before `from`): ln p(Z | L) = partial + its
// group's full sum - prior where the prior is finite, else -inf; from `priors` on no place is a
// hypothesis. Called for each tile of the race's last walk just after its postings, while its
// sums are in cache, and each value is written once (an assign first would fill the million
// values it then overwrites).
[[gnu::noinline]] void appendImpliedLogLikelihoods(const double* partial,
                                                   const std::uint32_t* group,
                                                   const double* fullSums, const double* prior,
                                                   std::size_t priors, std::size_t from,
                                                   std::size_t to, std::vector<double>& out) {
  const double inf = std::numeric_limits<double>::infinity();
  const std::size_t last = std::min(to, priors);
  for (std::size_t i = from; i < last; ++i)
    out.push_back(prior[i] > -inf ? partial[i] + fullSums[group[i]] - prior[i] : -inf);
  if (to > out.size()) out.resize(to, -inf);
}

// What one check's drop pass did to one set: hypotheses kept (moved to the front of the list),
// dropped, and dropped by the sure bound.
struct Drops {
  std::size_t kept = 0, dropped = 0, surely = 0;
};

// One check's cut and the terms of a dropped hypothesis' gap (see the drop pass in search()).
struct CheckCut {
  double cut, sureBelow;                        // dropped below either
  double leader, delta, gainAfter, sureLeader;  // its gap's terms
  const double* sums;                           // per group: the inactive and walked words' sum
  const double* fullSums;                       // per group: the same with every active word's base
};

// A dropped hypothesis' gap, from its value (partial + sums) and bound (partial + fullSums): the
// tighter of the two bounds on its final gap to the leader. The drop pass's pairs compute the
// same, lane by lane.
inline double dropGapOf(const CheckCut& c, double value, double bound) {
  const double sureGap = bound + c.gainAfter - c.sureLeader;
  return value < c.cut ? std::min(sureGap, value - c.leader + c.delta) : sureGap;
}

// A check's drop pass over one set's hypotheses: one whose value (partial plus its group's sum so
// far) is below `cut`, or whose bound (partial plus its group's full sum) is below `sureBelow`, is
// dropped (alive cleared, its gap added to `gapSum`); the others stay listed in order.
// kListed: the `n` hypotheses of `list`; else the set's first drop, over its places 0..n-1 (n its
// `priors`), the hypotheses those of finite partial: it sets the alive flags of those it keeps
// (the caller clears them all first) and lists them. kOneGroup: every place is in group 0 (`group`
// is not read). `gapBuffer` holds n + 1 values. Out of line over raw pointers and locals, so that
// the counters and the sums stay in registers (a byte store may alias anything). Whether a drop's
// gap lies within the sum's floor is data: as a branch it was mispredicted for the few per cent of
// a revisit's drops near the best (16 ns each, most of a million-place check). Those gaps are
// gathered without a branch and added after the pass, in order: the same sum as adding each in the
// loop.
template <bool kListed, bool kOneGroup>
[[gnu::noinline]] Drops dropBelow(const CheckCut& c, const double* partial,
                                  const std::uint32_t* group, std::uint8_t* alive, PlaceId* list,
                                  std::size_t n, double* gapBuffer, BinnedLogSum& gapSum) {
  const double inf = std::numeric_limits<double>::infinity();
  const double floor = gapSum.floor();
  const double cut = c.cut, sureBelow = c.sureBelow, leader = c.leader, delta = c.delta,
               gainAfter = c.gainAfter, sureLeader = c.sureLeader;
  const double* const sums = c.sums;
  const double* const fullSums = c.fullSums;
  const double sum0 = sums[0], fullSum0 = fullSums[0];
  std::size_t keep = 0, dropped = 0, surely = 0, gathered = 0;
  // One hypothesis (the a-th listed, or place a), as the pass judges it.
  auto judge = [&](std::size_t a) FABMAP_INLINE_CALLBACK {
    const PlaceId i = kListed ? list[a] : static_cast<PlaceId>(a);
    const double p = partial[i];
    if constexpr (!kListed) {
      if (!(p > -inf)) return;  // not a hypothesis
    }
    double value, bound;
    if constexpr (kOneGroup) {
      value = p + sum0;
      bound = p + fullSum0;
    } else {
      const std::uint32_t g = group[i];
      value = p + sums[g];
      bound = p + fullSums[g];
    }
    const bool sure = bound < sureBelow;
    if (value >= cut && !sure) {
      alive[i] = 1;
      list[keep++] = i;  // keep <= a: no entry still to be read is written
      return;
    }
    if constexpr (kListed) alive[i] = 0;
    ++dropped;
    surely += sure;
    const double gap = dropGapOf(c, value, bound);
    gapBuffer[gathered] = gap;
    gathered += !(gap < floor);  // as BinnedLogSum's own test (a NaN is added)
  };
  std::size_t a = 0;
  if constexpr (!kListed && kOneGroup) {
    // A set's first pass, two places at a time: a pair of dropped hypotheses (nearly every pair
    // on a revisit of a large map) is judged in vector arithmetic, the same operations in the
    // same order, so the same doubles; any other pair place by place. About half the pass's
    // time at a million places.
    using Pair = double __attribute__((vector_size(16)));
    const Pair vSum = {sum0, sum0}, vFull = {fullSum0, fullSum0}, vCut = {cut, cut},
               vSureBelow = {sureBelow, sureBelow}, vLeader = {leader, leader},
               vDelta = {delta, delta}, vGain = {gainAfter, gainAfter},
               vSureLeader = {sureLeader, sureLeader}, vFloor = {floor, floor},
               vNone = {-inf, -inf};
    for (; a + 2 <= n; a += 2) {
      Pair p;
      std::memcpy(&p, partial + a, sizeof p);
      const Pair value = p + vSum, bound = p + vFull;
      const auto hypothesis = p > vNone;
      const auto sure = bound < vSureBelow;
      const auto kept = hypothesis & (value >= vCut) & ~sure;
      if ((kept[0] | kept[1] | ~hypothesis[0] | ~hypothesis[1]) != 0) {
        judge(a);
        judge(a + 1);
        continue;
      }
      dropped += 2;
      surely += static_cast<std::size_t>((sure[0] & 1) + (sure[1] & 1));
      const Pair sureGap = bound + vGain - vSureLeader;
      const Pair trailing = value - vLeader + vDelta;
      const Pair tighter = trailing < sureGap ? trailing : sureGap;  // std::min(sureGap, t)
      const Pair gap = value < vCut ? tighter : sureGap;
      const auto counted = ~(gap < vFloor);
      gapBuffer[gathered] = gap[0];
      gathered += static_cast<std::size_t>(counted[0] & 1);
      gapBuffer[gathered] = gap[1];
      gathered += static_cast<std::size_t>(counted[1] & 1);
    }
  }
  for (; a < n; ++a) judge(a);
  gapSum.countBelowFloor(dropped - gathered);
  BinnedLogSum::Batch gaps(gapSum);
  for (std::size_t b = 0; b < gathered; ++b) gaps.add(gapBuffer[b]);
  return {keep, dropped, surely};
}

}  // namespace

SearchResult BailoutSearch::search(const std::vector<ActiveWord>& activeIn,
                                   std::span<const HypothesisSet> sets, bool learn) const {
  const auto start = std::chrono::steady_clock::now();
  const double inf = std::numeric_limits<double>::infinity();
  SearchResult result;
  result.logLikelihood.resize(sets.size());
  result.survivors.resize(sets.size());

  // The race saves postings work only; below this much of it, the exact path is cheaper.
  std::size_t postingsWork = 0, hypotheses = 0;
  for (const auto& set : sets) {
    for (const auto& w : activeIn) postingsWork += set.index->postings(w.word).size();
    hypotheses += set.index->size();
  }
  result.statistics.postingsWork = postingsWork;
  // Too few postings to pay for the race's set-up, or a map on which the race has been
  // walking most of them anyway (RaceCostModel).
  const bool volumePays = postingsWork >= 4 * (hypotheses + 8 * activeIn.size());
  const bool consultModel =
      !options_.alwaysRace && options_.learnWhenToRace && volumePays && (costModelUsed_ || !learn);
  RaceCostModel& costModel = learn ? costModel_ : unstoredCostModel_;
  const bool race =
      options_.alwaysRace || (consultModel ? costModel.shouldRace(hypotheses) : volumePays);
  result.statistics.costModel.asked = consultModel && learn;
  result.statistics.costModel.raced = race;
  result.statistics.costModel.hypotheses = hypotheses;
  if (!race) {
    for (std::size_t s = 0; s < sets.size(); ++s) {
      auto& out = result.logLikelihood[s];
      sets[s].index->logLikelihoods(activeIn, out, pool_);
      for (PlaceId i = 0; i < out.size(); ++i) {
        if (i < sets[s].logPrior.size() && sets[s].logPrior[i] > -inf) {
          ++result.statistics.hypotheses;
        } else {
          out[i] = -inf;
        }
      }
    }
    result.statistics.survivors = result.statistics.hypotheses;
    result.statistics.postingsWalked = static_cast<double>(postingsWork);
    result.statistics.raceCost = static_cast<double>(postingsWork);
    result.statistics.meanFeatures = model_.vocabularySize();
    result.statistics.meanActiveFeatures = static_cast<double>(activeIn.size());
    result.statistics.activeWords = activeIn.size();
    result.statistics.milliseconds =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    return result;
  }
  result.statistics.raced = true;

  // Groups (distinct m) over all sets.
  std::vector<std::vector<PlaceIndex::Group>> setGroups(sets.size());
  std::vector<std::uint32_t> ms;
  for (std::size_t s = 0; s < sets.size(); ++s) {
    setGroups[s] = sets[s].index->groups();
    for (const auto& g : setGroups[s]) ms.push_back(g.m);
  }
  std::sort(ms.begin(), ms.end());
  ms.erase(std::unique(ms.begin(), ms.end()), ms.end());
  const std::size_t nG = ms.size();
  auto groupOf = [&ms](std::uint32_t m) {
    return static_cast<std::size_t>(std::lower_bound(ms.begin(), ms.end(), m) - ms.begin());
  };
  std::vector<std::uint8_t> onlySeenOnce(sets.size(), 0);
  for (std::size_t s = 0; s < sets.size(); ++s) onlySeenOnce[s] = sets[s].index->allSeenOnce();
  std::vector<double> groupPlaces(nG, 0.0), allAbsent(nG, 0.0);
  std::size_t totalPlaces = 0;
  for (std::size_t s = 0; s < sets.size(); ++s) {
    for (const auto& g : setGroups[s]) {
      groupPlaces[groupOf(g.m)] += g.places;
      allAbsent[groupOf(g.m)] = g.allAbsent;
      totalPlaces += g.places;
    }
  }

  // Feature order: information gain -ln p(z_q = s_q | z_p = s_p) (Eq. 13), or random.
  std::vector<ActiveWord> active = activeIn;
  if (options_.order == FeatureOrder::InformationGain) {
    std::vector<std::pair<double, std::size_t>> gain(active.size());
    for (std::size_t k = 0; k < active.size(); ++k) {
      const auto& w = active[k];
      gain[k] = {model_.commonTerms(w.word)
                     .informationGain[(w.present ? 2 : 0) + (w.parentPresent ? 1 : 0)],
                 k};
    }
    std::sort(gain.begin(), gain.end(), [](const auto& a, const auto& b) {
      return a.first != b.first ? a.first > b.first : a.second < b.second;
    });
    std::vector<ActiveWord> ordered;
    ordered.reserve(active.size());
    for (const auto& [g, k] : gain) ordered.push_back(active[k]);
    active = std::move(ordered);
  } else {
    std::mt19937_64 rng(options_.seed + 0x9E3779B97F4A7C15ull * ++queries_);
    std::shuffle(active.begin(), active.end(), rng);
  }
  const std::size_t nA = active.size();

  // Per active word and group: d_q for places without the word (g) and its all-absent
  // value (b0); per (m, n) bin the corrections; and the spread of d_q over the hypotheses.
  std::vector<double> without(nA * nG), absentBase(nA * nG);
  std::vector<std::uint32_t> binStart(nA + 1, 0);
  std::vector<BinValue> bins;
  std::vector<double> suffixVariance(nA + 1, 0.0), suffixMax(nA + 1, 0.0),
      suffixRange2(nA + 1, 0.0);
  std::vector<double> variance(nA), range(nA);
  std::vector<double> withWord(nG);
  // The same per group, about the group's own mean, for the cut against an exact leader: per
  // word and group the mean of d_q, its variance and its largest rise above the mean (one
  // hypothesis' own spread, not the difference of two).
  std::vector<double> groupMean(nA * nG), groupVariance(nA * nG), groupRise(nA * nG);
  std::vector<double> groupSumOf(nG), groupSum2Of(nG), groupHi(nG);
  for (std::size_t k = 0; k < nA; ++k) {
    const ActiveWord& w = active[k];
    for (std::size_t j = 0; j < nG; ++j) {
      without[k * nG + j] = model_.termLog(w.word, w.present, w.parentPresent, ms[j], 0);
      absentBase[k * nG + j] = model_.termLog(w.word, false, false, ms[j], 0);
    }
    binStart[k] = static_cast<std::uint32_t>(bins.size());
    std::fill(withWord.begin(), withWord.end(), 0.0);
    std::fill(groupSumOf.begin(), groupSumOf.end(), 0.0);
    std::fill(groupSum2Of.begin(), groupSum2Of.end(), 0.0);
    std::fill(groupHi.begin(), groupHi.end(), -inf);
    double sum = 0, sum2 = 0, lo = inf, hi = -inf;
    for (std::size_t s = 0; s < sets.size(); ++s) {
      // An index whose places were all seen once has one bin per word, (1, 1), as large
      // as its postings list: no need to read the histogram.
      PlaceIndex::WordBin single{1, 1, 0};
      std::span<const PlaceIndex::WordBin> wordBins;
      if (onlySeenOnce[s]) {
        single.places = static_cast<std::uint32_t>(sets[s].index->postings(w.word).size());
        if (single.places > 0) wordBins = {&single, 1};
      } else {
        wordBins = sets[s].index->histogram(w.word);
      }
      for (const auto& b : wordBins) {
        const std::size_t j = groupOf(b.m);
        auto it = std::find_if(bins.begin() + binStart[k], bins.end(),
                               [&](const BinValue& v) { return v.m == b.m && v.n == b.n; });
        if (it == bins.end()) {
          const double e =
              model_.termLog(w.word, w.present, w.parentPresent, b.m, b.n) - without[k * nG + j];
          const double c = model_.termLog(w.word, false, false, b.m, b.n) - absentBase[k * nG + j];
          bins.push_back({b.m, b.n, e, c});
          it = bins.end() - 1;
        }
        const double value = without[k * nG + j] + it->present - it->absent;
        sum += b.places * value;
        sum2 += b.places * value * value;
        lo = std::min(lo, value);
        hi = std::max(hi, value);
        withWord[j] += b.places;
        groupSumOf[j] += b.places * value;
        groupSum2Of[j] += b.places * value * value;
        groupHi[j] = std::max(groupHi[j], value);
      }
    }
    for (std::size_t j = 0; j < nG; ++j) {
      const double rest = groupPlaces[j] - withWord[j];
      if (rest <= 0) continue;
      const double value = without[k * nG + j];
      sum += rest * value;
      sum2 += rest * value * value;
      lo = std::min(lo, value);
      hi = std::max(hi, value);
      groupSumOf[j] += rest * value;
      groupSum2Of[j] += rest * value * value;
      groupHi[j] = std::max(groupHi[j], value);
    }
    for (std::size_t j = 0; j < nG; ++j) {
      const double places = std::max(1.0, groupPlaces[j]);
      const double mean = groupSumOf[j] / places;
      groupMean[k * nG + j] = mean;
      groupVariance[k * nG + j] = std::max(0.0, groupSum2Of[j] / places - mean * mean);
      groupRise[k * nG + j] = groupHi[j] > mean ? groupHi[j] - mean : 0.0;
    }
    const double n = static_cast<double>(std::max<std::size_t>(1, totalPlaces));
    const double mean = sum / n;
    variance[k] = 2.0 * std::max(0.0, sum2 / n - mean * mean);  // Var(X) of two draws
    range[k] = hi > lo ? hi - lo : 0.0;
  }
  binStart[nA] = static_cast<std::uint32_t>(bins.size());
  // What a place can still gain from the words after k, at most: per word the largest
  // correction of any (m, n) bin it has (0 for a place without the word). The sure cut
  // below drops a place whose score plus this cannot come within C of an exact score.
  std::vector<double> suffixGain(nA + 1, 0.0);
  for (std::size_t k = nA; k-- > 0;) {
    suffixVariance[k] = suffixVariance[k + 1] + variance[k];
    suffixMax[k] = std::max(suffixMax[k + 1], range[k]);
    suffixRange2[k] = suffixRange2[k + 1] + range[k] * range[k];
    double gain = 0.0;
    for (std::uint32_t b = binStart[k]; b < binStart[k + 1]; ++b)
      gain = std::max(gain, bins[b].present - bins[b].absent);
    suffixGain[k] = suffixGain[k + 1] + gain;
  }
  // Per group, after word k: the remaining words' summed mean and variance, and their largest
  // rise above the mean.
  std::vector<double> suffixGroupMean((nA + 1) * nG, 0.0), suffixGroupVariance((nA + 1) * nG, 0.0),
      suffixGroupRise((nA + 1) * nG, 0.0);
  for (std::size_t k = nA; k-- > 0;) {
    for (std::size_t j = 0; j < nG; ++j) {
      const std::size_t at = k * nG + j, after = (k + 1) * nG + j;
      suffixGroupMean[at] = suffixGroupMean[after] + groupMean[at];
      suffixGroupVariance[at] = suffixGroupVariance[after] + groupVariance[at];
      suffixGroupRise[at] = std::max(suffixGroupRise[after], groupRise[at]);
    }
  }

  // The inactive words come first: their factors are known in closed form, per group
  // A(m) minus the active words' all-absent terms, per place C_i.
  std::vector<double> groupSum(nG), fullGroupSum(nG);
  for (std::size_t j = 0; j < nG; ++j) {
    groupSum[j] = allAbsent[j];
    for (std::size_t k = 0; k < nA; ++k) groupSum[j] -= absentBase[k * nG + j];
    fullGroupSum[j] = groupSum[j];
    for (std::size_t k = 0; k < nA; ++k) fullGroupSum[j] += without[k * nG + j];
  }
  // Active word -> its position in the race, to finish one place exactly from its own words.
  std::vector<std::int32_t>& position = position_;
  position.assign(model_.vocabularySize(), -1);
  for (std::size_t k = 0; k < nA; ++k) position[active[k].word] = static_cast<std::int32_t>(k);
  std::vector<SetState>& state = scratch_;
  state.resize(sets.size());
  std::size_t aliveTotal = 0;
  for (std::size_t s = 0; s < sets.size(); ++s) {
    const PlaceIndex& index = *sets[s].index;
    SetState& st = state[s];
    const std::size_t k = index.size();
    // One pass over the places. With one group (every place seen as often) the groups are
    // all 0 and stay so from one query to the next. The hypotheses stay implicit (the places
    // of finite partial) until the first drop pass lists those it keeps: on a revisit of a large
    // map that pass drops nearly all of them, so they are never listed (BailoutSearch::SetState).
    st.partial.resize(k);
    st.alive.resize(k);  // uninitialised (SetState): written by the first drop pass or listing
    st.aliveList.resize(k);
    const bool oneGroup = nG == 1;
    if (oneGroup && !st.groupsZero) std::fill(st.group.begin(), st.group.end(), 0);
    st.groupsZero = oneGroup;
    st.group.resize(k, 0);
    // Raw pointers: a flag's byte store may alias any member, which would otherwise be
    // reloaded (and the list's end re-read for a push_back) for every place.
    const std::uint32_t* const observations = index.observationCounts().data();
    const double* const prior = sets[s].logPrior.data();
    const std::size_t priors = std::min(sets[s].logPrior.size(), k);
    std::uint32_t* const group = st.group.data();
    if (!oneGroup)
      for (PlaceId i = 0; i < k; ++i)
        group[i] = static_cast<std::uint32_t>(groupOf(observations[i]));
    st.listed = false;
    st.priors = priors;
    // The sums start in the first walk, tile by tile (startPartials), which also counts the
    // hypotheses; until then the count is the caller's, or one pass over the priors. With no
    // active word there is no walk: they start here.
    if (nA == 0) {
      st.count =
          startPartials(prior, index.placeCorrections().data(), 0, priors, st.partial.data());
    } else {
      st.count = sets[s].hypotheses ? std::min(*sets[s].hypotheses, priors)
                                    : countHypotheses(prior, priors);
    }
    aliveTotal += st.count;
  }
  if (nA == 0) result.statistics.hypotheses = aliveTotal;
  result.statistics.activeWords = nA;
  // A set whose hypotheses are still implicit (no drop pass yet), listed.
  auto listAlive = [&](std::size_t s) {
    SetState& st = state[s];
    if (st.listed) return;
    st.count = listHypotheses(sets[s].logPrior.data(), st.priors, sets[s].index->size(),
                              st.alive.data(), st.aliveList.data());
    st.aliveList.resize(st.count);
    st.listed = true;
  };

  auto binOf = [&](std::size_t k, std::uint32_t m, std::uint32_t n) -> const BinValue& {
    for (std::uint32_t b = binStart[k]; b + 1 < binStart[k + 1]; ++b)
      if (bins[b].m == m && bins[b].n == n) return bins[b];
    assert(bins[binStart[k + 1] - 1].m == m && bins[binStart[k + 1] - 1].n == n);
    return bins[binStart[k + 1] - 1];  // the histogram guarantees the bin exists
  };

  // Postings still to walk after word k, to decide when finishing the survivors directly
  // is cheaper than racing on.
  std::vector<std::size_t> postingsAfter(nA + 1, 0);
  for (std::size_t k = nA; k-- > 0;) {
    postingsAfter[k] = postingsAfter[k + 1];
    for (const auto& set : sets) postingsAfter[k] += set.index->postings(active[k].word).size();
  }
  // Mean length of a hypothesis' word list: what finishing it by a merge walks.
  double volume = 0, places = 0;
  for (const auto& set : sets) {
    volume += static_cast<double>(set.index->postingsVolume());
    places += static_cast<double>(set.index->size());
  }
  const double meanPlaceWords = places > 0 ? volume / places : 0.0;
  // Measured (bench, one thread; docs/BENCHMARKS.md, "Cheaper checks" and "The posterior's
  // exps"): a finished word costs about four postings of a walk. At a million places a query
  // that finished 21,667 survivors took 27 ms for it, 4.2 ns per word against ~1 ns per
  // posting walked; with four instead of two the queries that race thousands of survivors to
  // the end check on and finish fewer (the three slowest: 61, 59, 47 -> 49, 49, 43 ms), and
  // at 100,000 places four gave about what two did.
  constexpr double finishCostPerWord = 4.0;

  // Place i's partial sum with the rest of its own words from position `next` on added
  // (in its word order, as a postings walk would).
  auto finished = [&](std::size_t s, PlaceId i, std::size_t next) {
    const PlaceIndex& index = *sets[s].index;
    const std::uint32_t m = index.observationCounts()[i];
    double value = state[s].partial[i];
    index.forEachWord(i, [&](WordId word, std::uint32_t count) {
      const std::int32_t k = position[word];
      if (k < 0 || static_cast<std::size_t>(k) < next) return;
      const BinValue& b = binOf(static_cast<std::size_t>(k), m, count);
      value += b.present - b.absent;
    });
    return value;
  };
  double sureLeader = -inf;  // the best exact score found so far
  // Every place finished at a check so far, with its exact final score: those within C of the
  // sure leader are held at every later check (the exact-leader cut would drop them).
  struct Finished {
    std::size_t set;
    PlaceId place;
    double score;
  };
  std::vector<Finished> finishedSoFar;
  // The drops' gaps of one check, every one below -C, summed to the bound of
  // SearchStatistics::discardedLogGap without an exp each (take() empties it for the next).
  BinnedLogSum& dropGaps = dropGaps_;

  std::size_t work = 0, processed = 0;
  double walked = 0;       // postings walked, and finishing's cost in postings
  std::size_t passed = 0;  // hypotheses visited by the checks
  std::size_t droppedTotal = 0;
  // A first check that leaves most hypotheses standing marks a query of no clear leader (an
  // unseen place): later checks would drop most of them, but only after walking most of the
  // postings anyway, and then finishing thousands of survivors from their own word lists at
  // random places in memory. Such a query gives up the race: the rest of its words are walked
  // for all it kept, as the exact pass would, with no further checks.
  bool givenUp = false;
  bool lastCheckDroppedMost = false;
  constexpr std::size_t kFinishAnyway = 64;
  // Whether `dropped` of the hypotheses leaves more than BailoutOptions::giveUpShare standing
  // (the kept count against the bar: at 0.99 exactly the old integer test, D * 100 < H).
  const auto keepsMost = [&](double dropped) {
    const auto hypotheses = static_cast<double>(result.statistics.hypotheses);
    return options_.giveUp && hypotheses - dropped > options_.giveUpShare * hypotheses;
  };
  double discardedFeatures = 0;  // active features evaluated by the discarded hypotheses
  // The words up to the next check are walked together, a tile of places at a time (every
  // word's postings in a tile before the next tile): a large map's per-place sums then stay
  // in cache instead of being fetched once per posting. Each place still sums its words in
  // race order, so the result is the same as walking word by word. The tile is the exact pass's
  // (PlaceIndex::logLikelihoodsOf).
  constexpr PlaceId kTile = 1 << 16, kMinThreadTile = 1 << 12;
  const unsigned threads = pool_ != nullptr ? pool_->threads() : 1;
  std::vector<PostingsList::Cursor> cursors;
  // A set no drop pass listed keeps every hypothesis (a race given up on at its first check:
  // an unseen place). It is listed only to finish its survivors or to hand them on; else its
  // likelihoods are written by its last walk (`written`), or in one pass over its places after.
  auto handsOnList = [&](std::size_t s, std::size_t survivors) {
    return options_.survivorListShare > 0.0 &&
           static_cast<double>(survivors) <=
               options_.survivorListShare * static_cast<double>(sets[s].index->size());
  };
  std::vector<std::uint8_t> written(sets.size(), 0);
  std::vector<Leading> setLeading(sets.size());  // a check's leader pass over each implicit set
  for (std::size_t k = 0; k < nA;) {
    // The batch [k, end): where the word-by-word race would check or finish next.
    std::size_t end = k;
    bool finish = false;
    while (end < nA) {
      for (std::size_t s = 0; s < sets.size(); ++s)
        if (state[s].count > 0) work += sets[s].index->postings(active[end].word).size();
      ++end;
      if (end == nA) break;
      if (givenUp) continue;  // the rest of the words in one batch, no more checks
      // Once few survive, finishing each survivor from its own word list costs less than the
      // remaining postings: finish them exactly, no more checks. A word of a place's own list
      // (a varint decoded, its race position looked up at random, its bin found) costs more
      // than a posting of a walk (a sequential read and an alive test): finishCostPerWord.
      // While the checks still drop most of what they judge and more than a few survive,
      // another check (due after a word or two) is cheaper still: a revisit whose first check
      // kept thousands near the leader (the exact-leader cut's band) drops most of them within
      // a few words, where finishing them all cost as much as the rest of the race.
      const bool checksPay = lastCheckDroppedMost && aliveTotal > kFinishAnyway;
      if (!checksPay && static_cast<double>(aliveTotal) * meanPlaceWords * finishCostPerWord <
                            static_cast<double>(postingsAfter[end])) {
        finish = true;
        break;
      }
      // Check when the work since the last check pays several times for a pass over the
      // survivors (an early check, with Delta still large, discards little).
      // (The first check sooner: BailoutOptions::firstCheckPostings.)
      const double perHypothesis = passed == 0 ? options_.firstCheckPostings : 4.0;
      if (static_cast<double>(work) >= perHypothesis * static_cast<double>(aliveTotal)) break;
    }
    const std::size_t batchWork = work;
    walked += static_cast<double>(batchWork);
    for (std::size_t j = k; j < end; ++j)
      for (std::size_t g = 0; g < nG; ++g) groupSum[g] += without[j * nG + g];
    // What the walk does besides its postings, tile by tile while a tile's sums are in cache
    // (each a pass of its own over a million places' sums otherwise): the first walk starts
    // the sums and counts the hypotheses; a walk that a check follows makes the check's leader
    // pass over a set still implicit; the last walk of a set that no drop pass listed writes
    // its likelihoods.
    const bool firstWalk = k == 0;
    const bool checkAfter = !finish && end < nA;
    const bool lastWalk = !finish && end == nA;
    for (auto& lead : setLeading) lead = Leading{};
    for (std::size_t s = 0; s < sets.size(); ++s) {
      const PlaceIndex& index = *sets[s].index;
      SetState& st = state[s];
      if (st.count == 0 && !firstWalk) continue;
      const std::uint32_t* const observations = index.observationCounts().data();
      const std::uint8_t* const alive = st.alive.data();
      double* const partial = st.partial.data();
      const double* const prior = sets[s].logPrior.data();
      const double* const correction = index.placeCorrections().data();
      const std::uint32_t* const group = st.group.data();
      const std::uint32_t* const leadGroup = nG > 1 ? group : nullptr;
      const std::size_t priors = st.priors;
      const PlaceId count = static_cast<PlaceId>(index.size());
      const bool leadHere = checkAfter && !st.listed;
      // Walks the batch's words from `cursors` (one per word of the batch) up to the place
      // tileEnd, leaving them there. A place's sum is only ever touched by its own tile.
      // Until the first drop every place is walked without testing whether it is alive: a
      // place that is not a hypothesis has a sum that nothing reads (the first batch of every
      // race, and all of one that gave up before its first drop pass).
      auto walkWords = [&](PlaceId tileEnd, std::span<PostingsList::Cursor> cursors,
                           auto testAlive) {
        for (std::size_t j = k; j < end; ++j) {
          constexpr std::size_t kAhead = 4;  // as the exact pass: each list's start is a miss
          if (j + kAhead < end)
            index.postings(active[j + kAhead].word).prefetch(cursors[j + kAhead - k]);
          const PostingsList& postings = index.postings(active[j].word);
          if (postings.empty()) continue;
          PostingsList::Cursor& cursor = cursors[j - k];
          const BinValue* last = &bins[binStart[j]];
          if (binStart[j + 1] - binStart[j] == 1) {  // every place with the word has one (m, n)
            const double only = last->present - last->absent;
            postings.walkPlaces(cursor, tileEnd, [&](PlaceId place) FABMAP_INLINE_CALLBACK {
              if (!testAlive || alive[place]) partial[place] += only;
            });
            continue;
          }
          postings.walk(cursor, tileEnd,
                        [&](PlaceId place, std::uint32_t count) FABMAP_INLINE_CALLBACK {
                          if (testAlive && !alive[place]) return;
                          const std::uint32_t m = observations[place];
                          if (last->m != m || last->n != count) last = &binOf(j, m, count);
                          partial[place] += last->present - last->absent;
                        });
        }
      };
      const bool noneDropped = droppedTotal == 0;
      // One tile [from, to): returns the hypotheses it started (the first walk), offers its
      // places to `lead` (a leader pass here), appends its likelihoods to `out` (non-null).
      auto walkTile = [&](PlaceId from, PlaceId to, std::span<PostingsList::Cursor> cursors,
                          Leading* lead, std::vector<double>* out) {
        const std::size_t last = std::min<std::size_t>(to, priors);
        std::size_t started = 0;
        if (firstWalk) started = startPartials(prior, correction, from, last, partial);
        if (noneDropped) {
          walkWords(to, cursors, std::false_type{});
        } else {
          walkWords(to, cursors, std::true_type{});
        }
        if (lead != nullptr && from < last)
          leadingOfRange(from, static_cast<PlaceId>(last), partial, leadGroup, groupSum.data(),
                         fullGroupSum.data(), options_.prune, s, *lead);
        if (out != nullptr)
          appendImpliedLogLikelihoods(partial, group, fullGroupSum.data(), prior, priors, from, to,
                                      *out);
        return started;
      };
      // With several threads, and a batch with postings enough to pay for waking them (as
      // the exact pass decides), the tiles are shared out: about four per thread so that
      // they even out (fewer on a small map: a tile holds at least kMinThreadTile places),
      // each finding its start in every list. The sums are the same to the bit: each place
      // still adds its words in race order, and the tiles' leader passes are merged in order.
      const bool share = threads > 1 && batchWork >= kWorkWorthSharing;
      const PlaceId tile =
          share ? std::clamp<PlaceId>(count / (4 * threads) + 1, kMinThreadTile, kTile) : kTile;
      const std::size_t tiles = (static_cast<std::size_t>(count) + tile - 1) / tile;
      std::size_t started = 0;
      if (share && tiles > 1) {
        ++result.statistics.sharedWalks;
        std::vector<Leading> tileLeading(leadHere ? tiles : 0);
        std::vector<std::size_t> tileStarted(tiles, 0);
        pool_->run(tiles, [&](std::size_t t) {
          const PlaceId from = static_cast<PlaceId>(t * tile);
          const auto to = static_cast<PlaceId>(std::min<std::size_t>(count, (t + 1) * tile));
          std::vector<PostingsList::Cursor> own(end - k);
          for (std::size_t j = k; j < end; ++j)
            own[j - k] = index.postings(active[j].word).cursorAt(from);
          tileStarted[t] = walkTile(from, to, own, leadHere ? &tileLeading[t] : nullptr, nullptr);
        });
        for (const Leading& lead : tileLeading) setLeading[s].merge(lead);
        for (const std::size_t n : tileStarted) started += n;
      } else {
        // A set that no drop pass listed and that hands on no list: its likelihoods are
        // written here (the survivors are all its hypotheses, the hint's count until counted).
        std::vector<double>* out = nullptr;
        if (lastWalk && !st.listed && !handsOnList(s, st.count)) {
          out = &result.logLikelihood[s];
          out->clear();
          out->reserve(count);
          written[s] = 1;
        }
        cursors.assign(end - k, PostingsList::Cursor{});
        for (PlaceId from = 0; from < count; from += std::min(tile, count - from))
          started += walkTile(from, from + std::min(tile, count - from), cursors,
                              leadHere ? &setLeading[s] : nullptr, out);
      }
      if (firstWalk) st.count = started;
    }
    if (firstWalk) {
      aliveTotal = 0;
      for (const SetState& st : state) aliveTotal += st.count;
      result.statistics.hypotheses = aliveTotal;
    }
    processed = end;
    k = end;
    if (finish || end == nA) break;
    work = 0;
    passed += aliveTotal;
    // With the exact-leader cut each of the two cuts may drop the best with half of epsilon.
    const bool bennett = options_.policy == BoundPolicy::Bennett ||
                         (options_.policy == BoundPolicy::Auto && aliveTotal >= 32);
    const bool leaderCut = options_.exactLeaderCut && options_.prune && bennett;
    const double epsilon = leaderCut ? options_.epsilon / 2.0 : options_.epsilon;
    const double delta = bailoutThreshold(options_.policy, epsilon, aliveTotal, suffixMax[end],
                                          suffixVariance[end], suffixRange2[end]);
    // The leader pass: the best value, and the few best by their bound (partial plus every
    // remaining word's largest gain, the same for all), finished exactly: their best is a sure
    // leader. A set still implicit had its pass in the walk; a listed one's is over its list.
    Leading lead;
    for (std::size_t s = 0; s < state.size(); ++s) {
      const SetState& st = state[s];
      if (!st.listed) {
        lead.merge(setLeading[s]);
        continue;
      }
      leadingOfList(st.aliveList.data(), st.count, st.partial.data(),
                    nG > 1 ? st.group.data() : nullptr, groupSum.data(), fullGroupSum.data(),
                    options_.prune, s, lead);
    }
    const double leader = lead.best;
    const auto& top = lead.top;
    for (const Leading::Entry& entry : top) {
      if (entry.bound == -inf) continue;
      const std::size_t set = entry.set;
      const PlaceId place = entry.place;
      const double score = finished(set, place, end) + fullGroupSum[state[set].group[place]];
      sureLeader = std::max(sureLeader, score);
      if (std::none_of(finishedSoFar.begin(), finishedSoFar.end(),
                       [&](const Finished& f) { return f.set == set && f.place == place; }))
        finishedSoFar.push_back({set, place, score});
    }
    const double cut = leader - delta - options_.margin;
    // The exact-leader cut, per group g: a place whose value plus the remaining words' mean for
    // g and Bennett's one-sided deviation (epsilon / 2) stays more than C below the sure
    // leader's exact score. One comparison serves both cuts: a group's sums are lowered by how
    // far its own cut lies above `cut`, so that value < cut where either cut drops, and the
    // trailing gap bound of a drop (value - leader + delta) becomes the tighter of the two
    // cuts' (value + mean + deviation - sure leader, where the exact-leader cut is higher).
    std::vector<double> judgedSums = groupSum;
    // The places finished so far within C of the sure leader (their scores are exact, and a
    // revisit's own remaining words are far above the mean: the cut would drop the best) stay.
    // Those still alive: every hypothesis before a set's first drop pass, its alive flag after.
    std::vector<Finished> held;
    const double band = 2.0 * options_.margin;
    // (With an infinite delta Bennett's cut is -inf and drops nothing; this cut is then off too.)
    if (leaderCut && sureLeader > -inf && cut > -inf) {
      for (const Finished& f : finishedSoFar)
        if (f.score >= sureLeader - options_.margin &&
            (!state[f.set].listed || state[f.set].alive[f.place] != 0))
          held.push_back(f);
      for (std::size_t g = 0; g < nG; ++g) {
        const std::size_t at = end * nG + g;
        const double deviation =
            oneSidedBennettThreshold(epsilon, suffixGroupRise[at], suffixGroupVariance[at]);
        // Never within `band` of the leader's value: the cut takes a place's remaining words
        // as a draw from all places', which a place that has matched the query as well as the
        // leader so far (a copy of it, a neighbour on the route) is not. Such places race on.
        // The gap bound of a drop below the clamped cut is then looser, never wrong.
        const double groupCut =
            std::min(sureLeader - options_.margin - deviation - suffixGroupMean[at], leader - band);
        if (groupCut > cut) judgedSums[g] -= groupCut - cut;
      }
    }
    spdlog::trace(
        "bail-out check after {} of {} active words: {} alive, M {:.3g}, v {:.3g}, delta {:.3g}",
        end, nA, aliveTotal, suffixMax[end], suffixVariance[end], delta);
    // Certain, no epsilon: the bound never underestimates the final score (the slack covers
    // rounding, so that with C = 0 the sure leader's own place is never dropped).
    const double sureBelow = sureLeader - options_.margin - 1e-9 * (1.0 + std::abs(sureLeader)) -
                             suffixGain[end];  // against partial + fullGroupSum
    // A check about to give up (it would leave most standing) need not drop anything: keeping a
    // hypothesis is always allowed, and a race with no drop walks the rest of its words without
    // testing who is alive and answers exactly. A sample of the hypotheses says so before the
    // pass that drops: on a query with no clear leader (an unseen place) that pass is skipped.
    if (keepsMost(static_cast<double>(droppedTotal))) {
      const double dropShare =
          sampledDropShare(state, judgedSums, fullGroupSum, cut, sureBelow, options_.giveUpSample);
      if (dropShare >= 0.0 && keepsMost(static_cast<double>(droppedTotal) +
                                        dropShare * static_cast<double>(aliveTotal))) {
        givenUp = true;
        result.statistics.gaveUpBeforeDropping = true;
        continue;
      }
    }
    aliveTotal = 0;
    std::size_t dropped = 0, surely = 0;
    const double gainAfter = suffixGain[end];
    const CheckCut checkCut{cut,
                            sureBelow,
                            leader,
                            delta,
                            gainAfter,
                            sureLeader,
                            judgedSums.data(),
                            fullGroupSum.data()};
    // The best few by their bound are likely the best of the drops: with the floor at theirs
    // from the start, the compare in add() is rarely mispredicted.
    const auto isHeld = [&](std::size_t s, PlaceId i) {
      return std::any_of(held.begin(), held.end(),
                         [&](const Finished& f) { return f.set == s && f.place == i; });
    };
    // The floor raised to place i's gap if the pass drops it.
    const auto raiseFloorTo = [&](std::size_t s, PlaceId i) {
      const double p = state[s].partial[i];
      if (!(p > -inf) || isHeld(s, i)) return;
      const std::uint32_t g = state[s].group[i];
      const double value = p + judgedSums[g];
      const double bound = p + fullGroupSum[g];
      if (value >= cut && !(bound < sureBelow)) return;
      dropGaps.raiseFloor(dropGapOf(checkCut, value, bound));
    };
    for (const Leading::Entry& e : top)
      if (e.bound > -inf) raiseFloorTo(e.set, e.place);
    // And an even spread of the hypotheses: when the best few are all held (places like the
    // leader), nothing else raised the floor, and the pass gathered every drop, the floor
    // rising as they came (a million of them at a million places: 5 to 13 ms instead of 1.7).
    // Each is a drop the pass adds, so the floor stays at or below the largest of them.
    constexpr std::size_t kFloorSample = 256;
    for (std::size_t s = 0; s < state.size(); ++s) {
      const SetState& st = state[s];
      const std::size_t n = st.listed ? st.count : st.priors;
      const std::size_t step = std::max<std::size_t>(1, n / kFloorSample);
      for (std::size_t a = 0; a < n; a += step)
        raiseFloorTo(s, st.listed ? st.aliveList[a] : static_cast<PlaceId>(a));
    }
    // Held places pass the drop pass with an infinite sum, restored after it.
    std::vector<double> heldPartial(held.size());
    for (std::size_t h = 0; h < held.size(); ++h) {
      double& p = state[held[h].set].partial[held[h].place];
      heldPartial[h] = p;
      p = inf;
    }
    for (std::size_t s = 0; s < state.size(); ++s) {
      SetState& st = state[s];
      const std::size_t n = st.listed ? st.count : st.priors;
      if (gapBuffer_.size() < n + 1) gapBuffer_.resize(n + 1);
      // A set's first pass sets only its kept places' flags: the others are cleared here, at
      // once (a store less per dropped place).
      if (!st.listed) std::fill(st.alive.begin(), st.alive.end(), std::uint8_t{0});
      const auto drop = [&](auto listed, auto oneGroup) {
        return dropBelow<decltype(listed)::value, decltype(oneGroup)::value>(
            checkCut, st.partial.data(), st.group.data(), st.alive.data(), st.aliveList.data(), n,
            gapBuffer_.data(), dropGaps);
      };
      const Drops d = st.listed ? (nG == 1 ? drop(std::true_type{}, std::true_type{})
                                           : drop(std::true_type{}, std::false_type{}))
                                : (nG == 1 ? drop(std::false_type{}, std::true_type{})
                                           : drop(std::false_type{}, std::false_type{}));
      dropped += d.dropped;
      surely += d.surely;
      st.aliveList.resize(d.kept);
      st.count = d.kept;
      st.listed = true;
      aliveTotal += d.kept;
    }
    for (std::size_t h = 0; h < held.size(); ++h)
      state[held[h].set].partial[held[h].place] = heldPartial[h];
    result.statistics.discardedLogGap =
        BinnedLogSum::logAdd(result.statistics.discardedLogGap, dropGaps.take());
    result.statistics.surelyDiscarded += surely;
    discardedFeatures += static_cast<double>(end) * static_cast<double>(dropped);
    droppedTotal += dropped;
    lastCheckDroppedMost = 2 * dropped > dropped + aliveTotal;
    if (keepsMost(static_cast<double>(droppedTotal))) givenUp = true;
  }
  result.statistics.gaveUp = givenUp;
  for (std::size_t s = 0; s < state.size(); ++s)
    if (processed < nA || handsOnList(s, state[s].count)) listAlive(s);

  if (processed < nA) {
    // The remaining active words, finished per survivor from its own word list (their
    // all-place terms are in fullGroupSum).
    walked += static_cast<double>(aliveTotal) * meanPlaceWords * finishCostPerWord;
    for (std::size_t s = 0; s < sets.size(); ++s) {
      SetState& st = state[s];
      for (PlaceId i : st.aliveList) st.partial[i] = finished(s, i, processed);
    }
  }

  // Survivors hold their exact log posterior; remove the prior.
  double features = 0, activeFeatures = 0;
  const double v = model_.vocabularySize();
  for (std::size_t s = 0; s < sets.size(); ++s) {
    const PlaceIndex& index = *sets[s].index;
    SetState& st = state[s];
    auto& out = result.logLikelihood[s];
    if (!st.listed) {
      if (!written[s]) {
        out.clear();
        out.reserve(index.size());
        appendImpliedLogLikelihoods(st.partial.data(), st.group.data(), fullGroupSum.data(),
                                    sets[s].logPrior.data(), st.priors, 0, index.size(), out);
      }
      result.statistics.survivors += st.count;
      continue;
    }
    out.assign(index.size(), -inf);
    for (PlaceId i : st.aliveList) {
      const std::uint32_t j = st.group[i];
      out[i] = st.partial[i] + fullGroupSum[j] - sets[s].logPrior[i];
    }
    result.statistics.survivors += st.aliveList.size();
    if (handsOnList(s, st.aliveList.size()))
      result.survivors[s] = std::vector<PlaceId>(st.aliveList.begin(), st.aliveList.end());
  }
  const double survivors = static_cast<double>(result.statistics.survivors);
  features = discardedFeatures + survivors * v;
  activeFeatures = discardedFeatures + survivors * static_cast<double>(nA);
  if (result.statistics.hypotheses > 0) {
    result.statistics.meanFeatures = features / static_cast<double>(result.statistics.hypotheses);
    result.statistics.meanActiveFeatures =
        activeFeatures / static_cast<double>(result.statistics.hypotheses);
  }
  result.statistics.postingsWalked = walked;
  result.statistics.checkedHypotheses = passed;
  // Beyond its postings, the race costs about kSetUpCost postings per hypothesis (its state
  // set, its output written) and kCheckCost per survivor a check visits (two sums, a compare,
  // a drop): a least-squares fit of the time ratio to the exact pass over 300 queries of
  // `fabmap bench --places 3000,10000,100000` (one thread), which it predicts within 15% for
  // revisits and unseen places at each size (docs/BENCHMARKS.md, "When the race pays").
  constexpr double kSetUpCost = 6.0, kCheckCost = 1.2;
  result.statistics.raceCost = walked +
                               kSetUpCost * static_cast<double>(result.statistics.hypotheses) +
                               kCheckCost * static_cast<double>(passed);
  double share =
      postingsWork > 0 ? result.statistics.raceCost / static_cast<double>(postingsWork) : 0.0;
  // A race that gave up walked every posting the exact pass walks, with its set-up and a
  // check on top: whatever the estimate says, it did not pay, and it counts as a race that
  // skips nothing (a map of unseen places only then takes the exact pass after two).
  if (givenUp) share = std::max(share, costModel.settings().hopelessShare);
  result.statistics.costModel.costShare = share;
  if (consultModel) costModel.recordRace(result.statistics.costModel.costShare, hypotheses);
  result.statistics.milliseconds =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace fabmap
