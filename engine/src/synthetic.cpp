#include "fabmap/synthetic.hpp"

#include <algorithm>
#include <bit>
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

TreeSampler::TreeSampler(const ChowLiuTree& tree)
    : tree_(tree),
      children_(treeChildren(tree)),
      position_(tree.size()),
      drawn_((tree.size() + 63) / 64, 0),
      present_((tree.size() + 63) / 64, 0),
      settled_(tree.size(), 0) {
  order_ = topologicalOrder(tree);
  for (std::uint32_t i = 0; i < order_.size(); ++i) position_[order_[i]] = i;
  // Classes by powers of two: a candidate is kept with probability p / top > 1/2, so the draws
  // cost at most about twice the words drawn, plus one skip per class.
  std::vector<ProbabilityClass> byExponent(64);
  for (WordId q = 0; q < tree.size(); ++q) {
    const double p = tree.pPresentGivenParent(q, false);
    if (!(p > 0.0)) continue;  // never present without its parent (an invalid tree has p = 0)
    int exponent = 0;
    std::frexp(p, &exponent);  // p in [2^(e-1), 2^e)
    const auto k = static_cast<std::size_t>(std::clamp(-exponent, 0, 63));
    byExponent[k].words.push_back(q);
    byExponent[k].top = std::max(byExponent[k].top, p);
  }
  for (auto& c : byExponent)
    if (!c.words.empty()) classes_.push_back(std::move(c));
}

Observation TreeSampler::sample(std::mt19937_64& rng) const {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (const auto& c : classes_) {
    const double logMiss = std::log1p(-c.top);
    for (double i = -1;;) {
      i += 1 + std::floor(std::log(1.0 - unit(rng)) / logMiss);  // the next index drawn
      if (!(i < static_cast<double>(c.words.size()))) break;
      const WordId q = c.words[static_cast<std::size_t>(i)];
      if (unit(rng) * c.top < tree_.pPresentGivenParent(q, false)) {
        const std::uint32_t pos = position_[q];
        drawn_[pos / 64] |= std::uint64_t{1} << (pos % 64);
      }
    }
  }
  ++stamp_;
  std::size_t count = 0;
  for (std::size_t block = 0; block < drawn_.size(); ++block) {
    for (std::uint64_t bits = drawn_[block]; bits != 0; bits &= bits - 1) {
      const WordId q = order_[block * 64 + static_cast<std::size_t>(std::countr_zero(bits))];
      // Not settled: its parent is absent (a present parent settles its children), so s_q
      // decides, and it is 1.
      if (settled_[q] == stamp_) continue;
      settled_[q] = stamp_;
      stack_.assign(1, q);
      while (!stack_.empty()) {
        const WordId x = stack_.back();
        stack_.pop_back();
        present_[x / 64] |= std::uint64_t{1} << (x % 64);
        ++count;
        for (WordId child : children_.of(x)) {
          settled_[child] = stamp_;
          if (unit(rng) < tree_.pPresentGivenParent(child, true)) stack_.push_back(child);
        }
      }
    }
    drawn_[block] = 0;
  }
  Observation z;
  z.reserve(count);
  for (std::size_t block = 0; block < present_.size(); ++block) {
    for (std::uint64_t bits = present_[block]; bits != 0; bits &= bits - 1)
      z.push_back(
          static_cast<WordId>(block * 64 + static_cast<std::size_t>(std::countr_zero(bits))));
    present_[block] = 0;
  }
  return z;
}

}  // namespace fabmap

namespace fabmap {

World makeWorld(const WorldOptions& o) {
  std::mt19937_64 rng(o.seed);
  const ChowLiuTree generator = randomChowLiuTree(
      o.vocabularySize, rng,
      optionsForWordsPerObservation(o.vocabularySize, o.wordsPerObservation / o.detection));
  const TreeSampler sampler(generator);
  std::bernoulli_distribution detect(o.detection), revisit(o.revisitShare);
  auto observe = [&](const Observation& appearance) {
    Observation z;
    for (WordId q : appearance)
      if (detect(rng)) z.push_back(q);
    return z;
  };
  World w;
  w.training.reserve(o.training);
  for (std::uint32_t i = 0; i < o.training; ++i) w.training.push_back(observe(sampler.sample(rng)));
  if (!o.sequence) {
    // Which places the queries revisit is drawn first, so that only those places'
    // appearances are kept while the map is made (all of a million would take gigabytes).
    w.revisits.assign(o.queries, -1);
    for (auto& j : w.revisits) {
      if (revisit(rng) && o.places > 0)
        j = std::uniform_int_distribution<std::int64_t>(0, o.places - 1)(rng);
    }
    std::vector<std::int64_t> wanted(w.revisits);
    std::sort(wanted.begin(), wanted.end());
    wanted.erase(std::unique(wanted.begin(), wanted.end()), wanted.end());
    std::vector<Observation> kept(wanted.size());
    w.map.reserve(o.places);
    for (std::uint32_t i = 0; i < o.places; ++i) {
      Observation a = sampler.sample(rng);
      w.map.push_back(observe(a));
      const auto it = std::lower_bound(wanted.begin(), wanted.end(), std::int64_t{i});
      if (it != wanted.end() && *it == i) kept[it - wanted.begin()] = std::move(a);
    }
    for (const std::int64_t j : w.revisits) {
      if (j < 0) {
        w.queries.push_back(observe(sampler.sample(rng)));
      } else {
        const auto at = std::lower_bound(wanted.begin(), wanted.end(), j) - wanted.begin();
        w.queries.push_back(observe(kept[at]));
      }
    }
    return w;
  }
  for (std::uint32_t i = 0; i < o.places; ++i) w.map.push_back(observe(sampler.sample(rng)));
  std::vector<Observation> seen;  // appearances of the places queried so far
  for (std::uint32_t k = 0; k < o.queries; ++k) {
    if (revisit(rng) && !seen.empty()) {
      const std::size_t j = std::uniform_int_distribution<std::size_t>(0, seen.size() - 1)(rng);
      w.queries.push_back(observe(seen[j]));
      w.revisits.push_back(static_cast<std::int64_t>(j));
      seen.push_back(seen[j]);
    } else {
      const Observation a = sampler.sample(rng);
      w.queries.push_back(observe(a));
      w.revisits.push_back(-1);
      seen.push_back(a);
    }
  }
  return w;
}

}  // namespace fabmap
