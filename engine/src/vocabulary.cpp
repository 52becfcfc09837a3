#include "fabmap/vocabulary.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <numeric>
#include <opencv2/features2d.hpp>
#include <opencv2/flann.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "fabmap/image_folder.hpp"
#include "fabmap/progress.hpp"

namespace fabmap {

FeatureType parseFeatureType(const std::string& name) {
  if (name == "sift") return FeatureType::Sift;
  if (name == "orb") return FeatureType::Orb;
  throw Error(fmt::format("unknown feature detector '{}' (expected sift or orb)", name));
}

std::string toString(FeatureType type) {
  return type == FeatureType::Sift ? "sift" : "orb";
}

Quantizer parseQuantizer(const std::string& name) {
  if (name == "exact") return Quantizer::Exact;
  if (name == "flann") return Quantizer::Flann;
  throw Error(fmt::format("unknown quantizer '{}' (expected exact or flann)", name));
}

std::string toString(Quantizer quantizer) {
  return quantizer == Quantizer::Exact ? "exact" : "flann";
}

void FeatureOptions::validate() const {
  if (maxFeatures < 0 || maxImageSize < 0)
    throw Error(fmt::format("max features {} and max image size {} must be >= 0", maxFeatures,
                            maxImageSize));
  // Written as a negation so that NaN fails too.
  if (!(verificationContrast >= 0.0 && verificationContrast < 0.04))
    throw Error(
        fmt::format("verification contrast {} is outside [0, 0.04): 0 adds no features, "
                    "and the words' own threshold is 0.04",
                    verificationContrast));
  if (verificationContrast > 0.0 && type != FeatureType::Sift)
    throw Error("a verification contrast needs the sift detector (orb has no contrast threshold)");
  if (verificationContrast > 0.0 && (verificationBelow < 1 || verificationBelow > 1000000))
    throw Error(
        fmt::format("verification below {} is outside 1..1000000 (the images that get "
                    "features for the check have fewer word features than this)",
                    verificationBelow));
}

FeatureOptions storedFeatureOptions(const std::string& detector, std::uint32_t maxFeatures,
                                    std::uint32_t maxImageSize, double verificationContrast,
                                    std::uint32_t verificationBelow) {
  constexpr std::uint32_t kMost = 1000000;
  if (maxFeatures > kMost)
    throw Error(fmt::format("max features {} is outside 0..{}", maxFeatures, kMost));
  if (maxImageSize > kMost)
    throw Error(fmt::format("max image size {} is outside 0..{}", maxImageSize, kMost));
  if (verificationContrast > 0.0 && verificationBelow > kMost)
    throw Error(
        fmt::format("verification below {} is outside 1..{} (the images that get "
                    "features for the check have fewer word features than this)",
                    verificationBelow, kMost));
  FeatureOptions features;
  features.type = parseFeatureType(detector);
  features.maxFeatures = static_cast<int>(maxFeatures);
  features.maxImageSize = static_cast<int>(maxImageSize);
  features.verificationContrast = verificationContrast;
  // Unused without a contrast: clamped only so that the conversion cannot wrap.
  features.verificationBelow =
      static_cast<int>(std::min<std::uint32_t>(verificationBelow, 1u << 30));
  features.validate();
  return features;
}

namespace {

// Indices of the features, strongest response first; stable, so that equal responses keep the
// detector's order.
std::vector<int> strongestFirst(const std::vector<cv::KeyPoint>& keypoints) {
  std::vector<int> order(keypoints.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](int a, int b) { return keypoints[a].response > keypoints[b].response; });
  return order;
}

// The `keep` strongest of the detector's features (all when 0), in the detector's order.
void keepStrongest(std::vector<cv::KeyPoint>& keypoints, cv::Mat& raw, std::size_t keep) {
  if (keep == 0 || keypoints.size() <= keep) return;
  std::vector<int> order = strongestFirst(keypoints);
  order.resize(keep);
  std::sort(order.begin(), order.end());
  std::vector<cv::KeyPoint> kept;
  cv::Mat rows(static_cast<int>(order.size()), raw.cols, raw.type());
  for (std::size_t i = 0; i < order.size(); ++i) {
    kept.push_back(keypoints[order[i]]);
    raw.row(order[i]).copyTo(rows.row(static_cast<int>(i)));
  }
  keypoints = std::move(kept);
  raw = rows;
}

// Appends to the words' features those of a second SIFT pass at `contrast` that are not among
// them (a weaker threshold finds the same extrema again, at the same positions), strongest
// first, up to `maxFeatures` in all (0: all).
void addVerificationFeatures(const cv::Mat& image, double contrast, int maxFeatures,
                             std::vector<cv::KeyPoint>& keypoints, cv::Mat& raw) {
  const std::size_t limit = maxFeatures > 0 ? static_cast<std::size_t>(maxFeatures) : SIZE_MAX;
  if (keypoints.size() >= limit) return;
  std::vector<cv::KeyPoint> weak;
  cv::Mat weakRaw;
  cv::SIFT::create(maxFeatures, 3, contrast)->detectAndCompute(image, cv::noArray(), weak, weakRaw);
  if (weak.empty()) return;
  const std::vector<int> order = strongestFirst(weak);
  const auto isWordFeature = [&](const cv::Point2f& p) {
    constexpr float kSame = 0.5f;  // pixels; the same extremum interpolates to the same point
    for (const auto& k : keypoints)
      if (std::abs(k.pt.x - p.x) < kSame && std::abs(k.pt.y - p.y) < kSame) return true;
    return false;
  };
  const std::size_t words = keypoints.size();
  std::vector<int> added;
  for (int i : order) {
    if (words + added.size() >= limit) break;
    if (!isWordFeature(weak[i].pt)) added.push_back(i);
  }
  if (added.empty()) return;
  cv::Mat rows(static_cast<int>(words + added.size()), weakRaw.cols, weakRaw.type());
  if (words > 0) raw.copyTo(rows.rowRange(0, static_cast<int>(words)));
  for (std::size_t j = 0; j < added.size(); ++j) {
    keypoints.push_back(weak[added[j]]);
    weakRaw.row(added[j]).copyTo(rows.row(static_cast<int>(words + j)));
  }
  raw = rows;
}

}  // namespace

ImageFeatures extractFeatures(const cv::Mat& grey, const FeatureOptions& options) {
  if (grey.empty() || grey.type() != CV_8UC1) throw Error("feature extraction needs a grey image");
  options.validate();
  cv::Mat image = grey;
  const int longer = std::max(grey.cols, grey.rows);
  if (options.maxImageSize > 0 && longer > options.maxImageSize) {
    const double scale = static_cast<double>(options.maxImageSize) / longer;
    cv::resize(grey, image, cv::Size(), scale, scale, cv::INTER_AREA);
  }
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat raw;
  if (options.type == FeatureType::Sift) {
    auto sift = cv::SIFT::create(options.maxFeatures);
    sift->detectAndCompute(image, cv::noArray(), keypoints, raw);
  } else {
    auto orb = cv::ORB::create(options.maxFeatures > 0 ? options.maxFeatures : 1500);
    orb->detectAndCompute(image, cv::noArray(), keypoints, raw);
  }
  keepStrongest(keypoints, raw, static_cast<std::size_t>(std::max(options.maxFeatures, 0)));
  ImageFeatures f;
  f.wordFeatures = keypoints.size();
  if (options.type == FeatureType::Sift && options.verificationContrast > 0.0 &&
      f.wordFeatures < static_cast<std::size_t>(options.verificationBelow))
    addVerificationFeatures(image, options.verificationContrast, options.maxFeatures, keypoints,
                            raw);
  f.size = image.size();
  for (const auto& k : keypoints) f.points.push_back(k.pt);
  if (raw.empty()) {
    f.descriptors = cv::Mat(0, options.type == FeatureType::Sift ? 128 : 256, CV_32F);
  } else if (raw.type() == CV_8U) {
    // Binary descriptors as 0/1 floats: squared Euclidean distance equals Hamming distance,
    // so one k-means and one quantizer serve both detectors.
    f.descriptors = cv::Mat(raw.rows, raw.cols * 8, CV_32F);
    for (int r = 0; r < raw.rows; ++r) {
      const auto* in = raw.ptr<std::uint8_t>(r);
      auto* out = f.descriptors.ptr<float>(r);
      for (int b = 0; b < raw.cols * 8; ++b) out[b] = (in[b / 8] >> (b % 8)) & 1 ? 1.0f : 0.0f;
    }
  } else {
    raw.convertTo(f.descriptors, CV_32F);
  }
  return f;
}

namespace {

std::shared_ptr<cv::flann::Index> buildIndex(const cv::Mat& centers) {
  // OpenCV 4.6's FLANN draws its kd-trees from the thread's OpenCV RNG (cv::theRNG), not from
  // std::rand: set it, so that every vocabulary of these centres, in any process or thread,
  // quantizes alike whatever drew from it before. The state is a fresh thread's, as in a process
  // that builds its index before drawing (the server, `words`, a robot's client), and the
  // caller's is restored. k-means' per-iteration trees are built the same way: its seed decides
  // the initial centres only.
  cv::RNG& rng = cv::theRNG();
  const std::uint64_t saved = rng.state;
  rng.state = 0xffffffffu;
  auto index = std::make_shared<cv::flann::Index>(centers, cv::flann::KDTreeIndexParams(4));
  rng.state = saved;
  return index;
}

// The k nearest centres of each row, nearest first, as a rows x k CV_32S matrix: FLANN's
// (approximate) when there is an index, else brute force. FLANN marks a missing one -1.
cv::Mat nearestCentres(const cv::Mat& data, const cv::Mat& centers, cv::flann::Index* index,
                       int k) {
  cv::Mat indices;
  if (index != nullptr) {
    cv::Mat dists;
    index->knnSearch(data, indices, dists, k, cv::flann::SearchParams(64));
  } else {
    indices.create(data.rows, k, CV_32S);
    cv::BFMatcher matcher(cv::NORM_L2);
    std::vector<std::vector<cv::DMatch>> matches;
    matcher.knnMatch(data, centers, matches, k);
    for (const auto& m : matches)
      for (int c = 0; c < k; ++c) indices.at<int>(m[0].queryIdx, c) = m[c].trainIdx;
  }
  return indices;
}

std::vector<WordId> nearest(const cv::Mat& data, const cv::Mat& centers, cv::flann::Index* index) {
  std::vector<WordId> result(data.rows);
  if (data.rows == 0) return result;
  const cv::Mat indices = nearestCentres(data, centers, index, 1);
  for (int r = 0; r < data.rows; ++r) result[r] = static_cast<WordId>(indices.at<int>(r, 0));
  return result;
}

// The second-nearest centre of each row, given its nearest (`first`): the nearer of the two
// closest centres found that is not `first` (kNoWord with a single centre, or when FLANN found
// one only). A separate search, so that the nearest words stay exactly those of `nearest`
// above (a 2-NN FLANN search prunes differently and can return another first neighbour).
std::vector<WordId> secondNearest(const cv::Mat& data, const cv::Mat& centers,
                                  cv::flann::Index* index, const std::vector<WordId>& first) {
  std::vector<WordId> result(data.rows, kNoWord);
  if (data.rows == 0 || centers.rows < 2) return result;
  const cv::Mat indices = nearestCentres(data, centers, index, 2);
  for (int r = 0; r < data.rows; ++r) {
    const auto a = static_cast<WordId>(indices.at<int>(r, 0));
    const auto b = static_cast<WordId>(indices.at<int>(r, 1));
    const WordId second = a != first[r] ? a : b;
    result[r] = second == first[r] ? kNoWord : second;
  }
  return result;
}

}  // namespace

Vocabulary::Vocabulary(FeatureOptions features, cv::Mat centers, Quantizer quantizer)
    : features_(features), centers_(std::move(centers)), quantizer_(quantizer) {
  try {
    features_.validate();
  } catch (const Error& e) {
    throw Error(fmt::format("vocabulary: {}", e.what()));
  }
  if (centers_.empty() || centers_.type() != CV_32F) {
    throw Error("vocabulary: centres must be a non-empty CV_32F matrix");
  }
  const int expected = features_.type == FeatureType::Sift ? 128 : 256;
  if (centers_.cols != expected) {
    throw Error(fmt::format("vocabulary: {} words have {} dimensions, but {} descriptors have {}",
                            centers_.rows, centers_.cols, toString(features_.type), expected));
  }
  if (quantizer_ == Quantizer::Flann) index_ = buildIndex(centers_);
  signatures_ = std::make_shared<const SignatureProjection>(centers_);
}

std::vector<WordId> Vocabulary::nearestWords(const cv::Mat& descriptors) const {
  if (descriptors.rows > 0 && (descriptors.cols != centers_.cols || descriptors.type() != CV_32F)) {
    throw Error(fmt::format("descriptors have {} dimensions, the vocabulary {}", descriptors.cols,
                            centers_.cols));
  }
  return nearest(descriptors, centers_, index_.get());
}

Observation Vocabulary::quantize(const cv::Mat& descriptors) const {
  std::vector<WordId> words = nearestWords(descriptors);
  std::sort(words.begin(), words.end());
  words.erase(std::unique(words.begin(), words.end()), words.end());
  return words;
}

Observation Vocabulary::wordsOfImage(const cv::Mat& grey) const {
  return quantize(extractFeatures(grey, features_.wordsOnly()).descriptors);
}

Vocabulary::ImageWords Vocabulary::describeImage(const cv::Mat& grey) const {
  const ImageFeatures f = extractFeatures(grey, features_);
  const std::vector<WordId> nearest = nearestWords(f.descriptors);
  const std::vector<WordId> second = secondNearest(f.descriptors, centers_, index_.get(), nearest);
  const std::vector<Signature> signatures = signatures_->of(f.descriptors);
  ImageWords out;
  out.features.width = static_cast<std::uint32_t>(f.size.width);
  out.features.height = static_cast<std::uint32_t>(f.size.height);
  out.features.features.reserve(nearest.size());
  for (std::size_t i = 0; i < nearest.size(); ++i)
    out.features.features.push_back(
        {nearest[i], f.points[i].x, f.points[i].y, second[i], signatures[i]});
  out.features.hasSignatures = true;
  out.words.assign(nearest.begin(), nearest.begin() + static_cast<std::ptrdiff_t>(f.wordFeatures));
  std::sort(out.words.begin(), out.words.end());
  out.words.erase(std::unique(out.words.begin(), out.words.end()), out.words.end());
  return out;
}

cv::Mat kmeansCenters(const cv::Mat& data, const KMeansOptions& options) {
  const int n = data.rows, d = data.cols;
  const int k = static_cast<int>(options.clusters);
  if (k < 1) throw Error("k-means: need at least one cluster");
  if (n < k) {
    throw Error(
        fmt::format("k-means: {} descriptors cannot make {} words: use a smaller "
                    "vocabulary or more training images",
                    n, k));
  }
  std::mt19937_64 rng(options.seed);
  cv::Mat centers(k, d, CV_32F);
  auto sqDist = [d](const float* a, const float* b) {
    float s = 0.f;
    for (int j = 0; j < d; ++j) {
      const float t = a[j] - b[j];
      s += t * t;
    }
    return s;
  };

  // Seeding: k-means++ on a subsample while it stays affordable, else distinct random rows.
  std::vector<int> rows(n);
  std::iota(rows.begin(), rows.end(), 0);
  std::shuffle(rows.begin(), rows.end(), rng);
  const std::int64_t sampleSize = std::min<std::int64_t>(n, std::max<std::int64_t>(20000, 4 * k));
  if (static_cast<double>(sampleSize) * k * d <= 1e10) {
    std::vector<float> best(sampleSize, std::numeric_limits<float>::max());
    data.row(rows[0]).copyTo(centers.row(0));
    for (int c = 1; c < k; ++c) {
      const float* last = centers.ptr<float>(c - 1);
      double total = 0.0;
      for (std::int64_t i = 0; i < sampleSize; ++i) {
        best[i] = std::min(best[i], sqDist(data.ptr<float>(rows[i]), last));
        total += best[i];
      }
      std::int64_t pick = 0;
      if (total > 0.0) {
        double target = std::uniform_real_distribution<double>(0.0, total)(rng);
        for (pick = 0; pick + 1 < sampleSize; ++pick) {
          target -= best[pick];
          if (target <= 0.0) break;
        }
      } else {
        pick = c % sampleSize;
      }
      data.row(rows[pick]).copyTo(centers.row(c));
      if (options.progress)
        options.progress(c, static_cast<std::uint64_t>(k) + options.iterations * k);
    }
  } else {
    for (int c = 0; c < k; ++c) data.row(rows[c]).copyTo(centers.row(c));
  }

  std::vector<WordId> assignment(n, 0), previous;
  for (int it = 0; it < options.iterations; ++it) {
    std::shared_ptr<cv::flann::Index> index;
    if (options.assignment == Quantizer::Flann && k > 64) index = buildIndex(centers);
    previous = assignment;
    assignment = nearest(data, centers, index.get());
    std::size_t changed = 0;
    for (int i = 0; i < n; ++i) changed += assignment[i] != previous[i];
    cv::Mat sums = cv::Mat::zeros(k, d, CV_64F);
    std::vector<int> members(k, 0);
    for (int i = 0; i < n; ++i) {
      const float* x = data.ptr<float>(i);
      double* s = sums.ptr<double>(static_cast<int>(assignment[i]));
      for (int j = 0; j < d; ++j) s[j] += x[j];
      ++members[assignment[i]];
    }
    int empty = 0;
    for (int c = 0; c < k; ++c) {
      float* out = centers.ptr<float>(c);
      if (members[c] == 0) {
        ++empty;
        data.row(std::uniform_int_distribution<int>(0, n - 1)(rng)).copyTo(centers.row(c));
        continue;
      }
      const double* s = sums.ptr<double>(c);
      for (int j = 0; j < d; ++j) out[j] = static_cast<float>(s[j] / members[c]);
    }
    spdlog::debug("k-means iteration {}: {} assignments changed, {} empty clusters re-seeded",
                  it + 1, it == 0 ? n : changed, empty);
    if (options.progress)
      options.progress(static_cast<std::uint64_t>(k) * (it + 2),
                       static_cast<std::uint64_t>(k) * (options.iterations + 1));
    if (it > 0 && changed <= static_cast<std::size_t>(n) / 1000 && empty == 0) break;
  }
  return centers;
}

ImageTrainingResult trainFromImages(const std::vector<std::filesystem::path>& images,
                                    const ImageTrainingOptions& options) {
  if (images.empty()) throw Error("training needs at least one image");
  std::mt19937_64 rng(options.seed);
  std::vector<ImageFeatures> features;
  features.reserve(images.size());
  std::size_t total = 0;
  {
    ProgressBar bar("features", images.size());
    // The words' features alone: the vocabulary and the tree learn what an image's words are.
    const FeatureOptions words = options.features.wordsOnly();
    for (std::size_t i = 0; i < images.size(); ++i) {
      features.push_back(extractFeatures(loadGreyImage(images[i]), words));
      total += features.back().descriptors.rows;
      bar.update(i + 1);
    }
  }
  const double perWord = static_cast<double>(total) / options.vocabularySize;
  spdlog::info("{} training images, {} descriptors: {:.1f} per word of V = {}", images.size(),
               total, perWord, options.vocabularySize);
  if (options.minDescriptorsPerWord > 0 && perWord < options.minDescriptorsPerWord) {
    throw Error(fmt::format(
        "{} descriptors from {} images make {:.1f} per word for V = {}, fewer than {:g}: such "
        "words are noise. Train on more images, use a smaller --vocab-size (at most {}), or "
        "allow it with --min-descriptors-per-word 0",
        total, images.size(), perWord, options.vocabularySize, options.minDescriptorsPerWord,
        static_cast<std::size_t>(static_cast<double>(total) / options.minDescriptorsPerWord)));
  }
  if (options.minDescriptorsPerWord > 0 && perWord < 3 * options.minDescriptorsPerWord) {
    spdlog::warn(
        "only {:.1f} training descriptors per word (V = {}): the vocabulary is thin; "
        "more training images would make its words more repeatable",
        perWord, options.vocabularySize);
  }

  // Descriptors for k-means: all, or a uniform sample.
  std::vector<std::pair<std::uint32_t, std::uint32_t>> refs;  // (image, row)
  refs.reserve(total);
  for (std::uint32_t i = 0; i < features.size(); ++i)
    for (int r = 0; r < features[i].descriptors.rows; ++r) refs.emplace_back(i, r);
  if (options.maxDescriptors > 0 && refs.size() > options.maxDescriptors) {
    std::shuffle(refs.begin(), refs.end(), rng);
    refs.resize(options.maxDescriptors);
  }
  const int dim = options.features.type == FeatureType::Sift ? 128 : 256;
  cv::Mat data(static_cast<int>(refs.size()), dim, CV_32F);
  for (std::size_t r = 0; r < refs.size(); ++r)
    features[refs[r].first]
        .descriptors.row(static_cast<int>(refs[r].second))
        .copyTo(data.row(static_cast<int>(r)));

  KMeansOptions km;
  km.clusters = options.vocabularySize;
  km.seed = options.seed;
  km.iterations = options.iterations;
  km.assignment = options.quantizer;
  ProgressBar bar("k-means", 1000);
  km.progress = [&bar](std::uint64_t done, std::uint64_t all) {
    bar.update(all ? done * 1000 / all : 0);
  };
  cv::Mat centers = kmeansCenters(data, km);
  bar.finish();

  ImageTrainingResult result{Vocabulary(options.features, centers, options.quantizer), {}, total};
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (const auto& f : features) {
    const std::vector<WordId> words = result.vocabulary.nearestWords(f.descriptors);
    auto observationOf = [&](const cv::Rect2f& window) {
      Observation z;
      for (std::size_t p = 0; p < words.size(); ++p)
        if (window.contains(f.points[p])) z.push_back(words[p]);
      std::sort(z.begin(), z.end());
      z.erase(std::unique(z.begin(), z.end()), z.end());
      return z;
    };
    result.observations.push_back(observationOf(
        cv::Rect2f(0, 0, static_cast<float>(f.size.width), static_cast<float>(f.size.height))));
    for (int c = 0; c < options.cropsPerImage; ++c) {
      float w = static_cast<float>(f.size.width * (0.4 + 0.4 * unit(rng)));
      float h = w * 0.75f;
      if (h > f.size.height) {
        h = static_cast<float>(f.size.height);
        w = h / 0.75f;
      }
      const float x = static_cast<float>(unit(rng) * (f.size.width - w));
      const float y = static_cast<float>(unit(rng) * (f.size.height - h));
      result.observations.push_back(observationOf(cv::Rect2f(x, y, w, h)));
    }
  }
  return result;
}

}  // namespace fabmap
