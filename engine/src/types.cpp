#include "fabmap/types.hpp"

#include <fmt/format.h>
#include <algorithm>

namespace fabmap {

void validateObservation(const Observation& z, std::uint32_t vocabularySize,
                         std::string_view context) {
  for (std::size_t i = 0; i < z.size(); ++i) {
    if (z[i] >= vocabularySize) {
      throw Error(fmt::format("{}: word id {} is out of range (vocabulary has {} words, ids 0..{})",
                              context, z[i], vocabularySize, vocabularySize - 1));
    }
    if (i > 0 && z[i] <= z[i - 1]) {
      if (z[i] == z[i - 1]) throw Error(fmt::format("{}: word id {} appears twice", context, z[i]));
      throw Error(fmt::format("{}: word ids are not sorted (at {})", context, z[i]));
    }
  }
}

void validateFeatures(const ObservationFeatures& f, std::uint32_t vocabularySize,
                      std::size_t maxFeatures, std::string_view context) {
  if (f.features.empty()) return;
  if (maxFeatures > 0 && f.features.size() > maxFeatures) {
    throw Error(fmt::format("{}: {} features, at most {} are allowed", context, f.features.size(),
                            maxFeatures));
  }
  constexpr std::uint32_t kMaxSide = 65536;
  if (f.width == 0 || f.height == 0 || f.width > kMaxSide || f.height > kMaxSide) {
    throw Error(fmt::format("{}: features in an image of {} x {} pixels (each side 1..{})", context,
                            f.width, f.height, kMaxSide));
  }
  for (std::size_t i = 0; i < f.features.size(); ++i) {
    const WordFeature& w = f.features[i];
    if (w.word >= vocabularySize) {
      throw Error(
          fmt::format("{}: feature {} has word id {}, out of range (vocabulary has {} words)",
                      context, i, w.word, vocabularySize));
    }
    if (w.second != kNoWord && (w.second >= vocabularySize || w.second == w.word)) {
      throw Error(fmt::format(
          "{}: feature {} has second word {}, {} (vocabulary has {} words)", context, i, w.second,
          w.second == w.word ? "the same as its word" : "out of range", vocabularySize));
    }
    // Written as a negation so that NaN positions fail too.
    if (!(w.x >= 0.0f && w.x < static_cast<float>(f.width) && w.y >= 0.0f &&
          w.y < static_cast<float>(f.height))) {
      throw Error(fmt::format("{}: feature {} at ({}, {}) is outside the {} x {} image", context, i,
                              w.x, w.y, f.width, f.height));
    }
  }
}

Observation normalizedObservation(std::vector<WordId> z, std::uint32_t vocabularySize,
                                  std::string_view context) {
  std::sort(z.begin(), z.end());
  validateObservation(z, vocabularySize, context);
  return z;
}

}  // namespace fabmap
