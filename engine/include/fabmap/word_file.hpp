#pragma once
// The plain word-occurrence format other tools can read and write:
//   line 1: "V N" (vocabulary size, number of observations)
//   then N lines, one per image in sequence order: its present word ids, 0-based,
//   separated by spaces (an empty line is an image with no words).
// Ids may come in any order; each must be < V and appear once per line.

#include <string>
#include <vector>

#include "fabmap/types.hpp"

namespace fabmap {

struct WordData {
  std::uint32_t vocabularySize = 0;
  std::vector<Observation> observations;  // sorted, per the Observation invariant
};

// Throws Error naming the file and line for anything malformed.
WordData readWordFile(const std::string& path);
void writeWordFile(const std::string& path, const WordData& data);

}  // namespace fabmap
