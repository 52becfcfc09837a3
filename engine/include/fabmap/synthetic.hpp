#pragma once
// Seeded synthetic worlds: random Chow-Liu models and observations sampled from them, for
// tests (known ground truth) and benchmarks (controlled sizes).

#include <cstdint>
#include <random>
#include <vector>

#include "fabmap/chow_liu_tree.hpp"

namespace fabmap {

struct SyntheticTreeOptions {
  // Marginals p(z_q = 1) are drawn log-uniformly in [minMarginal, maxMarginal].
  double minMarginal = 0.01;
  double maxMarginal = 0.1;
  // How strongly a word follows its parent: p(z = 1 | parent = 1) moves from the marginal
  // toward 1 by a share drawn uniformly in [minCoupling, maxCoupling] (0 = independent).
  double minCoupling = 0.0;
  double maxCoupling = 0.6;
};

// Options whose marginals (log-uniform on [a, 10a]) give about `wordsPerObservation`
// present words per sampled observation. Throws Error unless 0 < words < V / 20.
SyntheticTreeOptions optionsForWordsPerObservation(std::uint32_t v, double wordsPerObservation);

// A random tree over `v` words (each word's parent drawn uniformly from the words before it
// in a random permutation), with consistent marginals and conditionals.
ChowLiuTree randomChowLiuTree(std::uint32_t v, std::mt19937_64& rng,
                              const SyntheticTreeOptions& options = {});

// Ancestral sampling: each observation is drawn from p(Z) of the tree.
std::vector<Observation> sampleObservations(const ChowLiuTree& tree, std::size_t count,
                                            std::mt19937_64& rng);

// Words visited root first, each after its parent.
std::vector<WordId> topologicalOrder(const ChowLiuTree& tree);

// Draws observations from p(Z) of a tree in time proportional to the words present and V/64,
// not to V: what makes a million-place world quick to build. Exact, as ancestral sampling is,
// with another use of the random stream. Each word q has two independent draws, s_q with
// p(z_q = 1 | parent absent) and t_q with p(z_q = 1 | parent present), and z_q is the one its
// parent's value selects. The words with s_q = 1 are drawn by geometric skips over classes of
// similar probability (then thinned to each word's own); taken in topological order, each one
// whose parent is absent is present, and the t draws of its descendants follow depth first.
class TreeSampler {
 public:
  explicit TreeSampler(const ChowLiuTree& tree);  // `tree` must outlive the sampler
  // Not safe to call from several threads at once: it uses the sampler's scratch.
  Observation sample(std::mt19937_64& rng) const;

 private:
  struct ProbabilityClass {
    double top = 0.0;           // the largest probability of its words
    std::vector<WordId> words;  // p(z = 1 | parent absent) in (top / 2, top] (the last class:
                                // at most top)
  };
  const ChowLiuTree& tree_;
  TreeChildren children_;
  std::vector<std::uint32_t> position_;  // of each word in a topological order
  std::vector<WordId> order_;            // the words in that order
  std::vector<ProbabilityClass> classes_;
  // Scratch of one draw: the positions drawn by s, the words present (bitmaps), the words
  // whose value is settled (== stamp_), the depth-first stack.
  mutable std::vector<std::uint64_t> drawn_, present_;
  mutable std::vector<std::uint64_t> settled_;
  mutable std::uint64_t stamp_ = 0;
  mutable std::vector<WordId> stack_;
};

}  // namespace fabmap

namespace fabmap {

// A seeded synthetic world for benchmarks and the bail-out tests: every place has a hidden
// appearance (the words that exist there, a sample of a random Chow-Liu model), and each
// observation of it keeps each existing word with the detector's true-positive rate, so
// revisits share words as real ones do.
struct WorldOptions {
  std::uint32_t vocabularySize = 10000;
  double wordsPerObservation = 300;
  double detection = 0.39;        // D_t of the simulated detector (D_f = 0)
  std::uint32_t training = 5000;  // observations of other places: tree and sampling set
  std::uint32_t places = 1000;    // mapped places, observed once each
  std::uint32_t queries = 200;
  double revisitShare = 0.5;  // of the queries, revisits of a mapped place
  bool sequence = false;      // no map: queries revisit earlier queries' places
  std::uint64_t seed = 1;
};

struct World {
  std::vector<Observation> training;
  std::vector<Observation> map;
  std::vector<Observation> queries;
  // Per query: the mapped place it revisits (or, with `sequence`, the earlier query whose
  // place it revisits), -1 for a place seen for the first time.
  std::vector<std::int64_t> revisits;
};

World makeWorld(const WorldOptions& options);

}  // namespace fabmap
