// fabmap train: vocabulary (from images), Chow-Liu tree and sampling set -> model file.

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <sys/resource.h>
#include <chrono>

#include "commands.hpp"
#include "fabmap/image_folder.hpp"
#include "fabmap/model_io.hpp"
#include "fabmap/progress.hpp"
#include "fabmap/word_file.hpp"
#include "parameters.hpp"

namespace fabmap::cli {

namespace {

struct TrainOptions {
  std::string images, words, out, wordsOut, detector = "sift", quantizer = "auto";
  std::uint32_t vocabularySize = 5000, samplingSet = 0;
  std::uint64_t seed = 1;
  int crops = 0, maxFeatures = 500, maxImageSize = 640, iterations = 10;
  std::size_t maxDescriptors = 200000;
  double minDescriptorsPerWord = 10;
  double verificationContrast = -1.0;  // < 0: kDefaultVerificationContrast with sift, 0 with orb
  int verificationBelow = kDefaultVerificationBelow;
  double smoothing = 0.5;
  std::vector<std::string> extensions;
  ParameterOptions parameters;
};

double peakRssMiB() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_maxrss / 1024.0;
}

void train(const TrainOptions& o) {
  Model model;
  std::vector<Observation> observations;
  std::uint32_t v = 0;
  if (!o.images.empty()) {
    const auto images = listImages(o.images, o.extensions);
    ImageTrainingOptions t;
    t.vocabularySize = o.vocabularySize;
    t.seed = o.seed;
    t.iterations = o.iterations;
    t.features.type = parseFeatureType(o.detector);
    t.features.maxFeatures = o.maxFeatures;
    t.features.maxImageSize = o.maxImageSize;
    t.features.verificationContrast =
        o.verificationContrast >= 0.0
            ? o.verificationContrast
            : (t.features.type == FeatureType::Sift ? kDefaultVerificationContrast : 0.0);
    t.features.verificationBelow = o.verificationBelow;
    t.features.validate();
    t.quantizer = o.quantizer == "auto"
                      ? (o.vocabularySize > 1024 ? Quantizer::Flann : Quantizer::Exact)
                      : parseQuantizer(o.quantizer);
    t.cropsPerImage = o.crops;
    t.maxDescriptors = o.maxDescriptors;
    spdlog::info("training a {}-word {} vocabulary from {} images in '{}'", o.vocabularySize,
                 o.detector, images.size(), o.images);
    t.minDescriptorsPerWord = o.minDescriptorsPerWord;
    ImageTrainingResult r = trainFromImages(images, t);
    observations = std::move(r.observations);
    v = r.vocabulary.size();
    model.vocabulary.emplace(std::move(r.vocabulary));
    model.description = fmt::format(
        "trained on {} images of '{}' ({} training observations with {} crops each), {} "
        "vocabulary of {} words, seed {}",
        images.size(), o.images, observations.size(), o.crops, o.detector, v, o.seed);
  } else {
    WordData data = readWordFile(o.words);
    v = data.vocabularySize;
    observations = std::move(data.observations);
    model.description = fmt::format("trained on the {} observations of word file '{}' (V = {})",
                                    observations.size(), o.words, v);
  }
  if (!o.wordsOut.empty()) writeWordFile(o.wordsOut, WordData{v, observations});

  double words = 0;
  for (const auto& z : observations) words += z.size();
  spdlog::info(
      "learning the Chow-Liu tree over V = {} words from N = {} observations "
      "({:.1f} words each)",
      v, observations.size(), words / std::max<std::size_t>(1, observations.size()));
  const auto start = std::chrono::steady_clock::now();
  ChowLiuOptions co;
  co.smoothing = o.smoothing;
  ProgressBar bar("Chow-Liu tree", v);
  co.progress = [&bar](std::uint64_t done, std::uint64_t) { bar.update(done); };
  model.tree = learnChowLiuTree(observations, v, co);
  bar.finish();
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  spdlog::info("Chow-Liu tree learned in {:.2f} s (peak resident memory so far {:.0f} MiB)",
               seconds, peakRssMiB());

  const std::size_t keep = o.samplingSet == 0
                               ? observations.size()
                               : std::min<std::size_t>(o.samplingSet, observations.size());
  model.samplingSet.assign(observations.begin(),
                           observations.begin() + static_cast<std::ptrdiff_t>(keep));
  model.parameters = o.parameters.applyTo(ModelParameters{});
  saveModel(model, o.out);
  spdlog::info("model written to '{}' (V = {}, sampling set {} observations)", o.out, v,
               model.samplingSet.size());
}

}  // namespace

void addTrainCommand(CLI::App& app) {
  auto o = std::make_shared<TrainOptions>();
  auto* c = app.add_subcommand("train", "train a model: vocabulary, Chow-Liu tree, sampling set");
  auto* images = c->add_option("--images", o->images, "folder of training images");
  auto* words =
      c->add_option("--words", o->words, "word file of training observations (no vocabulary)");
  images->excludes(words);
  words->excludes(images);
  c->add_option("--out", o->out, "model file to write")->required();
  c->add_option("--ext", o->extensions, "image file extensions to read, e.g. --ext jpg")
      ->delimiter(',');
  c->add_option("--words-out", o->wordsOut, "also write the training observations as a word file");
  c->add_option("--vocab-size", o->vocabularySize, "V, words in the vocabulary (images only)")
      ->capture_default_str()
      ->check(CLI::Range(2u, 1000000u));
  c->add_option("--detector", o->detector, "local features: sift or orb")
      ->capture_default_str()
      ->check(CLI::IsMember({"sift", "orb"}));
  c->add_option("--quantizer", o->quantizer,
                "nearest word: exact, flann, or auto (flann above 1024 words)")
      ->capture_default_str()
      ->check(CLI::IsMember({"auto", "exact", "flann"}));
  c->add_option("--seed", o->seed, "seed of k-means and crops")->capture_default_str();
  c->add_option("--crops", o->crops, "random sub-windows per image, as extra training observations")
      ->capture_default_str()
      ->check(CLI::Range(0, 1000));
  c->add_option("--max-features", o->maxFeatures, "strongest features per image, 0 = all")
      ->capture_default_str();
  c->add_option("--verification-contrast", o->verificationContrast,
                fmt::format("SIFT contrast threshold of the features added for the geometric "
                            "check alone, not as words (the words' own is 0.04), given to images "
                            "with fewer than --verification-below word features; 0 = none. "
                            "Default {} with sift, 0 with orb",
                            kDefaultVerificationContrast))
      ->check(CLI::Range(0.0, 0.04));
  c->add_option("--verification-below", o->verificationBelow,
                "images with fewer word features than this get the features for the check")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000000));
  c->add_option("--max-image-size", o->maxImageSize,
                "scale images so the longer side is at most this")
      ->capture_default_str();
  c->add_option("--kmeans-iterations", o->iterations, "Lloyd iterations")->capture_default_str();
  c->add_option("--max-descriptors", o->maxDescriptors, "descriptors sampled for k-means, 0 = all")
      ->capture_default_str();
  c->add_option("--min-descriptors-per-word", o->minDescriptorsPerWord,
                "refuse to cluster fewer training descriptors per word than this (a word made "
                "of one or two descriptors is noise); 0 allows any")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1e6));
  c->add_option("--smoothing", o->smoothing, "pseudo-count per cell of the pairwise tables")
      ->capture_default_str();
  c->add_option("--sampling-set", o->samplingSet,
                "training observations kept as the new-place sampling set, 0 = all")
      ->capture_default_str();
  o->parameters.addTo(*c);
  c->callback([o, images, words] {
    if (images->count() == 0 && words->count() == 0)
      throw Error("train needs --images DIR or --words FILE");
    train(*o);
  });
}

}  // namespace fabmap::cli
