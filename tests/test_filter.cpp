// The filter: normalisation, new-place likelihood, data association and exclusion.

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <mutex>
#include <numeric>
#include <optional>
#include <random>
#include <set>
#include <string>
#include <thread>

#include "fabmap/dense_likelihood.hpp"
#include "fabmap/location_filter.hpp"
#include "fabmap/synthetic.hpp"
#include "fabmap/worker_pool.hpp"
#include "store_support.hpp"
#include "test_support.hpp"

namespace fabmap {
namespace {

struct World {
  ChowLiuTree tree;
  std::vector<Observation> training;
  std::vector<Observation> sequence;
};

World makeWorld(std::uint64_t seed, std::uint32_t v = 400) {
  std::mt19937_64 rng(seed);
  World w;
  w.tree = testing::randomTree(v, rng);
  w.training = sampleObservations(w.tree, 50, rng);
  w.sequence = sampleObservations(w.tree, 30, rng);
  return w;
}

// The first 10 observations of `w` as places 0..9 of "robot", each made without a check.
std::unique_ptr<LocationFilter> tenPlaces(const ObservationModel& model, const World& w,
                                          const FilterParameters& p) {
  auto filter = std::make_unique<LocationFilter>(model, w.training, p);
  for (int k = 0; k < 10; ++k) filter->process("robot", w.sequence[k], Association::AlwaysNewPlace);
  return filter;
}

// A check of 40 correspondences: `targetInliers` inliers for the place `target`, 9 (below any
// bar) for every other; passed when they reach what the filter asks for.
PairVerification targetCheck(PlaceId place, std::uint32_t needed, PlaceId target,
                             std::uint32_t targetInliers) {
  PairVerification v;
  v.correspondences = 40;
  v.inliers = place == target ? targetInliers : 9;
  v.passed = v.inliers >= needed;
  return v;
}

double total(const FilterResult& r) {
  return std::accumulate(r.posterior.begin(), r.posterior.end(), r.newPlacePosterior);
}

TEST(Filter, PosteriorSumsToOne) {
  for (auto method : {NewPlaceMethod::Sampling, NewPlaceMethod::MeanField}) {
    for (auto mode : {Association::LoopClosure, Association::AlwaysNewPlace}) {
      World w = makeWorld(1);
      const ObservationModel model(w.tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
      FilterParameters p;
      p.newPlace = method;
      p.excludeRecent = 2;
      LocationFilter filter(model, w.training, p);
      for (std::size_t k = 0; k < w.sequence.size(); ++k) {
        // Revisit earlier observations now and then so that loops close.
        const Observation& z = k >= 15 && k % 3 == 0 ? w.sequence[k - 12] : w.sequence[k];
        const FilterResult r = filter.process(k % 2 ? "a" : "b", z, mode);
        EXPECT_NEAR(total(r), 1.0, 1e-12);
        for (double p : r.posterior) EXPECT_GE(p, 0.0);
      }
    }
  }
}

TEST(Filter, SamplingNewPlaceIsTheMeanOverTheSamplingSet) {
  World w = makeWorld(2, 120);
  const DetectorModel d{0.39, 0.01};
  const ObservationModel model(w.tree, d, PlacePrior::Marginal);
  LocationFilter filter(model, w.training, FilterParameters{});
  const Observation& z = w.sequence[0];
  double mean = 0;
  for (const auto& s : w.training)
    mean +=
        std::exp(denseLogLikelihood(w.tree, d, PlacePrior::Marginal, placeFromObservation(s), z));
  mean /= w.training.size();
  const double got = filter.newPlaceLogLikelihood(activeWords(model, z));
  EXPECT_NEAR(got, std::log(mean), 1e-9 * std::abs(std::log(mean)));

  FilterParameters mf;
  mf.newPlace = NewPlaceMethod::MeanField;
  LocationFilter meanField(model, {}, mf);
  EXPECT_NEAR(meanField.newPlaceLogLikelihood(activeWords(model, z)),
              denseLogLikelihood(w.tree, d, PlacePrior::Marginal, PlaceModel{}, z), 1e-9);
}

TEST(Filter, RevisitClosesTheLoopAndUpdatesThePlace) {
  World w = makeWorld(3);
  const ObservationModel model(w.tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  FilterParameters p;
  p.excludeRecent = 3;
  LocationFilter filter(model, w.training, p);
  // Independent samples of one model are not distinct places (any of them may look like
  // another), so the map is built by adding; the revisit below is what is tested.
  for (int k = 0; k < 10; ++k) filter.process("robot", w.sequence[k], Association::AlwaysNewPlace);
  const FilterResult again = filter.process("robot", w.sequence[2], Association::LoopClosure);
  ASSERT_TRUE(again.hasBest);
  EXPECT_EQ(again.best, 2u);
  EXPECT_GE(again.bestPosterior, 0.99);
  EXPECT_EQ(again.decision, Decision::LoopClosure);
  EXPECT_EQ(filter.places().size(), 10u);
  EXPECT_EQ(filter.places().place(2).observations, 2u);
}

TEST(Filter, AnObservationOfNoWordsNeverClosesALoop) {
  World w = makeWorld(3);
  const ObservationModel model(w.tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  FilterParameters p;
  p.excludeRecent = 1;
  LocationFilter filter(model, w.training, p);
  for (int k = 0; k < 5; ++k) filter.process("robot", w.sequence[k], Association::AlwaysNewPlace);
  filter.process("robot", Observation{}, Association::AlwaysNewPlace);  // place 5: blank
  filter.process("robot", w.sequence[6], Association::AlwaysNewPlace);
  // The blank place is the confident best match of another blank view...
  const FilterResult blank = filter.process("robot", Observation{}, Association::LoopClosure);
  ASSERT_TRUE(blank.hasBest);
  EXPECT_EQ(blank.best, 5u);
  EXPECT_GE(blank.bestPosterior, p.loopThreshold);
  // ...and still not a loop closure.
  EXPECT_EQ(blank.decision, Decision::NewPlace);
  EXPECT_EQ(filter.places().size(), 8u);
  // A real revisit still closes.
  const FilterResult again = filter.process("robot", w.sequence[2], Association::LoopClosure);
  EXPECT_EQ(again.decision, Decision::LoopClosure);
}

TEST(Filter, AVerifiedLoopClosureNeedsAPassingCheckOnATopCandidate) {
  World w = makeWorld(3);
  const ObservationModel model(w.tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  FilterParameters p;
  p.excludeRecent = 3;
  auto build = [&] { return tenPlaces(model, w, p); };
  std::vector<PlaceId> asked;
  auto verifierPassing = [&](std::optional<PlaceId> passes) {
    return CandidateVerifier{3, 20, 0, 0, [&asked, passes](PlaceId place, std::uint32_t, bool) {
                               asked.push_back(place);
                               PairVerification v;
                               v.correspondences = 40;
                               v.inliers = passes && *passes == place ? 30 : 9;
                               v.passed = passes && *passes == place;
                               return v;
                             }};
  };
  {  // The best candidate fails and so do the next two: a new place, nothing merged.
    auto filter = build();
    const auto verifier = verifierPassing(std::nullopt);
    const FilterResult r =
        filter->process("robot", w.sequence[2], Association::LoopClosure, &verifier);
    EXPECT_EQ(r.best, 2u);
    EXPECT_EQ(r.decision, Decision::NewPlace);
    EXPECT_FALSE(r.verified);
    ASSERT_EQ(r.verification.size(), 3u);
    EXPECT_EQ(r.verification[0].place, 2u);  // best posterior first
    for (std::size_t i = 1; i < r.verification.size(); ++i)
      EXPECT_LE(r.verification[i].posterior, r.verification[i - 1].posterior);
    EXPECT_EQ(filter->places().size(), 11u);
    EXPECT_EQ(filter->places().place(2).observations, 1u);
  }
  {  // The best passes: the loop closes on it, as without verification.
    auto filter = build();
    asked.clear();
    const auto verifier = verifierPassing(2u);
    const FilterResult r =
        filter->process("robot", w.sequence[2], Association::LoopClosure, &verifier);
    EXPECT_TRUE(r.verified);
    EXPECT_EQ(r.decision, Decision::LoopClosure);
    EXPECT_EQ(r.place, 2u);
    EXPECT_EQ(asked, std::vector<PlaceId>{2u});
    EXPECT_EQ(filter->places().place(2).observations, 2u);
  }
  {  // The second candidate passes: the loop closes there, not on the best.
    auto filter = build();
    const FilterResult probe = filter->process("robot", w.sequence[2], Association::LocalizeOnly);
    PlaceId second = 0;
    double secondPosterior = -1;
    for (PlaceId j = 0; j < probe.posterior.size(); ++j)
      if (j != probe.best && probe.posterior[j] > secondPosterior)
        second = j, secondPosterior = probe.posterior[j];
    asked.clear();
    const auto verifier = verifierPassing(second);
    const FilterResult r =
        filter->process("robot", w.sequence[2], Association::LoopClosure, &verifier);
    EXPECT_TRUE(r.verified);
    EXPECT_EQ(r.candidate, second);
    EXPECT_EQ(r.place, second);
    EXPECT_EQ(r.decision, Decision::LoopClosure);
    EXPECT_EQ(asked.size(), 2u);
    EXPECT_EQ(filter->places().place(second).observations, 2u);
  }
  {  // A new place (the posterior of a revisit is below the loop threshold): nothing is checked.
    auto filter = build();
    asked.clear();
    const auto verifier = verifierPassing(2u);
    const FilterResult r =
        filter->process("robot", w.sequence[15], Association::LoopClosure, &verifier);
    ASSERT_GT(r.newPlacePosterior, 0.5);
    EXPECT_TRUE(asked.empty());
    EXPECT_TRUE(r.verification.empty());
    EXPECT_EQ(r.decision, Decision::NewPlace);
  }
}

// With bestOfPassing every candidate is checked and the loop closes with the passing one least
// likely by chance (lowest ln NFA), its check moved last; without, with the first that passes.
TEST(Filter, TheBestOfThePassingCandidatesClosesTheLoop) {
  World w = makeWorld(3);
  const ObservationModel model(w.tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  FilterParameters p;
  p.excludeRecent = 3;
  std::vector<PlaceId> asked;
  auto check = [&asked](PlaceId place, std::uint32_t, bool) {
    asked.push_back(place);
    PairVerification v;
    v.correspondences = 40;
    v.inliers = 30;
    v.passed = true;
    v.logFalseAlarms = -10.0 - static_cast<double>(place % 7);  // place 6 strongest of 0..6
    return v;
  };
  for (const bool best : {false, true}) {
    SCOPED_TRACE(best);
    auto filter = tenPlaces(model, w, p);
    asked.clear();
    CandidateVerifier verifier{3, 20, 0, 0, check};
    verifier.bestOfPassing = best;
    const FilterResult r =
        filter->process("robot", w.sequence[2], Association::LoopClosure, &verifier);
    ASSERT_TRUE(r.verified);
    EXPECT_EQ(r.decision, Decision::LoopClosure);
    ASSERT_EQ(r.verification.size(), asked.size());
    if (!best) {
      EXPECT_EQ(asked, std::vector<PlaceId>{r.best});
      EXPECT_EQ(r.candidate, r.best);
      continue;
    }
    ASSERT_EQ(asked.size(), 3u);
    PlaceId strongest = asked[0];
    for (PlaceId j : asked)
      if (j % 7 > strongest % 7) strongest = j;
    EXPECT_EQ(r.candidate, strongest);
    EXPECT_EQ(r.place, strongest);
    EXPECT_EQ(r.verification.back().place, strongest);
    // The others keep the order they were tried in.
    std::vector<PlaceId> others;
    for (PlaceId j : asked)
      if (j != strongest) others.push_back(j);
    for (std::size_t i = 0; i + 1 < r.verification.size(); ++i)
      EXPECT_EQ(r.verification[i].place, others[i]);
  }
}

// With every candidate checked (bestOfPassing), the checks run on the filter's worker pool and
// the answers are what checking them one after another on the caller's thread gives: the same
// attempts in the same order, the same decision. Without bestOfPassing they stay serial, as the
// first passing check ends them.
TEST(Filter, ChecksOnTheWorkerPoolGiveWhatOneAfterAnotherGives) {
  World w = makeWorld(3);
  const ObservationModel model(w.tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  FilterParameters p;
  p.excludeRecent = 3;
  std::mutex mutex;
  std::set<std::thread::id> threads;
  std::size_t checks = 0;
  // Passes for places 2 mod 3, with an NFA that differs by place; each takes 2 ms, so that the
  // pool's other thread, woken at each update's first check, takes some of them.
  auto check = [&](PlaceId place, std::uint32_t needed, bool) {
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    {
      const std::lock_guard lock(mutex);
      threads.insert(std::this_thread::get_id());
      ++checks;
    }
    PairVerification v;
    v.correspondences = 40;
    v.inliers = place % 3 == 2 ? 20 + place : 9;
    v.passed = v.inliers >= needed;
    v.logFalseAlarms = -static_cast<double>(v.inliers);
    return v;
  };
  WorkerPool pool(2);
  for (const bool best : {true, false}) {
    SCOPED_TRACE(best);
    auto serial = tenPlaces(model, w, p);
    auto pooled = tenPlaces(model, w, p);
    pooled->setWorkerPool(&pool);
    CandidateVerifier verifier{5, 20, 0, 0, check};
    verifier.bestOfPassing = best;
    verifier.gateThreshold = 1e-9;  // check every observation
    threads.clear();
    std::size_t checked = 0;
    for (std::size_t k = 0; k < w.sequence.size(); ++k) {
      const FilterResult a =
          serial->process("robot", w.sequence[k], Association::LoopClosure, &verifier);
      const std::size_t before = checks;
      const FilterResult b =
          pooled->process("robot", w.sequence[k], Association::LoopClosure, &verifier);
      EXPECT_EQ(checks - before, b.verification.size());
      EXPECT_EQ(a.verification, b.verification) << "observation " << k;
      EXPECT_EQ(a.verified, b.verified);
      EXPECT_EQ(a.decision, b.decision);
      EXPECT_EQ(a.place, b.place);
      EXPECT_EQ(a.candidate, b.candidate);
      EXPECT_EQ(a.posterior, b.posterior);
      checked += b.verification.size();
      if (!best && b.verified) {
        EXPECT_TRUE(b.verification.back().check.passed);
      }
    }
    EXPECT_GT(checked, w.sequence.size());  // most observations tried several candidates
    // Each pass ran through both filters: with every candidate checked, the pool's thread took
    // some checks; stopping at the first that passes, the caller's thread did them all.
    EXPECT_EQ(threads.size(), best ? 2u : 1u);
  }
  // Checks that throw for even places: the error is the first such candidate's, on the pool as
  // one after another, whichever thread raised its own first (places 0 mod 4 wait before they
  // throw, so a later candidate's error often comes first in time).
  auto throwing = [](PlaceId place, std::uint32_t, bool) -> PairVerification {
    if (place % 4 == 0) std::this_thread::sleep_for(std::chrono::milliseconds(3));
    if (place % 2 == 0) throw Error("place " + std::to_string(place));
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
    return PairVerification{};
  };
  auto serial = tenPlaces(model, w, p);
  auto pooled = tenPlaces(model, w, p);
  pooled->setWorkerPool(&pool);
  CandidateVerifier verifier{5, 20, 0, 0, throwing};
  verifier.bestOfPassing = true;
  verifier.gateThreshold = 1e-9;
  std::size_t thrown = 0;
  for (std::size_t k = 10; k < w.sequence.size(); ++k) {
    auto errorOf = [&](LocationFilter& f) {
      try {
        f.process("robot", w.sequence[k], Association::LoopClosure, &verifier);
      } catch (const Error& e) {
        return std::string(e.what());
      }
      return std::string();
    };
    const std::string a = errorOf(*serial), b = errorOf(*pooled);
    EXPECT_EQ(a, b) << "observation " << k;
    thrown += !a.empty();
  }
  EXPECT_GT(thrown, 0u);
}

// With a gate threshold the candidates are checked once the posterior of a revisit reaches
// it, below the loop threshold, and a passing one closes the loop; at 0 the loop threshold
// gates, as in models written before it existed.
TEST(Filter, TheGateThresholdChecksCandidatesBelowTheLoopThreshold) {
  World w = makeWorld(3);
  const ObservationModel model(w.tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  FilterParameters p;
  p.excludeRecent = 3;
  // An unseen place's observation with more and more of place 2's words, until FAB-MAP's
  // posterior of a revisit sits between 10^-6 and 0.5 (localizing changes nothing).
  auto probe = tenPlaces(model, w, p);
  Observation z;
  double revisit = 0.0;
  for (std::size_t m = 0; m <= w.sequence[2].size() && !(revisit >= 1e-6 && revisit <= 0.5); ++m) {
    z = w.sequence[25];
    z.insert(z.end(), w.sequence[2].begin(), w.sequence[2].begin() + static_cast<long>(m));
    std::sort(z.begin(), z.end());
    z.erase(std::unique(z.begin(), z.end()), z.end());
    revisit = 1.0 - probe->process("robot", z, Association::LocalizeOnly).newPlacePosterior;
  }
  ASSERT_GE(revisit, 1e-6);
  ASSERT_LE(revisit, 0.5);
  std::vector<PlaceId> asked;
  auto check = [&asked](PlaceId place, std::uint32_t needed, bool) {
    asked.push_back(place);
    return targetCheck(place, needed, 2, 30);
  };
  for (const double gate : {0.0, revisit / 2, revisit * 2}) {
    SCOPED_TRACE(gate);
    auto filter = tenPlaces(model, w, p);
    asked.clear();
    CandidateVerifier verifier{3, 20, 0, 0, check};
    verifier.gateThreshold = gate;
    const FilterResult r = filter->process("robot", z, Association::LoopClosure, &verifier);
    EXPECT_NEAR(1.0 - r.newPlacePosterior, revisit, 1e-9);
    if (gate > 0.0 && gate <= revisit) {
      EXPECT_FALSE(asked.empty());
      ASSERT_TRUE(r.verified);
      EXPECT_EQ(r.decision, Decision::LoopClosure);
      EXPECT_EQ(r.place, 2u);
    } else {
      EXPECT_TRUE(asked.empty());
      EXPECT_FALSE(r.verified);
      EXPECT_EQ(r.decision, Decision::NewPlace);
    }
  }
}

// A candidate among the places of the robot's last nearPast observations is checked with
// checkByWords; any other with check.
TEST(Filter, CandidatesOfTheRobotsNearPastAreCheckedByWords) {
  World w = makeWorld(3);
  const ObservationModel model(w.tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  FilterParameters p;
  p.excludeRecent = 1;
  std::vector<std::pair<PlaceId, bool>> asked;  // place, by words
  auto checker = [&asked](bool byWords) {
    return [&asked, byWords](PlaceId place, std::uint32_t, bool) {
      asked.emplace_back(place, byWords);
      return PairVerification{};  // fails: every candidate is tried
    };
  };
  for (const std::uint32_t nearPast : {0u, 4u}) {
    for (const int query : {2, 7}) {
      SCOPED_TRACE(::testing::Message() << "near past " << nearPast << ", query " << query);
      auto filter = tenPlaces(model, w, p);  // places 0..9; 9 is the recent, excluded one
      asked.clear();
      CandidateVerifier verifier{3, 20, 0, 0, checker(false)};
      verifier.nearPast = nearPast;
      verifier.checkByWords = checker(true);
      const FilterResult r =
          filter->process("robot", w.sequence[query], Association::LoopClosure, &verifier);
      ASSERT_EQ(r.best, static_cast<PlaceId>(query));
      ASSERT_FALSE(asked.empty());
      for (const auto& [place, byWords] : asked)
        EXPECT_EQ(byWords, nearPast > 0 && place >= 10 - nearPast) << "place " << place;
    }
  }
  // The near past is the robot's own: its snapshot carries it, and a restored robot keeps it.
  auto filter = tenPlaces(model, w, p);
  const auto snapshot = filter->robot("robot");
  ASSERT_TRUE(snapshot);
  EXPECT_EQ(snapshot->nearPast, (std::vector<PlaceId>{0, 1, 2, 3, 4, 5, 6, 7, 8, 9}));
}

// A revisit whose posterior spreads over more look-alike places than are tried (a walk
// recorded at video rate maps one scene as several places): the candidates tried hold less
// than the loop threshold, the posterior of a revisit more. The gate is the latter, so the
// candidates are checked and the loop closes on the one that passes.
TEST(Filter, TheGateIsThePosteriorOfARevisitNotTheCandidatesShare) {
  World w = makeWorld(3);
  const ObservationModel model(w.tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  std::vector<PlaceId> asked;
  auto verifier = [&](std::optional<PlaceId> passes, bool revisitGate) {
    return CandidateVerifier{3,
                             20,
                             0,
                             0,
                             [&asked, passes](PlaceId place, std::uint32_t, bool) {
                               asked.push_back(place);
                               PairVerification v;
                               v.correspondences = 40;
                               v.inliers = passes == place ? 30 : 9;
                               v.passed = passes == place;
                               return v;
                             },
                             revisitGate};
  };
  // The exact pass, and a race (whose survivors alone carry the posterior).
  for (const LikelihoodMethod method : {LikelihoodMethod::Full, LikelihoodMethod::Bailout}) {
    SCOPED_TRACE(toString(method));
    FilterParameters p;
    p.excludeRecent = 3;
    p.method = method;
    p.bailout.alwaysRace = true;
    auto build = [&] {
      auto filter = std::make_unique<LocationFilter>(model, w.training, p);
      // Places 0, 1; places 2..7 all the same view; places 8..10 (the recent, excluded).
      for (int k : {0, 1, 2, 2, 2, 2, 2, 2, 8, 9, 10})
        filter->process("robot", w.sequence[k], Association::AlwaysNewPlace);
      return filter;
    };
    for (const std::optional<PlaceId> passes :
         {std::optional<PlaceId>(3), std::optional<PlaceId>()}) {
      for (const bool revisitGate : {true, false}) {
        auto filter = build();
        asked.clear();
        const auto check = verifier(passes, revisitGate);
        const FilterResult r =
            filter->process("robot", w.sequence[2], Association::LoopClosure, &check);
        // The premise: six places share the revisit's posterior, no three of them hold 0.99.
        std::vector<double> sorted(r.posterior);
        std::sort(sorted.begin(), sorted.end(), std::greater<>());
        ASSERT_LT(sorted[0] + sorted[1] + sorted[2], p.loopThreshold);
        ASSERT_GE(1.0 - r.newPlacePosterior, p.loopThreshold);
        for (PlaceId j = 2; j <= 7; ++j) EXPECT_GT(r.posterior[j], 0.1) << "place " << j;
        if (method == LikelihoodMethod::Bailout) {  // the race dropped hypotheses: sparse
          ASSERT_LT(r.statistics.survivors, r.statistics.hypotheses);
        }
        if (!revisitGate) {  // the candidates' share (models from before): nothing is checked
          EXPECT_TRUE(asked.empty());
          EXPECT_EQ(r.decision, Decision::NewPlace);
          EXPECT_EQ(filter->places().size(), 12u);
          continue;
        }
        // Candidates 2, 3, 4 (equal posteriors: lower id first), up to the one that passes.
        const std::vector<PlaceId> expected =
            passes ? std::vector<PlaceId>{2, 3} : std::vector<PlaceId>{2, 3, 4};
        EXPECT_EQ(asked, expected);
        if (passes) {  // a candidate passes: the loop closes on it
          EXPECT_TRUE(r.verified);
          EXPECT_EQ(r.decision, Decision::LoopClosure);
          EXPECT_EQ(r.place, 3u);
          EXPECT_EQ(filter->places().size(), 11u);
          EXPECT_EQ(filter->places().place(3).observations, 2u);
        } else {  // none of the candidates does: a new place
          EXPECT_FALSE(r.verified);
          EXPECT_EQ(r.decision, Decision::NewPlace);
          EXPECT_EQ(filter->places().size(), 12u);
        }
      }
    }
  }
}

TEST(Filter, ACandidateContinuingARecentLoopClosureNeedsFewerInliers) {
  World w = makeWorld(3);
  const ObservationModel model(w.tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  FilterParameters p;
  p.excludeRecent = 3;
  auto build = [&] { return tenPlaces(model, w, p); };
  // Querying sequence[k] (place k): place k has 15 inliers (30 for k = 2), between
  // consistentMinInliers and minInliers, so it passes only where it continues a recent loop
  // closure; every other candidate has 9.
  std::vector<std::uint32_t> needed;
  PlaceId target = 0;
  const CandidateVerifier verifier{3, 20, 12, 3,
                                   [&](PlaceId place, std::uint32_t n, bool continued) {
                                     // Only a continued candidate is asked for 12.
                                     EXPECT_EQ(continued, n == 12) << "place " << place;
                                     if (place == target) needed.push_back(n);
                                     return targetCheck(place, n, target, target == 2 ? 30 : 15);
                                   }};
  auto closes = [&](LocationFilter& f, int k, const std::string& robot = "robot") {
    target = static_cast<PlaceId>(k);
    const FilterResult r = f.process(robot, w.sequence[k], Association::LoopClosure, &verifier);
    return r.decision == Decision::LoopClosure ? std::optional<PlaceId>(r.place) : std::nullopt;
  };
  {  // Without a loop closure before, 15 inliers are not enough.
    auto filter = build();
    needed.clear();
    EXPECT_EQ(closes(*filter, 4), std::nullopt);
    ASSERT_FALSE(needed.empty());
    EXPECT_EQ(needed.front(), 20u);
  }
  {  // After closing with place 2, place 3 (next on the route) needs 12: it closes.
    auto filter = build();
    ASSERT_EQ(closes(*filter, 2), std::optional<PlaceId>(2u));
    needed.clear();
    target = 3;
    const FilterResult r =
        filter->process("robot", w.sequence[3], Association::LoopClosure, &verifier);
    EXPECT_EQ(r.decision, Decision::LoopClosure);
    EXPECT_EQ(r.place, 3u);
    ASSERT_FALSE(r.verification.empty());
    EXPECT_TRUE(r.verification.back().consistent);
    EXPECT_EQ(r.verification.back().needed, 12u);
    EXPECT_EQ(r.verification.back().check.inliers, 15u);
  }
  {  // Place 6 is 4 places from 2, beyond the 3 steps: it needs 20 and fails.
    auto filter = build();
    ASSERT_EQ(closes(*filter, 2), std::optional<PlaceId>(2u));
    needed.clear();
    EXPECT_EQ(closes(*filter, 6), std::nullopt);
    ASSERT_FALSE(needed.empty());
    EXPECT_EQ(needed.front(), 20u);
  }
  {  // A new place in between: the closure two observations back still counts; after three
     // more new places (beyond the 3 observations) it no longer does.
    auto filter = build();
    ASSERT_EQ(closes(*filter, 2), std::optional<PlaceId>(2u));
    filter->process("robot", w.sequence[20], Association::AlwaysNewPlace);
    EXPECT_EQ(closes(*filter, 4), std::optional<PlaceId>(4u));
    for (int k : {21, 22, 23}) filter->process("robot", w.sequence[k], Association::AlwaysNewPlace);
    needed.clear();
    EXPECT_EQ(closes(*filter, 5), std::nullopt);
    ASSERT_FALSE(needed.empty());
    EXPECT_EQ(needed.front(), 20u);
  }
  {  // Revisiting its own route: the places it closed with are told from the ones it made,
     // even where they are among its newest (the window of exclude-recent holds both).
    FilterParameters q = p;
    q.excludeRecent = 10;
    LocationFilter own(model, w.training, q);
    for (int k = 0; k < 15; ++k) own.process("robot", w.sequence[k], Association::AlwaysNewPlace);
    target = 6;  // place 6 has 15 inliers: it needs the allowance
    const CandidateVerifier strong{3, 20, 12, 3, [&](PlaceId place, std::uint32_t n, bool) {
                                     return targetCheck(place, n, target, target == 6 ? 15 : 30);
                                   }};
    for (int k : {4, 5}) {
      target = static_cast<PlaceId>(k);
      ASSERT_EQ(own.process("robot", w.sequence[k], Association::LoopClosure, &strong).place,
                static_cast<PlaceId>(k));
    }
    target = 6;
    const FilterResult r = own.process("robot", w.sequence[6], Association::LoopClosure, &strong);
    EXPECT_EQ(r.decision, Decision::LoopClosure);
    EXPECT_EQ(r.place, 6u);
    ASSERT_FALSE(r.verification.empty());
    EXPECT_EQ(r.verification.back().needed, 12u);
  }
  {  // Another robot's loop closure says nothing about where this one is.
    auto filter = build();
    ASSERT_EQ(closes(*filter, 2, "other"), std::optional<PlaceId>(2u));
    needed.clear();
    EXPECT_EQ(closes(*filter, 3), std::nullopt);
    ASSERT_FALSE(needed.empty());
    EXPECT_EQ(needed.front(), 20u);
  }
  {  // A continued check with its own chance bar above 12 (many correspondences): the attempt
     // says it needed that bar, and 15 inliers no longer close the loop.
    auto filter = build();
    ASSERT_EQ(closes(*filter, 2), std::optional<PlaceId>(2u));
    const CandidateVerifier barred{3, 20, 12, 3,
                                   [&](PlaceId place, std::uint32_t n, bool continued) {
                                     PairVerification v = targetCheck(place, n, 3, 15);
                                     v.correspondences = 82;
                                     v.chanceInliers = 24;
                                     v.needed = continued ? std::max(n, 22u) : 24;
                                     v.passed = v.inliers >= v.needed;
                                     return v;
                                   }};
    const FilterResult r =
        filter->process("robot", w.sequence[3], Association::LoopClosure, &barred);
    EXPECT_EQ(r.decision, Decision::NewPlace);
    ASSERT_FALSE(r.verification.empty());
    bool sawContinued = false;
    for (const VerificationAttempt& a : r.verification) {
      EXPECT_EQ(a.needed, a.consistent ? 22u : 24u) << "place " << a.place;
      sawContinued |= a.consistent && a.place == 3;
    }
    EXPECT_TRUE(sawContinued);
  }
  {  // consistentMinInliers = 0: no allowance.
    auto filter = build();
    CandidateVerifier strict = verifier;
    strict.consistentMinInliers = 0;
    target = 2;
    ASSERT_EQ(filter->process("robot", w.sequence[2], Association::LoopClosure, &strict).place, 2u);
    target = 3;
    const FilterResult r =
        filter->process("robot", w.sequence[3], Association::LoopClosure, &strict);
    EXPECT_EQ(r.decision, Decision::NewPlace);
    ASSERT_FALSE(r.verification.empty());
    EXPECT_EQ(r.verification.front().needed, 20u);
  }
}

TEST(Filter, RecentPlacesAreExcludedAndOtherRobotsCanCloseLoops) {
  World w = makeWorld(4);
  const ObservationModel model(w.tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  FilterParameters p;
  p.excludeRecent = 5;
  LocationFilter filter(model, w.training, p);
  for (int k = 0; k < 4; ++k) filter.process("a", w.sequence[k], Association::AlwaysNewPlace);
  // Robot a sees its own last place again: excluded, so a new place.
  const FilterResult own = filter.process("a", w.sequence[3], Association::LoopClosure);
  EXPECT_EQ(own.decision, Decision::NewPlace);
  EXPECT_EQ(own.posterior[3], 0.0);
  // Robot b, which has no recent places, closes the loop on a's place.
  const FilterResult other = filter.process("b", w.sequence[1], Association::LoopClosure);
  EXPECT_EQ(other.decision, Decision::LoopClosure);
  EXPECT_EQ(other.place, 1u);
  EXPECT_EQ(filter.creatorOf(other.place), "a");
}

// The best place is the eligible place of the highest posterior, the first of equals: copies of
// one observation tie (the first eligible copy at an id that is not a multiple of four, the
// others after it at every other position of four, the last of them after the last multiple of
// four), and the robot's own recent copies, made before them, are not eligible.
TEST(Filter, TheBestIsTheFirstEligiblePlaceOfTheHighestPosterior) {
  World w = makeWorld(12);
  const ObservationModel model(w.tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  for (LikelihoodMethod method :
       {LikelihoodMethod::Full, LikelihoodMethod::Bailout, LikelihoodMethod::Dense}) {
    SCOPED_TRACE(toString(method));
    FilterParameters p;
    p.excludeRecent = 3;
    p.method = method;
    LocationFilter filter(model, w.training, p);
    for (int k = 0; k < 6; ++k) filter.addPlace("map", w.sequence[k]);  // places 0..5
    const Observation& seen = w.sequence[20];
    for (int c = 0; c < 3; ++c) filter.process("a", seen, Association::AlwaysNewPlace);  // 6..8
    // By a robot of their own: no place of a's belief has them as its temporal neighbours, so
    // they share one prior.
    for (int c = 0; c < 6; ++c) filter.addPlace("copies", seen);  // 9..14
    const FilterResult r = filter.process("a", seen, Association::LocalizeOnly);
    ASSERT_EQ(r.posterior.size(), 15u);
    for (PlaceId j = 6; j <= 8; ++j) EXPECT_EQ(r.posterior[j], 0.0) << j;
    for (PlaceId j = 10; j <= 14; ++j) EXPECT_EQ(r.posterior[j], r.posterior[9]) << j;
    for (PlaceId j = 0; j <= 5; ++j) EXPECT_LT(r.posterior[j], r.posterior[9]) << j;
    ASSERT_TRUE(r.hasBest);
    EXPECT_EQ(r.best, 9u);
    EXPECT_EQ(r.bestPosterior, r.posterior[9]);
  }
}

TEST(Filter, LocalizeOnlyChangesNothing) {
  World w = makeWorld(5);
  const ObservationModel model(w.tree, DetectorModel{}, PlacePrior::Marginal);
  LocationFilter filter(model, w.training, FilterParameters{});
  for (int k = 0; k < 5; ++k) filter.process("a", w.sequence[k], Association::AlwaysNewPlace);
  const FilterResult first = filter.process("b", w.sequence[6], Association::LocalizeOnly);
  const FilterResult second = filter.process("b", w.sequence[6], Association::LocalizeOnly);
  EXPECT_EQ(first.decision, Decision::None);
  EXPECT_EQ(filter.places().size(), 5u);
  EXPECT_EQ(first.posterior, second.posterior);
}

TEST(Filter, ALocalizationTrackCarriesTheBeliefAndTheVerifiedMatches) {
  World w = makeWorld(3);
  const ObservationModel model(w.tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  LocationFilter filter(model, w.training, FilterParameters{});
  for (int k = 0; k < 10; ++k) filter.process("a", w.sequence[k], Association::AlwaysNewPlace);
  // Without a track, a query is scored on its own: the same twice.
  const FilterResult alone = filter.process("b", w.sequence[4], Association::LocalizeOnly);
  // With one, the posterior after place 3 is the prior: place 4 (next on the route) gains.
  LocalizationTrack track;
  filter.process("b", w.sequence[3], Association::LocalizeOnly, nullptr, &track);
  const FilterResult tracked =
      filter.process("b", w.sequence[4], Association::LocalizeOnly, nullptr, &track);
  EXPECT_EQ(filter.places().size(), 10u);
  EXPECT_EQ(tracked.decision, Decision::None);
  ASSERT_EQ(alone.best, 4u);
  ASSERT_EQ(tracked.best, 4u);
  EXPECT_GT(tracked.bestLogOdds, alone.bestLogOdds);  // the posteriors both round to 1
  EXPECT_EQ(filter.process("b", w.sequence[4], Association::LocalizeOnly).posterior,
            alone.posterior);
  track.reset();
  EXPECT_EQ(
      filter.process("b", w.sequence[4], Association::LocalizeOnly, nullptr, &track).posterior,
      alone.posterior);

  // Verified matches: place k has 15 inliers (place 2: 30), enough only next to a recent one.
  PlaceId target = 0;
  const CandidateVerifier verifier{3, 20, 12, 3, [&](PlaceId place, std::uint32_t n, bool) {
                                     return targetCheck(place, n, target, target == 2 ? 30 : 15);
                                   }};
  auto localize = [&](int k, LocalizationTrack* t) {
    target = static_cast<PlaceId>(k);
    return filter.process("b", w.sequence[k], Association::LocalizeOnly, &verifier, t);
  };
  EXPECT_FALSE(localize(3, nullptr).verified);
  track.reset();
  ASSERT_TRUE(localize(2, &track).verified);
  const FilterResult next = localize(3, &track);
  EXPECT_TRUE(next.verified);
  EXPECT_EQ(next.candidate, 3u);
  EXPECT_TRUE(next.verification.back().consistent);
  // Staying where it was verified: the same place continues the match.
  const FilterResult stay = localize(3, &track);
  EXPECT_TRUE(stay.verified);
  EXPECT_EQ(stay.candidate, 3u);
  EXPECT_EQ(stay.verification.back().needed, 12u);
  EXPECT_EQ(filter.places().size(), 10u);
  EXPECT_FALSE(filter.robot("b").has_value());  // nothing of it kept in the filter
}

// The prior of ALGORITHM.md section 5 written out: each belief entry keeps (1 - b) of its mass
// and gives b / 2 to each temporal neighbour along its creator's route; the motion part (weight
// w) is renormalised over the eligible places, the rest is uniform over them. Checked on the
// log posterior of a query from a belief set by hand, for one robot's route (the belief's
// previous and next places then come in place order) and for two robots' (they do not).
TEST(Filter, ThePriorFollowsTheMotionModelForOneRouteAndForInterleavedOnes) {
  World w = makeWorld(7);
  const ObservationModel model(w.tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  for (const bool interleaved : {false, true}) {
    SCOPED_TRACE(interleaved ? "places 6-9 made by another robot" : "one robot");
    FilterParameters p;
    p.excludeRecent = 2;
    LocationFilter filter(model, w.training, p);
    std::vector<std::string> creator;
    for (int k = 0; k < 12; ++k) {
      creator.push_back(interleaved && k >= 6 && k < 10 ? "b" : "a");
      filter.process(creator.back(), w.sequence[k], Association::AlwaysNewPlace);
    }
    const std::size_t k = filter.places().size();
    // Each place's neighbours on its creator's route (itself at either end).
    std::vector<PlaceId> previous(k), next(k);
    for (PlaceId j = 0; j < k; ++j) {
      previous[j] = next[j] = j;
      for (PlaceId i = j; i-- > 0;)
        if (creator[i] == creator[j]) {
          previous[j] = i;
          break;
        }
      for (PlaceId i = j + 1; i < k; ++i)
        if (creator[i] == creator[j]) {
          next[j] = i;
          break;
        }
    }
    RobotSnapshot state;
    state.belief = {{3, 0.2}, {5, 0.25}, {6, 0.15}, {10, 0.3}};
    state.recent = {11};
    state.hasCreated = true;
    state.lastCreated = 11;
    filter.restoreRobot("a", state);
    // With robot b's places 6-9 in the middle, the previous places of the belief (2, 4, 6, 5)
    // and its next ones (4, 10, 7, 11) are out of order: the sort, not the merges.
    std::vector<PlaceId> previousRun, nextRun;
    for (const auto& [j, mass] : state.belief) {
      previousRun.push_back(previous[j]);
      nextRun.push_back(next[j]);
    }
    EXPECT_EQ(std::is_sorted(previousRun.begin(), previousRun.end()) &&
                  std::is_sorted(nextRun.begin(), nextRun.end()),
              !interleaved);

    std::vector<std::uint8_t> eligible(k, 1);
    for (PlaceId j : state.recent) eligible[j] = 0;
    std::vector<double> moved(k, 0.0);
    const double b = p.neighbourBias;
    for (const auto& [j, mass] : state.belief) {
      moved[j] += (1 - b) * mass;
      moved[previous[j]] += b / 2 * mass;
      moved[next[j]] += b / 2 * mass;
    }
    double movedSum = 0;
    std::size_t eligibleCount = 0;
    for (PlaceId j = 0; j < k; ++j) {
      if (!eligible[j]) continue;
      movedSum += moved[j];
      ++eligibleCount;
    }
    const FilterResult r = filter.process("a", w.sequence[12], Association::LocalizeOnly);
    // ln of each hypothesis' joint, with the motion model (weight m) and without it (m = 0).
    auto logJoint = [&](double m) {
      std::vector<double> out(k + 1, -std::numeric_limits<double>::infinity());
      for (PlaceId j = 0; j < k; ++j) {
        if (!eligible[j]) continue;
        const double prior = ((1 - m) / static_cast<double>(eligibleCount) + m * moved[j]) /
                             ((1 - m) + m * movedSum) * (1 - p.pNew);
        out[j] = std::log(prior) + r.logLikelihood[j];
      }
      out[k] = std::log(p.pNew) + r.newPlaceLogLikelihood;
      double top = *std::max_element(out.begin(), out.end()), sum = 0;
      for (double v : out) sum += std::exp(v - top);
      for (double& v : out) v -= top + std::log(sum);  // ln posterior
      return out;
    };
    const std::vector<double> expected = logJoint(p.motionWeight), uniform = logJoint(0.0);
    std::size_t compared = 0, moves = 0;
    for (PlaceId j = 0; j < k; ++j) {
      if (!eligible[j]) {
        EXPECT_EQ(r.posterior[j], 0.0) << "place " << j;
        continue;
      }
      if (expected[j] < -700) continue;  // the posterior underflows
      EXPECT_NEAR(std::log(r.posterior[j]), expected[j], 1e-9) << "place " << j;
      ++compared;
      moves += std::abs(expected[j] - uniform[j]) > 0.1;  // the motion model matters here
    }
    EXPECT_NEAR(std::log(r.newPlacePosterior), expected[k], 1e-9);
    EXPECT_GE(compared, 8u);
    EXPECT_GE(moves, 4u);
  }
}

TEST(Filter, RejectsBadParametersAndObservations) {
  World w = makeWorld(6, 50);
  const ObservationModel model(w.tree, DetectorModel{}, PlacePrior::Marginal);
  FilterParameters p;
  p.pNew = 1.0;
  EXPECT_THROW(LocationFilter(model, w.training, p), Error);
  p = FilterParameters{};
  p.loopThreshold = std::nan("");
  EXPECT_THROW(LocationFilter(model, w.training, p), Error);
  EXPECT_THROW(LocationFilter(model, {}, FilterParameters{}), Error);  // sampling needs samples
  LocationFilter filter(model, w.training, FilterParameters{});
  EXPECT_THROW(filter.process("a", {3, 50}, Association::LoopClosure), Error);
  EXPECT_THROW(filter.process("a", {4, 3}, Association::LoopClosure), Error);
  EXPECT_EQ(filter.places().size(), 0u);
}

}  // namespace
}  // namespace fabmap

namespace fabmap {
namespace {

TEST(Filter, SamplingSetSubsetIsSeeded) {
  World w = makeWorld(8, 200);
  const ObservationModel model(w.tree, DetectorModel{0.39, 0.01}, PlacePrior::Marginal);
  FilterParameters p;
  p.samples = 10;
  auto newPlace = [&](std::uint64_t seed) {
    p.samplesSeed = seed;
    LocationFilter f(model, w.training, p);
    return f.newPlaceLogLikelihood(activeWords(model, w.sequence[0]));
  };
  EXPECT_EQ(newPlace(3), newPlace(3));
  EXPECT_NE(newPlace(3), newPlace(4));
  // The mean over the drawn subset, checked against the dense reference.
  p.samplesSeed = 3;
  std::vector<std::size_t> chosen(w.training.size());
  std::iota(chosen.begin(), chosen.end(), 0);
  std::mt19937_64 rng(3);
  std::shuffle(chosen.begin(), chosen.end(), rng);
  chosen.resize(10);
  double mean = 0;
  for (std::size_t i : chosen)
    mean += std::exp(denseLogLikelihood(w.tree, model.detector(), PlacePrior::Marginal,
                                        placeFromObservation(w.training[i]), w.sequence[0]));
  EXPECT_NEAR(newPlace(3), std::log(mean / 10), 1e-9 * std::abs(std::log(mean / 10)));
}

}  // namespace
}  // namespace fabmap

// The log-odds that rank queries in the PR curves: equal to ln p / (1 - p) wherever the
// posterior does not round, and still finite and ordered where it rounds to 1.
TEST(Filter, BestLogOddsMatchesThePosteriorAndKeepsRankingWhereItRoundsToOne) {
  const auto world = fabmap::testing::storeWorld(7, fabmap::LikelihoodMethod::Full);
  const fabmap::ObservationModel model(world.model.tree, world.model.parameters.detector,
                                       world.model.parameters.placePrior);
  fabmap::LocationFilter filter(model, world.model.samplingSet, world.model.parameters.filter);
  std::size_t compared = 0, saturated = 0;
  for (const auto& z : world.stream) {
    const auto r = filter.process("robot", z, fabmap::Association::LoopClosure);
    if (!r.hasBest) continue;
    const double p = r.bestPosterior;
    if (p > 1e-9 && p < 1 - 1e-9) {
      EXPECT_NEAR(r.bestLogOdds, std::log(p / (1 - p)),
                  1e-6 * std::max(1.0, std::abs(r.bestLogOdds)));
      ++compared;
    }
    if (p == 1.0) {
      EXPECT_TRUE(std::isfinite(r.bestLogOdds));
      EXPECT_GT(r.bestLogOdds, 30.0);  // 1 - p below double resolution
      ++saturated;
    }
  }
  EXPECT_GT(compared, 20u);
  EXPECT_GE(saturated, 3u);
}

namespace fabmap {
namespace {

// A synthetic world of V = 2,000 words and 600 training observations (the tree's and the
// sampling set's), and the model learned from it: the worlds of the filter tests below.
fabmap::World syntheticWorld(std::uint32_t places, double words, std::uint32_t queries,
                             std::uint64_t seed) {
  WorldOptions o;
  o.vocabularySize = 2000;
  o.wordsPerObservation = words;
  o.training = 600;
  o.places = places;
  o.queries = queries;
  o.seed = seed;
  return fabmap::makeWorld(o);
}
ObservationModel modelOf(const fabmap::World& world) {
  return ObservationModel(learnChowLiuTree(world.training, 2000), DetectorModel{0.39, 0.0},
                          PlacePrior::Marginal);
}

// After a race that leaves few survivors the update reads only them (the posterior, its
// normalisation, the best, the log-odds, the candidates checked, the belief kept): the same
// terms in the same order as a pass over every place, so the same results to the bit, query
// after query (beliefs, recent places and loop closures carry over).
TEST(Filter, AnUpdateOverTheRaceSurvivorsEqualsOneOverEveryPlace) {
  const fabmap::World world = syntheticWorld(1500, 120, 60, 5);
  const ObservationModel model = modelOf(world);
  FilterParameters p;
  p.method = LikelihoodMethod::Bailout;
  p.samples = 200;
  p.bailout.alwaysRace = true;
  FilterParameters everyPlace = p;
  everyPlace.bailout.survivorListShare = 0.0;
  LocationFilter listed(model, world.training, p), dense(model, world.training, everyPlace);
  for (const auto& z : world.map) {
    listed.addPlace("map", z);
    dense.addPlace("map", z);
  }
  // Every third candidate passes: the candidates tried, and in which order, matter.
  const CandidateVerifier verifier{3, 20, 12, 3, [](PlaceId place, std::uint32_t needed, bool) {
                                     PairVerification v;
                                     v.correspondences = 40;
                                     v.inliers = place % 3 == 0 ? 30 : 9;
                                     v.passed = v.inliers >= needed;
                                     return v;
                                   }};
  LocalizationTrack listedTrack, denseTrack;
  std::size_t few = 0, closed = 0;
  for (std::size_t q = 0; q < world.queries.size(); ++q) {
    const Observation& z = world.queries[q];
    // Every fourth query is another robot localizing on its track, the others map.
    auto step = [&](LocationFilter& filter, LocalizationTrack& track) {
      return q % 4 == 3 ? filter.process("b", z, Association::LocalizeOnly, &verifier, &track)
                        : filter.process("robot", z, Association::LoopClosure, &verifier);
    };
    const FilterResult a = step(listed, listedTrack), b = step(dense, denseTrack);
    SCOPED_TRACE(q);
    ASSERT_TRUE(a.statistics.raced);
    // The map's survivors are the finite likelihoods: at most a quarter, the listed path.
    few +=
        4 * static_cast<std::size_t>(std::count_if(a.logLikelihood.begin(), a.logLikelihood.end(),
                                                   [](double x) { return std::isfinite(x); })) <=
        a.logLikelihood.size();
    closed += a.decision == Decision::LoopClosure;
    EXPECT_EQ(a.posterior, b.posterior);
    EXPECT_EQ(a.logLikelihood, b.logLikelihood);
    EXPECT_EQ(a.newPlacePosterior, b.newPlacePosterior);
    EXPECT_EQ(a.hasBest, b.hasBest);
    EXPECT_EQ(a.best, b.best);
    EXPECT_EQ(a.bestPosterior, b.bestPosterior);
    EXPECT_EQ(a.bestLogOdds, b.bestLogOdds);
    EXPECT_EQ(a.verification, b.verification);
    EXPECT_EQ(a.verified, b.verified);
    EXPECT_EQ(a.candidate, b.candidate);
    EXPECT_EQ(a.decision, b.decision);
    EXPECT_EQ(a.place, b.place);
  }
  EXPECT_GE(few, 20u);    // the survivors' path ran (revisits)
  EXPECT_GE(closed, 5u);  // and loop closures carried the belief on
  EXPECT_EQ(listed.robot("robot")->belief, dense.robot("robot")->belief);
}

}  // namespace
}  // namespace fabmap

namespace fabmap {
namespace {

// ln(sum of e^v) in long double, for the checks below.
long double logSumExpLong(const std::vector<long double>& values) {
  long double top = -std::numeric_limits<long double>::infinity();
  for (long double v : values) top = std::max(top, v);
  long double sum = 0;
  for (long double v : values) sum += std::exp(v - top);
  return top + std::log(sum);
}

// The posterior and the best place's log-odds against a long-double evaluation of their
// definitions from the update's own likelihoods (a uniform prior: a robot's first query), on
// revisits, whose best place leads by tens of nats (the rivals' sum then comes from the
// normalisation's terms, scaled), and on unseen places (where the new place leads).
TEST(Filter, ThePosteriorAndTheLogOddsAreTheirDefinitions) {
  std::size_t confident = 0, unseen = 0;
  for (double words : {40.0, 99.0}) {
    const fabmap::World world = syntheticWorld(3000, words, 40, 9);
    const ObservationModel model = modelOf(world);
    FilterParameters p;
    p.samples = 200;
    LocationFilter filter(model, world.training, p);
    for (const auto& z : world.map) filter.addPlace("map", z);
    const std::size_t k = world.map.size();
    for (std::size_t q = 0; q < world.queries.size(); ++q) {
      SCOPED_TRACE(q);
      const FilterResult r =
          filter.process("robot " + std::to_string(q), world.queries[q], Association::LocalizeOnly);
      ASSERT_TRUE(r.hasBest);
      const long double logPrior = std::log((1.0L - p.pNew) / static_cast<long double>(k));
      std::vector<long double> all, rivals;
      for (PlaceId j = 0; j < k; ++j) {
        all.push_back(r.logLikelihood[j] + logPrior);
        if (j != r.best) rivals.push_back(all.back());
      }
      const long double logNew =
          r.newPlaceLogLikelihood + std::log(static_cast<long double>(p.pNew));
      all.push_back(logNew);
      rivals.push_back(logNew);
      const long double norm = logSumExpLong(all);
      for (PlaceId j = 0; j < k; ++j) {
        const long double expected = std::exp(all[j] - norm);
        if (expected < 1e-290L) continue;  // subnormal results keep fewer bits
        // v = ln p(Z | L) + ln prior rounds to an ulp of its size, e^(v - top) moves as much.
        const long double ulps = 4e-16L * (1 + std::abs(all[j]));
        EXPECT_NEAR(r.posterior[j], static_cast<double>(expected), ulps * expected) << j;
      }
      const long double newPosterior = std::exp(logNew - norm);
      EXPECT_NEAR(r.newPlacePosterior, static_cast<double>(newPosterior),
                  4e-16L * (1 + std::abs(logNew)) * newPosterior + 1e-300L);
      // The best: the first place of the highest posterior (every place is eligible here).
      const auto top = std::max_element(r.posterior.begin(), r.posterior.end());
      EXPECT_EQ(r.best, static_cast<PlaceId>(top - r.posterior.begin()));
      EXPECT_EQ(r.bestPosterior, *top);
      const long double logOdds = all[r.best] - logSumExpLong(rivals);
      EXPECT_NEAR(r.bestLogOdds, static_cast<double>(logOdds), 1e-12 * std::abs(logOdds) + 1e-12);
      confident += logOdds > 20;
      unseen += newPosterior > 0.5L;
    }
  }
  EXPECT_GE(confident, 20u);  // revisits: their best place leads by tens of nats
  EXPECT_GE(unseen, 5u);      // unseen places where the new place leads
}

}  // namespace
}  // namespace fabmap
