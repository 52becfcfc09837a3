// Exact checks of the observation likelihood: normalisation over all 2^V observations,
// the sparse calculation against the dense reference, and commuting place updates.

#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <set>
#include <vector>

#include "fabmap/dense_likelihood.hpp"
#include "fabmap/exponentials.hpp"
#include "fabmap/place_index.hpp"
#include "test_support.hpp"

namespace fabmap {
namespace {

using testing::randomDetector;
using testing::randomObservation;
using testing::randomPlace;
using testing::randomTree;

Observation fromMask(std::uint32_t mask, std::uint32_t v) {
  Observation z;
  for (WordId q = 0; q < v; ++q)
    if (mask & (1u << q)) z.push_back(q);
  return z;
}

TEST(Likelihood, SumsToOneOverAllObservations) {
  std::mt19937_64 rng(7);
  int cases = 0;
  for (std::uint32_t v = 1; v <= 10; ++v) {
    for (int trial = 0; trial < 6; ++trial) {
      const bool zeroFp = trial % 2 == 0;
      const PlacePrior prior = trial % 3 == 0 ? PlacePrior::Corrected : PlacePrior::Marginal;
      const ChowLiuTree tree = randomTree(v, rng);
      const DetectorModel detector = randomDetector(rng, zeroFp);
      const ObservationModel model(tree, detector, prior);
      PlaceIndex index(model);
      std::vector<PlaceModel> places;
      for (std::uint32_t m = 0; m <= 4; ++m) places.push_back(randomPlace(v, m, rng));
      for (const auto& p : places) index.add(p);

      std::vector<double> denseSum(places.size(), 0.0), sparseSum(places.size(), 0.0);
      std::vector<double> ll;
      for (std::uint32_t mask = 0; mask < (1u << v); ++mask) {
        const Observation z = fromMask(mask, v);
        index.logLikelihoods(z, ll);
        for (std::size_t i = 0; i < places.size(); ++i) {
          denseSum[i] += std::exp(denseLogLikelihood(tree, detector, prior, places[i], z));
          sparseSum[i] += std::exp(ll[i]);
        }
      }
      for (std::size_t i = 0; i < places.size(); ++i) {
        EXPECT_NEAR(denseSum[i], 1.0, 1e-12) << "V=" << v << " trial " << trial << " place " << i;
        EXPECT_NEAR(sparseSum[i], 1.0, 1e-12) << "V=" << v << " trial " << trial << " place " << i;
      }
      ++cases;
    }
  }
  EXPECT_EQ(cases, 60);
}

// Relative agreement of the sparse calculation with the dense reference.
void expectAgreement(const ChowLiuTree& tree, const DetectorModel& detector, PlacePrior prior,
                     const PlaceIndex& index, const std::vector<Observation>& queries) {
  std::vector<double> ll;
  for (const auto& z : queries) {
    index.logLikelihoods(z, ll);
    ASSERT_EQ(ll.size(), index.size());
    for (PlaceId i = 0; i < index.size(); ++i) {
      const double dense = denseLogLikelihood(tree, detector, prior, index.place(i), z);
      ASSERT_TRUE(std::isfinite(dense));
      EXPECT_LE(std::abs(ll[i] - dense), 1e-9 * std::abs(dense))
          << "place " << i << " (m=" << index.place(i).observations << "): sparse " << ll[i]
          << " dense " << dense;
    }
  }
}

TEST(Likelihood, SparseAgreesWithDense) {
  std::mt19937_64 rng(11);
  for (int trial = 0; trial < 8; ++trial) {
    const std::uint32_t v = 200 + 100 * trial;
    const ChowLiuTree tree = randomTree(v, rng);
    const DetectorModel detector = randomDetector(rng, trial % 2 == 0);
    const PlacePrior prior = trial % 4 < 2 ? PlacePrior::Marginal : PlacePrior::Corrected;
    const ObservationModel model(tree, detector, prior);
    PlaceIndex index(model);
    // Places seen once (sampled from the model, as real places are), and several times.
    auto sampled = sampleObservations(tree, 60, rng);
    for (int i = 0; i < 40; ++i) index.add(placeFromObservation(sampled[i]));
    for (std::uint32_t m = 0; m < 6; ++m) index.add(randomPlace(v, m, rng));
    // Loop closures on existing places change their m and counts in place.
    for (int i = 0; i < 10; ++i) index.addObservation(i, sampled[40 + i]);
    std::vector<Observation> queries(sampled.begin() + 50, sampled.end());
    queries.push_back({});                              // nothing seen
    queries.push_back(randomObservation(v, 0.5, rng));  // dense, unlike the model
    queries.push_back(sampled[3]);                      // identical to a place
    expectAgreement(tree, detector, prior, index, queries);
  }
}

TEST(Likelihood, ActiveWordsAreExactlyTheWordsDifferingFromAllAbsent) {
  std::mt19937_64 rng(3);
  const ChowLiuTree tree = randomTree(500, rng);
  const ObservationModel model(tree, DetectorModel{}, PlacePrior::Marginal);
  for (int trial = 0; trial < 20; ++trial) {
    const Observation z = randomObservation(500, 0.05 * (trial % 5), rng);
    std::set<WordId> expected;
    for (WordId q = 0; q < 500; ++q) {
      const bool zq = std::binary_search(z.begin(), z.end(), q);
      const bool zp = q != tree.root && std::binary_search(z.begin(), z.end(), tree.parent[q]);
      if (zq || zp) expected.insert(q);
    }
    std::set<WordId> got;
    for (const auto& a : activeWords(model, z)) {
      EXPECT_TRUE(got.insert(a.word).second) << "word " << a.word << " listed twice";
      EXPECT_EQ(a.present, std::binary_search(z.begin(), z.end(), a.word));
      EXPECT_EQ(a.parentPresent,
                a.word != tree.root && std::binary_search(z.begin(), z.end(), tree.parent[a.word]));
    }
    EXPECT_EQ(got, expected);
  }
}

TEST(PlaceModel, UpdatesCommute) {
  std::mt19937_64 rng(5);
  const std::uint32_t v = 300;
  const ChowLiuTree tree = randomTree(v, rng);
  const DetectorModel detector{0.39, 0.01};
  std::vector<Observation> observations;
  for (int i = 0; i < 6; ++i) observations.push_back(randomObservation(v, 0.1, rng));
  PlaceModel inOrder;
  for (const auto& z : observations) inOrder.add(z);
  const Observation query = randomObservation(v, 0.1, rng);
  const double reference = denseLogLikelihood(tree, detector, PlacePrior::Marginal, inOrder, query);
  for (int shuffle = 0; shuffle < 10; ++shuffle) {
    std::shuffle(observations.begin(), observations.end(), rng);
    PlaceModel permuted;
    for (const auto& z : observations) permuted.add(z);
    EXPECT_EQ(permuted, inOrder);
    EXPECT_EQ(denseLogLikelihood(tree, detector, PlacePrior::Marginal, permuted, query), reference);
  }
  EXPECT_EQ(inOrder.observations, 6u);
  for (const auto& c : inOrder.counts) {
    const auto n = std::count_if(
        observations.begin(), observations.end(),
        [&](const Observation& z) { return std::binary_search(z.begin(), z.end(), c.word); });
    EXPECT_EQ(c.count, static_cast<std::uint32_t>(n));
  }
}

TEST(ObservationModel, ClosedFormExistenceMatchesSequentialUpdates) {
  std::mt19937_64 rng(9);
  const ChowLiuTree tree = randomTree(50, rng);
  for (double fp : {0.0, 0.02}) {
    const DetectorModel d{0.39, fp};
    const ObservationModel model(tree, d, PlacePrior::Marginal);
    for (WordId q = 0; q < 50; q += 7) {
      for (std::uint32_t m = 0; m <= 8; ++m) {
        for (std::uint32_t n = 0; n <= m; ++n) {
          double e = model.existencePrior(q);
          for (std::uint32_t k = 0; k < m; ++k) {
            const bool present = k < n;
            const double a = present ? d.truePositive : 1 - d.truePositive;
            const double b = present ? d.falsePositive : 1 - d.falsePositive;
            e = a * e / (a * e + b * (1 - e));
          }
          EXPECT_NEAR(model.existence(q, m, n), e, 1e-12) << "q=" << q << " m=" << m << " n=" << n;
        }
      }
    }
  }
}

TEST(ObservationModel, RejectsBadDetector) {
  std::mt19937_64 rng(1);
  const ChowLiuTree tree = randomTree(5, rng);
  EXPECT_THROW(ObservationModel(tree, DetectorModel{0.3, 0.4}, PlacePrior::Marginal), Error);
  EXPECT_THROW(ObservationModel(tree, DetectorModel{1.0, 0.0}, PlacePrior::Marginal), Error);
  EXPECT_THROW(ObservationModel(tree, DetectorModel{0.5, -0.1}, PlacePrior::Marginal), Error);
}

}  // namespace
}  // namespace fabmap

namespace fabmap {
namespace {

TEST(PlaceIndex, RejectsMalformedPlacesAndObservations) {
  std::mt19937_64 rng(2);
  const ObservationModel model(testing::randomTree(20, rng), DetectorModel{}, PlacePrior::Marginal);
  PlaceIndex index(model);
  PlaceModel unsorted{2, {{5, 1}, {3, 1}}};
  PlaceModel tooMany{1, {{3, 2}}};
  PlaceModel outOfRange{1, {{20, 1}}};
  EXPECT_THROW(index.add(unsorted), Error);
  EXPECT_THROW(index.add(tooMany), Error);
  EXPECT_THROW(index.add(outOfRange), Error);
  EXPECT_EQ(index.size(), 0u);
  const PlaceId id = index.add(placeFromObservation({1, 2}));
  EXPECT_THROW(index.addObservation(id, {3, 25}), Error);
  EXPECT_EQ(index.place(id).observations, 1u);  // unchanged by the rejected update
  std::vector<double> out;
  EXPECT_THROW(index.logLikelihoods(Observation{3, 20}, out), Error);  // word 20 of V = 20
}

}  // namespace
}  // namespace fabmap

namespace fabmap {
namespace {

TEST(WorkerPool, RunsEveryChunkOnceAndRethrowsTheFirstError) {
  for (unsigned threads : {1u, 2u, 4u}) {
    WorkerPool pool(threads);
    EXPECT_EQ(pool.threads(), threads);
    for (int round = 0; round < 50; ++round) {
      std::vector<int> hits(37, 0);
      pool.run(hits.size(), [&](std::size_t c) { ++hits[c]; });
      EXPECT_EQ(std::count(hits.begin(), hits.end(), 1), 37) << threads << " threads";
    }
    EXPECT_THROW(pool.run(8,
                          [](std::size_t c) {
                            if (c == 5) throw Error("chunk 5");
                          }),
                 Error);
    int after = 0;
    pool.run(1, [&](std::size_t) { ++after; });  // still serves after an error
    EXPECT_EQ(after, 1);
  }
  EXPECT_GE(WorkerPool(0).threads(), 1u);
}

// The likelihood pass spread over threads gives the single-threaded numbers to the bit, on a
// map big enough to be split (the pass splits above ~64k postings and places), with places
// seen several times (several m) and loop closures folded in.
TEST(PlaceIndex, ThreadedPassEqualsTheSingleThreadedOneToTheBit) {
  std::mt19937_64 rng(5);
  const std::uint32_t v = 1500;
  const ChowLiuTree tree = randomTree(v, rng);
  const ObservationModel model(tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  PlaceIndex index(model);
  for (int i = 0; i < 3000; ++i) index.add(placeFromObservation(randomObservation(v, 0.2, rng)));
  for (std::uint32_t m = 2; m < 5; ++m)
    for (int i = 0; i < 20; ++i) index.add(randomPlace(v, m, rng));
  for (PlaceId i = 0; i < 50; ++i) index.addObservation(i * 7, randomObservation(v, 0.2, rng));
  WorkerPool two(2), three(3);
  for (int q = 0; q < 5; ++q) {
    const Observation z = randomObservation(v, 0.2, rng);
    std::vector<double> one, a, b;
    index.logLikelihoods(z, one);
    index.logLikelihoods(z, a, &two);
    index.logLikelihoods(z, b, &three);
    ASSERT_EQ(one.size(), index.size());
    EXPECT_EQ(a, one);  // exact equality of doubles: the same sums in the same order
    EXPECT_EQ(b, one);
  }
}

// A reload adds places in batches: the index must be the one adding them one by one builds
// (the restart tests compare answers bit for bit).
TEST(PlaceIndex, AddingPlacesInBulkBuildsTheSameIndex) {
  std::mt19937_64 rng(9);
  const std::uint32_t v = 800;
  const ChowLiuTree tree = randomTree(v, rng);
  const ObservationModel model(tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  std::vector<PlaceModel> places;
  for (int i = 0; i < 700; ++i)
    places.push_back(placeFromObservation(randomObservation(v, 0.2, rng)));
  for (std::uint32_t m = 2; m < 6; ++m)
    for (int i = 0; i < 30; ++i) places.push_back(randomPlace(v, m, rng));
  std::shuffle(places.begin(), places.end(), rng);
  PlaceIndex one(model), bulk(model);
  for (const auto& p : places) one.add(p);
  const std::span<const PlaceModel> all(places);
  EXPECT_EQ(bulk.add(all.subspan(0, 1)), 0u);
  EXPECT_EQ(bulk.add(all.subspan(1, 500)), 1u);
  EXPECT_EQ(bulk.add(all.subspan(501, 0)), 501u);
  EXPECT_EQ(bulk.add(all.subspan(501)), 501u);
  ASSERT_EQ(bulk.size(), one.size());
  EXPECT_EQ(bulk.postingsVolume(), one.postingsVolume());
  for (WordId q = 0; q < v; ++q) {
    const auto a = one.histogram(q), b = bulk.histogram(q);
    ASSERT_EQ(a.size(), b.size()) << "word " << q;
    for (std::size_t i = 0; i < a.size(); ++i)
      EXPECT_TRUE(a[i].m == b[i].m && a[i].n == b[i].n && a[i].places == b[i].places);
  }
  for (PlaceId i = 0; i < one.size(); ++i) {
    EXPECT_EQ(bulk.placeCorrection(i), one.placeCorrection(i));
    EXPECT_EQ(bulk.place(i).counts, one.place(i).counts);
  }
  // Loop closures afterwards, then queries: the same to the bit.
  for (PlaceId i = 0; i < 40; ++i) {
    const Observation z = randomObservation(v, 0.2, rng);
    one.addObservation(i * 11, z);
    bulk.addObservation(i * 11, z);
  }
  for (int k = 0; k < 5; ++k) {
    const Observation z = randomObservation(v, 0.2, rng);
    std::vector<double> a, b;
    one.logLikelihoods(z, a);
    bulk.logLikelihoods(z, b);
    EXPECT_EQ(a, b);
  }
  // An invalid model anywhere in a batch: an error naming its id, and nothing added.
  std::vector<PlaceModel> bad(places.begin(), places.begin() + 3);
  bad[2].counts.push_back({v + 5, 1});
  const std::size_t before = bulk.size(), volume = bulk.postingsVolume();
  try {
    bulk.add(std::span<const PlaceModel>(bad));
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("place " + std::to_string(before + 2)), std::string::npos)
        << e.what();
  }
  EXPECT_EQ(bulk.size(), before);
  EXPECT_EQ(bulk.postingsVolume(), volume);
}

}  // namespace
}  // namespace fabmap

namespace fabmap {
namespace {

// Distance in units in the last place between two finite doubles of the same sign.
std::int64_t ulpsBetween(double a, double b) {
  const auto ia = std::bit_cast<std::int64_t>(a), ib = std::bit_cast<std::int64_t>(b);
  return ia > ib ? ia - ib : ib - ia;
}

// The posterior's exps: within 1 ulp of e^x computed in long double, over the whole range of
// normal results (an even sweep, random values, the ends and the near-integers of x / ln 2,
// where the range reduction changes k), the same bits with and without AVX2, and std::exp's
// values (bit for bit) where the result is subnormal, 0, infinite or NaN.
TEST(Exponentials, AreWithinAnUlpOfTheExactValueAndAgreeWithoutAvx2) {
  std::vector<double> x;
  for (double v = -708.0; v <= 709.0; v += 0.0137) x.push_back(v);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> wide(-708.0, 709.0), narrow(-1.0, 1.0);
  for (int i = 0; i < 200000; ++i) x.push_back(wide(rng));
  for (int i = 0; i < 50000; ++i) x.push_back(narrow(rng) * 1e-3);
  for (int k = -1020; k <= 1022; ++k) {
    const double at = k * std::log(2.0);
    for (double d : {-1e-9, 0.0, 1e-9, 0.3465, -0.3465, 0.3466, -0.3466})
      if (at + d >= -708.0 && at + d <= 709.0) x.push_back(at + d);
  }
  for (double v : {0.0, -0.0, -708.0, 709.0, 1e-300, -1e-300}) x.push_back(v);
  std::vector<double> fast = x, baseline = x;
  exponentials(fast);
  exponentialsWithoutAvx2(baseline);
  std::int64_t worst = 0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    const auto exact = static_cast<double>(std::exp(static_cast<long double>(x[i])));
    ASSERT_EQ(std::bit_cast<std::uint64_t>(fast[i]), std::bit_cast<std::uint64_t>(baseline[i]))
        << "x = " << x[i];
    const std::int64_t u = ulpsBetween(fast[i], exact);
    ASSERT_LE(u, 1) << "x = " << x[i] << ": " << fast[i] << " against " << exact;
    worst = std::max(worst, u);
  }
  EXPECT_LE(worst, 1);
  std::vector<double> zero = {0.0};
  exponentials(zero);
  EXPECT_EQ(zero[0], 1.0);
  // Outside: std::exp's own values, at any position in a block, and in a tail of each length
  // after the last whole vector (the last value always outside).
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> outside = {-708.5, -720.0, -745.0, -745.1, -745.2, -746.0, -800.0,
                                 -inf,   709.5,  709.78, 710.0,  1e6,    inf};
  for (std::size_t n = 600; n < 608; ++n) {
    std::vector<double> mixed;
    for (std::size_t i = 0; i < n; ++i)
      mixed.push_back(i % 7 == 0 || i + 1 == n ? outside[(i + n) % outside.size()] : -1.5);
    std::vector<double> got = mixed;
    exponentials(got);
    for (std::size_t i = 0; i < mixed.size(); ++i) {
      if (mixed[i] == -1.5) {
        EXPECT_LE(ulpsBetween(got[i], std::exp(-1.5)), 1);
      } else {
        EXPECT_EQ(std::bit_cast<std::uint64_t>(got[i]),
                  std::bit_cast<std::uint64_t>(std::exp(mixed[i])))
            << "x = " << mixed[i] << " at " << i << " of " << n;
      }
    }
  }
  std::vector<double> nan = {std::numeric_limits<double>::quiet_NaN(), -2.0};
  exponentials(nan);
  EXPECT_TRUE(std::isnan(nan[0]));
  EXPECT_EQ(nan[1], std::exp(-2.0));
}

}  // namespace
}  // namespace fabmap
