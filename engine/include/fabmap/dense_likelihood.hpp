#pragma once
// The reference observation likelihood, computed term by term over all V words straight
// from the equations of ALGORITHM.md section 4, with p(e_q = 1 | L) obtained by applying
// the Bayes update once per observation. O(V * m) per place: the paper's baseline and the
// check for every faster calculation. Shares no tables with ObservationModel on purpose.

#include <cstdint>
#include <map>
#include <vector>

#include "fabmap/chow_liu_tree.hpp"
#include "fabmap/observation_model.hpp"
#include "fabmap/place_model.hpp"

namespace fabmap {

// ln p(Z | L) for the place `place`.
double denseLogLikelihood(const ChowLiuTree& tree, const DetectorModel& detector, PlacePrior prior,
                          const PlaceModel& place, const Observation& z);

// The paper's dense baseline at production speed: every word of every hypothesis, each
// factor from ObservationModel's tables (one log per word and place), O(V) per place.
class DenseScorer {
 public:
  explicit DenseScorer(const ObservationModel& model) : model_(model) {}

  // z as a dense 0/1 vector of length V.
  std::vector<std::uint8_t> presence(const Observation& z) const;
  double logLikelihood(const PlaceModel& place, const std::vector<std::uint8_t>& present) const;

 private:
  const std::vector<double>& absentExistence(std::uint32_t m) const;

  const ObservationModel& model_;
  mutable std::map<std::uint32_t, std::vector<double>> absentExistence_;  // theta_q(m, 0) per m
};

}  // namespace fabmap
