// The bail-out: its tail bounds against Monte Carlo, the threshold solver, agreement with
// the full calculation, and the rate at which it loses the best hypothesis.

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <optional>
#include <random>

#include "fabmap/bailout_search.hpp"
#include "fabmap/binned_log_sum.hpp"
#include "fabmap/concentration_bounds.hpp"
#include "fabmap/location_filter.hpp"
#include "fabmap/race_trace.hpp"
#include "fabmap/worker_pool.hpp"
#include "test_support.hpp"

namespace fabmap {
namespace {

// The terms of a random sum: n ranges r_q in [0.1, 3) and probabilities p_q in [pLo, pHi), drawn
// a range then a probability per term.
struct RandomTerms {
  std::vector<double> r, p;
};
RandomTerms drawTerms(std::mt19937_64& rng, int n, double pLo, double pHi) {
  std::uniform_real_distribution<double> range(0.1, 3.0), prob(pLo, pHi);
  RandomTerms t{std::vector<double>(n), std::vector<double>(n)};
  for (int q = 0; q < n; ++q) {
    t.r[q] = range(rng);
    t.p[q] = prob(rng);
  }
  return t;
}

// The empirical P(S >= delta) for each delta, over `trials` sums S = sum(draw, unit) drawn with
// a generator seeded `seed` and a uniform on [0, 1).
template <typename Sum>
std::vector<double> monteCarloTail(const std::vector<double>& deltas, int trials,
                                   std::uint64_t seed, Sum sum) {
  std::mt19937_64 draw(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<double> hits(deltas.size(), 0.0);
  for (int t = 0; t < trials; ++t) {
    const double s = sum(draw, unit);
    for (std::size_t d = 0; d < deltas.size(); ++d) hits[d] += s >= deltas[d];
  }
  for (auto& h : hits) h /= trials;
  return hits;
}

// Three standard errors of an empirical probability from `trials` draws, the slack a bound is
// allowed over it.
double monteCarloSlack(double empirical, int trials) {
  return 3 * std::sqrt(empirical * (1 - empirical) / trials) + 1e-6;
}

// Sums of independent symmetric variables: X_q = +-r_q with probability p_q / 2 each, else 0.
TEST(ConcentrationBounds, HoldAgainstMonteCarlo) {
  std::mt19937_64 rng(1);
  for (int world = 0; world < 4; ++world) {
    const int n = 50 + 150 * world;
    // Named, not bound: clang 14 cannot capture a structured binding in a lambda.
    const RandomTerms terms = drawTerms(rng, n, 0.01, 0.5);
    const std::vector<double>&r = terms.r, &p = terms.p;
    double maxAbs = 0, variance = 0, range2 = 0;
    for (int q = 0; q < n; ++q) {
      maxAbs = std::max(maxAbs, r[q]);
      variance += p[q] * r[q] * r[q];
      range2 += r[q] * r[q];
    }
    const double sd = std::sqrt(variance);
    const std::vector<double> deltas = {0.5 * sd, sd, 2 * sd, 3 * sd, 4 * sd};
    constexpr int kTrials = 200000;
    const auto empirical = monteCarloTail(deltas, kTrials, 7 + world, [&](auto& draw, auto& unit) {
      double s = 0;
      for (int q = 0; q < n; ++q) {
        const double u = unit(draw);
        if (u < p[q] / 2)
          s += r[q];
        else if (u < p[q])
          s -= r[q];
      }
      return s;
    });
    for (std::size_t d = 0; d < deltas.size(); ++d) {
      const double slack = monteCarloSlack(empirical[d], kTrials);
      EXPECT_LE(empirical[d], bennettTailBound(deltas[d], maxAbs, variance) + slack)
          << "world " << world << " delta " << deltas[d];
      EXPECT_LE(empirical[d], hoeffdingTailBound(deltas[d], range2) + slack);
      // Bennett uses the variance, so it is the tighter of the two here.
      EXPECT_LE(bennettTailBound(deltas[d], maxAbs, variance),
                hoeffdingTailBound(deltas[d], range2) + 1e-12);
    }
  }
}

TEST(ConcentrationBounds, ThresholdInvertsTheBound) {
  for (double eps : {1e-2, 1e-5, 1e-9}) {
    for (double maxAbs : {0.01, 0.5, 3.0, 40.0}) {
      for (double variance : {1e-4, 0.3, 10.0, 5000.0}) {
        const double delta = bennettThreshold(eps, maxAbs, variance);
        EXPECT_NEAR(std::log(bennettTailBound(delta, maxAbs, variance)), std::log(eps),
                    1e-6 * std::abs(std::log(eps)))
            << "M " << maxAbs << " v " << variance;
        const double h = hoeffdingThreshold(eps, variance);
        EXPECT_NEAR(hoeffdingTailBound(h, variance), eps, 1e-9 * eps);
        // The one-sided form, with maxAbs as its bound above the mean.
        const double oneSided = oneSidedBennettThreshold(eps, maxAbs, variance);
        EXPECT_NEAR(std::log(oneSidedBennettTailBound(oneSided, maxAbs, variance)), std::log(eps),
                    1e-6 * std::abs(std::log(eps)))
            << "one-sided, b " << maxAbs << " v " << variance;
      }
    }
  }
  EXPECT_EQ(bennettThreshold(1e-5, 0.0, 3.0), 0.0);
  EXPECT_EQ(bennettThreshold(1e-5, 2.0, 0.0), 0.0);
  EXPECT_EQ(bennettTailBound(1.0, 0.0, 0.0), 0.0);
  EXPECT_NEAR(inverseBennettG(bennettG(7.25)), 7.25, 1e-9);
  // Near 0, g(u) = -u^2/2 + u^4/24 - ...: no cancellation, and the inverse still converges.
  EXPECT_NEAR(bennettG(1e-9), -0.5e-18, 1e-30);
  EXPECT_NEAR(inverseBennettG(bennettG(1e-6)), 1e-6, 1e-15);
  EXPECT_TRUE(std::isinf(bennettThreshold(1e-5, 1e200, 1e-200)));
}

// The one-sided form, for a sum of skewed variables: X_q = r_q (B_q - p_q), B_q a Bernoulli(p_q)
// (a place that has the word or not), zero mean, at most r_q (1 - p_q) above it, variance
// p_q (1 - p_q) r_q^2. Against Monte Carlo.
TEST(ConcentrationBounds, TheOneSidedBoundHoldsForSkewedSums) {
  std::mt19937_64 rng(5);
  for (int world = 0; world < 4; ++world) {
    const int n = 40 + 120 * world;
    const RandomTerms terms = drawTerms(rng, n, 0.01, 0.3);
    const std::vector<double>&r = terms.r, &p = terms.p;
    double maxUp = 0, variance = 0;
    for (int q = 0; q < n; ++q) {
      maxUp = std::max(maxUp, r[q] * (1 - p[q]));
      variance += p[q] * (1 - p[q]) * r[q] * r[q];
    }
    const double sd = std::sqrt(variance);
    const std::vector<double> deltas = {0.5 * sd, sd, 2 * sd, 3 * sd, 4 * sd};
    constexpr int kTrials = 200000;
    const auto empirical = monteCarloTail(deltas, kTrials, 11 + world, [&](auto& draw, auto& unit) {
      double s = 0;
      for (int q = 0; q < n; ++q) s += r[q] * ((unit(draw) < p[q] ? 1.0 : 0.0) - p[q]);
      return s;
    });
    for (std::size_t d = 0; d < deltas.size(); ++d) {
      EXPECT_LE(empirical[d], oneSidedBennettTailBound(deltas[d], maxUp, variance) +
                                  monteCarloSlack(empirical[d], kTrials))
          << "world " << world << " delta " << deltas[d];
    }
  }
  // Its threshold against the bound: ThresholdInvertsTheBound.
  EXPECT_EQ(oneSidedBennettThreshold(1e-5, 0.0, 3.0), 0.0);
  EXPECT_EQ(oneSidedBennettThreshold(1e-5, 2.0, 0.0), 0.0);
  EXPECT_NEAR(bennettH(1e-4), 0.5e-8 - 1e-12 / 6, 1e-15);  // u^2 / 2 - u^3 / 6 + ...
  EXPECT_TRUE(std::isinf(oneSidedBennettThreshold(1e-5, 1e200, 1e-200)));
}

struct Race {
  ChowLiuTree tree;
  std::vector<Observation> training, sequence;
};

Race makeRace(std::uint64_t seed, std::uint32_t v) {
  std::mt19937_64 rng(seed);
  Race r;
  r.tree = randomChowLiuTree(v, rng, optionsForWordsPerObservation(v, v / 25.0));
  r.training = sampleObservations(r.tree, 100, rng);
  r.sequence = sampleObservations(r.tree, 60, rng);
  return r;
}

TEST(Bailout, WithALargeMarginItEqualsTheFullCalculation) {
  for (std::uint64_t seed : {1, 2, 3}) {
    const Race race = makeRace(seed, 800);
    for (double falsePositive : {0.0, 0.01}) {
      const ObservationModel model(race.tree, DetectorModel{0.39, falsePositive},
                                   PlacePrior::Marginal);
      FilterParameters full, bailout;
      full.excludeRecent = bailout.excludeRecent = 3;
      bailout.method = LikelihoodMethod::Bailout;
      bailout.bailout.margin = 1e6;
      bailout.bailout.alwaysRace = true;
      // And with the default options, which on a map this small take the exact path.
      FilterParameters fallback = full;
      fallback.method = LikelihoodMethod::Bailout;
      LocationFilter a(model, race.training, full), b(model, race.training, bailout),
          c(model, race.training, fallback);
      for (std::size_t k = 0; k < race.sequence.size(); ++k) {
        // Revisits make places with several observations (several groups of m).
        const Observation& z = k > 20 && k % 4 == 0 ? race.sequence[k - 17] : race.sequence[k];
        const FilterResult ra = a.process("r", z, Association::LoopClosure);
        const FilterResult rb = b.process("r", z, Association::LoopClosure);
        const FilterResult rc = c.process("r", z, Association::LoopClosure);
        EXPECT_FALSE(rc.statistics.raced);
        ASSERT_EQ(rc.posterior.size(), ra.posterior.size());
        for (std::size_t i = 0; i < ra.posterior.size(); ++i)
          EXPECT_NEAR(ra.posterior[i], rc.posterior[i], 1e-12);
        ASSERT_EQ(ra.decision, rb.decision) << "query " << k;
        ASSERT_EQ(ra.posterior.size(), rb.posterior.size());
        for (std::size_t i = 0; i < ra.posterior.size(); ++i) {
          EXPECT_NEAR(ra.posterior[i], rb.posterior[i], 1e-9) << "query " << k << " place " << i;
          if (ra.posterior[i] > 0) {
            EXPECT_NEAR(ra.logLikelihood[i], rb.logLikelihood[i],
                        1e-9 * std::abs(ra.logLikelihood[i]));
          }
        }
        EXPECT_NEAR(ra.newPlacePosterior, rb.newPlacePosterior, 1e-9);
        EXPECT_EQ(rb.statistics.survivors, rb.statistics.hypotheses);
      }
    }
  }
}

TEST(Bailout, DiscardsAndKeepsTheBest) {
  const Race race = makeRace(5, 2000);
  const ObservationModel model(race.tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  FilterParameters p;
  p.method = LikelihoodMethod::Bailout;
  p.bailout.margin = 0;
  p.bailout.alwaysRace = true;
  LocationFilter filter(model, race.training, p);
  for (const auto& z : race.sequence) filter.process("a", z, Association::AlwaysNewPlace);
  const FilterResult r = filter.process("b", race.sequence[7], Association::LocalizeOnly);
  EXPECT_LT(r.statistics.survivors, r.statistics.hypotheses / 2);
  EXPECT_LT(r.statistics.meanFeatures, model.vocabularySize());
  ASSERT_TRUE(r.hasBest);
  EXPECT_EQ(r.best, 7u);
}

// Places observed through the detector model (D_t = 0.39), revisits drawn from their
// appearances: 200 training observations, then 200 map places (mapInto), all from one rng.
struct DetectedWorld {
  explicit DetectedWorld(std::uint64_t seed)
      : rng(seed),
        tree(randomChowLiuTree(kWords, rng, optionsForWordsPerObservation(kWords, 60 / 0.39))),
        appearances(sampleObservations(tree, 400, rng)),
        training(observeAll(0, 200)),
        // The generative model of the observations, as the engine would learn it.
        model(learnChowLiuTree(training, kWords), DetectorModel{0.39, 0.0}, PlacePrior::Marginal) {}

  Observation observe(const Observation& e) {
    Observation z;
    for (WordId q : e)
      if (detect(rng)) z.push_back(q);
    return z;
  }
  // The appearances 200-399, observed once each, as new places of both filters.
  void mapInto(LocationFilter& a, LocationFilter& b) {
    for (int i = 200; i < 400; ++i) {
      const Observation z = observe(appearances[i]);
      a.process("map", z, Association::AlwaysNewPlace);
      b.process("map", z, Association::AlwaysNewPlace);
    }
  }

  static constexpr std::uint32_t kWords = 1500;
  std::mt19937_64 rng;
  std::bernoulli_distribution detect{0.39};
  ChowLiuTree tree;
  std::vector<Observation> appearances, training;
  ObservationModel model;

 private:
  std::vector<Observation> observeAll(int begin, int end) {
    std::vector<Observation> out;
    for (int i = begin; i < end; ++i) out.push_back(observe(appearances[i]));
    return out;
  }
};

// The paper's guarantee: with probability >= 1 - epsilon the best hypothesis survives.
// Simulated maps: places observed through the detector model, revisits drawn from them.
TEST(Bailout, MissesTheBestAtMostEpsilonOfTheTime) {
  const double epsilon = 1e-2;
  std::size_t queries = 0, missed = 0, raced = 0, discarded = 0;
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    DetectedWorld world(seed);
    auto& rng = world.rng;
    const auto& appearances = world.appearances;
    const ObservationModel& model = world.model;
    FilterParameters full, fast;
    fast.method = LikelihoodMethod::Bailout;
    fast.bailout.epsilon = epsilon;
    fast.bailout.margin = 0;
    fast.bailout.policy = BoundPolicy::Bennett;
    fast.bailout.alwaysRace = true;
    fast.bailout.giveUp = false;  // the race to the end: every check's drops are at stake
    LocationFilter a(model, world.training, full), b(model, world.training, fast);
    world.mapInto(a, b);
    for (int t = 0; t < 150; ++t) {
      const auto& e = appearances[200 + std::uniform_int_distribution<int>(0, 199)(rng)];
      const Observation z = world.observe(e);
      const FilterResult ra = a.process("query", z, Association::LocalizeOnly);
      const FilterResult rb = b.process("query", z, Association::LocalizeOnly);
      // The best hypothesis of the full calculation: a place, or the new place.
      const bool bestIsPlace = ra.hasBest && ra.bestPosterior > ra.newPlacePosterior;
      ++queries;
      raced += rb.statistics.raced;
      discarded += rb.statistics.hypotheses - rb.statistics.survivors;
      if (bestIsPlace ? rb.posterior[ra.best] == 0.0 : rb.newPlacePosterior == 0.0) ++missed;
    }
  }
  const double rate = static_cast<double>(missed) / queries;
  EXPECT_EQ(raced, queries);
  EXPECT_GT(discarded, queries * 100)
      << "the race must actually discard for the test to mean anything";
  RecordProperty("miss_rate", std::to_string(rate));
  // Allow the binomial noise of `queries` trials above epsilon (3 standard deviations).
  EXPECT_LE(rate, epsilon + 3 * std::sqrt(epsilon * (1 - epsilon) / queries))
      << missed << " of " << queries << " queries lost their best hypothesis";
}

// The sure (MaxScore) bound, alone: with epsilon so small that Bennett's threshold drops
// nothing, every discarded place must end more than C below the best place of the exact
// calculation, whatever the query. Deterministic: no epsilon to allow for.
TEST(Bailout, TheSureBoundDropsOnlyPlacesFarBelowTheBest) {
  const double margin = 5.0;
  std::size_t sure = 0, discarded = 0, queries = 0;
  for (std::uint64_t seed = 1; seed <= 3; ++seed) {
    DetectedWorld world(seed);
    auto& rng = world.rng;
    const auto& appearances = world.appearances;
    const ObservationModel& model = world.model;
    FilterParameters full, pruned;
    pruned.method = LikelihoodMethod::Bailout;
    pruned.bailout.epsilon = 1e-300;
    pruned.bailout.margin = margin;
    pruned.bailout.policy = BoundPolicy::Bennett;
    pruned.bailout.alwaysRace = true;
    pruned.bailout.giveUp = false;  // the sure bound at every check, not only the first
    LocationFilter a(model, world.training, full), b(model, world.training, pruned);
    world.mapInto(a, b);
    for (int t = 0; t < 40; ++t) {
      // Revisits and, one in four, places never seen.
      const auto& e = t % 4 == 3
                          ? appearances[std::uniform_int_distribution<int>(0, 199)(rng)]
                          : appearances[200 + std::uniform_int_distribution<int>(0, 199)(rng)];
      const Observation z = world.observe(e);
      const FilterResult ra = a.process("query", z, Association::LocalizeOnly);
      const FilterResult rb = b.process("query", z, Association::LocalizeOnly);
      ++queries;
      ASSERT_TRUE(rb.statistics.raced);
      sure += rb.statistics.surelyDiscarded;
      discarded += rb.statistics.hypotheses - rb.statistics.survivors;
      // The leader may be a sampling-set place, whose share of the new place's mass is at
      // most the new place's posterior.
      double best = ra.newPlacePosterior;
      for (double p : ra.posterior) best = std::max(best, p);
      ASSERT_EQ(ra.posterior.size(), rb.posterior.size());
      for (std::size_t i = 0; i < ra.posterior.size(); ++i) {
        if (ra.posterior[i] == 0.0) continue;
        if (rb.logLikelihood[i] == -std::numeric_limits<double>::infinity()) {
          // Dropped: its exact posterior is more than C below the best hypothesis'.
          EXPECT_LT(std::log(ra.posterior[i]) - std::log(best), -margin + 1e-9)
              << "seed " << seed << " query " << t << " place " << i;
        } else {
          EXPECT_NEAR(ra.logLikelihood[i], rb.logLikelihood[i],
                      1e-9 * std::abs(ra.logLikelihood[i]));
        }
      }
    }
  }
  EXPECT_EQ(sure, discarded) << "Bennett's threshold dropped places it should not have";
  EXPECT_GT(discarded, queries * 50)
      << "the sure bound must drop places for the test to mean anything";
}

// The bound on the discarded mass is summed in bins: never below the exact log-sum-exp of
// what was added, whatever the spread of the values, and at most a bin (1/32 nat) above it
// when they lie within the bins' range below the ceiling.
TEST(BinnedLogSum, BoundsTheExactSumFromAboveByAtMostABin) {
  std::mt19937_64 rng(3);
  const double ceiling = -15.0;
  BinnedLogSum sum(ceiling);
  for (int trial = 0; trial < 200; ++trial) {
    // Clustered just below the ceiling (a check's many near-misses), spread over hundreds of
    // nats, far below the bins, or a handful: each trial its own mix.
    const int n = 1 + static_cast<int>(rng() % 5000);
    const double spread = trial % 4 == 0   ? 0.5
                          : trial % 4 == 1 ? 30.0
                          : trial % 4 == 2 ? 600.0
                                           : 5.0;
    const double offset = trial % 5 == 4 ? 250.0 : 0.0;  // all below the bins
    std::uniform_real_distribution<double> below(0.0, spread);
    double exact = -std::numeric_limits<double>::infinity();
    for (int i = 0; i < n; ++i) {
      const double x = ceiling - offset - below(rng);
      sum.add(x);
      exact = BinnedLogSum::logAdd(exact, x);
    }
    const double bound = sum.take();
    EXPECT_GE(bound, exact - 1e-9 * std::abs(exact)) << "trial " << trial;
    // Outside the bins the count-times-largest bound holds, but is not within a bin.
    if (offset == 0.0 && spread < static_cast<double>(BinnedLogSum::kRange)) {
      EXPECT_LE(bound, exact + 1.0 / BinnedLogSum::kBinsPerNat + 1e-9) << "trial " << trial;
    }
  }
  EXPECT_EQ(sum.take(), -std::numeric_limits<double>::infinity()) << "take() empties it";
  sum.add(-std::numeric_limits<double>::infinity());
  EXPECT_EQ(sum.take(), -std::numeric_limits<double>::infinity());
  sum.add(ceiling - 3.0);
  sum.add(std::numeric_limits<double>::quiet_NaN());
  EXPECT_EQ(sum.take(), std::numeric_limits<double>::infinity()) << "a NaN is no bound";
}

// A check adds its drops through a Batch, after raising the floor to the best drop it knows
// (or to any value): the sum stays an upper bound, within a bin of the exact one plus e^-40
// of the largest per value, and a batch never lowers the largest that the skipped count at.
TEST(BinnedLogSum, StaysABoundWithARaisedFloorAndThroughBatches) {
  std::mt19937_64 rng(5);
  const double ceiling = -15.0;
  BinnedLogSum sum(ceiling);
  for (int trial = 0; trial < 200; ++trial) {
    const int n = 1 + static_cast<int>(rng() % 5000);
    std::uniform_real_distribution<double> below(0.0, trial % 2 == 0 ? 80.0 : 400.0);
    std::vector<double> xs(n);
    for (double& x : xs) x = ceiling - below(rng);
    const double largest = *std::max_element(xs.begin(), xs.end());
    // The seed: the largest itself, a value below it, or one above every value added.
    const double seed = trial % 3 == 0   ? largest
                        : trial % 3 == 1 ? xs[rng() % xs.size()]
                                         : largest + 5.0;
    sum.raiseFloor(seed);
    double exact = -std::numeric_limits<double>::infinity();
    {
      BinnedLogSum::Batch first(sum);
      for (int i = 0; i < n / 2; ++i) first.add(xs[i]);
    }
    {
      BinnedLogSum::Batch second(sum);
      for (int i = n / 2; i < n; ++i) second.add(xs[i]);
    }
    for (double x : xs) exact = BinnedLogSum::logAdd(exact, x);
    const double bound = sum.take();
    EXPECT_GE(bound, exact - 1e-9 * std::abs(exact)) << "trial " << trial;
    // Values skipped count at (the larger of the seed and the largest) - 40 each.
    const double top = std::max(seed, largest);
    const double slack =
        BinnedLogSum::logAdd(exact + 1.0 / BinnedLogSum::kBinsPerNat,
                             top - BinnedLogSum::kNegligible + 1.0 / BinnedLogSum::kBinsPerNat +
                                 std::log(static_cast<double>(n)));
    if (trial % 2 == 0) {
      EXPECT_LE(bound, slack + 1e-9) << "trial " << trial;
    }
  }
}

// What a check's drop pass does: compare each value with floor() first, count those below it,
// add the others in order. The sum is then the one adding every value gives, to the bit.
TEST(BinnedLogSum, CountingTheValuesBelowTheFloorEqualsAddingThem) {
  std::mt19937_64 rng(9);
  const double ceiling = -15.0;
  BinnedLogSum every(ceiling), counted(ceiling);
  for (int trial = 0; trial < 100; ++trial) {
    const int n = 1 + static_cast<int>(rng() % 3000);
    std::uniform_real_distribution<double> below(0.0, trial % 2 == 0 ? 60.0 : 300.0);
    std::vector<double> xs(n);
    for (double& x : xs) x = ceiling - below(rng);
    const double seed = xs[rng() % xs.size()];  // later values may still raise the floor
    every.raiseFloor(seed);
    counted.raiseFloor(seed);
    {
      BinnedLogSum::Batch batch(every);
      for (double x : xs) batch.add(x);
    }
    const double floor = counted.floor();
    std::vector<double> rest;
    std::size_t under = 0;
    for (double x : xs) {
      if (x < floor) {
        ++under;
      } else {
        rest.push_back(x);
      }
    }
    counted.countBelowFloor(under);
    {
      BinnedLogSum::Batch batch(counted);
      for (double x : rest) batch.add(x);
    }
    EXPECT_EQ(every.take(), counted.take()) << "trial " << trial;
  }
}

// Until its first drop pass the race keeps its hypotheses implicit (the places of finite
// prior), and a race that never drops writes its likelihoods from them in one pass. Against the
// exact pass, with places that are no hypotheses (a run of -inf priors across tiles, and a
// prior shorter than the map: the places added after it), on a map where every place was seen
// once (one group) and on one with places seen up to three times: every survivor's sum is the
// exact one, every other place -inf, the hypotheses counted right; revisits drop most places and
// keep the best; unseen places that give up before dropping are answered exactly; and with a
// tight margin the race finishes its few survivors from their own words.
// A random world at V = 2,000, ~80 words per observation: its tree, `places` observations of it
// as a map, the model, and the generator the test goes on drawing from (the tree first, then the
// map, as the tests that use it drew them).
struct RandomMap {
  RandomMap(std::uint64_t seed, std::size_t places)
      : rng(seed),
        tree(randomChowLiuTree(kWords, rng, optionsForWordsPerObservation(kWords, 80))),
        map(sampleObservations(tree, places, rng)),
        model(tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal) {}
  static constexpr std::uint32_t kWords = 2000;
  std::mt19937_64 rng;
  ChowLiuTree tree;
  std::vector<Observation> map;
  ObservationModel model;
};

// How many of a race's finite likelihoods differ from the exact ones by more than 1e-9 relative.
std::size_t inexactSurvivors(const std::vector<double>& race, const std::vector<double>& exact) {
  std::size_t wrong = 0;
  for (std::size_t i = 0; i < race.size(); ++i)
    if (race[i] > -std::numeric_limits<double>::infinity())
      wrong += !(std::abs(race[i] - exact[i]) <= 1e-9 * std::abs(exact[i]));
  return wrong;
}

TEST(Bailout, ImplicitHypothesesGiveTheExactSumsAndLeaveOutTheOthers) {
  RandomMap world(31, 70000);
  auto& [rng, tree, map, model] = world;
  const double inf = std::numeric_limits<double>::infinity();
  std::size_t gaveUpEarly = 0;
  for (int groups = 0; groups < 2; ++groups) {
    PlaceIndex index(model);
    for (const auto& z : map) index.add(placeFromObservation(z));
    if (groups == 1)
      for (PlaceId i = 3; i < 70000; i += 101) {
        index.addObservation(i, map[(i + 11) % map.size()]);
        if (i % 2 == 0) index.addObservation(i, map[(i + 5) % map.size()]);
      }
    // The last 500 places have no prior at all; 2,000 around a tile boundary a -inf one.
    std::vector<double> prior(index.size() - 500, std::log(1.0 / 69500.0));
    for (PlaceId i = 64536; i < 66536; ++i) prior[i] = -inf;
    std::size_t hypotheses = 0;
    for (double p : prior) hypotheses += p > -inf;
    // The count of hypotheses the caller may give only plans the race's first check: none (the
    // race counts them first), the true one, or wrong ones (the race counts them as it walks).
    const std::optional<std::size_t> hints[] = {std::nullopt, hypotheses, 0, hypotheses / 3};
    for (int variant = 0; variant < 5; ++variant) {
      BailoutOptions o;
      o.alwaysRace = true;
      if (variant == 1) o.margin = 0.0;  // few survive: finished from their own word lists
      const HypothesisSet sets[] = {{&index, prior, hints[variant < 2 ? 0 : variant - 1]}};
      // A wrong count moves the first check: with 0 the race finishes every hypothesis from its
      // own words after the first word (none is dropped), with a third of the true count it
      // checks sooner and may keep most. The sums must still be exact.
      const bool plannedWell = variant < 3;
      BailoutSearch race(model, o);
      for (int t = 0; t < 8; ++t) {
        const bool revisit = t % 2 == 0;
        // Revisits of places that are hypotheses; unseen places sampled afresh.
        PlaceId j = 0;
        do {
          j = std::uniform_int_distribution<PlaceId>(0, 69499)(rng);
        } while (!(prior[j] > -inf));
        const Observation z = revisit ? map[j] : sampleObservations(tree, 1, rng)[0];
        const auto active = activeWords(model, z);
        std::vector<double> exact;
        index.logLikelihoods(active, exact, nullptr);
        const SearchResult r = race.search(active, sets);
        const std::string where = "groups " + std::to_string(groups) + ", variant " +
                                  std::to_string(variant) + ", query " + std::to_string(t);
        ASSERT_TRUE(r.statistics.raced) << where;
        EXPECT_EQ(r.statistics.hypotheses, hypotheses) << where;
        ASSERT_EQ(r.logLikelihood[0].size(), index.size()) << where;
        std::size_t finite = 0, wrong = 0, notHypotheses = 0;
        PlaceId best = 0;
        double bestExact = -inf;
        for (PlaceId i = 0; i < index.size(); ++i) {
          const double x = r.logLikelihood[0][i];
          const bool hypothesis = i < prior.size() && prior[i] > -inf;
          if (hypothesis && exact[i] + prior[i] > bestExact) {
            bestExact = exact[i] + prior[i];
            best = i;
          }
          if (!(x > -inf)) continue;
          ++finite;
          notHypotheses += !hypothesis;
          wrong += !(std::abs(x - exact[i]) <= 1e-9 * std::abs(exact[i]));
        }
        EXPECT_EQ(notHypotheses, 0u) << where;
        EXPECT_EQ(wrong, 0u) << where << ": survivors whose sum is not the exact one";
        EXPECT_EQ(finite, r.statistics.survivors) << where;
        EXPECT_GT(r.logLikelihood[0][best], -inf) << where << ": the best was dropped";
        if (revisit) {
          EXPECT_EQ(best, j) << where;
          if (plannedWell) {
            EXPECT_LT(r.statistics.survivors, hypotheses / 10) << where;
          }
          if (r.survivors[0]) {
            EXPECT_EQ(r.survivors[0]->size(), r.statistics.survivors) << where;
          }
        } else if (r.statistics.gaveUpBeforeDropping) {
          ++gaveUpEarly;
          EXPECT_EQ(r.statistics.survivors, hypotheses) << where;
          EXPECT_FALSE(r.survivors[0].has_value()) << where;
        }
      }
    }
  }
  EXPECT_GT(gaveUpEarly, 0u) << "no unseen place gave up before dropping: a path left untested";
}

// With no active word (an empty observation) the race has no walk: its sums still start from
// this query's priors, not the last query's scratch, and are the exact ones.
TEST(Bailout, AnObservationWithNoActiveWordGivesTheExactSums) {
  RandomMap world(37, 3000);
  auto& [rng, tree, map, model] = world;
  PlaceIndex index(model);
  for (const auto& z : map) index.add(placeFromObservation(z));
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> prior(index.size(), std::log(1.0 / 3000.0));
  for (PlaceId i = 0; i < 3000; i += 7) prior[i] = -inf;
  std::size_t hypotheses = 0;
  for (double p : prior) hypotheses += p > -inf;
  BailoutOptions o;
  o.alwaysRace = true;
  BailoutSearch race(model, o);
  const std::optional<std::size_t> hints[] = {std::nullopt, hypotheses};
  for (const std::optional<std::size_t>& hint : hints) {
    const HypothesisSet sets[] = {{&index, prior, hint}};
    race.search(activeWords(model, map[5]), sets);  // leaves its sums in the race's scratch
    const std::vector<ActiveWord> none;
    std::vector<double> exact;
    index.logLikelihoods(none, exact, nullptr);
    const SearchResult r = race.search(none, sets);
    ASSERT_TRUE(r.statistics.raced);
    EXPECT_EQ(r.statistics.hypotheses, hypotheses);
    EXPECT_EQ(r.statistics.survivors, hypotheses);
    ASSERT_EQ(r.logLikelihood[0].size(), index.size());
    for (PlaceId i = 0; i < index.size(); ++i) {
      if (prior[i] > -inf) {
        EXPECT_NEAR(r.logLikelihood[0][i], exact[i], 1e-9 * std::abs(exact[i])) << i;
      } else {
        EXPECT_EQ(r.logLikelihood[0][i], -inf) << i;
      }
    }
  }
}

// The exact-leader cut against places that look like the leader: revisits of a place the map
// holds six times (more places than a check finishes exactly), every copy with the same prior
// and so the leader's exact score. Each copy survives with its exact sum, with the cut and
// without it, while the race drops nearly every other place. (Taking the two copies left
// unfinished for draws of all places' remaining words, the cut drops them: the band.)
TEST(Bailout, CopiesOfTheLeaderSurviveTheExactLeaderCut) {
  RandomMap world(47, 40000);
  auto& [rng, tree, map, model] = world;
  for (int query = 0; query < 4; ++query) {
    std::vector<PlaceId> copies;
    for (int c = 0; c < 6; ++c) copies.push_back(static_cast<PlaceId>(1000 * query + 6601 * c + 7));
    PlaceIndex index(model);
    for (PlaceId i = 0; i < map.size(); ++i) {
      const bool copy = std::find(copies.begin(), copies.end(), i) != copies.end();
      index.add(placeFromObservation(copy ? map[copies[0]] : map[i]));
    }
    const std::vector<double> prior(index.size(), std::log(1.0 / 40000.0));
    const HypothesisSet sets[] = {{&index, prior}};
    const auto active = activeWords(model, map[copies[0]]);
    std::vector<double> exact;
    index.logLikelihoods(active, exact, nullptr);
    for (PlaceId c : copies) ASSERT_EQ(exact[c], exact[copies[0]]);  // the set-up: they tie
    for (bool leaderCut : {true, false}) {
      SCOPED_TRACE("query " + std::to_string(query) + (leaderCut ? ", cut" : ", no cut"));
      BailoutOptions o;
      o.alwaysRace = true;
      o.exactLeaderCut = leaderCut;
      // Sooner than the default: here the cut would drop copies at the first check, were
      // places like the leader not left to race on.
      o.firstCheckPostings = 0.5;
      const SearchResult r = BailoutSearch(model, o).search(active, sets);
      ASSERT_TRUE(r.statistics.raced);
      EXPECT_LT(r.statistics.survivors, 400u);
      for (PlaceId c : copies)
        EXPECT_NEAR(r.logLikelihood[0][c], exact[c], 1e-9 * std::abs(exact[c])) << "copy " << c;
      EXPECT_EQ(inexactSurvivors(r.logLikelihood[0], exact), 0u);
    }
  }
}

// BailoutOptions::giveUpShare: an unseen place whose first check would drop a tenth of the
// hypotheses (places of a far lower prior) and no more gives up at a bar of one half, answering
// every hypothesis exactly (or, with no sample to say so first, after its drop pass, each kept
// one exact), and races on at a bar of 95%; one that gives up at neither bar dropped at least
// half.
TEST(Bailout, AFirstCheckThatKeepsMostGivesUpAndAnswersExactly) {
  RandomMap world(43, 40000);
  auto& [rng, tree, map, model] = world;
  PlaceIndex index(model);
  for (const auto& z : map) index.add(placeFromObservation(z));
  std::vector<double> prior(index.size(), std::log(1.0 / 40000.0));
  for (PlaceId i = 0; i < index.size(); i += 10) prior[i] -= 1000.0;  // far behind from the start
  const HypothesisSet sets[] = {{&index, prior}};
  BailoutOptions half, most;
  half.alwaysRace = most.alwaysRace = true;
  half.giveUpShare = 0.5;
  most.giveUpShare = 0.95;
  BailoutOptions unsampled = half;  // no sample: it gives up after its drop pass
  unsampled.giveUpSample = 0;
  BailoutSearch atHalf(model, half), atMost(model, most), afterDropping(model, unsampled);
  std::size_t gaveUp = 0;
  for (int t = 0; t < 8; ++t) {
    const auto active = activeWords(model, sampleObservations(tree, 1, rng)[0]);
    std::vector<double> exact;
    index.logLikelihoods(active, exact, nullptr);
    const SearchResult a = atHalf.search(active, sets);
    const SearchResult b = atMost.search(active, sets);
    ASSERT_TRUE(a.statistics.raced && b.statistics.raced);
    // Some unseen places of a small map still have a clear leader: they race on at either bar.
    if (!a.statistics.gaveUp) {
      EXPECT_LE(a.statistics.survivors, index.size() / 2) << "query " << t;
      continue;
    }
    ++gaveUp;
    EXPECT_TRUE(a.statistics.gaveUpBeforeDropping) << "query " << t;
    EXPECT_EQ(a.statistics.survivors, index.size()) << "query " << t;
    EXPECT_EQ(inexactSurvivors(a.logLikelihood[0], exact), 0u)
        << "query " << t << ": given up, yet not every sum is the exact one";
    EXPECT_FALSE(b.statistics.gaveUp) << "query " << t;
    EXPECT_LE(b.statistics.survivors, index.size() * 9 / 10) << "query " << t;
    // Without the sample the same bar gives up once the pass has dropped the tenth: the rest
    // are walked to their end, each exact.
    const SearchResult c = afterDropping.search(active, sets);
    EXPECT_TRUE(c.statistics.gaveUp && !c.statistics.gaveUpBeforeDropping) << "query " << t;
    EXPECT_LE(c.statistics.survivors, index.size() * 9 / 10) << "query " << t;
    EXPECT_GE(c.statistics.survivors, index.size() / 2) << "query " << t;
    EXPECT_EQ(inexactSurvivors(c.logLikelihood[0], exact), 0u) << "query " << t;
  }
  EXPECT_GE(gaveUp, 2u) << "too few unseen places gave up: the bar went untested";
}

// What the ranking of eval reads: with the discarded hypotheses counted at their bounds, the
// bail-out's log-odds of its best place never claim more than the exact calculation's (the
// same best place, its rivals at least the exact ones with probability 1 - epsilon each).
TEST(Bailout, ItsLogOddsNeverExceedTheExactOnes) {
  std::size_t queries = 0, dropping = 0, bounding = 0;
  for (std::uint64_t seed = 1; seed <= 3; ++seed) {
    DetectedWorld world(seed);
    FilterParameters full, bailout;
    bailout.method = LikelihoodMethod::Bailout;
    bailout.bailout.alwaysRace = true;
    LocationFilter a(world.model, world.training, full), b(world.model, world.training, bailout);
    world.mapInto(a, b);
    for (int t = 0; t < 40; ++t) {
      const auto& e = world.appearances[t % 4 == 3 ? t
                                                   : 200 + std::uniform_int_distribution<int>(
                                                               0, 199)(world.rng)];
      const Observation z = world.observe(e);
      const FilterResult ra = a.process("query", z, Association::LocalizeOnly);
      const FilterResult rb = b.process("query", z, Association::LocalizeOnly);
      ASSERT_TRUE(ra.hasBest && rb.hasBest);
      // An unseen place's best map place may be dropped when a sampling place leads by C.
      if (ra.best != rb.best) continue;
      ++queries;
      dropping += rb.statistics.survivors < rb.statistics.hypotheses;
      EXPECT_LE(rb.bestLogOdds, ra.bestLogOdds + 1e-9 * (1.0 + std::abs(ra.bestLogOdds)))
          << "seed " << seed << " query " << t;
      // Whether the discarded mass decided the log-odds (it is then their main rival).
      bounding += std::abs(rb.bestLogOdds + rb.statistics.discardedLogGap) < 1.0;
    }
  }
  EXPECT_GE(queries, 90u);  // at least the revisits
  EXPECT_GT(dropping, queries / 2) << "the race must drop hypotheses for the test to mean anything";
  EXPECT_GT(bounding, queries / 4) << "the bound on the discarded mass must matter in some";
}

// A map larger than a tile of the race's walk (65,536 places): each batch of words is walked
// tile by tile, every word's cursor carried from one tile to the next.
TEST(Bailout, AMapOfSeveralTilesEqualsTheFullCalculation) {
  std::mt19937_64 rng(11);
  const std::uint32_t v = 2000;
  const ChowLiuTree tree = randomChowLiuTree(v, rng, optionsForWordsPerObservation(v, 80));
  const auto training = sampleObservations(tree, 200, rng);
  const auto map = sampleObservations(tree, 70000, rng);
  const ObservationModel model(tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  FilterParameters full, wide, tight;
  wide.method = tight.method = LikelihoodMethod::Bailout;
  wide.bailout.alwaysRace = tight.bailout.alwaysRace = true;
  wide.bailout.margin = 1e6;  // nothing is dropped: every sum must be the exact one
  tight.bailout.margin = 0;
  LocationFilter a(model, training, full), b(model, training, wide), c(model, training, tight);
  for (const auto& z : map) {
    a.addPlace("map", z);
    b.addPlace("map", z);
    c.addPlace("map", z);
  }
  const double inf = std::numeric_limits<double>::infinity();
  for (int t = 0; t < 6; ++t) {
    const Observation& z = map[std::uniform_int_distribution<std::size_t>(0, map.size() - 1)(rng)];
    const FilterResult ra = a.process("query", z, Association::LocalizeOnly);
    const FilterResult rb = b.process("query", z, Association::LocalizeOnly);
    const FilterResult rc = c.process("query", z, Association::LocalizeOnly);
    ASSERT_TRUE(rb.statistics.raced && rc.statistics.raced);
    EXPECT_EQ(rb.statistics.survivors, rb.statistics.hypotheses);
    EXPECT_LT(rc.statistics.survivors, rc.statistics.hypotheses / 10);
    ASSERT_EQ(ra.logLikelihood.size(), map.size());
    std::size_t wrong = 0, wrongSurvivor = 0;
    for (std::size_t i = 0; i < map.size(); ++i) {
      const double tol = 1e-9 * std::abs(ra.logLikelihood[i]);
      wrong += !(std::abs(ra.logLikelihood[i] - rb.logLikelihood[i]) <= tol);
      if (rc.logLikelihood[i] > -inf)
        wrongSurvivor += !(std::abs(ra.logLikelihood[i] - rc.logLikelihood[i]) <= tol);
    }
    EXPECT_EQ(wrong, 0u) << "query " << t << ": places whose race sum is not the exact one";
    EXPECT_EQ(wrongSurvivor, 0u) << "query " << t;
    ASSERT_TRUE(ra.hasBest && rc.hasBest);
    EXPECT_EQ(ra.best, rc.best) << "query " << t;
  }
}

// The race's postings walks shared between threads: the same survivors and the same sums to
// the bit as on one thread, on a map of many tiles whose places have one to four
// observations (so that a word's postings fall in several (m, n) bins), for revisits and
// for unseen places, with and without the sure cut, and with a prior that leaves out a run
// of places across a tile boundary (3 threads: tiles of 4,167 places, one ends at 33,336).
TEST(Bailout, ThreadsShareTheTilesAndGiveTheSameSumsToTheBit) {
  RandomMap world(23, 50000);
  auto& [rng, tree, map, model] = world;
  const auto extra = sampleObservations(tree, 200, rng);
  PlaceIndex index(model);
  for (const auto& z : map) index.add(placeFromObservation(z));
  for (PlaceId i = 0; i < 50000; i += 97) index.addObservation(i, extra[i % extra.size()]);
  for (PlaceId i = 5; i < 50000; i += 331) {
    index.addObservation(i, map[(i + 1) % map.size()]);
    index.addObservation(i, extra[(i + 7) % extra.size()]);
  }
  std::vector<double> prior(index.size(), std::log(1.0 / static_cast<double>(index.size())));
  for (PlaceId i = 33000; i < 34000; ++i) prior[i] = -std::numeric_limits<double>::infinity();
  const HypothesisSet sets[] = {{&index, prior}};
  WorkerPool pool(3);
  for (int variant = 0; variant < 4; ++variant) {
    // With and without the sure cut, and giving up on unseen places (the rest walked in one
    // batch of tiles) or racing them to the end; giving up when a sample says so before the
    // drop pass (nothing dropped), or only after it (the rest walked testing who is alive).
    const bool prune = variant != 1, giveUp = variant >= 2;
    BailoutOptions o;
    o.alwaysRace = true;
    o.prune = prune;
    o.giveUp = giveUp;
    if (variant == 3) o.giveUpSample = 0;
    // A revisit's first batch large enough to share out: at the default, one posting per
    // hypothesis, this map's is below kWorkWorthSharing.
    o.firstCheckPostings = 4.0;
    BailoutSearch one(model, o), shared(model, o);
    shared.setWorkerPool(&pool);
    for (int t = 0; t < 6; ++t) {
      const Observation z =
          t % 2 == 0 ? map[std::uniform_int_distribution<std::size_t>(0, map.size() - 1)(rng)]
                     : sampleObservations(tree, 1, rng)[0];
      const auto active = activeWords(model, z);
      const SearchResult a = one.search(active, sets);
      const SearchResult b = shared.search(active, sets);
      ASSERT_TRUE(a.statistics.raced && b.statistics.raced);
      EXPECT_EQ(a.statistics.survivors, b.statistics.survivors) << "query " << t;
      EXPECT_EQ(a.statistics.gaveUp, b.statistics.gaveUp) << "query " << t;
      if (!a.statistics.gaveUp) {
        EXPECT_LT(a.statistics.survivors, a.statistics.hypotheses);
      }
      EXPECT_EQ(a.statistics.surelyDiscarded, b.statistics.surelyDiscarded) << "query " << t;
      EXPECT_EQ(a.statistics.sharedWalks, 0u);
      EXPECT_GT(b.statistics.sharedWalks, 0u) << "query " << t << ": the threads were not used";
      ASSERT_EQ(a.logLikelihood[0].size(), b.logLikelihood[0].size());
      std::size_t differ = 0;
      for (std::size_t i = 0; i < a.logLikelihood[0].size(); ++i)
        differ += a.logLikelihood[0][i] != b.logLikelihood[0][i];
      EXPECT_EQ(differ, 0u) << "query " << t << (prune ? "" : ", no sure cut")
                            << (giveUp ? ", giving up" : "") << (variant == 3 ? ", no sample" : "");
      if (variant == 3) {
        EXPECT_FALSE(a.statistics.gaveUpBeforeDropping);
      }
    }
  }
}

TEST(Bailout, RejectsBadOptions) {
  BailoutOptions o;
  o.epsilon = 0;
  EXPECT_THROW(o.validate(), Error);
  o.epsilon = 1e-5;
  o.margin = -1;
  EXPECT_THROW(o.validate(), Error);
  o.margin = 15;
  EXPECT_NO_THROW(o.validate());
  o.giveUpShare = 1.0;
  EXPECT_THROW(o.validate(), Error);
  o.giveUpShare = 0.5;
  for (double bad : {0.0, -1.0, std::numeric_limits<double>::infinity()}) {
    o.firstCheckPostings = bad;
    EXPECT_THROW(o.validate(), Error) << bad;
  }
  EXPECT_THROW(parseBoundPolicy("chernoff"), Error);
  EXPECT_THROW(parseFeatureOrder("alphabetical"), Error);
}

}  // namespace
}  // namespace fabmap

namespace fabmap {
namespace {

TEST(RaceTrace, EndsAtTheExactLikelihoodsInEitherOrder) {
  const Race race = makeRace(9, 300);
  const ObservationModel model(race.tree, DetectorModel{0.39, 0.01}, PlacePrior::Marginal);
  PlaceIndex index(model);
  std::vector<PlaceModel> places;
  for (int i = 0; i < 30; ++i) places.push_back(placeFromObservation(race.sequence[i]));
  places[3].add(race.sequence[40]);
  for (const auto& p : places) index.add(p);
  std::vector<double> exact;
  index.logLikelihoods(race.sequence[3], exact);
  for (auto order : {FeatureOrder::InformationGain, FeatureOrder::Random}) {
    BailoutOptions o;
    o.order = order;
    const RaceTrace t = traceRace(model, places, race.sequence[3], o, {0, 3});
    ASSERT_EQ(t.finalLogLikelihood.size(), places.size());
    for (std::size_t i = 0; i < places.size(); ++i)
      EXPECT_NEAR(t.finalLogLikelihood[i], exact[i], 1e-9 * std::abs(exact[i]));
    EXPECT_EQ(t.partial[1].back(), t.finalLogLikelihood[3]);
    EXPECT_EQ(t.partial[0].front(), 0.0);
    // With no feature left Delta is 0: the threshold is the leader minus C.
    const double leader =
        *std::max_element(t.finalLogLikelihood.begin(), t.finalLogLikelihood.end());
    EXPECT_NEAR(t.threshold.back(), leader - o.margin, 1e-9);
    // Before that it lies at least C below the leader of the moment.
    EXPECT_LT(t.threshold.front(), -o.margin);
  }
}

}  // namespace
}  // namespace fabmap
