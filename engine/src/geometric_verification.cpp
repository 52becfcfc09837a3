#include "fabmap/geometric_verification.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <cstdlib>
#include <opencv2/calib3d.hpp>
#include <utility>

namespace fabmap {

VerificationModel parseVerificationModel(const std::string& name) {
  if (name == "fundamental") return VerificationModel::Fundamental;
  if (name == "homography") return VerificationModel::Homography;
  if (name == "off") return VerificationModel::Off;
  throw Error(fmt::format("unknown verification '{}' (expected fundamental, homography or off)",
                          name));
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
  if (top < 1 || top > 100) throw Error(fmt::format("verify top {} is outside 1..100", top));
  if (!(ransacThreshold > 0.0 && ransacThreshold <= 100.0))
    throw Error(fmt::format("RANSAC threshold {} px is outside (0, 100]", ransacThreshold));
  if (ransacIterations < 10 || ransacIterations > 1000000)
    throw Error(fmt::format("RANSAC iterations {} are outside 10..1000000", ransacIterations));
  if (observationsPerPlace < 1)
    throw Error("verification needs at least one observation per place");
}

namespace {

// (word, position) of the words seen exactly once, sorted by word.
std::vector<std::pair<WordId, cv::Point2f>> uniqueWords(const ObservationFeatures& f) {
  std::vector<std::pair<WordId, cv::Point2f>> all;
  all.reserve(f.features.size());
  for (const auto& w : f.features) all.emplace_back(w.word, cv::Point2f(w.x, w.y));
  std::sort(all.begin(), all.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  std::vector<std::pair<WordId, cv::Point2f>> unique;
  unique.reserve(all.size());
  for (std::size_t i = 0; i < all.size();) {
    std::size_t j = i + 1;
    while (j < all.size() && all[j].first == all[i].first) ++j;
    if (j == i + 1) unique.push_back(all[i]);
    i = j;
  }
  return unique;
}

}  // namespace

PairVerification verifyPair(const ObservationFeatures& query, const ObservationFeatures& stored,
                            const VerificationOptions& options) {
  PairVerification result;
  if (!options.enabled() || query.empty() || stored.empty()) return result;
  const auto a = uniqueWords(query), b = uniqueWords(stored);
  std::vector<cv::Point2f> pa, pb;
  for (std::size_t i = 0, j = 0; i < a.size() && j < b.size();) {
    if (a[i].first < b[j].first) {
      ++i;
    } else if (b[j].first < a[i].first) {
      ++j;
    } else {
      pa.push_back(a[i++].second);
      pb.push_back(b[j++].second);
    }
  }
  result.correspondences = static_cast<std::uint32_t>(pa.size());
  const std::size_t minimal = options.model == VerificationModel::Fundamental ? 8 : 4;
  if (pa.size() < std::max<std::size_t>(minimal, options.minInliers)) return result;
  std::vector<std::uint8_t> mask;
  try {
    cv::Mat model;
    if (options.model == VerificationModel::Fundamental) {
      static const int method = std::getenv("FM_METHOD") ? std::atoi(std::getenv("FM_METHOD")) : cv::FM_RANSAC;
      model = cv::findFundamentalMat(pa, pb, method, options.ransacThreshold, 0.999,
                                     options.ransacIterations, mask);
    } else {
      model = cv::findHomography(pa, pb, cv::RANSAC, options.ransacThreshold, mask,
                                 options.ransacIterations, 0.999);
    }
    if (model.empty()) mask.clear();
  } catch (const cv::Exception&) {
    mask.clear();  // degenerate configurations (all points on a line, say): no model
  }
  result.inliers = static_cast<std::uint32_t>(std::count(mask.begin(), mask.end(), 1));
  result.passed = result.inliers >= options.minInliers;
  return result;
}

void PlaceFeatures::add(PlaceId place, ObservationFeatures features) {
  if (place >= places_.size()) places_.resize(static_cast<std::size_t>(place) + 1);
  places_[place].push_back(std::move(features));
}

PairVerification PlaceFeatures::verify(const ObservationFeatures& query, PlaceId place,
                                       const VerificationOptions& options) const {
  PairVerification best;
  if (place >= places_.size()) return best;
  const auto& stored = places_[place];
  std::uint32_t tried = 0;
  for (auto it = stored.rbegin(); it != stored.rend() && tried < options.observationsPerPlace;
       ++it) {
    if (it->empty()) continue;
    ++tried;
    const PairVerification v = verifyPair(query, *it, options);
    if (v.inliers > best.inliers ||
        (v.inliers == best.inliers && v.correspondences > best.correspondences))
      best = v;
  }
  return best;
}

}  // namespace fabmap
