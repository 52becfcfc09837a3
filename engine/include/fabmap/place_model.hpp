#pragma once
// A place's appearance model stored sparsely (ALGORITHM.md section 3).

#include <cstdint>
#include <vector>

#include "fabmap/types.hpp"

namespace fabmap {

struct WordCount {
  WordId word;
  std::uint32_t count;  // n_q: observations of the place that contained the word, >= 1
  bool operator==(const WordCount&) const = default;
};

// Because the per-word Bayes updates commute, p(e_q = 1 | L) depends only on the number of
// observations m and the count n_q of those containing q: this is the whole model.
struct PlaceModel {
  std::uint32_t observations = 0;  // m
  std::vector<WordCount> counts;   // sorted by word, each count in [1, m]

  // Folds one more observation into the model (loop closure). O(|counts| + |z|).
  void add(const Observation& z);

  // Count n_q of word q (0 when absent). O(log |counts|).
  std::uint32_t countOf(WordId q) const;

  bool operator==(const PlaceModel&) const = default;
};

// The model of a place seen once, as `z`.
PlaceModel placeFromObservation(const Observation& z);

}  // namespace fabmap
