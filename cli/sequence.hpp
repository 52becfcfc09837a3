#pragma once
// Loading a sequence of observations from images or a word file, for a given model.

#include <filesystem>
#include <string>
#include <vector>

#include "fabmap/model_io.hpp"

namespace fabmap::cli {

struct ImageSequence {
  std::vector<std::string> names;  // file names, or "line N" for word files
  std::vector<Observation> observations;
  // Per observation (same length): its features for geometric verification, empty for word
  // files without a feature file.
  std::vector<ObservationFeatures> features;
  double meanQuantizeMs = 0.0;  // feature extraction and quantization, per image
};

// Throws Error when the model has no vocabulary or an image cannot be read.
ImageSequence quantizeImages(const Model& model, const std::string& folder,
                             const std::vector<std::string>& extensions = {},
                             const std::vector<std::filesystem::path>& exclude = {});
// Observations offset, offset + stride, ... of `sequence` (a lower frame rate), their names
// and features with them. Throws Error when stride is 0 or offset is not below the stride and
// the sequence's length.
ImageSequence everyNth(ImageSequence sequence, std::size_t stride, std::size_t offset);
// Throws Error when the file is malformed or its V differs from the model's. `featureFile`
// (optional) is the word file's companion (word_file.hpp).
ImageSequence readWordSequence(const Model& model, const std::string& wordFile,
                               const std::string& featureFile = {});

}  // namespace fabmap::cli
