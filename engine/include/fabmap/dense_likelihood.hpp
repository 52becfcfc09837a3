#pragma once
// The reference observation likelihood, computed term by term over all V words straight
// from the equations of ALGORITHM.md section 4, with p(e_q = 1 | L) obtained by applying
// the Bayes update once per observation. O(V * m) per place: the paper's baseline and the
// check for every faster calculation. Shares no tables with ObservationModel on purpose.

#include "fabmap/chow_liu_tree.hpp"
#include "fabmap/observation_model.hpp"
#include "fabmap/place_model.hpp"

namespace fabmap {

// ln p(Z | L) for the place `place`.
double denseLogLikelihood(const ChowLiuTree& tree, const DetectorModel& detector,
                          PlacePrior prior, const PlaceModel& place, const Observation& z);

}  // namespace fabmap
