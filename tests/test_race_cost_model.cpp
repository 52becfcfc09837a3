// Whether the bail-out races: the RaceCostModel's probes and decisions, its replay (what a
// reopened map rebuilds it from), and the search taking the exact path where racing does not
// pay, with the exact answers to the bit.

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "fabmap/location_filter.hpp"
#include "fabmap/race_cost_model.hpp"
#include "test_support.hpp"

namespace fabmap {
namespace {

// Feeds `model` one query of the given race cost (recorded only when it races), and returns
// the entry a search would report.
RaceCostEntry query(RaceCostModel& model, double cost, std::uint64_t hypotheses) {
  RaceCostEntry e{true, model.shouldRace(hypotheses), cost, hypotheses};
  if (e.raced) model.recordRace(cost, hypotheses);
  return e;
}

TEST(RaceCostModel, GivesUpAfterTwoRacesThatSkipNothing) {
  RaceCostModel model;
  EXPECT_TRUE(query(model, 1.7, 1000).raced);
  EXPECT_TRUE(query(model, 1.8, 1000).raced);
  EXPECT_NEAR(model.costShare(), 1.75, 1e-12);
  // Then the exact pass (but for a race in RaceCostSettings::exploreEvery).
  for (int q = 1; q < static_cast<int>(RaceCostSettings{}.exploreEvery); ++q)
    EXPECT_FALSE(query(model, 1.7, 1000).raced) << q;
}

TEST(RaceCostModel, KeepsRacingWhereRacesAreCheapOrMixedButCheaperOnAverage) {
  RaceCostModel cheap;
  for (int q = 0; q < 200; ++q) EXPECT_TRUE(query(cheap, 0.5, 1000).raced) << q;
  // Revisits at half the exact cost, unseen places at 1.3 times it (the bench's mix): a mean
  // of 0.9, below the bar, though a third of the races cost more than the exact pass.
  RaceCostModel mixed;
  std::mt19937_64 rng(3);
  std::bernoulli_distribution revisit(0.6);
  int raced = 0;
  for (int q = 0; q < 2000; ++q) raced += query(mixed, revisit(rng) ? 0.5 : 1.3, 1000).raced;
  EXPECT_EQ(raced, 2000);
  EXPECT_FALSE(mixed.probing());
  EXPECT_LT(mixed.costShare(), 1.2);
}

TEST(RaceCostModel, ProbesAgainWhenTheMapHasGrown) {
  RaceCostModel model;
  query(model, 1.7, 1000);
  query(model, 1.7, 1000);
  EXPECT_FALSE(query(model, 1.7, 1999).raced);
  // Twice the hypotheses of the last probe: a new probe, which finds racing pays now.
  EXPECT_TRUE(query(model, 0.4, 2000).raced);
  EXPECT_TRUE(model.probing());
  for (int q = 0; q < 3; ++q) EXPECT_TRUE(query(model, 0.4, 2000).raced);
  EXPECT_FALSE(model.probing());
  EXPECT_TRUE(query(model, 0.4, 2000).raced);
}

TEST(RaceCostModel, StillRacesNowAndThenWhereTheExactPassIsCheaperAndFollowsAChange) {
  const RaceCostSettings settings;
  RaceCostModel model(settings);
  query(model, 1.7, 1000);
  query(model, 1.7, 1000);
  std::vector<int> raced;
  for (int q = 1; q <= 4 * static_cast<int>(settings.exploreEvery); ++q)
    if (query(model, 1.7, 1000).raced) raced.push_back(q);
  const int every = static_cast<int>(settings.exploreEvery);
  EXPECT_EQ(raced, (std::vector<int>{every, 2 * every, 3 * every, 4 * every}));
  // The robot leaves for ground where the race pays (cost 0.4): the occasional races bring
  // the smoothed cost under the bar, and the model races every query again.
  int exact = 0;
  while (!model.probing() && !(model.costShare() <= settings.maxCostShare)) {
    exact += !query(model, 0.4, 1000).raced;
    ASSERT_LT(exact, 100 * every) << "never raced again";
  }
  for (int q = 0; q < 50; ++q) EXPECT_TRUE(query(model, 0.4, 1000).raced);
}

TEST(RaceCostModel, AReplayOfItsEntriesDecidesAsTheOriginalWould) {
  // Cheap races, then a map on which they stop paying, then growth and cheap races again:
  // every state the model has (probing, racing, exact, probing again).
  RaceCostModel original;
  std::vector<RaceCostEntry> entries;
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> jitter(-0.2, 0.2);
  for (int q = 0; q < 3000; ++q) {
    const double cost = (q < 400 ? 0.6 : q < 1500 ? 1.6 : 0.7) + jitter(rng);
    const std::uint64_t hypotheses = q < 1500 ? 1000 : 2500;
    entries.push_back(query(original, cost, hypotheses));
    if (q % 7 == 0) entries.push_back({});  // queries that did not ask (too few postings)
  }
  RaceCostModel replayed;
  for (const auto& e : entries) ASSERT_TRUE(replayed.replay(e));
  EXPECT_EQ(replayed.costShare(), original.costShare());
  for (int q = 0; q < 500; ++q) {
    const double cost = 1.0 + jitter(rng);
    ASSERT_EQ(query(replayed, cost, 2500).raced, query(original, cost, 2500).raced) << q;
  }
  // An entry the model would now decide otherwise (stored with other settings) is refused.
  RaceCostModel fresh;
  query(fresh, 1.7, 1000);
  query(fresh, 1.7, 1000);
  EXPECT_FALSE(fresh.replay({true, true, 0.5, 1000}));
}

// Places that are all the same observation: no hypothesis can fall behind another, so the
// race walks every posting and costs more than the exact pass.
TEST(Bailout, TakesTheExactPathOnAMapWhereTheRaceSkipsNothingAndAnswersExactly) {
  std::mt19937_64 rng(9);
  const std::uint32_t v = 1500;
  const ChowLiuTree tree = randomChowLiuTree(v, rng, optionsForWordsPerObservation(v, 80));
  const auto training = sampleObservations(tree, 100, rng);
  const auto views = sampleObservations(tree, 1, rng);
  const ObservationModel model(tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  FilterParameters full, bailout;
  bailout.method = LikelihoodMethod::Bailout;
  LocationFilter a(model, training, full), b(model, training, bailout);
  for (int i = 0; i < 3000; ++i) {
    a.addPlace("map", views[0]);
    b.addPlace("map", views[0]);
  }
  std::size_t raced = 0, exact = 0, localized = 0;
  int lastRaced = -1, firstExact = -1;
  for (int q = 0; q < 40; ++q) {
    // A robot per query, so that each starts from the uniform prior: the probe's races give
    // other posteriors, and a robot's belief would carry them into its next prior.
    const std::string robot = "robot " + std::to_string(q);
    const FilterResult ra = a.process(robot, views[0], Association::AlwaysNewPlace);
    const FilterResult rb = b.process(robot, views[0], Association::AlwaysNewPlace);
    // A localizing robot between them: its queries learn apart and do not move b's model.
    const FilterResult rl = b.process("localizer", views[0], Association::LocalizeOnly);
    EXPECT_FALSE(rl.statistics.costModel.asked);
    localized += rl.statistics.raced;
    ASSERT_TRUE(rb.statistics.costModel.asked)
        << "too few postings to ask: the test proves nothing";
    if (rb.statistics.raced) {
      ++raced;
      lastRaced = q;
      EXPECT_GT(rb.statistics.costModel.costShare, 1.2) << q;
      continue;
    }
    ++exact;
    if (firstExact < 0) firstExact = q;
    ASSERT_EQ(ra.posterior.size(), rb.posterior.size());
    for (std::size_t i = 0; i < ra.posterior.size(); ++i)
      ASSERT_EQ(ra.posterior[i], rb.posterior[i]) << "query " << q << " place " << i;
    EXPECT_EQ(ra.newPlacePosterior, rb.newPlacePosterior);
    EXPECT_EQ(ra.bestLogOdds, rb.bestLogOdds);
  }
  // The probe (two to four races), then the exact path only.
  EXPECT_GE(raced, 2u);
  EXPECT_LE(raced, 4u);
  EXPECT_LT(lastRaced, firstExact);
  EXPECT_EQ(raced + exact, 40u);
  EXPECT_GE(localized, 2u);  // its own probe, then the exact path too
  EXPECT_LE(localized, 4u);
}

// Revisits of a map of distinct places: the race skips most postings and keeps racing; a
// localizing robot's queries (not stored) learn apart, in a model of their own.
// The bench's shape (V = 10,000, ~300 words), smaller: the race's first check comes after a
// few postings per hypothesis, when a revisit already leads by far.
struct BenchShapedWorld {
  explicit BenchShapedWorld(std::uint64_t seed)
      : rng(seed),
        tree(randomChowLiuTree(kWords, rng, optionsForWordsPerObservation(kWords, 300))),
        training(sampleObservations(tree, 100, rng)),
        map(sampleObservations(tree, 10000, rng)),
        model(tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal) {}
  LocationFilter filter(LikelihoodMethod method, bool learnWhenToRace = true) const {
    FilterParameters p;
    p.method = method;
    p.bailout.learnWhenToRace = learnWhenToRace;
    LocationFilter f(model, training, p);
    for (const auto& z : map) f.addPlace("map", z);
    return f;
  }
  static constexpr std::uint32_t kWords = 10000;
  std::mt19937_64 rng;
  ChowLiuTree tree;
  std::vector<Observation> training, map;
  ObservationModel model;
};

// Revisits of a map of distinct places: the race skips most postings and keeps racing; a
// localizing robot's queries (not stored) learn apart, in a model of their own.
TEST(Bailout, KeepsRacingWhereItPaysAndLocalizingQueriesDoNotMoveTheModel) {
  const BenchShapedWorld world(13);
  LocationFilter filter = world.filter(LikelihoodMethod::Bailout);
  for (int q = 0; q < 60; ++q) {
    const Observation& z = world.map[static_cast<std::size_t>(q) * 61 % world.map.size()];
    const FilterResult r = filter.process("robot", z, Association::LoopClosure);
    ASSERT_TRUE(r.statistics.costModel.asked);
    EXPECT_TRUE(r.statistics.raced) << q;
    EXPECT_FALSE(r.statistics.gaveUp) << q;
    EXPECT_LT(r.statistics.costModel.costShare, 1.0) << q;
    const FilterResult l = filter.process("localizer", z, Association::LocalizeOnly);
    EXPECT_FALSE(l.statistics.costModel.asked);
    EXPECT_TRUE(l.statistics.raced);
  }
}

// A query of an unseen place: the first check would leave nearly every hypothesis standing, so
// the race gives up without dropping any, and finishes them exactly (the exact method's
// likelihoods). The
// race by volume alone: of unseen places only, the model would soon take the exact pass.
TEST(Bailout, GivesUpTheRaceOnAQueryWithNoClearLeaderAndFinishesItExactly) {
  BenchShapedWorld world(17);
  LocationFilter exact = world.filter(LikelihoodMethod::Full);
  LocationFilter bailout = world.filter(LikelihoodMethod::Bailout, false);
  const double inf = std::numeric_limits<double>::infinity();
  const auto unseen = sampleObservations(world.tree, 8, world.rng);
  for (std::size_t q = 0; q < unseen.size(); ++q) {
    const FilterResult ra = exact.process("robot", unseen[q], Association::LocalizeOnly);
    const FilterResult rb = bailout.process("robot", unseen[q], Association::LocalizeOnly);
    ASSERT_TRUE(rb.statistics.raced) << q;
    EXPECT_TRUE(rb.statistics.gaveUp) << q;
    // A sample of the hypotheses showed it first: nothing was dropped.
    EXPECT_TRUE(rb.statistics.gaveUpBeforeDropping) << q;
    EXPECT_EQ(rb.statistics.survivors, rb.statistics.hypotheses) << q;
    std::size_t wrong = 0;
    for (std::size_t i = 0; i < ra.logLikelihood.size(); ++i)
      if (rb.logLikelihood[i] > -inf)
        wrong += !(std::abs(ra.logLikelihood[i] - rb.logLikelihood[i]) <=
                   1e-9 * std::abs(ra.logLikelihood[i]));
    EXPECT_EQ(wrong, 0u) << q;
    EXPECT_NEAR(ra.newPlacePosterior, rb.newPlacePosterior, 1e-9) << q;
  }
}

}  // namespace
}  // namespace fabmap
