#include "fabmap/chow_liu_tree.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <cmath>
#include <limits>

namespace fabmap {

void ChowLiuTree::validate() const {
  const std::size_t v = parent.size();
  if (v == 0) throw Error("Chow-Liu tree: no words");
  if (marginal.size() != v || givenParent0.size() != v || givenParent1.size() != v) {
    throw Error(fmt::format(
        "Chow-Liu tree: {} parent links but {} marginals and {}/{} conditional probabilities", v,
        marginal.size(), givenParent0.size(), givenParent1.size()));
  }
  if (root >= v || parent[root] != root) {
    throw Error(fmt::format("Chow-Liu tree: root {} is not its own parent", root));
  }
  for (std::size_t q = 0; q < v; ++q) {
    if (parent[q] >= v) {
      throw Error(fmt::format("Chow-Liu tree: word {} has parent {} >= V = {}", q, parent[q], v));
    }
    if (q != root && parent[q] == q) {
      throw Error(fmt::format("Chow-Liu tree: word {} is its own parent but is not the root", q));
    }
    for (double p : {marginal[q], givenParent0[q], givenParent1[q]}) {
      if (!(p > 0.0 && p < 1.0)) {
        throw Error(fmt::format("Chow-Liu tree: word {} has probability {} outside (0, 1)", q, p));
      }
    }
  }
  // Every word must reach the root: 0 = unknown, 1 = on the current path, 2 = reaches root.
  std::vector<std::uint8_t> state(v, 0);
  state[root] = 2;
  std::vector<WordId> path;
  for (std::size_t start = 0; start < v; ++start) {
    path.clear();
    WordId q = static_cast<WordId>(start);
    while (state[q] == 0) {
      state[q] = 1;
      path.push_back(q);
      q = parent[q];
    }
    if (state[q] == 1) {
      throw Error(fmt::format("Chow-Liu tree: the parent links of word {} form a cycle", q));
    }
    for (WordId p : path) state[p] = 2;
  }
}

TreeChildren treeChildren(const ChowLiuTree& tree) {
  const std::uint32_t v = tree.size();
  TreeChildren c;
  c.offset.assign(v + 1, 0);
  for (WordId q = 0; q < v; ++q) {
    if (q != tree.root) ++c.offset[tree.parent[q] + 1];
  }
  for (std::uint32_t q = 0; q < v; ++q) c.offset[q + 1] += c.offset[q];
  c.list.resize(c.offset[v]);
  std::vector<std::uint32_t> fill(c.offset.begin(), c.offset.end() - 1);
  for (WordId q = 0; q < v; ++q) {
    if (q != tree.root) c.list[fill[tree.parent[q]]++] = q;
  }
  return c;
}

namespace {

void checkObservations(const std::vector<Observation>& observations, std::uint32_t v) {
  if (v == 0) throw Error("Chow-Liu training: vocabulary size is 0");
  if (observations.empty()) throw Error("Chow-Liu training: no training observations");
  for (std::size_t i = 0; i < observations.size(); ++i) {
    validateObservation(observations[i], v, fmt::format("training observation {}", i));
  }
}

}  // namespace

ChowLiuTree learnChowLiuTree(const std::vector<Observation>& observations,
                             std::uint32_t vocabularySize, const ChowLiuOptions& options) {
  const std::uint32_t v = vocabularySize;
  checkObservations(observations, v);
  const double alpha = options.smoothing;
  if (!(alpha > 0.0) || !std::isfinite(alpha)) {
    throw Error(fmt::format("Chow-Liu training: smoothing must be > 0 (got {})", alpha));
  }
  const std::uint32_t n = static_cast<std::uint32_t>(observations.size());
  const double total = n + 4.0 * alpha;

  // Word counts and the inverted index word -> observations (CSR).
  std::vector<std::uint32_t> count(v, 0);
  for (const auto& z : observations)
    for (WordId q : z) ++count[q];
  std::vector<std::uint64_t> offset(v + 1, 0);
  for (WordId q = 0; q < v; ++q) offset[q + 1] = offset[q] + count[q];
  std::vector<std::uint32_t> containing(offset[v]);
  {
    std::vector<std::uint64_t> fill(offset.begin(), offset.end() - 1);
    for (std::uint32_t i = 0; i < n; ++i)
      for (WordId q : observations[i]) containing[fill[q]++] = i;
  }

  // MI(a;b) = H(a) + H(b) - H(a,b); with smoothed cells p = (c + alpha) / total,
  // -H(a,b) = sum f(c) / total - ln(total), f(c) = (c + alpha) ln(c + alpha).
  std::vector<double> f(n + 1);
  for (std::uint32_t c = 0; c <= n; ++c) f[c] = (c + alpha) * std::log(c + alpha);
  std::vector<double> entropy(v);
  for (WordId q = 0; q < v; ++q) {
    const double p1 = (count[q] + 2.0 * alpha) / total;
    entropy[q] = -(p1 * std::log(p1) + (1.0 - p1) * std::log(1.0 - p1));
  }
  const double logTotal = std::log(total);
  auto mutualInformation = [&](WordId a, WordId b, std::uint32_t both) {
    const std::uint32_t na = count[a], nb = count[b];
    const double cells = f[both] + f[na - both] + f[nb - both] + f[n - na - nb + both];
    return entropy[a] + entropy[b] - logTotal + cells / total;
  };

  // Prim's algorithm on the implicit complete graph, maximising total MI.
  ChowLiuTree tree;
  tree.root = 0;
  tree.parent.assign(v, 0);
  std::vector<double> key(v, -std::numeric_limits<double>::infinity());
  std::vector<std::uint32_t> bothWithParent(v, 0);
  std::vector<WordId> outside;  // words not yet in the tree
  outside.reserve(v);
  for (WordId q = 1; q < v; ++q) outside.push_back(q);
  std::vector<std::uint32_t> row(v, 0);  // co-occurrence counts with the word just added

  WordId added = tree.root;
  const std::uint64_t report = std::max<std::uint64_t>(1, v / 200);
  for (std::uint32_t step = 1; step < v; ++step) {
    for (std::uint64_t k = offset[added]; k < offset[added + 1]; ++k)
      for (WordId w : observations[containing[k]]) ++row[w];
    std::size_t bestIndex = 0;
    double bestKey = -std::numeric_limits<double>::infinity();
    for (std::size_t i = 0; i < outside.size(); ++i) {
      const WordId w = outside[i];
      const double mi = mutualInformation(added, w, row[w]);
      if (mi > key[w]) {
        key[w] = mi;
        tree.parent[w] = added;
        bothWithParent[w] = row[w];
      }
      if (key[w] > bestKey) {
        bestKey = key[w];
        bestIndex = i;
      }
    }
    for (std::uint64_t k = offset[added]; k < offset[added + 1]; ++k)
      for (WordId w : observations[containing[k]]) row[w] = 0;
    added = outside[bestIndex];
    outside[bestIndex] = outside.back();
    outside.pop_back();
    if (options.progress && (step % report == 0 || step + 1 == v)) options.progress(step + 1, v);
  }

  tree.marginal.resize(v);
  tree.givenParent0.resize(v);
  tree.givenParent1.resize(v);
  for (WordId q = 0; q < v; ++q) {
    tree.marginal[q] = (count[q] + 2.0 * alpha) / total;
    if (q == tree.root) {
      tree.givenParent0[q] = tree.givenParent1[q] = tree.marginal[q];
      continue;
    }
    const std::uint32_t np = count[tree.parent[q]], both = bothWithParent[q];
    tree.givenParent1[q] = (both + alpha) / (np + 2.0 * alpha);
    tree.givenParent0[q] = (count[q] - both + alpha) / (n - np + 2.0 * alpha);
  }
  tree.trainingObservations = n;
  tree.smoothing = alpha;
  return tree;
}

double pairwiseMutualInformation(const std::vector<Observation>& observations, WordId a, WordId b,
                                 double smoothing) {
  double cell[2][2] = {{smoothing, smoothing}, {smoothing, smoothing}};
  for (const auto& z : observations) {
    const bool za = std::binary_search(z.begin(), z.end(), a);
    const bool zb = std::binary_search(z.begin(), z.end(), b);
    cell[za][zb] += 1.0;
  }
  const double total = observations.size() + 4.0 * smoothing;
  double mi = 0.0;
  for (int x = 0; x < 2; ++x) {
    for (int y = 0; y < 2; ++y) {
      const double pxy = cell[x][y] / total;
      const double px = (cell[x][0] + cell[x][1]) / total;
      const double py = (cell[0][y] + cell[1][y]) / total;
      mi += pxy * std::log(pxy / (px * py));
    }
  }
  return mi;
}

}  // namespace fabmap
