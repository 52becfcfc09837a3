#pragma once
// Binary signatures of local descriptors: a feature's descriptor in 128 bits, kept with its
// word and position so that geometric verification can match features whose words differ.

#include <vector>

#include <opencv2/core.hpp>

#include "fabmap/types.hpp"

namespace fabmap {

// The hyperplanes of a vocabulary: kBits orthonormal directions, drawn from a fixed seed, each
// through the median of the word centres' projections on it, so that every bit splits the
// descriptors about evenly. A function of the centres alone: the same vocabulary gives the
// same signatures on every machine (the map server, a robot's client, the `words` command).
class SignatureProjection {
 public:
  static constexpr int kBits = 128;
  // `centers`: CV_32F, one row per word, at least kBits columns. Throws Error otherwise.
  explicit SignatureProjection(const cv::Mat& centers);
  Signature of(const float* descriptor) const;
  // One signature per row of CV_32F `descriptors` (of the centres' width).
  std::vector<Signature> of(const cv::Mat& descriptors) const;

 private:
  int dimension_ = 0;
  std::vector<float> directions_;  // kBits rows of dimension_
  std::vector<float> offsets_;     // each direction's median over the centres
};

}  // namespace fabmap
