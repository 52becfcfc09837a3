#pragma once
// Visual vocabulary: local features, k-means clustering and nearest-word quantization
// (ALGORITHM.md section 1).

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "fabmap/descriptor_signature.hpp"
#include "fabmap/types.hpp"

namespace cv::flann {
class Index;
}

namespace fabmap {

enum class FeatureType { Sift, Orb };
FeatureType parseFeatureType(const std::string& name);  // "sift" | "orb"
std::string toString(FeatureType type);

enum class Quantizer {
  Exact,  // brute-force nearest centre
  Flann,  // FLANN randomized kd-trees (4 trees, 64 checks): approximate, much faster
};
Quantizer parseQuantizer(const std::string& name);  // "exact" | "flann"
std::string toString(Quantizer quantizer);

// A quarter of the words' threshold (Lowe's 0.04, OpenCV's default), for images with fewer than 100
// of the words' features: docs/RESULTS.md, "Features for the check alone", says why.
inline constexpr double kDefaultVerificationContrast = 0.01;
inline constexpr int kDefaultVerificationBelow = 100;

struct FeatureOptions {
  FeatureType type = FeatureType::Sift;
  int maxFeatures = 500;   // strongest features kept per image (0 = all)
  int maxImageSize = 640;  // longer side is scaled down to this first (0 = keep)
  // SIFT only. When > 0, an image with fewer than `verificationBelow` of the words' features gets
  // the features the detector finds at this lower contrast threshold (OpenCV's default, which
  // the words use, is 0.04), after the words' own and up to maxFeatures in all, for the geometric
  // check alone: they are not words of the observation. Texture-poor and blurred images hold too
  // few features of full contrast to verify, while weak features in the words make FAB-MAP rank
  // worse; added to images that already verify, they let the scene a robot approaches pass as a
  // return (docs/RESULTS.md, "Features for the check alone"). 0: the check uses the words'
  // features (models trained before session 29).
  double verificationContrast = 0.0;
  int verificationBelow = 0;  // >= 1 with a verification contrast
  void validate() const;      // throws Error

  // These settings without the features for the check: what the observation's words, training
  // and a picture of shared words are made from.
  FeatureOptions wordsOnly() const {
    FeatureOptions words = *this;
    words.verificationContrast = 0.0;
    return words;
  }
};

// The feature settings as a model file and the Vocabulary topic store them (unsigned, the
// detector by name), checked as validate() does and for counts beyond 10^6: throws Error naming
// the bad one. Models and servers written before a field existed store 0 for it.
FeatureOptions storedFeatureOptions(const std::string& detector, std::uint32_t maxFeatures,
                                    std::uint32_t maxImageSize, double verificationContrast,
                                    std::uint32_t verificationBelow);

struct ImageFeatures {
  std::vector<cv::Point2f> points;  // in the scaled image
  cv::Size size;                    // of the scaled image
  cv::Mat descriptors;              // CV_32F, one row per point; ORB bits unpacked to 0/1
  // The first `wordFeatures` points are the words' (FeatureOptions::maxFeatures strongest at the
  // detector's own threshold); the others are for the check alone (verificationContrast).
  std::size_t wordFeatures = 0;
};

// Detects and describes features in an 8-bit grey image: at most options.maxFeatures of them
// (the strongest; detectors can return a few more on ties, which are cut here), then, with
// options.verificationContrast, the strongest of the weaker ones up to maxFeatures in all.
ImageFeatures extractFeatures(const cv::Mat& grey, const FeatureOptions& options);

class Vocabulary {
 public:
  // `centers`: CV_32F, one row per word.
  Vocabulary(FeatureOptions features, cv::Mat centers, Quantizer quantizer);

  std::uint32_t size() const { return static_cast<std::uint32_t>(centers_.rows); }
  int dimension() const { return centers_.cols; }
  const FeatureOptions& features() const { return features_; }
  const cv::Mat& centers() const { return centers_; }
  Quantizer quantizer() const { return quantizer_; }

  // The nearest word of each descriptor row. Not safe to call concurrently (FLANN).
  std::vector<WordId> nearestWords(const cv::Mat& descriptors) const;
  // The set of words present among `descriptors`.
  Observation quantize(const cv::Mat& descriptors) const;
  // Features of a grey image, quantized (the words' features only: no verification features).
  Observation wordsOfImage(const cv::Mat& grey) const;
  // The same, with each kept feature's word, its second-nearest word, its position and its
  // descriptor's signature (geometric verification), the verification features included
  // (FeatureOptions::verificationContrast): their words need not be among the observation's.
  // The words are exactly wordsOfImage's.
  struct ImageWords {
    Observation words;
    ObservationFeatures features;
  };
  ImageWords describeImage(const cv::Mat& grey) const;

 private:
  FeatureOptions features_;
  cv::Mat centers_;
  Quantizer quantizer_;
  std::shared_ptr<cv::flann::Index> index_;
  std::shared_ptr<const SignatureProjection> signatures_;
};

using ProgressFn = std::function<void(std::uint64_t done, std::uint64_t total)>;

struct KMeansOptions {
  std::uint32_t clusters = 1000;
  std::uint64_t seed = 1;
  int iterations = 10;
  Quantizer assignment = Quantizer::Flann;  // how points are assigned each iteration
  ProgressFn progress;
};

// Lloyd's k-means with k-means++ seeding (on a subsample when the data are large), seeded
// and deterministic. Empty clusters are re-seeded with random points. Throws Error when
// there are fewer rows than clusters.
cv::Mat kmeansCenters(const cv::Mat& data, const KMeansOptions& options);

struct ImageTrainingOptions {
  std::uint32_t vocabularySize = 1000;
  std::uint64_t seed = 1;
  int iterations = 10;
  FeatureOptions features;
  Quantizer quantizer = Quantizer::Flann;
  // Besides the whole image, this many random sub-windows (4:3, 40-80% of the width) of
  // each training image become training observations: the Chow-Liu tree needs many more
  // observations than a photo collection has images.
  int cropsPerImage = 0;
  // Descriptors used for k-means, sampled uniformly when there are more (0 = all).
  std::size_t maxDescriptors = 200000;
  // Training refuses fewer descriptors per word than this (0 = any): k-means on one or two
  // descriptors per centre makes words that no later image reproduces. Below three times it,
  // training warns.
  double minDescriptorsPerWord = 10;
};

struct ImageTrainingResult {
  Vocabulary vocabulary;
  std::vector<Observation> observations;  // training observations, for the tree and samples
  std::size_t descriptors = 0;
};

// Builds a vocabulary from training images and quantizes them. Throws Error on unreadable
// images or too few descriptors per word (minDescriptorsPerWord) for the vocabulary size.
ImageTrainingResult trainFromImages(const std::vector<std::filesystem::path>& images,
                                    const ImageTrainingOptions& options);

}  // namespace fabmap
