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

// The companion of a word file: each image's features (word, second-nearest word and
// position), so that features computed elsewhere can be verified geometrically.
//   line 1: "fabmap-features 2 N"
//   then N lines, one per image in the word file's order:
//     "WIDTH HEIGHT  w s x y  w s x y ..." (image size in pixels, then per feature: word id,
//     second-nearest word id or -1 when unknown, column, row); "0 0" is an image without
//     features (unverifiable).
// Version 1 files ("fabmap-features 1 N", triples "w x y") are read too: no second words.
// Files are always written as version 2.
// readFeatureFile checks each line against its observation (validateFeatures) and throws
// Error naming the file and line.
std::vector<ObservationFeatures> readFeatureFile(const std::string& path, const WordData& words);
void writeFeatureFile(const std::string& path, const std::vector<ObservationFeatures>& features);

}  // namespace fabmap
