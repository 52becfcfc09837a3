// Vocabulary: k-means, quantization and training from images.

#include <gtest/gtest.h>

#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "fabmap/vocabulary.hpp"

namespace fabmap {
namespace {

namespace fs = std::filesystem;

TEST(KMeans, FindsWellSeparatedClustersDeterministically) {
  std::mt19937_64 rng(1);
  std::normal_distribution<float> noise(0.f, 0.05f);
  const int k = 8, d = 16, per = 200;
  cv::Mat truth(k, d, CV_32F);
  for (int c = 0; c < k; ++c)
    for (int j = 0; j < d; ++j)
      truth.at<float>(c, j) = (j == c ? 5.f : 0.f) + (j == c + 8 ? 3.f : 0.f);
  cv::Mat data(k * per, d, CV_32F);
  for (int i = 0; i < k * per; ++i)
    for (int j = 0; j < d; ++j) data.at<float>(i, j) = truth.at<float>(i % k, j) + noise(rng);
  for (auto assignment : {Quantizer::Exact, Quantizer::Flann}) {
    KMeansOptions o;
    o.clusters = k;
    o.seed = 42;
    o.assignment = assignment;
    const cv::Mat a = kmeansCenters(data, o);
    const cv::Mat b = kmeansCenters(data, o);
    EXPECT_EQ(cv::norm(a, b), 0.0) << "same seed, same centres";
    for (int c = 0; c < k; ++c) {
      double best = 1e9;
      for (int r = 0; r < k; ++r) best = std::min(best, cv::norm(a.row(r), truth.row(c)));
      EXPECT_LT(best, 0.1) << "cluster " << c;
    }
  }
  KMeansOptions tooMany;
  tooMany.clusters = k * per + 1;
  EXPECT_THROW(kmeansCenters(data, tooMany), Error);
}

TEST(Vocabulary, QuantizesToTheNearestWord) {
  cv::Mat centers = cv::Mat::zeros(300, 128, CV_32F);
  for (int r = 0; r < 300; ++r) centers.at<float>(r, r % 128) = 1.f + static_cast<float>(r / 128);
  const Vocabulary exact(FeatureOptions{}, centers, Quantizer::Exact);
  const Vocabulary flann(FeatureOptions{}, centers, Quantizer::Flann);
  cv::Mat queries = centers.rowRange(0, 50).clone() + 0.01;
  const auto e = exact.nearestWords(queries);
  for (int r = 0; r < 50; ++r) EXPECT_EQ(e[r], static_cast<WordId>(r));
  const auto f = flann.nearestWords(queries);
  int agree = 0;
  for (int r = 0; r < 50; ++r) agree += f[r] == e[r];
  EXPECT_GE(agree, 45);
  EXPECT_THROW(exact.nearestWords(cv::Mat::zeros(2, 64, CV_32F)), Error);
  EXPECT_THROW(Vocabulary(FeatureOptions{}, cv::Mat::zeros(10, 64, CV_32F), Quantizer::Exact),
               Error);
}

cv::Mat texturedImage(std::mt19937_64& rng) {
  cv::Mat img(240, 320, CV_8UC1, cv::Scalar(128));
  std::uniform_int_distribution<int> x(0, 319), y(0, 239), r(3, 25), g(0, 255);
  for (int i = 0; i < 120; ++i) {
    cv::circle(img, {x(rng), y(rng)}, r(rng), cv::Scalar(g(rng)), cv::FILLED);
    cv::rectangle(img, cv::Rect(x(rng), y(rng), r(rng), r(rng)), cv::Scalar(g(rng)), cv::FILLED);
  }
  return img;
}

TEST(Vocabulary, TrainsFromImages) {
  for (auto type : {FeatureType::Sift, FeatureType::Orb}) {
    const fs::path dir = fs::temp_directory_path() / ("fabmap-vocab-" + std::to_string(::getpid()));
    fs::create_directories(dir);
    std::mt19937_64 rng(5);
    std::vector<fs::path> images;
    for (int i = 0; i < 4; ++i) {
      images.push_back(dir / (std::to_string(i) + ".png"));
      cv::imwrite(images.back().string(), texturedImage(rng));
    }
    ImageTrainingOptions o;
    o.vocabularySize = 50;
    o.features.type = type;
    o.cropsPerImage = 3;
    const ImageTrainingResult r = trainFromImages(images, o);
    EXPECT_EQ(r.vocabulary.size(), 50u);
    EXPECT_EQ(r.observations.size(), 16u);
    EXPECT_GT(r.observations[0].size(), 10u);
    // An image's words are those of its whole-image training observation.
    EXPECT_EQ(r.vocabulary.wordsOfImage(cv::imread(images[0].string(), cv::IMREAD_GRAYSCALE)),
              r.observations[0]);
    o.vocabularySize = 1000000;
    EXPECT_THROW(trainFromImages(images, o), Error);
    images.push_back(dir / "missing.png");
    o.vocabularySize = 50;
    EXPECT_THROW(trainFromImages(images, o), Error);
    fs::remove_all(dir);
  }
}

}  // namespace
}  // namespace fabmap
