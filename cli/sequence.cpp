#include "sequence.hpp"

#include <fmt/format.h>
#include <chrono>

#include "fabmap/image_folder.hpp"
#include "fabmap/progress.hpp"
#include "fabmap/word_file.hpp"

namespace fabmap::cli {

ImageSequence quantizeImages(const Model& model, const std::string& folder,
                             const std::vector<std::string>& extensions,
                             const std::vector<std::filesystem::path>& exclude) {
  if (!model.vocabulary) {
    throw Error(
        "this model has no vocabulary (it was trained from a word file): give the "
        "sequence as --words FILE");
  }
  const auto images = listImages(folder, extensions, exclude);
  ImageSequence seq;
  ProgressBar bar("quantizing", images.size());
  double totalMs = 0;
  for (std::size_t i = 0; i < images.size(); ++i) {
    const cv::Mat grey = loadGreyImage(images[i]);
    const auto start = std::chrono::steady_clock::now();
    Vocabulary::ImageWords described = model.vocabulary->describeImage(grey);
    seq.observations.push_back(std::move(described.words));
    seq.features.push_back(std::move(described.features));
    totalMs +=
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    seq.names.push_back(images[i].filename().string());
    bar.update(i + 1);
  }
  seq.meanQuantizeMs = images.empty() ? 0.0 : totalMs / static_cast<double>(images.size());
  return seq;
}

ImageSequence everyNth(ImageSequence sequence, std::size_t stride, std::size_t offset) {
  const std::size_t n = sequence.observations.size();
  if (stride == 0) throw Error("--stride 0 keeps no image: give 1 or more");
  if (stride == 1 && offset == 0) return sequence;
  if (offset >= stride || offset >= n)
    throw Error(fmt::format("--stride-offset {} is not below the stride {} and the {} images",
                            offset, stride, n));
  ImageSequence kept;
  kept.meanQuantizeMs = sequence.meanQuantizeMs;
  for (std::size_t k = offset; k < n; k += stride) {  // features: one entry per observation
    kept.names.push_back(std::move(sequence.names[k]));
    kept.observations.push_back(std::move(sequence.observations[k]));
    kept.features.push_back(std::move(sequence.features[k]));
  }
  return kept;
}

ImageSequence readWordSequence(const Model& model, const std::string& wordFile,
                               const std::string& featureFile) {
  WordData data = readWordFile(wordFile);
  if (data.vocabularySize != model.vocabularySize()) {
    throw Error(fmt::format("word file '{}' is for V = {} words, the model has V = {}", wordFile,
                            data.vocabularySize, model.vocabularySize()));
  }
  ImageSequence seq;
  if (!featureFile.empty()) {
    seq.features = readFeatureFile(featureFile, data);
  } else {
    seq.features.resize(data.observations.size());
  }
  seq.observations = std::move(data.observations);
  for (std::size_t i = 0; i < seq.observations.size(); ++i)
    seq.names.push_back(fmt::format("line {}", i + 2));
  return seq;
}

}  // namespace fabmap::cli
