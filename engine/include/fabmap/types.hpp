#pragma once
// Basic vocabulary of the engine: word ids, observations and the error type.

#include <array>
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

// No word: a feature without a second-nearest word (kNoWord as WordFeature::second).
inline constexpr WordId kNoWord = 0xFFFFFFFFu;

// A feature's descriptor in 128 bits (SignatureProjection, descriptor_signature.hpp). Bit b:
// on which side of hyperplane b the descriptor lies; the Hamming distance of two signatures
// estimates the angle between their descriptors (Charikar 2002: a random hyperplane separates
// two vectors with probability angle / pi).
using Signature = std::array<std::uint64_t, 2>;

// Always inlined, so that a caller compiled for the POPCNT instruction
// ([[gnu::target("popcnt")]], the signature pairing's hot loop) counts with it; x86-64's
// baseline has no POPCNT, and an out-of-line count calls libgcc's __popcountdi2.
[[gnu::always_inline]] inline int hammingDistance(const Signature& a, const Signature& b) {
  return __builtin_popcountll(a[0] ^ b[0]) + __builtin_popcountll(a[1] ^ b[1]);
}

// One kept feature of an image: its word and where it was seen, in pixels of the image the
// features were extracted from (after scaling to the model's image size). `second` is the
// next nearest word to the feature's descriptor (kNoWord when unknown: producers before
// session 24): a descriptor near the boundary of two words lands in either on another visit,
// so geometric verification may pair features through it (VerificationOptions::secondWords).
// It is never one of the observation's words by necessity, and never equals `word`.
struct WordFeature {
  WordId word = 0;
  float x = 0.0f, y = 0.0f;
  WordId second = kNoWord;
  Signature signature{};  // meaningful when the observation hasSignatures
  bool operator==(const WordFeature&) const = default;
};

// The features behind an observation, for geometric verification of loop closures. Empty
// (no features, size 0 x 0) when the producer sent words only: such an observation is
// scored as usual and its loop closures are unverified.
struct ObservationFeatures {
  std::uint32_t width = 0, height = 0;  // of the image the positions are in
  std::vector<WordFeature> features;    // one per kept keypoint, in any order
  // Whether each feature carries its descriptor's signature (producers before session 26, and
  // features computed elsewhere without one, do not): verification then matches by words.
  bool hasSignatures = false;
  bool empty() const { return features.empty(); }
  bool operator==(const ObservationFeatures&) const = default;
};

// Every error the engine reports to a user: the message says what is wrong and where.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Throws Error naming `context` when `z` is unsorted, has duplicates or an id >= V.
void validateObservation(const Observation& z, std::uint32_t vocabularySize,
                         std::string_view context);

// Throws Error naming `context` when `f` is not a valid set of features: a feature's word >= V,
// a second word >= V (other than kNoWord) or equal to its word, a position outside [0, width) x
// [0, height), a size of 0 or above 65,536 with features, or more than `maxFeatures` features (0
// = no limit). A feature's word need not be among the observation's words: features found for
// the check alone are not words (FeatureOptions::verificationContrast).
void validateFeatures(const ObservationFeatures& f, std::uint32_t vocabularySize,
                      std::size_t maxFeatures, std::string_view context);

// Sorts `z` and checks it. Duplicates and ids >= V are errors (they mean the producer is
// confused about the vocabulary), not something to silently repair.
Observation normalizedObservation(std::vector<WordId> z, std::uint32_t vocabularySize,
                                  std::string_view context);

}  // namespace fabmap
