#pragma once
// Scoring a run against ground truth (ALGORITHM.md section 8) and drawing PR curves.

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace fabmap {

// Which images of a sequence show the same place. Symmetric; the diagonal is ignored.
class GroundTruth {
 public:
  explicit GroundTruth(std::size_t images) : n_(images), same_(images * images, 0) {}
  std::size_t size() const { return n_; }
  bool same(std::size_t i, std::size_t j) const { return same_[i * n_ + j] != 0; }
  void mark(std::size_t i, std::size_t j) { same_[i * n_ + j] = same_[j * n_ + i] = 1; }
  // Does query k have a true match among images 0..k-1?
  bool hasEarlierMatch(std::size_t k) const;
  std::size_t positivePairs() const;  // unordered pairs i != j marked same
  // The ground truth of images offset, offset + stride, offset + 2 stride, ... renumbered
  // 0, 1, 2, ... (a sequence taken at a lower frame rate); stride 1 from 0 is a copy. Throws
  // Error when stride is 0 or offset is not below min(stride, size()).
  GroundTruth every(std::size_t stride, std::size_t offset = 0) const;

 private:
  std::size_t n_;
  std::vector<std::uint8_t> same_;
};

// Loads ground truth by extension:
//  .bmp/.png/.pgm: an N x N 8-bit image, pixel (i, j) = 255 marks images i and j (RTAB-Map);
//  .mat: MATLAB file with an N x N matrix `truth`, nonzero = same (City Centre, New College,
//        Lip6);
//  .csv/.txt: lines "i,j" of 0-based image indices ('#' comments and a non-numeric first
//        line are skipped); N is given by `images` or is the largest index + 1.
// Throws Error when the file is missing, malformed, not square, or does not have `images`
// rows when `images` > 0.
GroundTruth loadGroundTruth(const std::filesystem::path& path, std::size_t images = 0);

// One query's outcome: its candidate place (the verified one, else the best earlier place)
// and whether it shows the query's place.
struct QueryOutcome {
  bool hasCandidate = false;  // an earlier place was eligible
  double posterior = 0.0;     // of the candidate (the verified place, else the best)
  bool correct = false;       // ground truth marks it (any image of it) as the same place
  bool hasTrueMatch = false;  // the query has a true match among earlier images
  // Ranks the queries for the curve, in three tiers of evidence: verified loop closures whose
  // check found at least the strong-inlier count (PrRanking), then the other verified ones,
  // then every unverified candidate; within a tier by the best place's log-odds
  // (FilterResult::bestLogOdds, which keeps the order where posteriors round to 1) plus the
  // geometric evidence of the candidate's own check, passed or failed (`geometry`).
  bool verified = false;
  std::uint32_t inliers = 0;  // of the passing check, when verified
  // The passing check's chance bar (PairVerification::chanceInliers): a strong loop closure
  // needs it as well, so that many correspondences cannot make chance look strong.
  std::uint32_t chanceInliers = 0;
  double score = 0.0;
  // -ln NFA of the candidate's check (the passing one; else the best place's own, failed),
  // when below one false alarm; else 0 (PairVerification::logFalseAlarms). Added to the
  // log-odds it is the log of the geometry's likelihood ratio, which the NFA bounds under
  // chance (a right place's geometry is likely under the right place): a check far beyond
  // chance, even one that failed its bar, says the place is more likely right.
  double geometry = 0.0;
};

// A verified loop closure with at least `strongInliers` inliers ranks above the other verified
// ones: its geometry alone says it is right. The default, 20, is above the most inliers that
// pairs of unrelated real photographs reach at the default settings (16, docs/RESULTS.md);
// loop closures continuing a previous one are accepted from 12 (a level unrelated pairs do
// reach) because the temporal prior backs them, and rank below. 0 = one verified tier.
struct PrRanking {
  std::uint32_t strongInliers = 20;
  // Within each tier by log-odds plus QueryOutcome::geometry (false: log-odds alone).
  bool geometry = true;
};

struct PrPoint {
  double threshold;  // on QueryOutcome::score (plus geometry, when ranked by it)
  double precision;
  double recall;
  bool verified = false;  // the point's queries are verified loop closures
  bool strong = false;    // with at least PrRanking::strongInliers inliers
};

struct PrEvaluation {
  std::size_t queries = 0;
  std::size_t queriesWithTrueMatch = 0;
  double recallAt100Precision = 0.0;
  double thresholdAt100Precision = 1.0;  // lowest threshold with no false positive
  bool verifiedAt100Precision = false;   // that threshold is among the verified tiers
  bool strongAt100Precision = false;     // among the strong verified tier
  double recallAt99Precision = 0.0;      // highest recall with precision >= 99%
  // Area under the PR curve (average precision: precision summed at each true positive,
  // over the queries with a true match).
  double averagePrecision = 0.0;
  std::vector<PrPoint> curve;  // one point per distinct (tier, threshold), decreasing
};

PrEvaluation evaluatePrecisionRecall(const std::vector<QueryOutcome>& outcomes,
                                     const PrRanking& ranking = {});

struct PrSeries {
  std::string label;
  std::vector<PrPoint> curve;
};

// Draws precision (y) against recall (x) for each series into a PNG.
void plotPrecisionRecall(const std::filesystem::path& png, const std::string& title,
                         const std::vector<PrSeries>& series);

}  // namespace fabmap
