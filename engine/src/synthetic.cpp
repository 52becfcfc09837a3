#include "fabmap/synthetic.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace fabmap {

SyntheticTreeOptions optionsForWordsPerObservation(std::uint32_t v, double wordsPerObservation) {
  // The mean of a log-uniform law on [a, 10a] is 9a / ln 10.
  SyntheticTreeOptions t;
  t.minMarginal = wordsPerObservation / v * std::log(10.0) / 9.0;
  t.maxMarginal = 10 * t.minMarginal;
  if (!(wordsPerObservation > 0 && t.maxMarginal < 0.9)) {
    throw Error("synthetic world: words per observation must be in (0, V / 20)");
  }
  return t;
}

ChowLiuTree randomChowLiuTree(std::uint32_t v, std::mt19937_64& rng,
                              const SyntheticTreeOptions& options) {
  std::vector<WordId> order(v);
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), rng);
  ChowLiuTree tree;
  tree.root = order[0];
  tree.parent.assign(v, tree.root);
  tree.marginal.assign(v, 0.0);
  tree.givenParent0.assign(v, 0.0);
  tree.givenParent1.assign(v, 0.0);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double lo = std::log(options.minMarginal), hi = std::log(options.maxMarginal);
  for (std::uint32_t k = 0; k < v; ++k) {
    const WordId q = order[k];
    const double target = std::exp(lo + (hi - lo) * unit(rng));
    if (k == 0) {
      tree.marginal[q] = tree.givenParent0[q] = tree.givenParent1[q] = target;
      continue;
    }
    const WordId p = order[std::uniform_int_distribution<std::uint32_t>(0, k - 1)(rng)];
    tree.parent[q] = p;
    // Choose p(q | parent = 1) between the target and 1, then p(q | parent = 0) so that the
    // marginal equals the target where possible.
    const double pp = tree.marginal[p];
    const double share =
        options.minCoupling + (options.maxCoupling - options.minCoupling) * unit(rng);
    double g1 = target + share * (1.0 - target);
    double g0 = (target - pp * g1) / (1.0 - pp);
    if (g0 < 1e-4) {
      g0 = 1e-4;
      g1 = std::min(0.999, (target - (1.0 - pp) * g0) / pp);
    }
    g1 = std::clamp(g1, 1e-4, 0.999);
    tree.givenParent1[q] = g1;
    tree.givenParent0[q] = g0;
    tree.marginal[q] = pp * g1 + (1.0 - pp) * g0;
  }
  tree.trainingObservations = 0;
  tree.smoothing = 0.0;
  return tree;
}

std::vector<WordId> topologicalOrder(const ChowLiuTree& tree) {
  const TreeChildren children = treeChildren(tree);
  std::vector<WordId> order;
  order.reserve(tree.size());
  order.push_back(tree.root);
  for (std::size_t i = 0; i < order.size(); ++i)
    for (WordId c : children.of(order[i])) order.push_back(c);
  return order;
}

std::vector<Observation> sampleObservations(const ChowLiuTree& tree, std::size_t count,
                                            std::mt19937_64& rng) {
  const std::vector<WordId> order = topologicalOrder(tree);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<std::uint8_t> z(tree.size());
  std::vector<Observation> out(count);
  for (auto& obs : out) {
    for (WordId q : order) {
      const bool parentPresent = q != tree.root && z[tree.parent[q]];
      z[q] = unit(rng) < tree.pPresentGivenParent(q, parentPresent);
    }
    for (WordId q = 0; q < tree.size(); ++q)
      if (z[q]) obs.push_back(q);
  }
  return out;
}

}  // namespace fabmap

namespace fabmap {

World makeWorld(const WorldOptions& o) {
  std::mt19937_64 rng(o.seed);
  const ChowLiuTree generator = randomChowLiuTree(
      o.vocabularySize, rng,
      optionsForWordsPerObservation(o.vocabularySize, o.wordsPerObservation / o.detection));
  std::bernoulli_distribution detect(o.detection), revisit(o.revisitShare);
  auto observe = [&](const Observation& appearance) {
    Observation z;
    for (WordId q : appearance)
      if (detect(rng)) z.push_back(q);
    return z;
  };
  auto appearances = [&](std::size_t n) { return sampleObservations(generator, n, rng); };
  World w;
  for (const auto& a : appearances(o.training)) w.training.push_back(observe(a));
  const auto mapped = appearances(o.places);
  for (const auto& a : mapped) w.map.push_back(observe(a));
  std::vector<Observation> seen;  // appearances of the places queried so far (sequence mode)
  for (std::uint32_t k = 0; k < o.queries; ++k) {
    const bool again = revisit(rng) && (o.sequence ? !seen.empty() : !mapped.empty());
    if (again) {
      const std::size_t pool = o.sequence ? seen.size() : mapped.size();
      const std::size_t j = std::uniform_int_distribution<std::size_t>(0, pool - 1)(rng);
      w.queries.push_back(observe(o.sequence ? seen[j] : mapped[j]));
      w.revisits.push_back(static_cast<std::int64_t>(j));
      if (o.sequence) seen.push_back(seen[j]);
    } else {
      const Observation a = appearances(1).front();
      w.queries.push_back(observe(a));
      w.revisits.push_back(-1);
      if (o.sequence) seen.push_back(a);
    }
  }
  return w;
}

}  // namespace fabmap
