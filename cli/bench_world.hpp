#pragma once
// What the storage and service benchmarks share: a model for a synthetic world, and the map
// change that records one of its observations as a new place.

#include <string>

#include "fabmap/model_io.hpp"
#include "fabmap/place_store.hpp"
#include "fabmap/synthetic.hpp"

namespace fabmap::cli {

// The world's tree over V words (learned from its training observations), its first
// `samples` training observations as the sampling set, D_t 0.39, D_f 0, `method`.
Model worldModel(const World& world, std::uint32_t vocabularySize, std::size_t samples,
                 LikelihoodMethod method, const std::string& description);

// `z` as place `id`, made by `robot` at sequence number `sequence` (also its history index):
// the records a surveying robot that never revisits would write.
MapChange newPlaceChange(const std::string& robot, PlaceId id, const Observation& z,
                         std::uint64_t sequence);

}  // namespace fabmap::cli
