#include "fabmap/place_model.hpp"

#include <algorithm>

namespace fabmap {

void PlaceModel::add(const Observation& z) {
  std::vector<WordCount> merged;
  merged.reserve(counts.size() + z.size());
  auto c = counts.begin();
  auto w = z.begin();
  while (c != counts.end() || w != z.end()) {
    if (w == z.end() || (c != counts.end() && c->word < *w)) {
      merged.push_back(*c++);
    } else if (c == counts.end() || *w < c->word) {
      merged.push_back({*w++, 1});
    } else {
      merged.push_back({c->word, c->count + 1});
      ++c;
      ++w;
    }
  }
  counts = std::move(merged);
  ++observations;
}

std::uint32_t PlaceModel::countOf(WordId q) const {
  auto it = std::lower_bound(counts.begin(), counts.end(), q,
                             [](const WordCount& c, WordId w) { return c.word < w; });
  return it != counts.end() && it->word == q ? it->count : 0;
}

PlaceModel placeFromObservation(const Observation& z) {
  PlaceModel p;
  p.add(z);
  return p;
}

}  // namespace fabmap
