#pragma once
// Basic vocabulary of the engine: word ids, observations and the error type.

#include <cstdint>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace fabmap {

// Visual word id, 0-based. 32-bit everywhere so vocabularies beyond 65,535 words work.
using WordId = std::uint32_t;

// The words present in one image: sorted ascending, no duplicates, every id < V.
// Every function taking an Observation relies on that invariant; validateObservation
// checks it at the boundaries (files, the network).
using Observation = std::vector<WordId>;

// Every error the engine reports to a user: the message says what is wrong and where.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Throws Error naming `context` when `z` is unsorted, has duplicates or an id >= V.
void validateObservation(const Observation& z, std::uint32_t vocabularySize,
                         std::string_view context);

// Sorts `z` and checks it. Duplicates and ids >= V are errors (they mean the producer is
// confused about the vocabulary), not something to silently repair.
Observation normalizedObservation(std::vector<WordId> z, std::uint32_t vocabularySize,
                                  std::string_view context);

}  // namespace fabmap
