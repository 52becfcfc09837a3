// Geometric verification on real photographs (Debian's opencv-doc, which tools/setup.sh
// installs): two warped views of one photograph pass, unrelated photographs fail; malformed
// features are refused.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <numeric>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "fabmap/descriptor_signature.hpp"
#include "fabmap/geometric_verification.hpp"
#include "fabmap/location_filter.hpp"
#include "fabmap/vocabulary.hpp"

namespace fabmap {
namespace {

namespace fs = std::filesystem;
const fs::path kPhotos = "/usr/share/doc/opencv-doc/examples/data";

cv::Mat grey(const std::string& name) {
  return cv::imread((kPhotos / name).string(), cv::IMREAD_GRAYSCALE);
}

// A view of `image` as a robot's camera would see it again: perspective warp, relighting,
// noise (as fabmap make-routes does).
cv::Mat warpedView(const cv::Mat& image, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> jitter(-0.08f, 0.08f);
  const float w = static_cast<float>(image.cols), h = static_cast<float>(image.rows);
  const cv::Point2f from[] = {{0, 0}, {w, 0}, {w, h}, {0, h}};
  cv::Point2f to[4];
  for (int i = 0; i < 4; ++i) to[i] = from[i] + cv::Point2f(jitter(rng) * w, jitter(rng) * h);
  cv::Mat view;
  cv::warpPerspective(image, view, cv::getPerspectiveTransform(from, to), image.size(),
                      cv::INTER_LINEAR, cv::BORDER_REFLECT);
  view.convertTo(view, -1, 0.8 + 0.4 * std::uniform_real_distribution<double>(0, 1)(rng), 10);
  cv::Mat noise(view.size(), CV_8UC1);
  cv::randn(noise, 0, 4);
  cv::add(view, noise, view);
  return view;
}

class VerificationTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (!fs::exists(kPhotos / "building.jpg")) return;
    // A vocabulary from photographs other than the ones verified below.
    std::vector<fs::path> training;
    for (const char* name : {"aero1.jpg",        "aero3.jpg",
                             "baboon.jpg",       "fruits.jpg",
                             "messi5.jpg",       "home.jpg",
                             "leuvenA.jpg",      "leuvenB.jpg",
                             "board.jpg",        "stuff.jpg",
                             "apple.jpg",        "orange.jpg",
                             "HappyFish.jpg",    "ela_original.jpg",
                             "smarties.png",     "basketball1.png",
                             "graf3.png",        "left02.jpg",
                             "left03.jpg",       "left04.jpg",
                             "left05.jpg",       "left06.jpg",
                             "left07.jpg",       "chicky_512.png",
                             "rubberwhale1.png", "licenseplate_motion.jpg",
                             "text_motion.jpg"})
      if (fs::exists(kPhotos / name)) training.push_back(kPhotos / name);
    ImageTrainingOptions o;
    // Correspondences are words seen once in each image: V must be well above the features
    // per image (here 1,000 words for 500 features).
    o.vocabularySize = 1000;
    o.features.maxFeatures = 500;
    vocabulary_ = new Vocabulary(trainFromImages(training, o).vocabulary);
  }
  static void TearDownTestSuite() { delete vocabulary_; }
  void SetUp() override {
    if (vocabulary_ == nullptr) GTEST_SKIP() << kPhotos << " not found: install opencv-doc";
  }
  static Vocabulary* vocabulary_;
};
Vocabulary* VerificationTest::vocabulary_ = nullptr;

TEST_F(VerificationTest, AcceptsTwoWarpedViewsOfOnePhotograph) {
  for (const char* name : {"building.jpg", "graf1.png", "box_in_scene.png"}) {
    const cv::Mat photo = grey(name);
    const auto a = vocabulary_->describeImage(warpedView(photo, 1));
    const auto b = vocabulary_->describeImage(warpedView(photo, 2));
    for (auto model : {VerificationModel::Fundamental, VerificationModel::Homography}) {
      VerificationOptions o;
      o.model = model;
      const PairVerification v = verifyPair(a.features, b.features, o);
      EXPECT_TRUE(v.passed) << name << " " << toString(model) << ": " << v.inliers << " of "
                            << v.correspondences;
      EXPECT_GE(v.inliers, o.minInliers);
      EXPECT_LE(v.inliers, v.correspondences);
      // Far beyond chance: a million expected false alarms' worth below one, and more.
      EXPECT_LT(v.logFalseAlarms, std::log(1e-6)) << name << " " << toString(model);
    }
  }
}

TEST_F(VerificationTest, RejectsUnrelatedPhotographs) {
  const char* names[] = {"building.jpg",  "graf1.png",  "box_in_scene.png",
                         "butterfly.jpg", "left01.jpg", "squirrel_cls.jpg"};
  for (const char* x : names) {
    for (const char* y : names) {
      if (std::string(x) >= y) continue;
      const auto a = vocabulary_->describeImage(grey(x));
      const auto b = vocabulary_->describeImage(grey(y));
      VerificationOptions o;
      const PairVerification v = verifyPair(a.features, b.features, o);
      EXPECT_FALSE(v.passed) << x << " vs " << y << ": " << v.inliers << " of "
                             << v.correspondences;
      // Their best model is within chance, or barely beyond it: little evidence to rank by.
      EXPECT_GT(v.logFalseAlarms, std::log(1e-3)) << x << " vs " << y;
    }
  }
}

TEST_F(VerificationTest, FeaturesFollowTheModelsSettingsAndBelongToTheirWords) {
  FeatureOptions f = vocabulary_->features();
  EXPECT_EQ(f.maxFeatures, 500);
  const cv::Mat photo = grey("building.jpg");
  const auto d = vocabulary_->describeImage(photo);
  EXPECT_LE(d.features.features.size(), 500u);
  EXPECT_GT(d.features.features.size(), 100u);
  EXPECT_EQ(d.words, vocabulary_->wordsOfImage(photo));
  EXPECT_LE(std::max(d.features.width, d.features.height), 640u);
  EXPECT_NO_THROW(validateFeatures(d.features, vocabulary_->size(), 500, "test"));
  EXPECT_THROW(validateFeatures(d.features, vocabulary_->size(), 100, "test"), Error);
}

// Features for the check alone (verificationContrast) come after the words' own, which stay
// exactly those of an extraction without them; they are not words, and they fill up to the
// feature limit, not beyond it.
TEST_F(VerificationTest, FeaturesForTheCheckAloneComeAfterTheWordsAndAreNotWords) {
  FeatureOptions options = vocabulary_->features();
  options.verificationContrast = kDefaultVerificationContrast;
  options.verificationBelow = 500;  // any image under the limit
  const Vocabulary withCheckFeatures(options, vocabulary_->centers(), vocabulary_->quantizer());
  // A blurred, washed-out photograph: few features of full contrast, as in a texture-poor
  // corridor.
  cv::Mat blurred;
  cv::GaussianBlur(grey("building.jpg"), blurred, cv::Size(), 2.0);
  blurred.convertTo(blurred, -1, 0.3, 90);
  const auto words = vocabulary_->describeImage(blurred);
  const auto all = withCheckFeatures.describeImage(blurred);
  ASSERT_LT(words.features.features.size(), 400u);
  ASSERT_GT(words.features.features.size(), 20u);
  const ImageFeatures e = extractFeatures(blurred, options);
  EXPECT_EQ(e.wordFeatures, words.features.features.size());
  EXPECT_EQ(all.words, words.words);
  EXPECT_EQ(all.words, withCheckFeatures.wordsOfImage(blurred));
  ASSERT_GT(all.features.features.size(), words.features.features.size() + 20);
  EXPECT_LE(all.features.features.size(), 500u);
  std::size_t notWords = 0;
  for (std::size_t i = 0; i < all.features.features.size(); ++i) {
    const WordFeature& f = all.features.features[i];
    if (i < words.features.features.size()) {
      const WordFeature& w = words.features.features[i];
      EXPECT_EQ(f.word, w.word);
      EXPECT_EQ(f.x, w.x);
      EXPECT_EQ(f.y, w.y);
      continue;
    }
    notWords += !std::binary_search(all.words.begin(), all.words.end(), f.word);
    for (const WordFeature& w : words.features.features)  // found again: not added twice
      EXPECT_FALSE(std::abs(w.x - f.x) < 0.5f && std::abs(w.y - f.y) < 0.5f) << i;
  }
  EXPECT_GT(notWords, 0u);
  EXPECT_NO_THROW(validateFeatures(all.features, vocabulary_->size(), 500, "test"));

  // An image with as many of the words' features as verificationBelow gets none added.
  FeatureOptions enough = options;
  enough.verificationBelow = static_cast<int>(words.features.features.size());
  const Vocabulary notBelow(enough, vocabulary_->centers(), vocabulary_->quantizer());
  EXPECT_EQ(notBelow.describeImage(blurred).features.features.size(),
            words.features.features.size());
  ++enough.verificationBelow;
  const Vocabulary justBelow(enough, vocabulary_->centers(), vocabulary_->quantizer());
  EXPECT_EQ(justBelow.describeImage(blurred).features.features.size(),
            all.features.features.size());

  // Settings no detector can use are refused, naming the setting.
  for (const double bad : {-0.01, 0.04, 0.5, std::nan("")}) {
    FeatureOptions b = options;
    b.verificationContrast = bad;
    EXPECT_THROW(b.validate(), Error) << bad;
  }
  FeatureOptions never = options;
  never.verificationBelow = 0;
  EXPECT_THROW(never.validate(), Error);
  FeatureOptions orb = options;
  orb.type = FeatureType::Orb;
  EXPECT_THROW(orb.validate(), Error);
  orb.verificationContrast = 0.0;
  EXPECT_NO_THROW(orb.validate());
}

// FLANN's trees are drawn from the thread's OpenCV RNG (cv::theRNG): a vocabulary built
// after something else drew from that RNG (here, noise) quantizes as the first one did.
TEST_F(VerificationTest, VocabulariesOfTheSameCentresQuantizeAlike) {
  ASSERT_EQ(vocabulary_->quantizer(), Quantizer::Flann);
  cv::Mat noise(64, 64, CV_8UC1);
  cv::randu(noise, 0, 255);
  const Vocabulary again(vocabulary_->features(), vocabulary_->centers(), vocabulary_->quantizer());
  const ImageFeatures f = extractFeatures(grey("building.jpg"), vocabulary_->features());
  EXPECT_EQ(again.nearestWords(f.descriptors), vocabulary_->nearestWords(f.descriptors));
}

// A descriptor's second-nearest word is the next centre out, found apart from the nearest so
// that the words stay exactly the image's (wordsOfImage).
TEST_F(VerificationTest, EachFeatureCarriesItsSecondNearestWord) {
  const cv::Mat photo = grey("building.jpg");
  const auto d = vocabulary_->describeImage(photo);
  EXPECT_EQ(d.words, vocabulary_->wordsOfImage(photo));
  const ImageFeatures f = extractFeatures(photo, vocabulary_->features());
  ASSERT_EQ(static_cast<std::size_t>(f.descriptors.rows), d.features.features.size());
  const cv::Mat& centres = vocabulary_->centers();
  std::size_t exact = 0;
  for (std::size_t i = 0; i < d.features.features.size(); ++i) {
    const WordFeature& w = d.features.features[i];
    ASSERT_NE(w.second, kNoWord);
    ASSERT_NE(w.second, w.word);
    ASSERT_LT(w.second, vocabulary_->size());
    // FLANN is approximate: the second word is never nearer than the word, and is the true
    // second-nearest centre for most features.
    const cv::Mat row = f.descriptors.row(static_cast<int>(i));
    const double toWord = cv::norm(row, centres.row(static_cast<int>(w.word)));
    const double toSecond = cv::norm(row, centres.row(static_cast<int>(w.second)));
    EXPECT_GE(toSecond, toWord * (1 - 1e-6));
    double best = 1e300, second = 1e300;
    for (int c = 0; c < centres.rows; ++c) {
      const double dist = cv::norm(row, centres.row(c));
      if (dist < best)
        second = best, best = dist;
      else if (dist < second)
        second = dist;
    }
    exact += std::abs(toSecond - second) <= 1e-4 * second;
  }
  EXPECT_GE(exact, d.features.features.size() * 6 / 10)
      << exact << " of " << d.features.features.size() << " second words are the second-nearest";
  EXPECT_NO_THROW(validateFeatures(d.features, vocabulary_->size(), 500, "test"));
}

// A vocabulary's signatures: the same centres give the same projection; every bit splits the
// centres about evenly; a descriptor moved a little keeps most bits, unrelated ones differ in
// about half (a random hyperplane separates two vectors with probability angle / pi).
TEST_F(VerificationTest, SignaturesAreTheVocabularysAndFollowTheDescriptors) {
  const cv::Mat& centres = vocabulary_->centers();
  const SignatureProjection a(centres), b(centres.clone());
  const auto sa = a.of(centres), sb = b.of(centres);
  EXPECT_EQ(sa, sb);
  for (int bit = 0; bit < SignatureProjection::kBits; ++bit) {
    int set = 0;
    for (const Signature& s : sa) set += (s[bit / 64] >> (bit % 64)) & 1;
    EXPECT_NEAR(static_cast<double>(set) / centres.rows, 0.5, 0.01) << "bit " << bit;
  }
  std::mt19937 rng(3);
  double unrelated = 0.0;
  int near = 0;
  const int n = 500;
  for (int k = 0; k < n; ++k) {
    const int i = static_cast<int>(rng() % centres.rows),
              j = static_cast<int>(rng() % centres.rows);
    if (i != j) unrelated += hammingDistance(sa[i], sa[j]);
    cv::Mat moved = centres.row(i).clone(), noise(moved.size(), CV_32F);
    cv::randn(noise, 0.0, 0.02 * cv::norm(moved) / std::sqrt(moved.cols));
    moved += noise;
    near += hammingDistance(a.of(moved.ptr<float>()), sa[i]) <= 12;
  }
  EXPECT_GT(near, n * 9 / 10);
  EXPECT_GT(unrelated / n, 40.0);
  EXPECT_THROW(SignatureProjection(cv::Mat::zeros(10, 64, CV_32F)), Error);
  // describeImage gives every feature its descriptor's signature, the same on every call.
  const auto d1 = vocabulary_->describeImage(grey("building.jpg"));
  const auto d2 = vocabulary_->describeImage(grey("building.jpg"));
  EXPECT_TRUE(d1.features.hasSignatures);
  EXPECT_EQ(d1.features, d2.features);
}

// Signatures pair features whatever their words: two warped views of one photograph still
// verify when every word of one view is moved to an id the other never has; by words (ratio 0,
// or one side without signatures) nothing pairs.
TEST_F(VerificationTest, SignaturesPairFeaturesWhoseWordsDiffer) {
  for (const char* name : {"building.jpg", "graf1.png", "box_in_scene.png"}) {
    const cv::Mat photo = grey(name);
    const auto a = vocabulary_->describeImage(warpedView(photo, 1));
    auto b = vocabulary_->describeImage(warpedView(photo, 2));
    for (WordFeature& f : b.features.features) f.word += 100000, f.second = kNoWord;
    VerificationOptions o;
    const PairVerification bySignatures = verifyPair(a.features, b.features, o);
    EXPECT_TRUE(bySignatures.passed)
        << name << ": " << bySignatures.inliers << " of " << bySignatures.correspondences;
    EXPECT_LT(bySignatures.logFalseAlarms, std::log(1e-6)) << name;
    o.signatureRatio = 0.0;
    EXPECT_EQ(verifyPair(a.features, b.features, o).correspondences, 0u) << name;
    o.signatureRatio = 0.6;
    auto unsignedB = b.features;
    unsignedB.hasSignatures = false;
    EXPECT_EQ(verifyPair(a.features, unsignedB, o).correspondences, 0u) << name;
    // A stricter ratio keeps no more correspondences, nor does the cross-check (a sanity check:
    // that it removes pairs is the synthetic test's).
    o.mutualSignatures = false;
    const PairVerification unchecked = verifyPair(a.features, b.features, o);
    EXPECT_TRUE(unchecked.passed) << name;
    EXPECT_LE(bySignatures.correspondences, unchecked.correspondences) << name;
    o.mutualSignatures = true;
    o.signatureRatio = 0.3;
    EXPECT_LE(verifyPair(a.features, b.features, o).correspondences, bySignatures.correspondences);
  }
}

// The cross-check (VerificationOptions::mutualSignatures): of two query features whose nearest
// stored feature is the same, only the nearer is paired with it; off, both are.
TEST(Verification, TheCrossCheckPairsAStoredFeatureWithItsNearestQueryFeatureOnly) {
  const Signature a{0x0123456789abcdefull, 0x0f1e2d3c4b5a6978ull};
  const Signature far{~a[0], ~a[1]};  // 128 bits from a
  Signature near = a, other = a;      // 3 and 5 bits from a: both pick a's feature
  near[0] ^= 0x7ull;
  other[1] ^= 0x1full;
  ObservationFeatures stored{
      640, 480, {{1, 10, 10, kNoWord, a}, {2, 300, 200, kNoWord, far}}, true};
  ObservationFeatures query{
      640, 480, {{5, 12, 11, kNoWord, other}, {6, 14, 9, kNoWord, near}}, true};
  // Correspondences with the cross-check on, then off.
  auto pairs = [&] {
    VerificationOptions o;
    const std::uint32_t on = verifyPair(query, stored, o).correspondences;
    o.mutualSignatures = false;
    return std::pair{on, verifyPair(query, stored, o).correspondences};
  };
  ASSERT_TRUE(VerificationOptions{}.mutualSignatures);  // the default
  EXPECT_EQ(pairs(), std::pair(1u, 2u));
  // A third query feature nearer to the far one pairs with it either way.
  Signature nearFar = far;
  nearFar[1] ^= 0x3ull;
  query.features.push_back({7, 290, 210, kNoWord, nearFar});
  EXPECT_EQ(pairs(), std::pair(2u, 3u));
  // A tie keeps both: a fourth query feature exactly as near to a's feature as `near` is.
  Signature tie = a;
  tie[1] ^= 0x7ull;
  query.features.push_back({8, 16, 12, kNoWord, tie});
  EXPECT_EQ(pairs().first, 3u);
}

TEST(Verification, MalformedFeaturesAreRefused) {
  const Observation z = {3, 7, 9};
  ObservationFeatures f{100, 80, {{3, 10, 10}, {7, 99.5f, 79.5f}, {9, 0, 0}}};
  EXPECT_NO_THROW(validateFeatures(f, 10, 0, "f"));
  auto refused = [&](ObservationFeatures g, const std::string& text) {
    try {
      validateFeatures(g, 10, 3, "f");
      ADD_FAILURE() << "accepted: " << text;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(text), std::string::npos) << e.what();
    }
  };
  auto g = f;
  g.features[1].x = 100;  // on the right edge: outside
  refused(g, "outside the 100 x 80 image");
  g = f;
  g.features[0].y = -1;
  refused(g, "outside");
  g = f;
  g.features[2].x = std::numeric_limits<float>::quiet_NaN();
  refused(g, "outside");
  g = f;
  g.features[0].word = 12;
  refused(g, "word id 12, out of range");
  g = f;
  g.features[0].word = 4;  // < V but not among the observation's words: a feature for the check
  EXPECT_NO_THROW(validateFeatures(g, 10, 3, "f"));
  g = f;
  g.features.push_back({3, 1, 1});
  refused(g, "4 features, at most 3");
  g = f;
  g.width = 0;
  refused(g, "0 x 80");
  g = f;
  g.features[0].second = 10;  // a second word must be a word of the vocabulary
  refused(g, "second word 10, out of range");
  g = f;
  g.features[1].second = 7;
  refused(g, "second word 7, the same as its word");
  g = f;
  g.features[1].second = 4;  // any word of the vocabulary: the observation need not hold it
  EXPECT_NO_THROW(validateFeatures(g, 10, 3, "f"));
  EXPECT_NO_THROW(validateFeatures(ObservationFeatures{}, 10, 3, "f"));  // none: fine
}

TEST(Verification, PlaceFeaturesTryTheNewestObservationsAndKeepTheBest) {
  // Two views of a synthetic scene: 60 points seen from two camera positions (a homography
  // of a plane), each point its own word; plus an unrelated observation.
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<float> u(10, 500);
  ObservationFeatures a{640, 480, {}}, b{640, 480, {}}, unrelated{640, 480, {}};
  for (WordId q = 0; q < 60; ++q) {
    const float x = u(rng), y = u(rng) * 0.9f;
    a.features.push_back({q, x, y});
    b.features.push_back({q, 0.9f * x + 0.05f * y + 20, 0.95f * y - 0.02f * x + 10});
    unrelated.features.push_back({q, u(rng), u(rng) * 0.9f});
  }
  VerificationOptions o;
  EXPECT_TRUE(verifyPair(a, b, o).passed);
  EXPECT_EQ(verifyPair(a, b, o).correspondences, 60u);
  EXPECT_FALSE(verifyPair(a, unrelated, o).passed);
  EXPECT_FALSE(verifyPair(a, ObservationFeatures{}, o).passed);
  o.model = VerificationModel::Off;
  EXPECT_FALSE(verifyPair(a, b, o).passed);
  o.model = VerificationModel::Fundamental;

  PlaceFeatures places;
  places.add(0, b);
  places.add(0, unrelated);  // newest
  places.add(2, ObservationFeatures{});
  EXPECT_TRUE(places.verify(a, 0, o).passed);  // the older one passes
  o.observationsPerPlace = 1;                  // only the newest: fails
  EXPECT_FALSE(places.verify(a, 0, o).passed);
  EXPECT_FALSE(places.verify(a, 1, o).passed);  // a place with nothing stored
  EXPECT_FALSE(places.verify(a, 2, o).passed);  // stored without features
  EXPECT_FALSE(places.verify(a, 7, o).passed);  // beyond the map

  // A word seen twice in an image pairs with both (by default), or with neither when only
  // words seen once count; a word seen three times pairs with nothing.
  auto doubled = b;
  doubled.features.push_back({0, 5, 5});
  VerificationOptions once;
  once.maxOccurrences = 1;
  EXPECT_EQ(verifyPair(a, doubled, once).correspondences, 59u);
  EXPECT_EQ(verifyPair(a, doubled, VerificationOptions{}).correspondences, 61u);
  doubled.features.push_back({0, 7, 7});
  EXPECT_EQ(verifyPair(a, doubled, VerificationOptions{}).correspondences, 59u);
  EXPECT_TRUE(verifyPair(a, doubled, VerificationOptions{}).passed);
}

}  // namespace
}  // namespace fabmap

namespace fabmap {
namespace {

// Two pinhole views (focal 500 px, 640 x 480) of `points`, the second from a camera rotated by
// `yaw` radians about the vertical axis and moved by `t`; features outside either image are
// dropped. Every point is its own word.
struct TwoViews {
  ObservationFeatures a{640, 480, {}}, b{640, 480, {}};
};
TwoViews project(const std::vector<cv::Point3d>& points, double yaw, cv::Point3d t,
                 std::uint64_t seed, double outliers) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.5);
  std::uniform_real_distribution<double> anywhere(0.0, 1.0);
  TwoViews v;
  const double c = std::cos(yaw), s = std::sin(yaw);
  WordId q = 0;
  for (const auto& p : points) {
    const cv::Point3d r{c * p.x + s * p.z - t.x, p.y - t.y, -s * p.x + c * p.z - t.z};
    if (p.z <= 0.1 || r.z <= 0.1) continue;
    const double x1 = 320 + 500 * p.x / p.z, y1 = 240 + 500 * p.y / p.z;
    double x2 = 320 + 500 * r.x / r.z + noise(rng), y2 = 240 + 500 * r.y / r.z + noise(rng);
    if (anywhere(rng) < outliers) x2 = 640 * anywhere(rng), y2 = 480 * anywhere(rng);
    if (x1 < 0 || x1 >= 640 || y1 < 0 || y1 >= 480 || x2 < 0 || x2 >= 640 || y2 < 0 || y2 >= 480)
      continue;
    v.a.features.push_back({q, static_cast<float>(x1), static_cast<float>(y1)});
    v.b.features.push_back({q, static_cast<float>(x2), static_cast<float>(y2)});
    ++q;
  }
  return v;
}

std::vector<cv::Point3d> scene(std::uint64_t seed, bool planar) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-3, 3), depth(4, 12);
  std::vector<cv::Point3d> points;
  for (int i = 0; i < 200; ++i) points.push_back({u(rng), u(rng) * 0.7, planar ? 8.0 : depth(rng)});
  return points;
}

// How second words pair: a feature's second word with the other's word, never two second
// words, and a pair of features found through two words once. The check by words alone comes
// first; with second words on, each of the two tests has half the false alarms.
TEST(Verification, SecondWordsPairWithWordsOnlyAndEachPairOnce) {
  TwoViews v = project(scene(3, false), 0.15, {0.8, 0.05, 0.6}, 3, 0.2);
  ASSERT_GE(v.a.features.size(), 60u);
  VerificationOptions on, off;
  off.secondWords = false;
  const PairVerification byWords = verifyPair(v.a, v.b, off);
  ASSERT_TRUE(byWords.passed);
  // No second words: the check by words alone, at half the false alarms (a test of two).
  VerificationOptions halved = off;
  halved.maxFalseAlarms /= 2;
  halved.consistentMaxFalseAlarms /= 2;
  const PairVerification first = verifyPair(v.a, v.b, on), half = verifyPair(v.a, v.b, halved);
  EXPECT_EQ(first.correspondences, half.correspondences);
  EXPECT_EQ(first.inliers, half.inliers);
  EXPECT_EQ(first.chanceInliers, half.chanceInliers);
  EXPECT_EQ(first.needed, half.needed);
  EXPECT_TRUE(first.passed);
  EXPECT_NEAR(first.logFalseAlarms, half.logFalseAlarms + std::log(2.0), 1e-9);
  // Every word of the query moved to a fresh id, the old one its second: words alone pair
  // nothing, second words pair them all back.
  ObservationFeatures moved = v.a;
  for (WordFeature& f : moved.features) f.second = f.word, f.word += 100000;
  EXPECT_EQ(verifyPair(moved, v.b, off).correspondences, 0u);
  const PairVerification back = verifyPair(moved, v.b, on);
  EXPECT_EQ(back.correspondences, byWords.correspondences);
  EXPECT_TRUE(back.passed);
  // With second words off, features that carry them are checked by their words alone.
  ObservationFeatures marked = v.a;
  for (WordFeature& f : marked.features) f.second = f.word + 100000;
  EXPECT_EQ(verifyPair(marked, v.b, off), byWords);
  // Both sides' second words the same, their words different: no pair.
  ObservationFeatures a2 = v.a, b2 = v.b;
  for (WordFeature& f : a2.features) f.second = f.word + 200000, f.word += 100000;
  for (WordFeature& f : b2.features) f.second = f.word + 200000, f.word += 300000;
  EXPECT_EQ(verifyPair(a2, b2, on).correspondences, 0u);
  // Crosswise (each one's word the other's second): two ways to the same pair, counted once.
  ObservationFeatures a3 = v.a, b3 = v.b;
  for (std::size_t i = 0; i < a3.features.size(); ++i) {
    a3.features[i].second = a3.features[i].word + 100000;
    b3.features[i].second = b3.features[i].word;
    b3.features[i].word += 100000;
  }
  const PairVerification crosswise = verifyPair(a3, b3, on);
  EXPECT_EQ(crosswise.correspondences, byWords.correspondences);
  EXPECT_TRUE(crosswise.passed);
}

TEST(Verification, TheCandidateVerifierChecksWithTheInliersTheFilterAsksFor) {
  // 16 features of distinct words at the same positions in both images: 16 inliers.
  ObservationFeatures f;
  f.width = 640;
  f.height = 480;
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<float> x(0, 640), y(0, 480);
  for (WordId w = 0; w < 16; ++w) f.features.push_back({w * 7, x(rng), y(rng)});
  PlaceFeatures places;
  places.add(0, f);
  VerificationOptions o;
  o.minInliers = 20;
  o.consistentMinInliers = 12;
  o.gateThreshold = 0.02;
  o.top = 7;
  const CandidateVerifier v = candidateVerifier(places, f, o);
  EXPECT_EQ(v.minInliers, 20u);
  EXPECT_EQ(v.consistentMinInliers, 12u);
  EXPECT_EQ(v.gateThreshold, 0.02);
  EXPECT_EQ(v.top, 7u);
  const PairVerification loose = v.check(0, 12, true), strict = v.check(0, 20, false);
  EXPECT_TRUE(loose.passed);
  EXPECT_GE(loose.inliers, 12u);
  EXPECT_FALSE(strict.passed);
  EXPECT_EQ(strict.correspondences, 16u);
}

TEST(Verification, ConsistencySettingsAreChecked) {
  VerificationOptions o;
  o.consistentMinInliers = 7;
  EXPECT_THROW(o.validate(), Error);
  o.consistentMinInliers = 100001;
  EXPECT_THROW(o.validate(), Error);
  o.consistentMinInliers = 25;  // above min inliers: it is min inliers
  EXPECT_NO_THROW(o.validate());
  o.consistentMinInliers = 0;  // none
  EXPECT_NO_THROW(o.validate());
  o.consistentMinInliers = 12;
  o.consistentSteps = 17;
  EXPECT_THROW(o.validate(), Error);
}

// A passing check reports about as many inliers as the best model explains, not as many as
// the first model that reached min_inliers (the local optimisation): the count ranks verified
// loop closures. Reference: the same RANSAC asked for every correspondence (it cannot pass, and
// reports its best model).
TEST(Verification, APassingCheckReportsTheInliersOfARefinedModel) {
  VerificationOptions o;
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    for (double outliers : {0.2, 0.5}) {
      TwoViews v = project(scene(seed, false), 0.15, {0.8, 0.05, 0.6}, seed, outliers);
      const PairVerification first = verifyPair(v.a, v.b, o);
      VerificationOptions exhaustive = o;
      exhaustive.minInliers = static_cast<std::uint32_t>(v.a.features.size());
      const PairVerification best = verifyPair(v.a, v.b, exhaustive);
      ASSERT_TRUE(first.passed) << "seed " << seed;
      EXPECT_GE(first.inliers, best.inliers * 9 / 10)
          << "seed " << seed << ", outliers " << outliers << ": " << first.inliers
          << " reported, the best model explains " << best.inliers;
    }
  }
}

// The fundamental-matrix RANSAC on the configurations a robot meets: a general 3D scene with
// a third of outliers, and the degenerate ones where a whole family of matrices fits (a
// camera that did not move, one that only turned, a planar scene): all must pass, as views
// of one place; the same points with their second positions shuffled must not.
TEST(Verification, FundamentalRansacPassesEveryTwoViewConfigurationOfOnePlace) {
  struct Case {
    const char* name;
    bool planar;
    double yaw;
    cv::Point3d t;
  };
  const Case cases[] = {{"general 3D, moved and turned", false, 0.15, {0.8, 0.05, 0.6}},
                        {"camera did not move", false, 0.0, {0, 0, 0}},
                        {"camera only turned", false, 0.2, {0, 0, 0}},
                        {"planar scene", true, 0.1, {0.5, 0, 0.3}}};
  VerificationOptions o;
  for (const Case& c : cases) {
    for (std::uint64_t seed = 1; seed <= 5; ++seed) {
      for (double outliers : {0.0, 0.33}) {
        TwoViews v = project(scene(seed, c.planar), c.yaw, c.t, seed, outliers);
        ASSERT_GE(v.a.features.size(), 60u) << c.name;
        const PairVerification r = verifyPair(v.a, v.b, o);
        EXPECT_TRUE(r.passed) << c.name << ", seed " << seed << ", outliers " << outliers << ": "
                              << r.inliers << " inliers of " << r.correspondences;
        // Shuffled: the same words, their positions in the second view permuted.
        std::mt19937_64 rng(seed);
        std::vector<std::size_t> order(v.b.features.size());
        std::iota(order.begin(), order.end(), 0);
        std::shuffle(order.begin(), order.end(), rng);
        ObservationFeatures shuffled = v.b;
        for (std::size_t i = 0; i < order.size(); ++i) {
          shuffled.features[i].x = v.b.features[order[i]].x;
          shuffled.features[i].y = v.b.features[order[i]].y;
        }
        EXPECT_FALSE(verifyPair(v.a, shuffled, o).passed) << c.name << ", shuffled";
      }
    }
  }
  // The very same features again (a robot that stood still and re-sent its image): every
  // 7-point sample is degenerate, exactly.
  const TwoViews v = project(scene(9, false), 0.0, {0, 0, 0}, 9, 0.0);
  const PairVerification same = verifyPair(v.a, v.a, o);
  EXPECT_TRUE(same.passed);
  EXPECT_EQ(same.correspondences, v.a.features.size());
}

// The chance bar against its definition, summed term by term: the smallest k with
// models (n - s) C(n, k) C(k, s) alpha^(k - s) <= maxFalseAlarms.
TEST(Verification, TheChanceBarIsTheFewestMeaningfulInliers) {
  auto direct = [](VerificationModel model, std::uint32_t n, double w, double h, double t,
                   double nfa) {
    const bool f = model == VerificationModel::Fundamental;
    const int s = f ? 7 : 4;
    const double alpha = f ? 2 * t * std::hypot(w, h) / (w * h) : M_PI * t * t / (w * h);
    auto logChoose = [](double a, double b) {
      return std::lgamma(a + 1) - std::lgamma(b + 1) - std::lgamma(a - b + 1);
    };
    for (std::uint32_t k = s + 1; k <= n; ++k) {
      const double logNfa = std::log((f ? 3.0 : 1.0) * (n - s)) + logChoose(n, k) +
                            logChoose(k, s) + (k - s) * std::log(alpha);
      if (logNfa <= std::log(nfa) + 1e-9) return k;
    }
    return n + 1;
  };
  for (VerificationModel model : {VerificationModel::Fundamental, VerificationModel::Homography})
    for (std::uint32_t n : {8u, 12u, 20u, 40u, 50u, 100u, 200u, 500u, 2000u})
      for (double nfa : {1e-3, 1.0, 100.0})
        EXPECT_EQ(chanceInliers(model, n, 512, 384, 3.0, nfa), direct(model, n, 512, 384, 3.0, nfa))
            << toString(model) << ", " << n << " correspondences, NFA " << nfa;
  // logFalseAlarms is the same ln NFA(k): the bar is the first k it puts at or below ln NFA,
  // and it is 0 where there is nothing to judge.
  for (VerificationModel model : {VerificationModel::Fundamental, VerificationModel::Homography})
    for (std::uint32_t n : {20u, 50u, 100u, 200u, 500u}) {
      const std::uint32_t bar = chanceInliers(model, n, 512, 384, 3.0, 1.0);
      ASSERT_LE(bar, n);
      EXPECT_LE(logFalseAlarms(model, n, bar, 512, 384, 3.0), 1e-9) << n;
      if (bar > (model == VerificationModel::Fundamental ? 8u : 5u)) {
        EXPECT_GT(logFalseAlarms(model, n, bar - 1, 512, 384, 3.0), -1e-9) << n;
      }
      EXPECT_LT(logFalseAlarms(model, n, n, 512, 384, 3.0),
                logFalseAlarms(model, n, bar, 512, 384, 3.0));
    }
  EXPECT_EQ(logFalseAlarms(VerificationModel::Fundamental, 7, 7, 512, 384, 3.0), 0.0);
  EXPECT_EQ(logFalseAlarms(VerificationModel::Fundamental, 50, 0, 512, 384, 3.0), 0.0);
  EXPECT_EQ(logFalseAlarms(VerificationModel::Fundamental, 50, 30, 0, 0, 3.0), 0.0);
  EXPECT_EQ(logFalseAlarms(VerificationModel::Off, 50, 30, 512, 384, 3.0), 0.0);
  // What the defaults ask at 512 x 384 (rtabmap-samples): below 20 up to ~50 correspondences,
  // then growing with them.
  EXPECT_EQ(chanceInliers(VerificationModel::Fundamental, 50, 512, 384, 3.0, 1.0), 19u);
  EXPECT_EQ(chanceInliers(VerificationModel::Fundamental, 100, 512, 384, 3.0, 1.0), 26u);
  EXPECT_EQ(chanceInliers(VerificationModel::Fundamental, 200, 512, 384, 3.0, 1.0), 36u);
  std::uint32_t last = 0;
  for (std::uint32_t n = 8; n < 1000; n += 7) {
    const std::uint32_t k = chanceInliers(VerificationModel::Fundamental, n, 640, 480, 3.0, 1.0);
    EXPECT_GE(k, last) << n;
    last = k;
  }
  // A wider threshold or a smaller image makes chance inliers likelier: the bar rises.
  EXPECT_GT(chanceInliers(VerificationModel::Fundamental, 200, 640, 480, 6.0, 1.0),
            chanceInliers(VerificationModel::Fundamental, 200, 640, 480, 3.0, 1.0));
  EXPECT_GT(chanceInliers(VerificationModel::Fundamental, 200, 320, 240, 3.0, 1.0),
            chanceInliers(VerificationModel::Fundamental, 200, 640, 480, 3.0, 1.0));
}

// Each stored observation has its own chance bar: a place reports a passing one before a
// failing one with more inliers; and a pair's bar is the higher of its two images' (alpha
// grows with an image's diameter over its area, not with its area alone).
TEST(Verification, APlaceReportsAPassingObservationAndThePairsHigherBar) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<float> x(0, 640), y(0, 480);
  ObservationFeatures query{640, 480, {}}, noise{640, 480, {}}, view{640, 480, {}};
  for (WordId q = 0; q < 1200; ++q) {
    query.features.push_back({q, x(rng), y(rng)});
    noise.features.push_back({q, x(rng), y(rng)});
  }
  for (WordId q = 5000; q < 5022; ++q) {
    const WordFeature f{q, x(rng), y(rng)};
    query.features.push_back(f);
    view.features.push_back(f);
  }
  const VerificationOptions o;
  const PairVerification ofNoise = verifyPair(query, noise, o), ofView = verifyPair(query, view, o);
  ASSERT_FALSE(ofNoise.passed);
  ASSERT_TRUE(ofView.passed);
  ASSERT_GT(ofNoise.inliers, ofView.inliers);  // chance explains more than the 22 of the view
  PlaceFeatures places;
  places.add(0, view);
  places.add(0, noise);  // the newest
  EXPECT_EQ(places.verify(query, 0, o), ofView);

  ObservationFeatures square{400, 400, {}}, wide{1000, 170, {}};  // 160,000 and 170,000 px
  for (WordId q = 0; q < 150; ++q) {
    const WordFeature f{q, 399 * (q % 10) / 10.0f, 169 * (q / 10) / 15.0f};
    square.features.push_back(f);
    wide.features.push_back(f);
  }
  // With second words each of the check's two tests has half the false alarms.
  const double perTest = o.secondWords ? o.maxFalseAlarms / 2 : o.maxFalseAlarms;
  const std::uint32_t bySquare =
      chanceInliers(VerificationModel::Fundamental, 150, 400, 400, 3.0, perTest);
  const std::uint32_t byWide =
      chanceInliers(VerificationModel::Fundamental, 150, 1000, 170, 3.0, perTest);
  ASSERT_GT(byWide, bySquare);
  EXPECT_EQ(verifyPair(square, wide, o).chanceInliers, byWide);
  EXPECT_EQ(verifyPair(wide, square, o).chanceInliers, byWide);
}

// Many random correspondences: RANSAC finds a fundamental matrix explaining 20 of them by
// chance, which a fixed bar of 20 accepts; the chance bar does not. A real two-view pair with
// as many correspondences still passes it.
TEST(Verification, ManyRandomCorrespondencesDoNotPassTheChanceBar) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<float> x(0, 640), y(0, 480);
  ObservationFeatures a{640, 480, {}}, b{640, 480, {}};
  for (WordId q = 0; q < 1200; ++q) {
    a.features.push_back({q, x(rng), y(rng)});
    b.features.push_back({q, x(rng), y(rng)});
  }
  VerificationOptions fixed;
  fixed.maxFalseAlarms = 0;
  const PairVerification byChance = verifyPair(a, b, fixed);
  ASSERT_EQ(byChance.correspondences, 1200u);
  EXPECT_TRUE(byChance.passed) << byChance.inliers << " inliers";
  EXPECT_EQ(byChance.chanceInliers, 0u);
  const PairVerification barred = verifyPair(a, b, VerificationOptions{});
  EXPECT_FALSE(barred.passed) << barred.inliers << " inliers, bar " << barred.chanceInliers;
  EXPECT_GT(barred.chanceInliers, 20u);
  EXPECT_EQ(barred.needed, barred.chanceInliers);
  // A continued loop closure's check asks fewer inliers (12) but applies its own chance bar,
  // consistentMaxFalseAlarms' (1 by default, above the fresh check's 1e-3; 100 here),
  // and reports the fresh one all the same: chance-level evidence is refused there too.
  VerificationOptions continued;
  continued.chanceBar = false;
  continued.minInliers = 12;
  continued.consistentMaxFalseAlarms = 100;
  const PairVerification lower = verifyPair(a, b, continued);
  EXPECT_FALSE(lower.passed) << lower.inliers << " inliers, bar " << lower.needed;
  EXPECT_EQ(lower.chanceInliers, barred.chanceInliers);
  EXPECT_EQ(lower.needed, chanceInliers(VerificationModel::Fundamental, 1200, 640, 480, 3.0,
                                        continued.consistentMaxFalseAlarms));
  EXPECT_GT(lower.needed, byChance.inliers);
  EXPECT_LT(lower.needed, barred.chanceInliers);
  // Without it (models from before it existed) a continued check asks min inliers alone.
  continued.consistentMaxFalseAlarms = 0;
  const PairVerification allowed = verifyPair(a, b, continued);
  EXPECT_TRUE(allowed.passed);
  EXPECT_EQ(allowed.needed, 12u);
  EXPECT_EQ(allowed.chanceInliers, barred.chanceInliers);
  // It is never above the fresh check's bar: none when the fresh check has none, the fresh one
  // when it is asked for fewer false alarms than a fresh check.
  continued.consistentMaxFalseAlarms = 1;
  continued.maxFalseAlarms = 0;
  EXPECT_EQ(verifyPair(a, b, continued).needed, 12u);
  EXPECT_TRUE(verifyPair(a, b, continued).passed);
  continued.maxFalseAlarms = 1;
  continued.consistentMaxFalseAlarms = 1e-3;
  EXPECT_EQ(verifyPair(a, b, continued).needed,
            chanceInliers(VerificationModel::Fundamental, 1200, 640, 480, 3.0, 1.0));

  // The candidate verifier applies the fresh bar to a fresh candidate, the lower one to a
  // continued candidate, and neither when both are off.
  PlaceFeatures places;
  places.add(0, b);
  const VerificationOptions defaults;
  const CandidateVerifier verifier = candidateVerifier(places, a, defaults);
  const PairVerification fresh = verifier.check(0, 20, false), next = verifier.check(0, 12, true);
  EXPECT_FALSE(fresh.passed);
  EXPECT_EQ(fresh.needed, barred.chanceInliers);
  EXPECT_FALSE(next.passed);
  // The defaults: 1 false alarm for a continued check, fewer (1e-3) for a fresh one.
  EXPECT_EQ(next.needed, chanceInliers(VerificationModel::Fundamental, 1200, 640, 480, 3.0,
                                       defaults.consistentMaxFalseAlarms));
  EXPECT_LT(next.needed, fresh.needed);
  VerificationOptions old = defaults;
  old.maxFalseAlarms = old.consistentMaxFalseAlarms = 0;
  const CandidateVerifier oldVerifier = candidateVerifier(places, a, old);
  EXPECT_TRUE(oldVerifier.check(0, 20, false).passed);
  EXPECT_TRUE(oldVerifier.check(0, 12, true).passed);

  // One real scene seen twice (~190 points in both views), with 200 random correspondences
  // added: half of them outliers, and a bar of ~50.
  std::vector<cv::Point3d> points = scene(4, false);
  TwoViews v = project(points, 0.1, {0.6, 0.0, 0.4}, 4, 0.0);
  const auto inScene = static_cast<WordId>(v.a.features.size());
  for (WordId q = 0; q < 200; ++q) {
    v.a.features.push_back({inScene + q, x(rng), y(rng)});
    v.b.features.push_back({inScene + q, x(rng), y(rng)});
  }
  const PairVerification real = verifyPair(v.a, v.b, VerificationOptions{});
  EXPECT_GT(real.chanceInliers, 40u);
  EXPECT_TRUE(real.passed) << real.inliers << " inliers of " << real.correspondences << ", bar "
                           << real.chanceInliers;
}

// Appends `count` correspondences at random positions of a 640 x 480 image pair, words from
// `first` on.
void addRandomCorrespondences(ObservationFeatures& a, ObservationFeatures& b, WordId first,
                              WordId count, std::mt19937_64& rng) {
  std::uniform_real_distribution<float> x(0, 640), y(0, 480);
  for (WordId q = first; q < first + count; ++q) {
    a.features.push_back({q, x(rng), y(rng)});
    b.features.push_back({q, x(rng), y(rng)});
  }
}

// A pass by a tight fit (VerificationOptions::tightFitFactor): a scene's 24 correspondences,
// fitting within about a pixel (0.5 px noise), among 64 random ones that lift the bar at the
// full 3 px above 24 (which chance inliers within 3 px sometimes reach). On, more scenes pass,
// some within less than 3 px with fewer inliers than `needed` and an ln NFA below the tight
// bar. A structure spread evenly over the 3 px, and random correspondences alone, never pass
// by a tight fit, and a check that passes without it passes with it.
TEST(Verification, ATightFitPassesWithFewerInliersAndChanceDoesNot) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<float> x(0, 640), y(0, 480);
  ASSERT_EQ(VerificationOptions{}.tightFitFactor, 1e-3);  // the default
  // Enough iterations to sample the scene's model (a quarter of the correspondences): what is
  // tested here is the bar, not how often RANSAC's 2,000 draw 7 inliers.
  VerificationOptions on;
  on.ransacIterations = 100000;
  VerificationOptions off = on;
  off.tightFitFactor = 0;
  int tight = 0, passedWith = 0, passedWithout = 0;
  for (std::uint64_t seed = 1; seed <= 8; ++seed) {
    const TwoViews scene24 = project(scene(seed, false), 0.1, {0.6, 0.0, 0.4}, seed, 0.0);
    ObservationFeatures a{640, 480, {}}, b{640, 480, {}};
    for (std::size_t i = 0; i < 24; ++i) {
      a.features.push_back(scene24.a.features[i]);
      b.features.push_back(scene24.b.features[i]);
    }
    addRandomCorrespondences(a, b, 24, 64, rng);
    const PairVerification without = verifyPair(a, b, off), with = verifyPair(a, b, on);
    ASSERT_GT(without.needed, 24u) << "seed " << seed;
    passedWithout += without.passed;
    passedWith += with.passed;
    if (without.passed) {
      EXPECT_TRUE(with.passed) << "seed " << seed;
    }
    if (!with.passed) {
      EXPECT_EQ(with.fitPixels, 0.0);
      continue;
    }
    if (with.inliers >= with.needed) {  // chance inliers and the refinement reached the bar
      EXPECT_EQ(with.fitPixels, on.ransacThreshold);
      continue;
    }
    ++tight;
    EXPECT_GE(with.inliers, on.minInliers);
    EXPECT_GE(with.fitPixels, 0.5);
    EXPECT_LT(with.fitPixels, on.ransacThreshold);
    EXPECT_LT(with.logFalseAlarms, std::log(on.maxFalseAlarms * on.tightFitFactor));
  }
  EXPECT_GE(tight, 1) << "of 8 scenes passed by a tight fit";
  EXPECT_GE(passedWith, passedWithout + 2)
      << passedWith << " of 8 passed, " << passedWithout << " without a tight fit";

  // Structure without precision: 24 correspondences of a sideways step (epipolar lines
  // horizontal), each up to 3 px off its line, uniformly, among the same 64 random ones. They
  // fit an epipolar model within the threshold, but no better than chance would within it:
  // no pass by a tight fit, with as many iterations.
  for (std::uint64_t seed = 1; seed <= 8; ++seed) {
    std::uniform_real_distribution<float> off3(-3.0f, 3.0f), disparity(5.0f, 60.0f);
    ObservationFeatures a{640, 480, {}}, b{640, 480, {}};
    for (WordId q = 0; q < 24;) {
      const float x1 = x(rng), y1 = y(rng), x2 = x1 - disparity(rng), y2 = y1 + off3(rng);
      if (x2 < 0 || y2 < 0 || y2 >= 480) continue;
      a.features.push_back({q, x1, y1});
      b.features.push_back({q, x2, y2});
      ++q;
    }
    addRandomCorrespondences(a, b, 24, 64, rng);
    // (It may pass at the full threshold: it is an epipolar structure within 3 px, and chance
    // inliers can lift it to the bar.)
    const PairVerification r = verifyPair(a, b, on);
    EXPECT_FALSE(r.passed && r.fitPixels < on.ransacThreshold)
        << "loose structure, seed " << seed << ": " << r.inliers << " inliers of "
        << r.correspondences << ", within " << r.fitPixels << " px";
  }

  on = VerificationOptions{};
  off = on;
  off.tightFitFactor = 0;
  for (std::uint32_t n : {30u, 60u, 120u, 400u}) {
    for (std::uint64_t seed = 1; seed <= 10; ++seed) {
      ObservationFeatures a{640, 480, {}}, b{640, 480, {}};
      addRandomCorrespondences(a, b, 0, n, rng);
      const PairVerification r = verifyPair(a, b, on);
      EXPECT_FALSE(r.passed) << n << " random correspondences, seed " << seed << ": " << r.inliers
                             << " inliers within " << r.fitPixels << " px";
      VerificationOptions continued = on;
      continued.chanceBar = false;
      continued.minInliers = on.consistentMinInliers;
      EXPECT_FALSE(verifyPair(a, b, continued).passed) << n << ", continued, seed " << seed;
    }
  }

  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    for (double outliers : {0.3, 0.6, 0.8}) {
      const TwoViews v = project(scene(seed, false), 0.15, {0.8, 0.05, 0.6}, seed, outliers);
      const PairVerification without = verifyPair(v.a, v.b, off), with = verifyPair(v.a, v.b, on);
      if (without.passed) {
        EXPECT_TRUE(with.passed) << "seed " << seed << ", outliers " << outliers;
        EXPECT_LE(with.logFalseAlarms, without.logFalseAlarms + 1e-9);
      }
    }
  }
}

}  // namespace
}  // namespace fabmap
