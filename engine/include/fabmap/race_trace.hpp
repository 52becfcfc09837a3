#pragma once
// The bail-out race made visible (the paper's Fig. 2): the partial log-likelihood of
// hypotheses against the number of features considered, in information-gain or random
// order over ALL V words, with the discard threshold (leader - Delta_n - C). Dense and
// exact, O(V x hypotheses): a diagnostic, not the production search.

#include <cstdint>
#include <vector>

#include "fabmap/bailout_search.hpp"
#include "fabmap/observation_model.hpp"
#include "fabmap/place_model.hpp"

namespace fabmap {

struct RaceTrace {
  std::vector<WordId> order;                 // features in the order considered
  std::vector<std::vector<double>> partial;  // per traced hypothesis: D_n for n = 0..V
  std::vector<double> threshold;             // leader_n - Delta_n - C, n = 0..V
  std::vector<std::size_t> discardedAt;      // per traced hypothesis: first n below it, or V
  std::vector<double> finalLogLikelihood;    // of every hypothesis
};

// `traced`: indices into `hypotheses` to record.
RaceTrace traceRace(const ObservationModel& model, const std::vector<PlaceModel>& hypotheses,
                    const Observation& z, const BailoutOptions& options,
                    const std::vector<std::size_t>& traced);

}  // namespace fabmap
