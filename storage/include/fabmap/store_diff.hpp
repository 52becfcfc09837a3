#pragma once
// Compares two place databases record by record (`fabmap db diff`): what a primary and its
// standby must agree on after replication (server/include/fabmap/replication.hpp).

#include <cstddef>
#include <string>
#include <vector>

#include "fabmap/place_store.hpp"

namespace fabmap {

struct StoreDiff {
  std::vector<std::string> differences;  // the first `limit`, each naming its record
  std::size_t count = 0;                 // differences in all
  RecordCounts a, b;
  bool equal() const { return count == 0; }
};

// The model id; every place (creator, observation count, word counts); every observation
// (words, features, the robot's stamp, log index, and the answer it got: decision, place,
// posteriors, top places, geometric checks); every robot (last sequence, count, filter state).
// Not compared, as replicas differ in them by nature: times of receipt and of record updates,
// and compute times. Memory: one hash per record of `a`.
StoreDiff diffStores(const PlaceStore& a, const PlaceStore& b, std::size_t limit = 20);

}  // namespace fabmap
