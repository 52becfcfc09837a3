#pragma once
// The Chow-Liu tree: the generative model of observations (ALGORITHM.md section 2).

#include <cstdint>
#include <functional>
#include <span>
#include <vector>

#include "fabmap/types.hpp"

namespace fabmap {

// p(Z) ~ p(z_root) * prod_{q != root} p(z_q | z_parent(q)), all probabilities smoothed
// strictly inside (0, 1).
struct ChowLiuTree {
  WordId root = 0;
  std::vector<WordId> parent;        // parent[root] == root
  std::vector<double> marginal;      // p(z_q = 1)
  std::vector<double> givenParent0;  // p(z_q = 1 | z_parent = 0)
  std::vector<double> givenParent1;  // p(z_q = 1 | z_parent = 1)
  std::uint32_t trainingObservations = 0;
  double smoothing = 0.0;

  std::uint32_t size() const { return static_cast<std::uint32_t>(parent.size()); }

  // p(z_q = 1 | z_parent = b); for the root, its marginal whatever b.
  double pPresentGivenParent(WordId q, bool parentPresent) const {
    if (q == root) return marginal[q];
    return parentPresent ? givenParent1[q] : givenParent0[q];
  }

  // Throws Error when the arrays disagree in size, the parent links do not form one tree
  // rooted at `root`, or a probability is outside (0, 1).
  void validate() const;
};

// Children of every word in compressed form: children of q are
// list[offset[q] .. offset[q + 1]).
struct TreeChildren {
  std::vector<std::uint32_t> offset;
  std::vector<WordId> list;
  std::span<const WordId> of(WordId q) const {
    return {list.data() + offset[q], list.data() + offset[q + 1]};
  }
};
TreeChildren treeChildren(const ChowLiuTree& tree);

struct ChowLiuOptions {
  // Pseudo-count added to each of the four cells of every pairwise joint table, so that no
  // estimated probability is 0 or 1 (marginals get 2 * smoothing per value).
  double smoothing = 0.5;
  // Called with (words done, total) during the spanning-tree search.
  std::function<void(std::uint64_t, std::uint64_t)> progress;
};

// Learns the maximum-mutual-information spanning tree over ALL word pairs by Prim's
// algorithm on the implicit complete graph: O(V) memory besides the observations,
// O(V^2) mutual-information evaluations of O(1) each (a table of c*ln(c) for integer
// counts), co-occurrence counts gathered one row at a time from an inverted index, so
// O(sum over observations of |z|^2) for the counting. Pairs that never co-occur take part
// (count 0). Observations must satisfy the Observation invariant for `vocabularySize`.
ChowLiuTree learnChowLiuTree(const std::vector<Observation>& observations,
                             std::uint32_t vocabularySize, const ChowLiuOptions& options = {});

// Mutual information (nats) between words a and b under the same smoothed estimate the
// learner uses, computed directly; for tests and diagnostics (O(N)).
double pairwiseMutualInformation(const std::vector<Observation>& observations, WordId a, WordId b,
                                 double smoothing);

}  // namespace fabmap
