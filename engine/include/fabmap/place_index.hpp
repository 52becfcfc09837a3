#pragma once
// The exact sparse likelihood calculation (ALGORITHM.md section 4) over a growing set of
// places, with an inverted index from words to the places that contain them.
//
// For a place with m observations, the factor of every word it never saw depends on m
// alone, and for the all-absent observation the whole product is a per-m constant A(m).
// A query therefore costs, exactly:
//   per distinct m: A(m) corrected for the active words (present words and their children,
//     the only words whose factor differs from the all-absent observation);
//   per place: that base plus C_i, its own all-absent correction for the words it saw
//     (kept up to date when the place changes);
//   per active word: one correction per place in its postings list.
// No term is dropped: the result equals the dense calculation up to rounding.

#include <cstdint>
#include <map>
#include <span>
#include <vector>

#include "fabmap/observation_model.hpp"
#include "fabmap/place_model.hpp"

namespace fabmap {

using PlaceId = std::uint32_t;

// A word whose factor for this observation differs from the all-absent observation's.
struct ActiveWord {
  WordId word;
  bool present;        // z_q
  bool parentPresent;  // z_parent(q); false for the root
};

// Present words and the absent children of present words, each once, in no fixed order.
// O(|z| log |z| + children of present words): independent of V.
std::vector<ActiveWord> activeWords(const ObservationModel& model, const Observation& z);

class PlaceIndex {
 public:
  // `model` must outlive the index.
  explicit PlaceIndex(const ObservationModel& model);

  PlaceId add(PlaceModel place);
  // Loop closure: folds `z` into place `id`'s model and updates the index.
  void addObservation(PlaceId id, const Observation& z);

  std::size_t size() const { return places_.size(); }
  const PlaceModel& place(PlaceId id) const { return places_[id]; }
  const ObservationModel& model() const { return model_; }

  // ln p(Z | L_i) for every place i, written to out[i] (out is resized).
  void logLikelihoods(const Observation& z, std::vector<double>& out) const;
  void logLikelihoods(std::span<const ActiveWord> active, std::vector<double>& out) const;

  // Bytes held by the place models, postings and per-place sums, for benchmarks.
  std::size_t memoryBytes() const;

 private:
  struct Posting {
    PlaceId place;
    std::uint32_t count;
  };
  struct ObservationGroup {  // the places seen exactly m times
    double allAbsent = 0.0;  // A(m) = sum_q ln p(z_q = 0 | z_p = 0, theta_q(m, 0))
    std::uint32_t places = 0;
  };

  double allAbsentCorrection(const PlaceModel& place) const;
  void enterGroup(std::uint32_t m);
  void leaveGroup(std::uint32_t m);
  void insertPosting(WordId q, PlaceId id, std::uint32_t count);

  const ObservationModel& model_;
  std::vector<PlaceModel> places_;
  std::vector<double> placeCorrection_;  // C_i
  std::vector<std::vector<Posting>> postings_;
  std::map<std::uint32_t, ObservationGroup> groups_;
};

}  // namespace fabmap
