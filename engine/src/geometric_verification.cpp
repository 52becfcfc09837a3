#include "fabmap/geometric_verification.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <opencv2/calib3d.hpp>
#include <utility>

namespace fabmap {

VerificationModel parseVerificationModel(const std::string& name) {
  if (name == "fundamental") return VerificationModel::Fundamental;
  if (name == "homography") return VerificationModel::Homography;
  if (name == "off") return VerificationModel::Off;
  throw Error(
      fmt::format("unknown verification '{}' (expected fundamental, homography or off)", name));
}

std::string toString(VerificationModel model) {
  switch (model) {
    case VerificationModel::Fundamental:
      return "fundamental";
    case VerificationModel::Homography:
      return "homography";
    case VerificationModel::Off:
      break;
  }
  return "off";
}

void VerificationOptions::validate() const {
  if (!enabled()) return;
  if (minInliers < 8 || minInliers > 100000)
    throw Error(fmt::format("min inliers {} is outside 8..100000", minInliers));
  // 32: the checks a reply can carry (Reply.checks).
  if (top < 1 || top > 32) throw Error(fmt::format("verify top {} is outside 1..32", top));
  if (!(ransacThreshold > 0.0 && ransacThreshold <= 100.0))
    throw Error(fmt::format("RANSAC threshold {} px is outside (0, 100]", ransacThreshold));
  if (ransacIterations < 10 || ransacIterations > 1000000)
    throw Error(fmt::format("RANSAC iterations {} are outside 10..1000000", ransacIterations));
  if (observationsPerPlace < 1 || observationsPerPlace > PlaceFeatures::kKept)
    throw Error(fmt::format("observations per place {} is outside 1..{}", observationsPerPlace,
                            PlaceFeatures::kKept));
  if (maxOccurrences < 1 || maxOccurrences > 4)
    throw Error(fmt::format("max occurrences {} is outside 1..4", maxOccurrences));
}

namespace {

// Features sorted by word.
std::vector<WordFeature> byWord(const ObservationFeatures& f) {
  std::vector<WordFeature> all = f.features;
  std::stable_sort(all.begin(), all.end(),
                   [](const WordFeature& a, const WordFeature& b) { return a.word < b.word; });
  return all;
}

}  // namespace

PairVerification verifyPair(const ObservationFeatures& query, const ObservationFeatures& stored,
                            const VerificationOptions& options) {
  PairVerification result;
  if (!options.enabled() || query.empty() || stored.empty()) return result;
  const auto a = byWord(query), b = byWord(stored);
  // Tentative correspondences: every pair of features of a word seen at most
  // options.maxOccurrences times in each image (a word seen more often, on a repeated
  // texture, says nothing about where).
  std::vector<cv::Point2f> pa, pb;
  std::vector<std::pair<std::uint32_t, std::uint32_t>> index;  // feature of a, of b
  for (std::size_t i = 0, j = 0; i < a.size() && j < b.size();) {
    if (a[i].word < b[j].word) {
      ++i;
    } else if (b[j].word < a[i].word) {
      ++j;
    } else {
      std::size_t ie = i, je = j;
      while (ie < a.size() && a[ie].word == a[i].word) ++ie;
      while (je < b.size() && b[je].word == b[j].word) ++je;
      if (ie - i <= options.maxOccurrences && je - j <= options.maxOccurrences) {
        for (std::size_t x = i; x < ie; ++x) {
          for (std::size_t y = j; y < je; ++y) {
            pa.emplace_back(a[x].x, a[x].y);
            pb.emplace_back(b[y].x, b[y].y);
            index.emplace_back(static_cast<std::uint32_t>(x), static_cast<std::uint32_t>(y));
          }
        }
      }
      i = ie;
      j = je;
    }
  }
  result.correspondences = static_cast<std::uint32_t>(pa.size());
  const std::size_t minimal = options.model == VerificationModel::Fundamental ? 8 : 4;
  if (pa.size() < std::max<std::size_t>(minimal, options.minInliers)) return result;
  std::vector<std::uint8_t> mask;
  try {
    cv::Mat model;
    if (options.model == VerificationModel::Fundamental) {
      // Plain RANSAC, not USAC: USAC (with or without its local optimisation) also lifts the
      // inliers of wrong candidates (measured on the demo's routes: up to 20, against 15 with
      // RANSAC), which eats the margin below min_inliers; it is ~10x faster, though.
      model = cv::findFundamentalMat(pa, pb, cv::FM_RANSAC, options.ransacThreshold, 0.999,
                                     options.ransacIterations, mask);
    } else {
      model = cv::findHomography(pa, pb, cv::RANSAC, options.ransacThreshold, mask,
                                 options.ransacIterations, 0.999);
    }
    if (model.empty()) mask.clear();
  } catch (const cv::Exception&) {
    mask.clear();  // degenerate configurations (all points on a line, say): no model
  }
  // Inliers are features, not pairs: a feature of a repeated word counts once on each side.
  std::vector<std::uint8_t> usedA(a.size(), 0), usedB(b.size(), 0);
  std::uint32_t inA = 0, inB = 0;
  for (std::size_t k = 0; k < mask.size(); ++k) {
    if (!mask[k]) continue;
    inA += !usedA[index[k].first];
    inB += !usedB[index[k].second];
    usedA[index[k].first] = usedB[index[k].second] = 1;
  }
  result.inliers = std::min(inA, inB);
  result.passed = result.inliers >= options.minInliers;
  return result;
}

void PlaceFeatures::add(PlaceId place, ObservationFeatures features) {
  if (place >= places_.size()) places_.resize(static_cast<std::size_t>(place) + 1);
  if (features.empty()) return;  // nothing to verify against
  auto& stored = places_[place];
  stored.push_back(std::move(features));
  if (stored.size() > kKept) stored.erase(stored.begin());
}

PairVerification PlaceFeatures::verify(const ObservationFeatures& query, PlaceId place,
                                       const VerificationOptions& options) const {
  PairVerification best;
  if (place >= places_.size()) return best;
  const auto& stored = places_[place];
  std::uint32_t tried = 0;
  for (auto it = stored.rbegin(); it != stored.rend() && tried < options.observationsPerPlace;
       ++it) {
    ++tried;
    const PairVerification v = verifyPair(query, *it, options);
    if (v.inliers > best.inliers ||
        (v.inliers == best.inliers && v.correspondences > best.correspondences))
      best = v;
  }
  return best;
}

}  // namespace fabmap
