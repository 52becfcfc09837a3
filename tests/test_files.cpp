// Files: models, word files, ground truth and image folders, good and bad.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "fabmap/evaluation.hpp"
#include "fabmap/image_folder.hpp"
#include "fabmap/model_io.hpp"
#include "fabmap/vocabulary.hpp"
#include "fabmap/word_file.hpp"
#include "test_support.hpp"

namespace fabmap {
namespace {

namespace fs = std::filesystem;

class TempDir {
 public:
  TempDir() {
    path_ = fs::temp_directory_path() /
            ("fabmap-test-" + std::to_string(::getpid()) + "-" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() { fs::remove_all(path_); }
  fs::path operator/(const std::string& name) const { return path_ / name; }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

void writeText(const fs::path& p, const std::string& text) {
  std::ofstream(p, std::ios::binary) << text;
}

std::string readBytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

template <typename F>
std::string errorOf(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

Model sampleModel(bool withVocabulary) {
  std::mt19937_64 rng(3);
  Model m;
  m.tree = testing::randomTree(64, rng);
  m.samplingSet = sampleObservations(m.tree, 20, rng);
  m.parameters.detector = {0.4, 0.01};
  m.parameters.placePrior = PlacePrior::Corrected;
  m.parameters.filter.pNew = 0.8;
  m.parameters.filter.excludeRecent = 7;
  m.parameters.filter.newPlace = NewPlaceMethod::MeanField;
  m.parameters.verification.consistentMinInliers = 14;
  m.parameters.verification.consistentSteps = 2;
  m.parameters.verification.maxFalseAlarms = 0.25;
  m.parameters.verification.consistentMaxFalseAlarms = 40.0;
  m.parameters.verification.top = 7;
  m.description = "test model";
  if (withVocabulary) {
    cv::Mat centers(64, 128, CV_32F);
    cv::randu(centers, 0, 1);
    m.vocabulary.emplace(FeatureOptions{}, centers, Quantizer::Exact);
  }
  return m;
}

TEST(ModelFile, RoundTrips) {
  TempDir dir;
  for (bool vocab : {false, true}) {
    const Model m = sampleModel(vocab);
    saveModel(m, dir / "m.fabmap");
    const Model back = loadModel(dir / "m.fabmap");
    EXPECT_EQ(back.tree.parent, m.tree.parent);
    EXPECT_EQ(back.tree.marginal, m.tree.marginal);
    EXPECT_EQ(back.tree.givenParent0, m.tree.givenParent0);
    EXPECT_EQ(back.tree.givenParent1, m.tree.givenParent1);
    EXPECT_EQ(back.samplingSet, m.samplingSet);
    EXPECT_EQ(back.parameters.detector.falsePositive, 0.01);
    EXPECT_EQ(back.parameters.placePrior, PlacePrior::Corrected);
    EXPECT_EQ(back.parameters.filter.excludeRecent, 7u);
    EXPECT_EQ(back.parameters.filter.newPlace, NewPlaceMethod::MeanField);
    EXPECT_EQ(back.parameters.verification.consistentMinInliers, 14u);
    EXPECT_EQ(back.parameters.verification.consistentSteps, 2u);
    EXPECT_EQ(back.parameters.verification.maxFalseAlarms, 0.25);
    EXPECT_EQ(back.parameters.verification.consistentMaxFalseAlarms, 40.0);
    EXPECT_EQ(back.parameters.verification.top, 7u);
    EXPECT_EQ(back.parameters.verification.gate, VerificationGate::Revisit);  // the default
    EXPECT_TRUE(back.parameters.verification.secondWords);                    // the default
    EXPECT_EQ(back.parameters.verification.tightFitFactor, 1e-3);             // the default
    EXPECT_EQ(back.description, "test model");
    ASSERT_EQ(back.vocabulary.has_value(), vocab);
    if (vocab) {
      EXPECT_EQ(cv::norm(back.vocabulary->centers(), m.vocabulary->centers()), 0.0);
    }
  }
}

TEST(ModelFile, AModelFromBeforeTemporalConsistencyKeepsItsIdAndHasNone) {
  // Written by the release before temporal consistency (tests/data): its databases name it
  // by the hash of its payload, which reading and writing it again must reproduce.
  const std::filesystem::path file =
      std::filesystem::path(FABMAP_TEST_DATA) / "model-before-consistency.fabmap";
  std::ifstream in(file, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ASSERT_GT(bytes.size(), 32u);
  const std::uint64_t payloadHash = fnv1a64(bytes.data() + 32, bytes.size() - 32);  // 32: envelope
  const Model m = loadModel(file);
  EXPECT_EQ(modelId(m), payloadHash);
  EXPECT_EQ(m.parameters.verification.consistentMinInliers, 0u);
  EXPECT_EQ(m.parameters.verification.consistentSteps, 0u);
  EXPECT_EQ(m.parameters.verification.maxFalseAlarms, 0.0);  // no chance bar: replays as stored
  EXPECT_EQ(m.parameters.verification.consistentMaxFalseAlarms, 0.0);
  // Its checks are gated on the candidates' posterior, as when it was written, by words alone.
  EXPECT_EQ(m.parameters.verification.gate, VerificationGate::Candidates);
  EXPECT_FALSE(m.parameters.verification.secondWords);
  EXPECT_EQ(m.parameters.verification.tightFitFactor, 0.0);  // no pass by a tight fit
  // No signatures, near past, best of passing or cross-check: fields it never wrote read off.
  EXPECT_EQ(m.parameters.verification.signatureRatio, 0.0);
  EXPECT_EQ(m.parameters.verification.nearPast, 0u);
  EXPECT_FALSE(m.parameters.verification.bestOfPassing);
  EXPECT_FALSE(m.parameters.verification.mutualSignatures);
  EXPECT_EQ(m.parameters.verification.gateThreshold, 0.0);
  EXPECT_TRUE(m.parameters.verification.enabled());
}

TEST(ModelFile, TheGateIsStoredAndAnOverrideReplacesIt) {
  TempDir dir;
  Model m = sampleModel(false);
  m.parameters.verification.gate = VerificationGate::Candidates;
  saveModel(m, dir / "candidates.fabmap");
  EXPECT_EQ(loadModel(dir / "candidates.fabmap").parameters.verification.gate,
            VerificationGate::Candidates);
  ParameterOverrides o;
  o.verifyGate = "revisit";
  EXPECT_EQ(o.applyTo(m.parameters).verification.gate, VerificationGate::Revisit);
  o.verifyGate = "everything";
  EXPECT_THROW(o.applyTo(m.parameters), Error);
}

TEST(ModelFile, SecondWordsAreStoredAndAnOverrideReplacesThem) {
  TempDir dir;
  Model m = sampleModel(false);
  m.parameters.verification.secondWords = false;
  saveModel(m, dir / "words-only.fabmap");
  const Model back = loadModel(dir / "words-only.fabmap");
  EXPECT_FALSE(back.parameters.verification.secondWords);
  ParameterOverrides o;
  o.secondWords = true;
  EXPECT_TRUE(o.applyTo(back.parameters).verification.secondWords);
}

// A verification setting written to a model reads back as written, including `old`, what
// models from before the setting hold (0: their maps replay as stored); an override replaces
// it, and each of `bad` is refused.
template <typename T>
void expectStoredAndOverridden(T VerificationOptions::*setting,
                               std::optional<T> ParameterOverrides::*override, T stored, T old,
                               T replacement, const std::vector<T>& bad) {
  TempDir dir;
  Model m = sampleModel(false);
  for (const T value : {stored, old}) {
    SCOPED_TRACE(value);
    m.parameters.verification.*setting = value;
    saveModel(m, dir / "m.fabmap");
    EXPECT_EQ(loadModel(dir / "m.fabmap").parameters.verification.*setting, value);
  }
  const ModelParameters back = loadModel(dir / "m.fabmap").parameters;
  ParameterOverrides o;
  o.*override = replacement;
  EXPECT_EQ(o.applyTo(back).verification.*setting, replacement);
  for (const T value : bad) {
    ParameterOverrides b;
    b.*override = value;
    EXPECT_THROW(b.applyTo(back), Error) << value;
  }
}

TEST(ModelFile, TheTightFitFactorIsStoredAndAnOverrideReplacesIt) {
  EXPECT_EQ(sampleModel(false).parameters.verification.tightFitFactor, 1e-3);
  expectStoredAndOverridden(&VerificationOptions::tightFitFactor,
                            &ParameterOverrides::tightFitFactor, 0.5, 0.0, 0.01,
                            {-0.5, 2.0, std::nan("")});
}

// The signature settings are stored; a model written without them (every field 0) reads
// correspondences by words, no near past, the first passing candidate and no cross-check: its
// maps replay.
TEST(ModelFile, TheSignatureSettingsAreStoredAndOverridesReplaceThem) {
  Model m = sampleModel(false);
  EXPECT_EQ(m.parameters.verification.signatureRatio, 0.6);
  EXPECT_EQ(m.parameters.verification.nearPast, 30u);
  EXPECT_TRUE(m.parameters.verification.bestOfPassing);
  EXPECT_TRUE(m.parameters.verification.mutualSignatures);
  {  // all four unset at once, as models from before them hold
    TempDir dir;
    m.parameters.verification.signatureRatio = 0.0;
    m.parameters.verification.nearPast = 0;
    m.parameters.verification.bestOfPassing = false;
    m.parameters.verification.mutualSignatures = false;
    saveModel(m, dir / "old.fabmap");
    const VerificationOptions back = loadModel(dir / "old.fabmap").parameters.verification;
    EXPECT_EQ(back.signatureRatio, 0.0);
    EXPECT_EQ(back.nearPast, 0u);
    EXPECT_FALSE(back.bestOfPassing);
    EXPECT_FALSE(back.mutualSignatures);
  }
  expectStoredAndOverridden(&VerificationOptions::signatureRatio,
                            &ParameterOverrides::signatureRatio, 0.5, 0.0, 0.7,
                            {-0.1, 1.5, std::nan("")});
  expectStoredAndOverridden<std::uint32_t>(&VerificationOptions::nearPast,
                                           &ParameterOverrides::nearPast, 12, 0, 40,
                                           {kNearPastKept + 1});
  expectStoredAndOverridden<bool>(&VerificationOptions::bestOfPassing,
                                  &ParameterOverrides::bestOfPassing, true, false, true, {});
  expectStoredAndOverridden<bool>(&VerificationOptions::mutualSignatures,
                                  &ParameterOverrides::mutualSignatures, true, false, true, {});
}

// The gate threshold is stored; a model written without it (0) gates on the loop threshold,
// so its maps replay. Values outside 0..1 are refused.
TEST(ModelFile, TheGateThresholdIsStoredAndOverridesReplaceIt) {
  EXPECT_EQ(sampleModel(false).parameters.verification.gateThreshold, 1e-3);
  expectStoredAndOverridden(&VerificationOptions::gateThreshold, &ParameterOverrides::gateThreshold,
                            0.25, 0.0, 0.01, {-1e-3, 1.5, std::nan("")});
}

// The contrast threshold of the features for the check alone is a feature-extraction setting:
// stored with the vocabulary (0 in models trained before it: no such features), and a value no
// detector can use is refused when the model is read.
TEST(ModelFile, TheVerificationContrastIsStoredWithTheVocabulary) {
  TempDir dir;
  Model m = sampleModel(true);
  const cv::Mat centers = m.vocabulary->centers().clone();
  EXPECT_EQ(m.vocabulary->features().verificationContrast, 0.0);  // FeatureOptions' default
  saveModel(m, dir / "none.fabmap");
  EXPECT_EQ(loadModel(dir / "none.fabmap").vocabulary->features().verificationContrast, 0.0);

  FeatureOptions options;
  options.verificationContrast = 0.02;
  options.verificationBelow = 100;
  m.vocabulary.emplace(options, centers, Quantizer::Exact);
  saveModel(m, dir / "set.fabmap");
  const FeatureOptions back = loadModel(dir / "set.fabmap").vocabulary->features();
  EXPECT_EQ(back.verificationContrast, 0.02);
  EXPECT_EQ(back.verificationBelow, 100);

  // No vocabulary holds a bad setting (the constructor refuses it), so the stored value is
  // rewritten in the file, and the checksum after it.
  options.verificationContrast = 0.5;
  EXPECT_NE(errorOf([&] {
              (void)Vocabulary(options, centers, Quantizer::Exact);
            }).find("vocabulary: verification contrast 0.5 is outside"),
            std::string::npos);
  const double stored = 0.0312345, bad = 0.5;
  options.verificationContrast = stored;
  m.vocabulary.emplace(options, centers, Quantizer::Exact);
  saveModel(m, dir / "bad.fabmap");
  std::string bytes = readBytes(dir / "bad.fabmap");
  const std::size_t at = bytes.find(std::string(reinterpret_cast<const char*>(&stored), 8));
  ASSERT_NE(at, std::string::npos);
  ASSERT_EQ(bytes.find(std::string(reinterpret_cast<const char*>(&stored), 8), at + 1),
            std::string::npos);
  std::memcpy(bytes.data() + at, &bad, 8);
  constexpr std::size_t kHeader = 32;  // magic, version, length, then the payload's checksum
  const std::uint64_t checksum = fnv1a64(bytes.data() + kHeader, bytes.size() - kHeader);
  for (int i = 0; i < 8; ++i) bytes[24 + i] = static_cast<char>((checksum >> (8 * i)) & 0xff);
  writeText(dir / "bad.fabmap", bytes);
  const std::string error = errorOf([&] { loadModel(dir / "bad.fabmap"); });
  EXPECT_NE(error.find("verification contrast 0.5 is outside"), std::string::npos) << error;

  // The same settings as the Vocabulary topic carries them, and the words' own.
  EXPECT_EQ(storedFeatureOptions("sift", 500, 640, 0.01, 100).verificationBelow, 100);
  EXPECT_NE(errorOf([&] {
              storedFeatureOptions("sift", 500, 640, 0.01, 4000000000u);
            }).find("verification below 4000000000 is outside 1..1000000"),
            std::string::npos);
  EXPECT_NE(errorOf([&] {
              storedFeatureOptions("sift", 2000000, 640, 0, 0);
            }).find("max features 2000000 is outside 0..1000000"),
            std::string::npos);
  EXPECT_NE(
      errorOf([&] { storedFeatureOptions("orb", 500, 640, 0.01, 100); }).find("needs the sift"),
      std::string::npos);
  EXPECT_EQ(storedFeatureOptions("sift", 500, 640, 0.01, 100).wordsOnly().verificationContrast,
            0.0);
}

// Feature files: version 3 carries each feature's second word (-1 = none) and its signature
// (32 hex digits, "-" = none); versions 2 (no signatures, written in sessions 24-25) and 1
// (word x y triples, before session 24) are still read, without them.
TEST(FeatureFile, RoundTripsVersionThreeAndReadsVersionsOneAndTwo) {
  TempDir dir;
  writeText(dir / "w.txt", "10 3\n1 2 3\n\n1\n");
  const WordData words = readWordFile(dir / "w.txt");
  std::vector<ObservationFeatures> f(3);
  f[0] = {64, 48, {{1, 0.5f, 1.25f, 7}, {3, 63.0f, 47.5f, kNoWord}, {2, 10.0f, 10.0f, 9}}};
  f[2] = {64, 48, {{1, 2.0f, 3.0f, kNoWord, {0x0123456789abcdefull, 0xfedcba9876543210ull}}}, true};
  writeFeatureFile((dir / "f.txt").string(), f);
  const std::string text = readBytes(dir / "f.txt");
  EXPECT_EQ(text.substr(0, 20), "fabmap-features 3 3\n");
  EXPECT_NE(text.find("fedcba98765432100123456789abcdef"), std::string::npos) << text;
  EXPECT_EQ(readFeatureFile((dir / "f.txt").string(), words), f);
  writeText(dir / "v1.txt", "fabmap-features 1 3\n64 48 1 0.5 1.25 3 63 47.5\n0 0\n0 0\n");
  const auto v1 = readFeatureFile((dir / "v1.txt").string(), words);
  ASSERT_EQ(v1[0].features.size(), 2u);
  EXPECT_EQ(v1[0].features[1], (WordFeature{3, 63.0f, 47.5f, kNoWord}));
  EXPECT_FALSE(v1[0].hasSignatures);
  EXPECT_TRUE(v1[1].empty());
  writeText(dir / "v2.txt", "fabmap-features 2 3\n64 48 1 7 0.5 1.25\n0 0\n0 0\n");
  const auto v2 = readFeatureFile((dir / "v2.txt").string(), words);
  ASSERT_EQ(v2[0].features.size(), 1u);
  EXPECT_EQ(v2[0].features[0], (WordFeature{1, 0.5f, 1.25f, 7}));
  EXPECT_FALSE(v2[0].hasSignatures);
  auto err = [&](const std::string& text) {
    writeText(dir / "bad.txt", text);
    return errorOf([&] { readFeatureFile((dir / "bad.txt").string(), words); });
  };
  EXPECT_NE(err("fabmap-features 2 3\n64 48 1 0.5 1.25\n0 0\n0 0\n").find("'word second x y'"),
            std::string::npos);
  EXPECT_NE(err("fabmap-features 3 3\n64 48 1 -1 0.5 1.25\n0 0\n0 0\n")
                .find("'word second x y signature'"),
            std::string::npos);
  EXPECT_NE(err("fabmap-features 2 3\n64 48 1 10 0.5 1.25\n0 0\n0 0\n")
                .find("second word 10, out of range"),
            std::string::npos);
  EXPECT_NE(err("fabmap-features 2 3\n64 48 1 1 0.5 1.25\n0 0\n0 0\n").find("the same as its word"),
            std::string::npos);
  EXPECT_NE(err("fabmap-features 2 3\n64 48 1 -2 0.5 1.25\n0 0\n0 0\n").find("-1 = none"),
            std::string::npos);
  EXPECT_NE(err("fabmap-features 3 3\n64 48 1 -1 0.5 1.25 12ab\n0 0\n0 0\n").find("32 hex digits"),
            std::string::npos);
  EXPECT_NE(err("fabmap-features 3 3\n64 48 1 -1 0.5 1.25 0123456789abcdefg123456789abcdef\n0 "
                "0\n0 0\n")
                .find("32 hex digits"),
            std::string::npos);
  EXPECT_NE(err("fabmap-features 3 3\n64 48 1 -1 0.5 1.25 - 2 -1 1 1 "
                "0123456789abcdef0123456789abcdef\n0 0\n0 0\n")
                .find("either every feature has a signature or none"),
            std::string::npos);
  EXPECT_NE(err("fabmap-features 4 3\n").find("header"), std::string::npos);
}

TEST(ModelFile, BadFilesGiveClearErrors) {
  TempDir dir;
  saveModel(sampleModel(true), dir / "good.fabmap");
  const std::string good = readBytes(dir / "good.fabmap");

  EXPECT_NE(errorOf([&] { loadModel(dir / "missing.fabmap"); }).find("cannot open"),
            std::string::npos);

  writeText(dir / "truncated.fabmap", good.substr(0, good.size() / 2));
  EXPECT_NE(errorOf([&] { loadModel(dir / "truncated.fabmap"); }).find("truncated"),
            std::string::npos);

  writeText(dir / "short.fabmap", good.substr(0, 10));
  EXPECT_NE(errorOf([&] { loadModel(dir / "short.fabmap"); }).find("not a fabmap model"),
            std::string::npos);

  std::string flipped = good;
  flipped[flipped.size() / 2] ^= 0x10;
  writeText(dir / "flipped.fabmap", flipped);
  EXPECT_NE(errorOf([&] { loadModel(dir / "flipped.fabmap"); }).find("corrupted"),
            std::string::npos);

  writeText(dir / "words.txt", "10 1\n1 2 3\n");
  EXPECT_NE(errorOf([&] { loadModel(dir / "words.txt"); }).find("not a fabmap model"),
            std::string::npos);

  std::string newer = good;
  newer[8] = 9;  // envelope version
  writeText(dir / "newer.fabmap", newer);
  EXPECT_NE(errorOf([&] { loadModel(dir / "newer.fabmap"); }).find("envelope version 9"),
            std::string::npos);
}

TEST(WordFile, RoundTripsAndSortsIds) {
  TempDir dir;
  writeText(dir / "w.txt", "10 3\n3 1 2\n\n9\n");
  const WordData d = readWordFile(dir / "w.txt");
  EXPECT_EQ(d.vocabularySize, 10u);
  ASSERT_EQ(d.observations.size(), 3u);
  EXPECT_EQ(d.observations[0], (Observation{1, 2, 3}));
  EXPECT_TRUE(d.observations[1].empty());
  writeWordFile(dir / "out.txt", d);
  EXPECT_EQ(readBytes(dir / "out.txt"), "10 3\n1 2 3\n\n9\n");
}

TEST(WordFile, BadFilesGiveClearErrors) {
  TempDir dir;
  auto err = [&](const std::string& text) {
    writeText(dir / "w.txt", text);
    return errorOf([&] { readWordFile(dir / "w.txt"); });
  };
  EXPECT_NE(err("10 2\n1 2\n3 10\n").find("w.txt:3: word id 10 is out of range (V = 10)"),
            std::string::npos);
  EXPECT_NE(err("10 2\n1 1\n3\n").find("appears twice"), std::string::npos);
  EXPECT_NE(err("10 3\n1\n2\n").find("truncated"), std::string::npos);
  EXPECT_NE(err("10 1\n1\n2\n").find("more observation lines"), std::string::npos);
  EXPECT_NE(err("ten 1\n1\n").find("not a non-negative integer"), std::string::npos);
  EXPECT_NE(err("10\n1\n").find("header"), std::string::npos);
  EXPECT_NE(err("").find("empty"), std::string::npos);
  EXPECT_NE(err("10 1\n1 -2\n").find("not a non-negative integer"), std::string::npos);
  EXPECT_NE(errorOf([&] { readWordFile(dir / "none.txt"); }).find("cannot open"),
            std::string::npos);
}

TEST(GroundTruth, ReadsTheRtabmapImage) {
  const fs::path gt = fs::path(FABMAP_SHARED_DATA) / "rtabmap-samples" / "samples_GT.bmp";
  if (!fs::exists(gt)) GTEST_SKIP() << "shared data not found at " << gt;
  const GroundTruth t = loadGroundTruth(gt, 84);
  EXPECT_EQ(t.size(), 84u);
  EXPECT_EQ(t.positivePairs(), 228u);  // as ../shared/data/README.md says
  EXPECT_TRUE(t.same(40, 0));          // image 41 revisits image 1
  EXPECT_TRUE(t.same(0, 40));
  EXPECT_FALSE(t.same(1, 0));
  std::size_t withMatch = 0;
  for (std::size_t k = 0; k < 84; ++k) withMatch += t.hasEarlierMatch(k);
  EXPECT_EQ(withMatch, 44u);
  EXPECT_THROW(loadGroundTruth(gt, 90), Error);
}

// A lower frame rate (eval --stride): the kept images' pairs, renumbered. On the real
// sequence every second image (67 pairs from image 0, 67 from image 1, as the full matrix
// gives them) still has 22 revisits with a true match.
TEST(GroundTruth, EveryNthImageKeepsTheirPairs) {
  GroundTruth t(7);
  t.mark(6, 0);
  t.mark(4, 2);
  t.mark(5, 1);
  const GroundTruth even = t.every(2), odd = t.every(2, 1), third = t.every(3, 0);
  EXPECT_EQ(even.size(), 4u);  // images 0, 2, 4, 6
  EXPECT_TRUE(even.same(3, 0));
  EXPECT_TRUE(even.same(2, 1));
  EXPECT_EQ(even.positivePairs(), 2u);
  EXPECT_EQ(odd.size(), 3u);  // images 1, 3, 5
  EXPECT_TRUE(odd.same(2, 0));
  EXPECT_EQ(odd.positivePairs(), 1u);
  EXPECT_EQ(third.size(), 3u);  // images 0, 3, 6
  EXPECT_TRUE(third.same(2, 0));
  EXPECT_EQ(third.positivePairs(), 1u);
  EXPECT_EQ(t.every(1).positivePairs(), 3u);
  EXPECT_NE(errorOf([&] { t.every(0); }).find("stride of 0"), std::string::npos);
  EXPECT_NE(errorOf([&] { t.every(2, 2); }).find("offset 2 is not below"), std::string::npos);

  const fs::path gt = fs::path(FABMAP_SHARED_DATA) / "rtabmap-samples" / "samples_GT.bmp";
  if (!fs::exists(gt)) GTEST_SKIP() << "shared data not found at " << gt;
  const GroundTruth full = loadGroundTruth(gt, 84);
  for (std::size_t offset : {0u, 1u}) {
    const GroundTruth half = full.every(2, offset);
    EXPECT_EQ(half.size(), 42u);
    EXPECT_EQ(half.positivePairs(), 67u);
    std::size_t withMatch = 0;
    for (std::size_t k = 0; k < half.size(); ++k) withMatch += half.hasEarlierMatch(k);
    EXPECT_EQ(withMatch, 22u);
  }
}

TEST(GroundTruth, ReadsMatlabFiles) {
  const fs::path dir = fs::path(FABMAP_SHARED_DATA) / "ground-truth";
  if (!fs::exists(dir)) GTEST_SKIP() << "shared data not found at " << dir;
  const GroundTruth lip6 = loadGroundTruth(dir / "Lip6IndoorGroundTruth.mat");
  EXPECT_EQ(lip6.size(), 388u);
  EXPECT_GT(lip6.positivePairs(), 0u);
  const GroundTruth nc = loadGroundTruth(dir / "NewCollegeGroundTruth.mat");
  EXPECT_EQ(nc.size(), 2146u);
  EXPECT_GT(nc.positivePairs(), 0u);
}

TEST(GroundTruth, ReadsCsvPairsAndRejectsBadOnes) {
  TempDir dir;
  writeText(dir / "gt.csv", "query,match\n3,0\n# comment\n4, 1\n");
  const GroundTruth t = loadGroundTruth(dir / "gt.csv", 5);
  EXPECT_TRUE(t.same(3, 0));
  EXPECT_TRUE(t.same(1, 4));
  EXPECT_EQ(t.positivePairs(), 2u);
  writeText(dir / "bad.csv", "3,0\n3;x\n");
  EXPECT_NE(errorOf([&] { loadGroundTruth(dir / "bad.csv"); }).find("bad.csv:2"),
            std::string::npos);
  EXPECT_NE(errorOf([&] { loadGroundTruth(dir / "gt.csv", 4); }).find("beyond"), std::string::npos);
  EXPECT_NE(errorOf([&] { loadGroundTruth(dir / "none.csv"); }).find("does not exist"),
            std::string::npos);
  writeText(dir / "gt.xyz", "1");
  EXPECT_NE(errorOf([&] { loadGroundTruth(dir / "gt.xyz"); }).find("unknown format"),
            std::string::npos);
}

TEST(ImageFolder, NaturalOrderAndErrors) {
  EXPECT_TRUE(naturalLess("2.jpg", "10.jpg"));
  EXPECT_FALSE(naturalLess("10.jpg", "2.jpg"));
  EXPECT_TRUE(naturalLess("img9", "img10"));
  EXPECT_TRUE(naturalLess("a", "b"));
  TempDir dir;
  EXPECT_NE(errorOf([&] { listImages(dir.path().string()); }).find("has no images"),
            std::string::npos);
  EXPECT_NE(errorOf([&] { listImages((dir / "nope").string()); }).find("is not a folder"),
            std::string::npos);
  cv::Mat img(8, 8, CV_8UC1, cv::Scalar(7));
  cv::imwrite((dir / "10.png").string(), img);
  cv::imwrite((dir / "2.png").string(), img);
  writeText(dir / "notes.txt", "x");
  const auto images = listImages(dir.path().string());
  ASSERT_EQ(images.size(), 2u);
  EXPECT_EQ(images[0].filename(), "2.png");
  writeText(dir / "broken.jpg", "this is not a jpeg");
  EXPECT_NE(errorOf([&] { loadGreyImage(dir / "broken.jpg"); }).find("broken.jpg"),
            std::string::npos);
  writeText(dir / "empty.png", "");
  EXPECT_THROW(loadGreyImage(dir / "empty.png"), Error);
}

// A PNG whose header claims `width` x `height` grey pixels, with no image data behind it.
std::string pngHeaderOnly(std::uint32_t width, std::uint32_t height) {
  auto crc = [](const std::string& bytes) {
    std::uint32_t c = 0xffffffffu;
    for (unsigned char b : bytes) {
      c ^= b;
      for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xedb88320u & (0u - (c & 1u)));
    }
    return c ^ 0xffffffffu;
  };
  auto be32 = [](std::uint32_t v) {
    return std::string{static_cast<char>(v >> 24), static_cast<char>(v >> 16),
                       static_cast<char>(v >> 8), static_cast<char>(v)};
  };
  auto chunk = [&](const std::string& type, const std::string& data) {
    return be32(static_cast<std::uint32_t>(data.size())) + type + data + be32(crc(type + data));
  };
  const std::string ihdr = be32(width) + be32(height) + std::string{8, 0, 0, 0, 0};
  return std::string("\x89PNG\r\n\x1a\n", 8) + chunk("IHDR", ihdr) + chunk("IDAT", "") +
         chunk("IEND", "");
}

TEST(ImageFolder, HugeImagesAreScaledOrRefused) {
  TempDir dir;
  // Large but real (64 megapixels): decoded, and scaled to max_image_size before features.
  // Random blocks of 80 x 80 pixels: corners that survive the scaling down.
  cv::Mat blocks(100, 100, CV_8UC1), big;
  cv::randu(blocks, 0, 255);
  cv::resize(blocks, big, cv::Size(8000, 8000), 0, 0, cv::INTER_NEAREST);
  cv::imwrite((dir / "big.png").string(), big);
  const cv::Mat loaded = loadGreyImage(dir / "big.png");
  EXPECT_EQ(loaded.size(), big.size());
  FeatureOptions options;
  options.maxImageSize = 640;
  const ImageFeatures f = extractFeatures(loaded, options);
  EXPECT_EQ(std::max(f.size.width, f.size.height), 640);
  EXPECT_GT(f.points.size(), 0u);
  // A header claiming 50,000 x 50,000 (2.5 gigapixels, over OpenCV's 2^30-pixel limit): an
  // error naming the file, without allocating the image.
  writeText(dir / "bomb.png", pngHeaderOnly(50000, 50000));
  const std::string error = errorOf([&] { loadGreyImage(dir / "bomb.png"); });
  EXPECT_NE(error.find("bomb.png"), std::string::npos) << error;
  // A header with no data behind it at a size OpenCV accepts: also an error, not a crash.
  writeText(dir / "hollow.png", pngHeaderOnly(3000, 3000));
  EXPECT_NE(errorOf([&] { loadGreyImage(dir / "hollow.png"); }).find("hollow.png"),
            std::string::npos);
}

TEST(Evaluation, PrecisionRecallByHand) {
  // Posteriors 0.9 (correct), 0.8 (correct), 0.7 (wrong), 0.6 (correct); 5 queries with a
  // true match.
  std::vector<QueryOutcome> q = {{true, 0.9, true, true},   {true, 0.8, true, true},
                                 {true, 0.7, false, true},  {true, 0.6, true, true},
                                 {false, 0.0, false, true}, {true, 0.95, false, false}};
  q[5].correct = false;
  q[5].posterior = 0.5;
  for (auto& o : q) o.score = o.posterior;
  const PrEvaluation e = evaluatePrecisionRecall(q);
  EXPECT_EQ(e.queries, 6u);
  EXPECT_EQ(e.queriesWithTrueMatch, 5u);
  EXPECT_DOUBLE_EQ(e.recallAt100Precision, 0.4);
  EXPECT_DOUBLE_EQ(e.thresholdAt100Precision, 0.8);
  ASSERT_EQ(e.curve.size(), 5u);
  EXPECT_DOUBLE_EQ(e.curve[2].precision, 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(e.curve[3].recall, 0.6);
  TempDir dir;
  plotPrecisionRecall(dir / "pr.png", "test", {{"run", e.curve}});
  const cv::Mat png = cv::imread((dir / "pr.png").string());
  EXPECT_EQ(png.cols, 800);
}

TEST(Evaluation, VerifiedLoopClosuresRankByTheirEvidenceTier) {
  // Verified: right with 35 and 22 inliers, wrong with 13 (a continued closure) though its
  // log-odds is the highest, right with 12; one unverified right candidate.
  auto verified = [](double score, bool correct, std::uint32_t inliers) {
    QueryOutcome q{true, 1.0, correct, true};
    q.verified = true;
    q.inliers = inliers;
    q.score = score;
    return q;
  };
  std::vector<QueryOutcome> q = {verified(30, true, 35),
                                 verified(20, true, 22),
                                 verified(90, false, 13),
                                 verified(10, true, 12),
                                 {true, 0.5, true, true}};
  q[4].score = 40;
  // Strong tier (>= 20 inliers) first: the two right ones, then the wrong one.
  const PrEvaluation tiers = evaluatePrecisionRecall(q);
  EXPECT_DOUBLE_EQ(tiers.recallAt100Precision, 0.4);
  EXPECT_TRUE(tiers.strongAt100Precision);
  ASSERT_EQ(tiers.curve.size(), 5u);
  EXPECT_TRUE(tiers.curve[0].strong);
  EXPECT_EQ(tiers.curve[0].threshold, 30);
  EXPECT_FALSE(tiers.curve[2].strong);
  EXPECT_EQ(tiers.curve[2].threshold, 90);
  EXPECT_FALSE(tiers.curve[4].verified);
  // One verified tier: the wrong closure's log-odds puts it first.
  const PrEvaluation flat = evaluatePrecisionRecall(q, PrRanking{0});
  EXPECT_DOUBLE_EQ(flat.recallAt100Precision, 0.0);
  EXPECT_EQ(flat.curve[0].threshold, 90);
  // A wrong closure with 24 inliers of many correspondences, whose chance bar is 30: not
  // strong, so it ranks below the right strong ones (it would top them as strong).
  q[2].inliers = 24;
  q[2].chanceInliers = 30;
  const PrEvaluation chance = evaluatePrecisionRecall(q);
  EXPECT_DOUBLE_EQ(chance.recallAt100Precision, 0.4);
  EXPECT_FALSE(chance.curve[2].strong);
  q[2].chanceInliers = 0;
  EXPECT_DOUBLE_EQ(evaluatePrecisionRecall(q).recallAt100Precision, 0.0);
}

TEST(Evaluation, CandidatesRankByLogOddsPlusTheirChecksGeometryWithinTheirTier) {
  // Unverified only: a wrong place of log-odds 12 and no geometry; right ones of log-odds 8
  // whose failed check found a model 6 nats beyond chance, and of 3 with none.
  auto outcome = [](double score, bool correct, double geometry) {
    QueryOutcome q{true, 1.0, correct, true};
    q.score = score;
    q.geometry = geometry;
    return q;
  };
  std::vector<QueryOutcome> q = {outcome(12, false, 0), outcome(8, true, 6), outcome(3, true, 0)};
  const PrEvaluation byGeometry = evaluatePrecisionRecall(q);
  EXPECT_DOUBLE_EQ(byGeometry.recallAt100Precision, 1.0 / 3.0);  // of 3 with a true match
  EXPECT_EQ(byGeometry.curve[0].threshold, 14);                  // log-odds plus geometry
  PrRanking logOdds;
  logOdds.geometry = false;
  EXPECT_DOUBLE_EQ(evaluatePrecisionRecall(q, logOdds).recallAt100Precision, 0.0);
  // Verified loop closures of the strong tier: a wrong one of log-odds 30 whose geometry is
  // barely beyond chance ranks below a right one of log-odds 20 with 40 nats of it.
  auto verified = [&](double score, bool correct, double geometry) {
    QueryOutcome v = outcome(score, correct, geometry);
    v.verified = true;
    v.inliers = 30;
    return v;
  };
  std::vector<QueryOutcome> w = {verified(30, false, 2), verified(20, true, 40)};
  EXPECT_DOUBLE_EQ(evaluatePrecisionRecall(w).recallAt100Precision, 0.5);
  EXPECT_DOUBLE_EQ(evaluatePrecisionRecall(w, logOdds).recallAt100Precision, 0.0);
  // The tiers still come first: no geometry lifts an unverified candidate above a verified one.
  q.push_back(verified(-5, false, 1));
  const PrEvaluation tiers = evaluatePrecisionRecall(q);
  EXPECT_TRUE(tiers.curve[0].verified);
  EXPECT_EQ(tiers.curve[0].threshold, -4);
  EXPECT_DOUBLE_EQ(tiers.recallAt100Precision, 0.0);
}

}  // namespace
}  // namespace fabmap
