#pragma once
// A trained model (vocabulary, Chow-Liu tree, sampling set, parameters) and its file.
//
// File layout: an envelope of 32 bytes, then a serialized fabmap.proto.Model (idl/model.proto):
//   "FABMAPMD" | u32 envelope version | u32 0 | u64 payload bytes | u64 FNV-1a 64 of payload
// (little endian). A missing, truncated, corrupted or foreign file is a clear Error.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "fabmap/chow_liu_tree.hpp"
#include "fabmap/geometric_verification.hpp"
#include "fabmap/location_filter.hpp"
#include "fabmap/observation_model.hpp"
#include "fabmap/vocabulary.hpp"

namespace fabmap {

struct ModelParameters {
  DetectorModel detector;
  PlacePrior placePrior = PlacePrior::Marginal;
  FilterParameters filter;
  VerificationOptions verification;
};

// Parameters given at run time (command line, server configuration) over a model's own:
// each one set replaces the model's value.
struct ParameterOverrides {
  std::optional<double> pTruePositive, pFalsePositive, pNew, motionWeight, neighbourBias,
      loopThreshold, epsilon, margin;
  std::optional<std::string> placePrior, newPlace, method, bound, order, verify, verifyGate;
  std::optional<std::uint32_t> excludeRecent, samples, minInliers, verifyTop, consistentMinInliers,
      consistentSteps;
  std::optional<double> ransacThreshold, maxFalseAlarms, consistentMaxFalseAlarms, tightFitFactor,
      signatureRatio, gateThreshold;
  std::optional<std::uint32_t> nearPast;
  std::optional<bool> bestOfPassing;
  std::optional<bool> mutualSignatures;  // VerificationOptions::mutualSignatures
  std::optional<std::uint64_t> samplesSeed;
  std::optional<bool> alwaysRace;
  std::optional<bool> learnWhenToRace;  // BailoutOptions::learnWhenToRace
  std::optional<bool> exactLeaderCut;   // BailoutOptions::exactLeaderCut
  std::optional<bool> secondWords;      // VerificationOptions::secondWords

  // `parameters` with the overrides applied; throws Error naming an invalid result.
  ModelParameters applyTo(ModelParameters parameters) const;
};

struct Model {
  std::optional<Vocabulary> vocabulary;  // absent when trained from word files
  ChowLiuTree tree;
  std::vector<Observation> samplingSet;
  ModelParameters parameters;
  std::string description;

  std::uint32_t vocabularySize() const { return tree.size(); }
};

// Writes atomically (a temporary file renamed into place), so a crash never leaves a
// half-written model under `path`.
void saveModel(const Model& model, const std::filesystem::path& path);
Model loadModel(const std::filesystem::path& path);

std::uint64_t fnv1a64(const void* data, std::size_t size);

// The model as a fabmap.proto.Model payload (what a model file and a database hold), and back.
std::string serializeModel(const Model& model);
Model parseModel(std::string_view payload, const std::string& where);  // throws Error

// The model's content hash (FNV-1a 64 of its payload): the vocabulary id by which clients,
// servers and databases check that word ids mean the same thing to all of them.
std::uint64_t modelId(const Model& model);
std::string formatModelId(std::uint64_t id);  // 16 hex digits

}  // namespace fabmap
