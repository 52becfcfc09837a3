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

Observation normalizedObservation(std::vector<WordId> z, std::uint32_t vocabularySize,
                                  std::string_view context) {
  std::sort(z.begin(), z.end());
  validateObservation(z, vocabularySize, context);
  return z;
}

}  // namespace fabmap
