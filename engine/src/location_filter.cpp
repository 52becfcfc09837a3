#include "fabmap/location_filter.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <exception>
#include <limits>
#include <numeric>
#include <optional>
#include <random>
#include <tuple>

#include "fabmap/exponentials.hpp"

namespace fabmap {

NewPlaceMethod parseNewPlaceMethod(const std::string& name) {
  if (name == "sampling") return NewPlaceMethod::Sampling;
  if (name == "mean-field") return NewPlaceMethod::MeanField;
  throw Error(fmt::format("unknown new-place method '{}' (expected sampling or mean-field)", name));
}

std::string toString(NewPlaceMethod method) {
  return method == NewPlaceMethod::Sampling ? "sampling" : "mean-field";
}

LikelihoodMethod parseLikelihoodMethod(const std::string& name) {
  if (name == "dense") return LikelihoodMethod::Dense;
  if (name == "full") return LikelihoodMethod::Full;
  if (name == "bailout") return LikelihoodMethod::Bailout;
  throw Error(
      fmt::format("unknown likelihood method '{}' (expected dense, full or bailout)", name));
}

std::string toString(LikelihoodMethod method) {
  switch (method) {
    case LikelihoodMethod::Dense:
      return "dense";
    case LikelihoodMethod::Full:
      return "full";
    case LikelihoodMethod::Bailout:
      return "bailout";
  }
  return "?";
}

Association parseAssociation(const std::string& name) {
  if (name == "loop-closure") return Association::LoopClosure;
  if (name == "new-place") return Association::AlwaysNewPlace;
  if (name == "localize") return Association::LocalizeOnly;
  throw Error(fmt::format(
      "unknown association mode '{}' (expected loop-closure, new-place or localize)", name));
}

std::string toString(Association mode) {
  switch (mode) {
    case Association::LoopClosure:
      return "loop-closure";
    case Association::AlwaysNewPlace:
      return "new-place";
    case Association::LocalizeOnly:
      return "localize";
  }
  return "?";
}

std::string toString(Decision decision) {
  switch (decision) {
    case Decision::NewPlace:
      return "new-place";
    case Decision::LoopClosure:
      return "loop-closure";
    case Decision::None:
      return "none";
  }
  return "?";
}

void FilterParameters::validate() const {
  auto probability = [](double value, const char* name, bool open) {
    const bool ok = open ? (value > 0.0 && value < 1.0) : (value >= 0.0 && value <= 1.0);
    if (!ok) {
      throw Error(fmt::format("filter parameter {} must be in {} (got {})", name,
                              open ? "(0, 1)" : "[0, 1]", value));
    }
  };
  probability(pNew, "p_new", true);
  probability(motionWeight, "motion_weight", false);
  probability(neighbourBias, "neighbour_bias", false);
  probability(loopThreshold, "loop_threshold", false);
  if (loopThreshold <= 0.0)
    throw Error("filter parameter loop_threshold must be in (0, 1] (got 0)");
  bailout.validate();
}

namespace {

// Terms more than 60 nats below the largest add less than e^-60 each: leaving them out of a
// sum changes nothing at double precision for any realistic number of hypotheses (their
// posteriors are still computed).
constexpr double kNegligible = -60.0;

// Calls f(j) for the places of `listed` when it is given (ascending ids), else for every
// place 0..k-1: the places whose posterior may be non-zero.
template <typename F>
void forEachPlace(const std::vector<PlaceId>* listed, std::size_t k, F f) {
  if (listed != nullptr) {
    for (PlaceId j : *listed) f(j);
  } else {
    for (std::size_t j = 0; j < k; ++j) f(static_cast<PlaceId>(j));
  }
}

// The log posteriors v_t = ln p(Z | L) + ln prior of the places `listed` (ascending ids), or
// of every place 0..n-1 when it is null, written to `out`; -inf where the prior is. Also the
// largest (the first of equals, at firstAt; n when none is finite) and the largest of the
// others. Free functions over raw pointers, here and below: the values stay in registers
// (inside the update, the sums were kept in memory, a dependency through the stack per place).
struct Largest {
  double first, second;
  std::size_t firstAt;
};
template <bool kListed>
[[gnu::noinline]] Largest logPosteriorsOf(const double* logLikelihood, const double* logPrior,
                                          const PlaceId* listed, std::size_t n, double* out) {
  const double inf = std::numeric_limits<double>::infinity();
  double first = -inf, second = -inf;  // locals: a returned struct's members stayed in memory
  std::size_t firstAt = n;
  for (std::size_t t = 0; t < n; ++t) {
    const std::size_t j = kListed ? listed[t] : t;
    const double v = logPrior[j] > -inf ? logLikelihood[j] + logPrior[j] : -inf;
    out[t] = v;
    if (v > first) {
      second = first;
      first = v;
      firstAt = t;
    } else {
      second = std::max(second, v);
    }
  }
  return {first, second, firstAt};
}

// Replaces each v_t by its term e^(v_t - top) (the exps a block at a time, by exponentials():
// within an ulp of std::exp; glibc's exp, one call per value, was most of a large map's update
// after the likelihoods). Returns the sum of the terms within kNegligible of the top, and the
// sum of the terms of t != skip within kNegligible of rivalTop (when `rivals`), each added in
// place order. Not inlined, and the sums locals within a block: inside the update (its many
// values spilled) or held in a lambda's captured references (a store to values[t] might change
// them), they went through memory at every value, 5.8 ns a value at a million places where the
// exps take 2.
[[gnu::noinline]] std::pair<double, double> termsOf(double* values, std::size_t n, double top,
                                                    std::size_t skip, double rivalTop,
                                                    bool rivals) {
  constexpr std::size_t kBlock = 512;
  std::array<double, kBlock> exps;
  double sum = 0.0, rivalSum = 0.0;
  for (std::size_t b = 0; b < n; b += kBlock) {
    const std::size_t m = std::min(kBlock, n - b);
    double* const v = values + b;
    for (std::size_t i = 0; i < m; ++i) exps[i] = v[i] - top;
    exponentials({exps.data(), m});
    double s = sum, r = rivalSum;
    // Within the block skip is at skipAt (m or more: not in it).
    const std::size_t skipAt = skip >= b ? skip - b : m;
    for (std::size_t i = 0; i < m; ++i) {
      // Selects, not branches (which way each goes is random); adding 0.0 changes no sum.
      // A NaN log posterior (none is expected) gets the 0 it got before, not a NaN posterior.
      const double x = v[i];
      const double term = x - top >= -746.0 ? exps[i] : 0.0;
      s += x - top > kNegligible ? term : 0.0;
      r += rivals && i != skipAt && x - rivalTop > kNegligible ? term : 0.0;
      v[i] = term;
    }
    sum = s;
    rivalSum = r;
  }
  return {sum, rivalSum};
}

// posterior[j] = term_t / sum for the t-th place j of `listed`; the best eligible place (the
// first of equals) and its posterior when there is one.
std::optional<std::pair<PlaceId, double>> listedPosteriorsOf(const double* terms, double sum,
                                                             const PlaceId* listed, std::size_t n,
                                                             const std::uint8_t* eligible,
                                                             double* posterior) {
  bool found = false;
  PlaceId best = 0;
  double bestPosterior = 0.0;
  for (std::size_t t = 0; t < n; ++t) {
    const PlaceId j = listed[t];
    const double p = terms[t] / sum;
    posterior[j] = p;
    if (eligible[j] && (!found || p > bestPosterior)) {
      found = true;
      best = j;
      bestPosterior = p;
    }
  }
  if (!found) return std::nullopt;
  return std::pair{best, bestPosterior};
}

// listedPosteriorsOf for every place 0..n-1 in order, without a chain from one place to the next:
// the bests of four interleaved runs of places (each the first of its equals), combined at the end
// into the first of equals of them all. One running best carried a compare and a select from
// each place to the next (~3.6 ns a place at a million). The posteriors are never NaN (each
// term is in [0, 1] and the sum at least 1), so an eligible place's posterior is never below 0,
// and -1 stands for an ineligible one.
[[gnu::noinline]] std::optional<std::pair<PlaceId, double>> allPosteriorsOf(
    const double* terms, double sum, std::size_t n, const std::uint8_t* eligible,
    double* posterior) {
  constexpr std::size_t kRuns = 4;
  std::array<double, kRuns> bestOf{-1.0, -1.0, -1.0, -1.0};
  std::array<std::size_t, kRuns> bestAt{n, n, n, n};
  auto place = [&](std::size_t t, std::size_t run) {
    const double p = terms[t] / sum;
    posterior[t] = p;
    const double q = eligible[t] ? p : -1.0;
    if (q > bestOf[run]) {
      bestOf[run] = q;
      bestAt[run] = t;
    }
  };
  std::size_t t = 0;
  for (; t + kRuns <= n; t += kRuns)
    for (std::size_t run = 0; run < kRuns; ++run) place(t + run, run);
  for (; t < n; ++t) place(t, t - (n - n % kRuns));  // the last places, after the others
  std::size_t run = 0;
  for (std::size_t o = 1; o < kRuns; ++o)
    if (bestOf[o] > bestOf[run] || (bestOf[o] == bestOf[run] && bestAt[o] < bestAt[run])) run = o;
  if (bestOf[run] < 0.0) return std::nullopt;
  return std::pair{static_cast<PlaceId>(bestAt[run]), bestOf[run]};
}

double logSumExp(const std::vector<double>& values) {
  double top = -std::numeric_limits<double>::infinity();
  for (double v : values) top = std::max(top, v);
  if (!std::isfinite(top)) return top;
  std::vector<double> terms(values.size());
  for (std::size_t i = 0; i < values.size(); ++i) terms[i] = values[i] - top;
  exponentials(terms);
  double sum = 0.0;  // the terms within kNegligible of the top, in order
  for (std::size_t i = 0; i < values.size(); ++i)
    sum += values[i] - top > kNegligible ? terms[i] : 0.0;  // adding 0.0 changes nothing
  return top + std::log(sum);
}

// ln of the mean of exp(values): p(Z | L_new) over the new-place hypotheses (one for the
// mean-field place, n_s for sampling).
double meanLogLikelihood(const std::vector<double>& values) {
  return logSumExp(values) - std::log(static_cast<double>(values.size()));
}

}  // namespace

LocationFilter::LocationFilter(const ObservationModel& model,
                               const std::vector<Observation>& samplingSet,
                               FilterParameters parameters)
    : model_(model),
      parameters_(parameters),
      places_(model),
      samples_(model),
      meanField_(model),
      bailout_(model, parameters.bailout),
      dense_(model) {
  parameters_.validate();
  const std::size_t n = parameters_.samples == 0
                            ? samplingSet.size()
                            : std::min<std::size_t>(parameters_.samples, samplingSet.size());
  if (parameters_.newPlace == NewPlaceMethod::Sampling && n == 0) {
    throw Error(
        "new place by sampling needs a sampling set, and the model has none: train with "
        "sampling observations or use the mean-field new place");
  }
  if (parameters_.newPlace == NewPlaceMethod::Sampling) {
    // n_s of the sampling set, drawn without replacement with the seed (all when n_s = 0).
    std::vector<std::size_t> chosen(samplingSet.size());
    std::iota(chosen.begin(), chosen.end(), 0);
    if (n < samplingSet.size()) {
      std::mt19937_64 rng(parameters_.samplesSeed);
      std::shuffle(chosen.begin(), chosen.end(), rng);
      chosen.resize(n);
      std::sort(chosen.begin(), chosen.end());
    }
    for (std::size_t i : chosen) {
      validateObservation(samplingSet[i], model.vocabularySize(),
                          fmt::format("sampling-set observation {}", i));
      samples_.add(placeFromObservation(samplingSet[i]));
    }
  }
  meanField_.add(PlaceModel{});
}

LocationFilter::RobotState& LocationFilter::robotState(const std::string& robot) {
  auto [it, inserted] = robots_.try_emplace(robot);
  if (inserted) {
    it->second.index = static_cast<std::uint32_t>(robotNames_.size());
    robotNames_.push_back(robot);
  }
  return it->second;
}

double LocationFilter::newPlaceLogLikelihood(const std::vector<ActiveWord>& active) const {
  std::vector<double> ll;
  newPlaceIndex().logLikelihoods(active, ll);
  return meanLogLikelihood(ll);
}

std::size_t LocationFilter::motionPrior(const std::vector<std::pair<PlaceId, double>>& belief,
                                        const std::deque<PlaceId>& excluded,
                                        std::size_t eligibleCount) {
  const std::size_t k = eligible_.size();
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double>& out = mapLogPrior_;
  if (eligibleCount == 0) {
    out.assign(k, -inf);
    return 0;
  }
  // Motion model: spread the previous belief over each place and its temporal neighbours.
  // Only the belief's places and their neighbours move (moved_ is all zero between queries),
  // so a large map costs one fill of the log prior, not passes over every place: the sums
  // below add the same terms in the same order as a pass over all places would.
  if (moved_.size() < k) moved_.resize(k, 0.0);
  touched_.clear();
  // Whatever happens below (an allocation may throw), moved_ is zero again on the way out:
  // every entry changed is in touched_ before it changes.
  struct ZeroOnExit {
    std::vector<double>& moved;
    const std::vector<PlaceId>& touched;
    ~ZeroOnExit() {
      for (PlaceId j : touched) moved[j] = 0.0;
    }
  } zeroOnExit{moved_, touched_};
  const double stay = 1.0 - parameters_.neighbourBias, step = parameters_.neighbourBias / 2.0;
  // The belief's places (ascending), then their previous places, then their next ones, as
  // three runs: on a route one robot made each run is ascending too, and two merges sort them
  // in one pass instead of a sort of them all.
  const std::size_t n = belief.size();
  touched_.resize(3 * n);
  std::size_t held = 0;
  for (const auto& [j, mass] : belief) {
    if (j >= k) continue;
    const PlaceId run[3] = {j, meta_[j].previous, meta_[j].next};
    const double share[3] = {stay, step, step};
    for (std::size_t r = 0; r < 3; ++r) {
      touched_[r * n + held] = run[r];
      moved_[run[r]] += share[r] * mass;
    }
    ++held;
  }
  if (held < n) {  // close the gaps between the runs (a shift to the left: std::copy allows it)
    const auto at = [this](std::size_t i) {
      return touched_.begin() + static_cast<std::ptrdiff_t>(i);
    };
    std::copy(at(n), at(n + held), at(held));
    std::copy(at(2 * n), at(2 * n + held), at(2 * held));
    touched_.resize(3 * held);
  }
  const auto one = touched_.begin() + static_cast<std::ptrdiff_t>(held);
  const auto two = one + static_cast<std::ptrdiff_t>(held);
  if (std::is_sorted(touched_.begin(), one) && std::is_sorted(one, two) &&
      std::is_sorted(two, touched_.end())) {
    std::inplace_merge(touched_.begin(), one, two);
    std::inplace_merge(touched_.begin(), two, touched_.end());
  } else {
    std::sort(touched_.begin(), touched_.end());
  }
  touched_.erase(std::unique(touched_.begin(), touched_.end()), touched_.end());
  // The belief that stays on eligible places follows the motion model; the belief that
  // sat on excluded (recent) places says nothing about the others, so it joins the uniform
  // part rather than being renormalised onto whatever eligible neighbour had a trace of it.
  double movedSum = 0.0;
  for (PlaceId j : touched_) {
    if (!eligible_[j]) moved_[j] = 0.0;
    movedSum += moved_[j];
  }
  const double w = parameters_.motionWeight;
  const double total = (1.0 - w) + w * movedSum;
  const double uniform = (1.0 - w) / static_cast<double>(eligibleCount);
  auto prior = [&](double moved) {
    return total > 0.0 ? (uniform + w * moved) / total : 1.0 / static_cast<double>(eligibleCount);
  };
  auto logOf = [&](double p) { return p > 0.0 ? std::log((1.0 - parameters_.pNew) * p) : -inf; };
  // Most places share the uniform prior: one log for all of them.
  const double untouched = logOf(prior(0.0));
  out.assign(k, untouched);
  std::size_t finite = untouched > -inf ? eligibleCount : 0;
  for (PlaceId j : excluded) out[j] = -inf;
  for (PlaceId j : touched_) {
    if (eligible_[j]) {
      out[j] = logOf(prior(moved_[j]));
      finite += (out[j] > -inf) - (untouched > -inf);
    }
  }
  return finite;
}

bool LocationFilter::score(const Observation& z, const std::vector<double>& mapLogPrior,
                           std::size_t mapHypotheses, FilterResult& r, bool stored,
                           std::vector<PlaceId>& support) const {
  bool sparse = false;
  const auto start = std::chrono::steady_clock::now();
  const std::size_t k = places_.size();
  const PlaceIndex& newPlaces = newPlaceIndex();
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> newLogLikelihood;
  const std::size_t hypotheses = newPlaces.size() + mapHypotheses;
  switch (parameters_.method) {
    case LikelihoodMethod::Full: {
      const auto active = activeWords(model_, z);
      places_.logLikelihoods(active, r.logLikelihood, pool_);
      newPlaces.logLikelihoods(active, newLogLikelihood, pool_);
      break;
    }
    case LikelihoodMethod::Dense: {
      const auto present = dense_.presence(z);
      r.logLikelihood.assign(k, -inf);
      for (PlaceId j = 0; j < k; ++j)
        if (mapLogPrior[j] > -inf)
          r.logLikelihood[j] = dense_.logLikelihood(places_.place(j), present);
      newLogLikelihood.resize(newPlaces.size());
      for (PlaceId j = 0; j < newPlaces.size(); ++j)
        newLogLikelihood[j] = dense_.logLikelihood(newPlaces.place(j), present);
      break;
    }
    case LikelihoodMethod::Bailout: {
      // Each new-place hypothesis carries its share of p_new: the race is for the posterior.
      const std::vector<double> newLogPrior(
          newPlaces.size(), std::log(parameters_.pNew / static_cast<double>(newPlaces.size())));
      const HypothesisSet sets[] = {
          {&places_, mapLogPrior, mapHypotheses},
          {&newPlaces, newLogPrior, parameters_.pNew > 0.0 ? newPlaces.size() : 0}};
      SearchResult s = bailout_.search(activeWords(model_, z), sets, stored);
      r.logLikelihood = std::move(s.logLikelihood[0]);
      newLogLikelihood = std::move(s.logLikelihood[1]);
      r.statistics = s.statistics;
      if (s.survivors[0]) {
        support = std::move(*s.survivors[0]);
        sparse = true;
      }
      break;
    }
  }
  // p(Z | L_new): the mean over the sampling set (discarded samples count as 0), or the
  // mean-field place's.
  r.newPlaceLogLikelihood = meanLogLikelihood(newLogLikelihood);
  if (parameters_.method != LikelihoodMethod::Bailout) {
    r.statistics.hypotheses = r.statistics.survivors = hypotheses;
    r.statistics.meanFeatures = model_.vocabularySize();
  }
  r.statistics.milliseconds =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  return sparse;
}

PlaceId LocationFilter::appendPlace(RobotState& state, PlaceModel place) {
  const PlaceId id = places_.add(std::move(place));
  linkPlace(state, id);
  return id;
}

void LocationFilter::linkPlace(RobotState& state, PlaceId id) {
  const PlaceId previous = state.hasCreated ? state.lastCreated : id;
  meta_.push_back({state.index, previous, id});
  if (state.hasCreated) meta_[previous].next = id;
  state.hasCreated = true;
  state.lastCreated = id;
}

PlaceId LocationFilter::restorePlaces(std::span<const std::string> creators,
                                      std::span<const PlaceModel> places) {
  if (creators.size() != places.size())
    throw Error(
        fmt::format("restorePlaces: {} creators for {} places", creators.size(), places.size()));
  const PlaceId first = places_.add(places);
  for (std::size_t k = 0; k < places.size(); ++k)
    linkPlace(robotState(creators[k]), static_cast<PlaceId>(first + k));
  return first;
}

PlaceId LocationFilter::addPlace(const std::string& robot, const Observation& z) {
  validateObservation(z, model_.vocabularySize(), "observation");
  return appendPlace(robotState(robot), placeFromObservation(z));
}

PlaceId LocationFilter::restorePlace(const std::string& creator, PlaceModel place) {
  return appendPlace(robotState(creator), std::move(place));  // the index checks the model
}

void LocationFilter::restoreRobot(const std::string& robot, const RobotSnapshot& snapshot) {
  const std::size_t k = places_.size();
  auto bad = [&](const std::string& what) {
    return Error(fmt::format("state of robot '{}': {} (the map has {} places)", robot, what, k));
  };
  if (snapshot.belief.size() > kBeliefEntries)
    throw bad(fmt::format("{} belief entries, at most {}", snapshot.belief.size(), kBeliefEntries));
  for (std::size_t i = 0; i < snapshot.belief.size(); ++i) {
    const auto [place, mass] = snapshot.belief[i];
    if (place >= k) throw bad(fmt::format("belief on place {}", place));
    if (i > 0 && place <= snapshot.belief[i - 1].first)
      throw bad("belief places are not ascending and unique");
    if (!(mass > 0.0 && mass <= 1.0)) throw bad(fmt::format("belief mass {}", mass));
  }
  for (PlaceId id : snapshot.recent)
    if (id >= k) throw bad(fmt::format("recent place {}", id));
  for (PlaceId id : snapshot.nearPast)
    if (id >= k) throw bad(fmt::format("place {} of its near past", id));
  if (snapshot.hasCreated && snapshot.lastCreated >= k)
    throw bad(fmt::format("last created place {}", snapshot.lastCreated));
  if (snapshot.hasCreated && robotNames_[meta_[snapshot.lastCreated].creator] != robot)
    throw bad(fmt::format("last created place {} was made by another robot", snapshot.lastCreated));
  RobotState& state = robotState(robot);
  state.belief = snapshot.belief;
  // A map reopened with a smaller exclude_recent keeps the newest of the recent places.
  const std::size_t keep = std::min<std::size_t>(snapshot.recent.size(), parameters_.excludeRecent);
  state.recent.assign(snapshot.recent.end() - static_cast<std::ptrdiff_t>(keep),
                      snapshot.recent.end());
  state.hasCreated = snapshot.hasCreated;
  state.lastCreated = snapshot.lastCreated;
  const std::size_t near = std::min<std::size_t>(snapshot.nearPast.size(), kNearPastKept);
  state.nearPast.assign(snapshot.nearPast.end() - static_cast<std::ptrdiff_t>(near),
                        snapshot.nearPast.end());
}

std::optional<RobotSnapshot> LocationFilter::robot(const std::string& robot) const {
  const auto it = robots_.find(robot);
  if (it == robots_.end()) return std::nullopt;
  const RobotState& state = it->second;
  return RobotSnapshot{state.belief,
                       {state.recent.begin(), state.recent.end()},
                       state.hasCreated,
                       state.lastCreated,
                       {state.nearPast.begin(), state.nearPast.end()}};
}

void LocationFilter::keepBelief(std::vector<std::pair<PlaceId, double>>& belief,
                                const std::vector<double>& posterior, double newPlace,
                                const std::vector<PlaceId>* support) {
  belief.clear();
  const std::size_t k = posterior.size();
  auto keep = [&](PlaceId j, double mass) {
    if (mass >= kBeliefFloor) belief.emplace_back(j, mass);
  };
  forEachPlace(support, k, [&](PlaceId j) { keep(j, posterior[j]); });
  keep(static_cast<PlaceId>(k), newPlace);
  if (belief.size() > kBeliefEntries) {
    // Largest masses first, ties by place id so that the choice is deterministic.
    auto larger = [](const auto& a, const auto& b) {
      return a.second != b.second ? a.second > b.second : a.first < b.first;
    };
    std::nth_element(belief.begin(), belief.begin() + static_cast<std::ptrdiff_t>(kBeliefEntries),
                     belief.end(), larger);
    belief.resize(kBeliefEntries);
    std::sort(belief.begin(), belief.end());
  }
}

bool LocationFilter::near(PlaceId q, PlaceId j, std::uint32_t steps) const {
  if (j == q) return true;  // (a localizing robot may stay where it was verified)
  PlaceId back = q, ahead = q;
  for (std::uint32_t s = 0; s < steps; ++s) {
    back = meta_[back].previous;
    ahead = meta_[ahead].next;
    if (back == j || ahead == j) return true;
  }
  return false;
}

std::optional<PlaceId> LocationFilter::recentClosure(const RobotState& state,
                                                     const LocalizationTrack* track,
                                                     std::uint32_t steps) const {
  if (track != nullptr) {
    const std::size_t span = std::min<std::size_t>(steps, track->matched_.size());
    for (std::size_t g = 1; g <= span; ++g) {
      const auto& q = track->matched_[track->matched_.size() - g];
      if (q && *q < meta_.size()) return q;
    }
    return std::nullopt;
  }
  // `recent` holds one place per observation, newest last. The places the robot made in that
  // span are the newest of its route, in order: walking back, an entry that is the next one
  // expected of the route is a place it made, any other a place it closed a loop with.
  const std::size_t span = std::min<std::size_t>(steps, state.recent.size());
  std::optional<PlaceId> expect;
  if (state.hasCreated) expect = state.lastCreated;
  for (std::size_t g = 1; g <= span; ++g) {
    const PlaceId q = state.recent[state.recent.size() - g];
    if (q >= meta_.size()) continue;
    if (expect && q == *expect) {
      expect = meta_[q].previous != q ? std::optional<PlaceId>(meta_[q].previous) : std::nullopt;
      continue;
    }
    return q;
  }
  return std::nullopt;
}

void LocationFilter::verify(const CandidateVerifier& verifier, std::optional<PlaceId> closedWith,
                            const RobotState* state, const std::vector<PlaceId>* support,
                            FilterResult& r) const {
  // The top candidates among the eligible places, best posterior first (ties: lower id).
  const std::size_t top = std::max<std::uint32_t>(1, verifier.top);
  std::vector<PlaceId> candidates;
  auto better = [&](PlaceId a, PlaceId b) {
    return r.posterior[a] != r.posterior[b] ? r.posterior[a] > r.posterior[b] : a < b;
  };
  // The gate is the posterior of a revisit, every eligible place's mass (1 - the new place's,
  // up to rounding), not the candidates' alone: where neighbouring places look alike (a walk
  // recorded at video rate) the posterior of a revisit spreads over more places than are
  // tried, and the candidates' share fell below the threshold on revisits the check then
  // verified (docs/RESULTS.md, "The gate is the posterior of a revisit"). Models written
  // before it gate on the candidates' share (revisitGate false), so their maps replay.
  double revisit = 0.0;
  auto consider = [&](PlaceId j) {
    if (!eligible_[j] || r.posterior[j] <= 0.0) return;
    revisit += r.posterior[j];
    if (candidates.size() == top && !better(j, candidates.back())) return;
    candidates.insert(std::upper_bound(candidates.begin(), candidates.end(), j, better), j);
    if (candidates.size() > top) candidates.pop_back();
  };
  forEachPlace(support, r.posterior.size(), consider);
  const double gate =
      verifier.revisitGate
          ? revisit
          : std::accumulate(candidates.begin(), candidates.end(), 0.0,
                            [&](double mass, PlaceId j) { return mass + r.posterior[j]; });
  const double threshold =
      verifier.gateThreshold > 0.0 ? verifier.gateThreshold : parameters_.loopThreshold;
  if (candidates.empty() || gate < threshold) return;
  auto attempt = [&](PlaceId j) {
    VerificationAttempt a;
    a.place = j;
    a.posterior = r.posterior[j];
    a.consistent = closedWith && near(*closedWith, j, verifier.consistentSteps);
    a.needed = a.consistent ? std::min(verifier.consistentMinInliers, verifier.minInliers)
                            : verifier.minInliers;
    const bool nearPast =
        verifier.checkByWords && state != nullptr && verifier.nearPast > 0 &&
        std::find(state->nearPast.end() - static_cast<std::ptrdiff_t>(std::min<std::size_t>(
                                              verifier.nearPast, state->nearPast.size())),
                  state->nearPast.end(), j) != state->nearPast.end();
    a.check = nearPast ? verifier.checkByWords(j, a.needed, a.consistent)
                       : verifier.check(j, a.needed, a.consistent);
    // The check raised the bar to the chance bar it applied; a check with nothing to compare
    // (no features) reports none, and a fresh one is still said to need the fresh bar.
    a.needed = std::max(a.needed, a.check.needed);
    if (!a.consistent) a.needed = std::max(a.needed, a.check.chanceInliers);
    return a;
  };
  if (verifier.bestOfPassing) {
    // Every candidate is checked and each check reads only the query, its place's stored
    // features and the robot's state, none written here: they run on the likelihood pass's
    // threads, a few milliseconds each, and give what one after another gives. A check that
    // throws (a stored feature it cannot read) is reported as one after another would: the
    // first candidate's error, whichever thread raised its own first.
    r.verification.resize(candidates.size());
    std::vector<std::exception_ptr> errors(candidates.size());
    auto check = [&](std::size_t c) {
      try {
        r.verification[c] = attempt(candidates[c]);
      } catch (...) {
        errors[c] = std::current_exception();
      }
    };
    if (pool_ != nullptr && candidates.size() > 1) {
      pool_->run(candidates.size(), check);
    } else {
      for (std::size_t c = 0; c < candidates.size(); ++c) check(c);
    }
    for (const std::exception_ptr& e : errors)
      if (e) std::rethrow_exception(e);
    r.verified = std::any_of(r.verification.begin(), r.verification.end(),
                             [](const VerificationAttempt& a) { return a.check.passed; });
  } else {
    for (PlaceId j : candidates) {  // up to the first that passes
      r.verification.push_back(attempt(j));
      if (r.verification.back().check.passed) {
        r.verified = true;
        break;
      }
    }
  }
  if (!r.verified) return;
  // The passing check least likely by chance (the first of equals), moved last.
  auto chosen = r.verification.end();
  for (auto it = r.verification.begin(); it != r.verification.end(); ++it)
    if (it->check.passed &&
        (chosen == r.verification.end() || it->check.logFalseAlarms < chosen->check.logFalseAlarms))
      chosen = it;
  std::rotate(chosen, chosen + 1, r.verification.end());
  r.candidate = r.verification.back().place;
}

FilterResult LocationFilter::process(const std::string& robot, const Observation& z,
                                     Association mode, const CandidateVerifier* verifier,
                                     LocalizationTrack* track) {
  validateObservation(z, model_.vocabularySize(), "observation");
  const bool changesMap = mode != Association::LocalizeOnly;
  if (changesMap) track = nullptr;
  RobotState unknownRobot;
  RobotState* state = &unknownRobot;
  if (changesMap) {
    state = &robotState(robot);
  } else if (auto it = robots_.find(robot); it != robots_.end()) {
    state = &it->second;
  }

  FilterResult r;
  const std::size_t k = places_.size();
  eligible_.assign(k, 1);
  std::size_t eligibleCount = k;
  for (PlaceId id : state->recent) {
    eligibleCount -= eligible_[id];
    eligible_[id] = 0;
  }
  const std::size_t hypotheses =
      motionPrior(track != nullptr ? track->belief_ : state->belief, state->recent, eligibleCount);
  const double inf = std::numeric_limits<double>::infinity();
  const std::vector<double>& mapLogPrior = mapLogPrior_;
  std::vector<PlaceId>& support = support_;
  const bool sparse = score(z, mapLogPrior, hypotheses, r, changesMap, support);
  const std::vector<PlaceId>* const listed = sparse ? &support : nullptr;

  // Posterior in log space, normalised over the eligible places and the new place. After a
  // race that left few survivors, only they have a non-zero posterior: the sums and the
  // search for the best run over them alone, in place order, which adds the same terms in
  // the same order as a pass over every place (the others' terms are exact zeros).
  const double logNew = r.newPlaceLogLikelihood + std::log(parameters_.pNew);
  const std::size_t n = sparse ? support.size() : k;
  auto placeAt = [&](std::size_t t) { return sparse ? support[t] : static_cast<PlaceId>(t); };
  auto logPosteriorOf = [&](PlaceId j) {
    return mapLogPrior[j] > -inf ? r.logLikelihood[j] + mapLogPrior[j] : -inf;
  };
  std::vector<double>& logPosterior = logPosterior_;  // of placeAt(t)
  logPosterior.resize(n);
  // The largest (first of equals) and the largest of the others: the rivals' top below.
  const Largest largest = sparse
                              ? logPosteriorsOf<true>(r.logLikelihood.data(), mapLogPrior.data(),
                                                      support.data(), n, logPosterior.data())
                              : logPosteriorsOf<false>(r.logLikelihood.data(), mapLogPrior.data(),
                                                       nullptr, n, logPosterior.data());
  const double first = largest.first, second = largest.second;
  const std::size_t firstAt = largest.firstAt;
  const double top = std::max(first, logNew);
  // The bail-out's discarded hypotheses, each at the bound on its gap to the leader when it
  // was discarded (below e^-C of the leader, usually far below): one more rival.
  double bound = -inf;
  if (parameters_.method == LikelihoodMethod::Bailout &&
      r.statistics.hypotheses > r.statistics.survivors)
    bound = top + r.statistics.discardedLogGap;
  // The top of the best place's rivals (every other hypothesis, the new place included).
  auto rivalTopOf = [&](bool bestIsFirst) {
    return std::max({logNew, bestIsFirst ? second : first, bound});
  };
  // One pass over the places: each place's term e^(v - top) (exponentials, several at a time;
  // one exp per place where there were a term's and a posterior's, most of the update's work on
  // a large map after the likelihoods), kept in logPosterior's place for the posterior (term /
  // sum); the normalisation's sum of the terms within kNegligible of the top; and the rivals'
  // sum for the case, nearly always, that the best place is the first of the largest. The
  // rivals count within kNegligible of their own top; their terms relative to it are the terms
  // relative to the top times one factor, as accurate while every term that counts is a normal
  // double (their top at most 600 nats below the top; else they are summed on their own below).
  const double rivalTop0 = rivalTopOf(true);
  const bool rivalsFromTerms = std::isfinite(rivalTop0) && top - rivalTop0 <= 600.0;
  double sum = 0.0, rivals = 0.0;
  if (std::isfinite(top)) {
    std::tie(sum, rivals) =
        termsOf(logPosterior.data(), n, top, firstAt, rivalTop0, rivalsFromTerms);
    if (logNew - top > kNegligible) sum += std::exp(logNew - top);
  } else {
    std::fill(logPosterior.begin(), logPosterior.end(), 0.0);
    sum = 1.0;  // every posterior is 0
  }
  std::vector<double>& terms = logPosterior;  // from here on
  if (sparse) {
    r.posterior.assign(k, 0.0);
  } else {
    r.posterior.resize(k);
  }
  const auto best =
      sparse ? listedPosteriorsOf(terms.data(), sum, support.data(), n, eligible_.data(),
                                  r.posterior.data())
             : allPosteriorsOf(terms.data(), sum, n, eligible_.data(), r.posterior.data());
  if (best) {
    r.hasBest = true;
    std::tie(r.best, r.bestPosterior) = *best;
  }
  if (sparse && (!r.hasBest || r.bestPosterior == 0.0)) {
    // No survivor has any posterior: the best is then the first eligible place, as a pass
    // over every place finds it.
    const auto first = std::find(eligible_.begin(), eligible_.end(), 1);
    if (first != eligible_.end()) {
      r.hasBest = true;
      r.best = static_cast<PlaceId>(first - eligible_.begin());
      r.bestPosterior = r.posterior[r.best];
    }
  }
  // As the places': its term over the sum (NaN, as before, when nothing is finite).
  r.newPlacePosterior = std::exp(logNew - top) / sum;
  if (r.hasBest) {
    // ln of the rivals' mass, from the pass above when the best is the first of the largest
    // (posteriors that round alike may make an earlier place the best), else summed here.
    const bool bestFirst = firstAt < n && placeAt(firstAt) == r.best;
    const double rivalTop = rivalTopOf(bestFirst);
    if (!std::isfinite(rivalTop)) {
      r.bestLogOdds = inf;
    } else {
      double rivalSum = 0.0;
      if (bestFirst && rivalsFromTerms) {
        rivalSum = rivals * std::exp(top - rivalTop);
      } else {
        for (std::size_t t = 0; t < n; ++t) {
          const PlaceId j = placeAt(t);
          if (j == r.best) continue;
          const double v = logPosteriorOf(j);
          if (v - rivalTop > kNegligible) rivalSum += std::exp(v - rivalTop);
        }
      }
      if (logNew - rivalTop > kNegligible) rivalSum += std::exp(logNew - rivalTop);
      if (bound - rivalTop > kNegligible) rivalSum += std::exp(bound - rivalTop);
      r.bestLogOdds = logPosteriorOf(r.best) - (rivalTop + std::log(rivalSum));
    }
  }

  r.candidate = r.best;
  if (verifier != nullptr && verifier->check && r.hasBest) {
    std::optional<PlaceId> closedWith;
    if (verifier->consistentMinInliers > 0 && verifier->consistentSteps > 0)
      closedWith = recentClosure(*state, track, verifier->consistentSteps);
    verify(*verifier, closedWith, changesMap ? state : nullptr, listed, r);
  }

  if (!changesMap) {
    if (track != nullptr) {
      // The mass on "not in the map" is not kept: it would name the next place any robot
      // adds. It joins the uniform share of the next prior.
      keepBelief(track->belief_, r.posterior, 0.0, listed);
      track->matched_.push_back(r.verified ? std::optional<PlaceId>(r.candidate) : std::nullopt);
      while (track->matched_.size() > 16) track->matched_.pop_front();
    }
    return r;
  }
  const bool closes = !z.empty() && (verifier != nullptr && verifier->check
                                         ? r.verified
                                         : r.hasBest && r.bestPosterior > 0.0 &&
                                               r.bestPosterior >= parameters_.loopThreshold);
  if (mode == Association::LoopClosure && closes) {
    r.decision = Decision::LoopClosure;
    r.place = r.candidate;
    places_.addObservation(r.place, z);
    keepBelief(state->belief, r.posterior, 0.0, listed);
  } else {
    r.decision = Decision::NewPlace;
    r.place = appendPlace(*state, placeFromObservation(z));
    // The new place (id k) is where the robot is.
    keepBelief(state->belief, r.posterior, r.newPlacePosterior, listed);
  }
  state->recent.push_back(r.place);
  while (state->recent.size() > parameters_.excludeRecent) state->recent.pop_front();
  state->nearPast.push_back(r.place);
  while (state->nearPast.size() > kNearPastKept) state->nearPast.pop_front();
  return r;
}

CandidateVerifier candidateVerifier(const PlaceFeatures& features, const ObservationFeatures& query,
                                    const VerificationOptions& options) {
  // The check at the filter's bar; `byWords`: with correspondences by words alone.
  auto checkWith = [&features, &query, &options](bool byWords) {
    return [&features, &query, &options, byWords](PlaceId place, std::uint32_t needed,
                                                  bool continued) {
      VerificationOptions o = options;
      o.minInliers = needed;
      o.chanceBar = !continued;
      if (byWords) o.signatureRatio = 0.0;
      return features.verify(query, place, o);
    };
  };
  return CandidateVerifier{options.top,
                           options.minInliers,
                           options.consistentMinInliers,
                           options.consistentSteps,
                           checkWith(false),
                           options.gate == VerificationGate::Revisit,
                           options.gateThreshold,
                           options.nearPast,
                           checkWith(true),
                           options.bestOfPassing};
}

}  // namespace fabmap
