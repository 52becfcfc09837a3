#pragma once
// Geometric verification of a loop-closure candidate (FAB-MAP 2.0, DBoW2, RTAB-Map do the
// same): the query's features are put in correspondence with a stored observation's by word
// id, and a RANSAC epipolar model must explain enough of them. Appearance alone cannot tell
// two similar corridors apart; the scene's geometry can.

#include <cstdint>
#include <string>
#include <vector>

#include "fabmap/place_index.hpp"
#include "fabmap/types.hpp"

namespace fabmap {

enum class VerificationModel {
  Off,          // no check: a loop closes on the posterior alone
  Fundamental,  // a fundamental matrix (any rigid scene, any camera motion)
  Homography,   // a homography (planar scenes, or rotation only)
};
VerificationModel parseVerificationModel(const std::string& name);  // fundamental|homography|off
std::string toString(VerificationModel model);

struct VerificationOptions {
  VerificationModel model = VerificationModel::Fundamental;
  // Inliers a candidate needs. A fundamental matrix has 7 degrees of freedom: RANSAC fits 8-10
  // inliers to random correspondences easily, so the bar must be well above that.
  std::uint32_t minInliers = 20;
  // Inliers a candidate needs when it continues the robot's previous loop closure: at most
  // consistentSteps places from that place along its route (CandidateVerifier says why).
  // 12: above the 8-10 inliers RANSAC fits to random correspondences. 0 = no allowance.
  std::uint32_t consistentMinInliers = 12;
  std::uint32_t consistentSteps = 3;
  // Candidates tried, best posterior first, when the best fails (1..32). FAB-MAP ranks the
  // right place first for most revisits; the next ones are mostly its temporal neighbours.
  std::uint32_t top = 3;
  // RANSAC inlier distance in pixels of the images the features come from (640 px on the
  // longer side by default), and its iteration cap.
  double ransacThreshold = 3.0;
  int ransacIterations = 2000;
  // Correspondences come from words seen at most this often in each image (every pair of
  // their features); 1 = words seen exactly once. 2 doubles the correct candidates' inliers
  // on real images and adds one or two to wrong ones' (docs/RESULTS.md).
  std::uint32_t maxOccurrences = 2;
  // Stored observations (with features) of one candidate place tried, newest first
  // (1..PlaceFeatures::kKept).
  std::uint32_t observationsPerPlace = 4;

  bool enabled() const { return model != VerificationModel::Off; }
  void validate() const;  // throws Error naming the bad setting
};

struct PairVerification {
  std::uint32_t correspondences = 0;  // tentative pairs (see maxOccurrences)
  std::uint32_t inliers = 0;
  bool passed = false;
  bool operator==(const PairVerification&) const = default;
};

// Correspondences pair the features of each word seen in both images at most
// options.maxOccurrences times in each; fewer than the model's minimal set, or than
// options.minInliers, fail without RANSAC. Inliers are counted as features (a feature in
// several inlying pairs counts once). The fundamental-matrix RANSAC stops at the first model
// whose inliers reach options.minInliers and refines it (LO-RANSAC: least-squares refits while
// they explain more features), so a passing check reports about as many inliers as the best
// model explains, and never fewer than minInliers; a failing one reports its best model's.
// Deterministic: both RANSACs (ours, OpenCV's for the homography) have fixed seeds.
PairVerification verifyPair(const ObservationFeatures& query, const ObservationFeatures& stored,
                            const VerificationOptions& options);

// The stored features of every place's observations, and the check of a candidate place
// against them: what run/eval and the map server hold beside the filter.
class PlaceFeatures {
 public:
  // The newest observations with features kept per place: all a check can read.
  static constexpr std::uint32_t kKept = 16;

  // Appends the features of an observation folded into `place` (ids are the filter's; a place
  // with no features yet is created on first use). Empty features add nothing (a place with
  // none cannot be verified); beyond kKept the oldest are dropped.
  void add(PlaceId place, ObservationFeatures features);
  // Verifies `query` against the newest options.observationsPerPlace observations of `place`
  // that have features; the one with the most inliers is reported.
  PairVerification verify(const ObservationFeatures& query, PlaceId place,
                          const VerificationOptions& options) const;
  std::size_t places() const { return places_.size(); }
  void clear() { places_.clear(); }

 private:
  std::vector<std::vector<ObservationFeatures>> places_;
};

}  // namespace fabmap
