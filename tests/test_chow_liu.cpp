// The Chow-Liu learner: recovery of a known tree, optimality against brute force, and the
// consistency of its probabilities.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <set>

#include "fabmap/chow_liu_tree.hpp"
#include "fabmap/synthetic.hpp"

namespace fabmap {
namespace {

std::set<std::pair<WordId, WordId>> edges(const ChowLiuTree& t) {
  std::set<std::pair<WordId, WordId>> e;
  for (WordId q = 0; q < t.size(); ++q)
    if (q != t.root) e.insert({std::min(q, t.parent[q]), std::max(q, t.parent[q])});
  return e;
}

TEST(ChowLiu, RecoversAKnownTreeFromItsSamples) {
  for (std::uint64_t seed : {1, 2, 3}) {
    std::mt19937_64 rng(seed);
    const SyntheticTreeOptions o{
        .minMarginal = 0.1, .maxMarginal = 0.4, .minCoupling = 0.5, .maxCoupling = 0.9};
    const ChowLiuTree truth = randomChowLiuTree(40, rng, o);
    const auto samples = sampleObservations(truth, 20000, rng);
    const ChowLiuTree learned = learnChowLiuTree(samples, 40);
    learned.validate();
    EXPECT_EQ(edges(learned), edges(truth)) << "seed " << seed;
  }
}

// Total MI of a tree's edges under the learner's estimate.
double treeWeight(const ChowLiuTree& t, const std::vector<Observation>& obs) {
  double w = 0;
  for (auto [a, b] : edges(t)) w += pairwiseMutualInformation(obs, a, b, t.smoothing);
  return w;
}

TEST(ChowLiu, MatchesBruteForceMaximumSpanningTree) {
  std::mt19937_64 rng(17);
  const std::uint32_t v = 14;
  const ChowLiuTree truth = randomChowLiuTree(v, rng);
  auto obs = sampleObservations(truth, 300, rng);
  const ChowLiuTree learned = learnChowLiuTree(obs, v);
  // Kruskal over the explicitly computed complete graph.
  std::vector<std::tuple<double, WordId, WordId>> all;
  for (WordId a = 0; a < v; ++a)
    for (WordId b = a + 1; b < v; ++b)
      all.emplace_back(pairwiseMutualInformation(obs, a, b, 0.5), a, b);
  std::sort(all.rbegin(), all.rend());
  std::vector<WordId> group(v);
  std::iota(group.begin(), group.end(), 0);
  auto find = [&](WordId x) {
    while (group[x] != x) x = group[x] = group[group[x]];
    return x;
  };
  double best = 0;
  for (auto [w, a, b] : all) {
    if (find(a) != find(b)) {
      group[find(a)] = find(b);
      best += w;
    }
  }
  EXPECT_NEAR(treeWeight(learned, obs), best, 1e-9);
}

TEST(ChowLiu, ProbabilitiesAreSmoothedAndConsistent) {
  std::mt19937_64 rng(23);
  const ChowLiuTree truth = randomChowLiuTree(200, rng);
  auto obs = sampleObservations(truth, 150, rng);
  const ChowLiuTree t = learnChowLiuTree(obs, 200);
  t.validate();  // all in (0, 1), one tree
  const double total = obs.size() + 4 * t.smoothing;
  for (WordId q = 0; q < t.size(); ++q) {
    if (q == t.root) continue;
    const double pp = t.marginal[t.parent[q]];
    // The conditionals come from the same smoothed joint as the marginals.
    EXPECT_NEAR(pp * t.givenParent1[q] + (1 - pp) * t.givenParent0[q], t.marginal[q], 1e-12);
    const auto n = std::count_if(obs.begin(), obs.end(), [&](const Observation& z) {
      return std::binary_search(z.begin(), z.end(), q);
    });
    EXPECT_NEAR(t.marginal[q], (n + 2 * t.smoothing) / total, 1e-12);
  }
}

TEST(ChowLiu, NeverCoOccurringWordsCanBeLinked) {
  // Words 0 and 1 are mutually exclusive and each present half the time: the strongest
  // dependency in the data, although they never co-occur.
  std::vector<Observation> obs;
  for (int i = 0; i < 200; ++i)
    obs.push_back(i % 2 ? Observation{0, 2 + static_cast<WordId>(i % 3 == 0)} : Observation{1});
  const ChowLiuTree t = learnChowLiuTree(obs, 4);
  EXPECT_TRUE(edges(t).count({0, 1}));
  EXPECT_LT(t.givenParent1[t.root == 0 ? 1 : 0], 0.01);
}

TEST(ChowLiu, RejectsBadInput) {
  EXPECT_THROW(learnChowLiuTree({}, 10), Error);
  EXPECT_THROW(learnChowLiuTree({{1, 2}}, 0), Error);
  try {
    learnChowLiuTree({{1, 12}}, 10);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("word id 12 is out of range"), std::string::npos)
        << e.what();
  }
  ChowLiuTree cyclic;
  cyclic.root = 0;
  cyclic.parent = {0, 2, 1};
  cyclic.marginal = cyclic.givenParent0 = cyclic.givenParent1 = {0.5, 0.5, 0.5};
  EXPECT_THROW(cyclic.validate(), Error);
}

// The sparse sampler against the tree's exact law: every word's marginal and every
// parent-child joint within 5 standard errors, over trees whose probabilities spread over
// several classes of the sampler (and from 1e-4 to 0.999, the generator's limits).
TEST(TreeSampler, DrawsTheTreesMarginalsAndParentChildJoints) {
  for (std::uint64_t seed : {1, 2, 3}) {
    std::mt19937_64 rng(seed);
    const SyntheticTreeOptions o{
        .minMarginal = 0.002, .maxMarginal = 0.5, .minCoupling = 0.0, .maxCoupling = 0.9};
    const ChowLiuTree tree = randomChowLiuTree(60, rng, o);
    const TreeSampler sampler(tree);
    constexpr int kSamples = 200000;
    std::vector<int> present(tree.size(), 0), both(tree.size(), 0);
    for (int k = 0; k < kSamples; ++k) {
      const Observation z = sampler.sample(rng);
      ASSERT_TRUE(std::is_sorted(z.begin(), z.end()));
      ASSERT_EQ(std::adjacent_find(z.begin(), z.end()), z.end());
      for (WordId q : z) {
        ++present[q];
        if (q != tree.root && std::binary_search(z.begin(), z.end(), tree.parent[q])) ++both[q];
      }
    }
    auto expectNear = [&](double count, double p, const char* what, WordId q) {
      const double sd = std::sqrt(p * (1 - p) / kSamples);
      EXPECT_NEAR(count / kSamples, p, 5 * sd + 1e-12)
          << what << " of word " << q << ", seed " << seed;
    };
    for (WordId q = 0; q < tree.size(); ++q) {
      expectNear(present[q], tree.marginal[q], "marginal", q);
      if (q != tree.root)
        expectNear(both[q], tree.marginal[tree.parent[q]] * tree.givenParent1[q], "joint", q);
    }
  }
}

}  // namespace
}  // namespace fabmap
