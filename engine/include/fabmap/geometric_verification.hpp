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

// When the candidates are checked at all: the posterior that must reach the loop threshold.
enum class VerificationGate {
  Candidates,  // the candidates' summed posterior (every model written before session 21)
  Revisit,     // the posterior of a revisit: every eligible place's, summed
};
VerificationGate parseVerificationGate(const std::string& name);  // revisit|candidates
std::string toString(VerificationGate gate);

// The most observations a robot's near past spans (VerificationOptions::nearPast).
inline constexpr std::uint32_t kNearPastKept = 256;

struct VerificationOptions {
  VerificationModel model = VerificationModel::Fundamental;
  // Inliers a fresh candidate needs at least. A fundamental matrix has 7 degrees of freedom:
  // RANSAC fits 8-10 inliers to random correspondences easily. 16 keeps a margin of 4 over
  // the most inliers pairs of unrelated real photographs reach below 25 correspondences (12);
  // from ~30 correspondences on the chance bar (maxFalseAlarms) asks more. Models trained
  // before session 23 store 20 (RTAB-Map's default) with a chance bar at 1 false alarm; at
  // 16 and 1e-3, 96 runs of the real sequence and its copies gained recall at 100% precision
  // on 33, lost 0.4-2.3 points on 5, and made 1 false loop closure instead of 5
  // (docs/RESULTS.md, "A stricter chance bar").
  std::uint32_t minInliers = 16;
  // Inliers a candidate needs when it continues the robot's previous loop closure: at most
  // consistentSteps places from that place along its route (CandidateVerifier says why).
  // Raised to the continued check's chance bar (consistentMaxFalseAlarms), which decides from
  // ~13 correspondences on: this floor only matters for the fewest. 10 since session 30 (12 from
  // session 7, chosen before that chance bar and the signatures' cross-check existed): the
  // 7-point sample and 3 more. Over 162 runs of the real sequence and its copies, with the
  // cross-check (mutualSignatures), 11 -> 10 raised recall at 100% precision on 53 runs and
  // lowered none, with no false loop closure more, and 12 -> 10 on 96, lowered 1, with 2 fewer; 9
  // let a false loop closure continue (a look-alike's, at 9-12 inliers), with or without the
  // cross-check: a margin of one, taken because the cross-check leaves fewer correspondences for
  // the same geometry ("A cross-check of the signatures" in docs/RESULTS.md). Models written before
  // store theirs. 0 = no allowance.
  std::uint32_t consistentMinInliers = 10;
  std::uint32_t consistentSteps = 3;
  // Candidates tried, best posterior first, when the best fails (1..32). FAB-MAP ranks the
  // right place first for most revisits; the next ones are mostly its temporal neighbours,
  // which on a walk recorded at video rate share its posterior. 5: on denser copies of the
  // real sequence, with a weaker vocabulary too, 3 -> 5 raised recall at 100% precision on
  // 13 of 24 runs (1.45x the checks), 5 -> 10 on 4 (1.75x more), 10 -> 20 on 5 but lowered
  // one and made a false loop closure (docs/RESULTS.md). 10 since session 27: checked from a
  // low posterior (gateThreshold), where FAB-MAP ranks revisits poorly the right place is often
  // below the fifth. Over the 108 runs, 5 -> 10 raised recall at 100% precision on 34 and
  // lowered it on 2 (-0.5, -0.7), +103 points, no false loop closure more, 1.98x the checks; 8:
  // +73; 15: +125 but 12 false loop closures and wrong verified matches more, on the video-rate
  // copies (K = 4), where 15 candidates reach the frames the robot approached from
  // ("Ten candidates" in docs/RESULTS.md). Models written before store theirs (5).
  std::uint32_t top = 10;
  // Revisit: where neighbouring places look alike (a walk recorded at video rate) the
  // posterior of a revisit spreads over more places than are tried, and the candidates'
  // share fell below the threshold on revisits the check then verified (docs/RESULTS.md).
  // A model that does not store it reads Candidates, so its maps replay as stored.
  VerificationGate gate = VerificationGate::Revisit;
  // The gate's posterior at or above which the candidates are checked; a passing check then
  // closes the loop. FAB-MAP's posterior of a revisit collapses where appearance changes (a
  // second walk a few metres aside, darker, blurred: true revisits down to 10^-4), and at the
  // loop threshold (0.99) those candidates were never checked, while the check alone kept
  // precision. RTAB-Map likewise checks its Bayes filter's candidates from a low posterior
  // (LoopThr 0.11). Over 108 runs of the real sequence and its copies: at 0.5 recall at 100%
  // precision rose on 52 and fell on none, +249 points; at 0.1 +291 (58 / 0); at 10^-2 +325
  // (64 / 0); at 10^-3 +343 (66 / 0); at 10^-5 +342 (67 / 1); at 10^-12 +347 (68 / 1); no false
  // loop closure or wrong verified match more at any (docs/RESULTS.md, "Checked from a low
  // posterior"). 10^-3: where the gain levels off, before checks of candidates FAB-MAP gives
  // almost nothing lower a run. 0 = the filter's loop threshold (models written before
  // session 27: their maps replay as stored). Verification off: the loop threshold alone.
  double gateThreshold = 1e-3;
  // RANSAC inlier distance in pixels of the images the features come from (640 px on the
  // longer side by default), and its iteration cap.
  double ransacThreshold = 3.0;
  int ransacIterations = 2000;
  // Correspondences come from words seen at most this often in each image (every pair of
  // their features); 1 = words seen exactly once. 2 doubles the correct candidates' inliers
  // on real images and adds one or two to wrong ones' (docs/RESULTS.md).
  std::uint32_t maxOccurrences = 2;
  // When the check by words alone fails, a second check whose correspondences also pair a
  // feature's second-nearest word (WordFeature::second) with the other image's feature of that
  // word; each test at half the expected false alarms (maxFalseAlarms, consistentMaxFalseAlarms),
  // so that the two together expect no more than one. A descriptor near the boundary of two
  // words lands in either on a revisit seen from elsewhere, through blur, noise or another
  // exposure, and pairing by the nearest word alone loses that match ("lost in quantization":
  // Philbin, Chum, Isard, Sivic & Zisserman 2008, soft assignment). Words alone go first because
  // where they already match, second words add mostly chance correspondences, which raise the
  // bar more than the inliers. On a copy of the real sequence whose second traversal is slid,
  // blurred, noisier and darker (the regime of a second walk a few metres to the side), the
  // queries with a passing true place rose from 4 to 12 of 44, with none of 1,169 false pairs
  // passing; over 108 runs of the real sequence and its copies recall at 100% precision rose
  // on 57, fell on 6 (docs/RESULTS.md, "Second words"). Features without one (kNoWord) pair by
  // their word only. Models written before session 24 read false: their maps replay as stored.
  bool secondWords = true;
  // Stored observations (with features) of one candidate place tried, newest first
  // (1..PlaceFeatures::kKept).
  std::uint32_t observationsPerPlace = 4;
  // The chance bar, a contrario (chanceInliers below): a fresh loop closure also needs more
  // inliers than random correspondences would give a model with at most this many expected
  // false alarms. It rises with the correspondences (at 512 x 384 and 3 px, at 1e-3: 20
  // inliers for 40, 22 for 50, 29 for 100, 39 for 200; at 1: 18, 19, 26, 36), where a fixed
  // bar comes within chance; look-alike real scenes beat the random null, hence 1e-3 rather
  // than 1 (models trained before session 23). 0 = off (models written before it existed). A
  // continued loop closure has its own setting (next), 1: its temporal prior is the margin.
  double maxFalseAlarms = 1e-3;
  // The chance bar of a continued loop closure's check (its fewer inliers, consistentMinInliers,
  // raised to it). The temporal prior lowers the fixed bar, not this one: with 12 inliers
  // alone, chance-level geometry (12 inliers of 82 correspondences, 13 of 33, 12 of 94, 14 of
  // 31) closed four false loops on copies of the real sequence, and 1,000 let one through again
  // (docs/RESULTS.md). At 1 (a fresh check's too before session 23): 13 inliers of 21
  // correspondences at 512 x 384, 18 of 45, 24 of 82, 28 of 120. Never above the fresh check's bar
  // (the lower of the two applies; none when maxFalseAlarms is 0). 0 = none (models written before
  // it existed: consistentMinInliers alone).
  double consistentMaxFalseAlarms = 1.0;
  // A fit tighter than ransacThreshold (AC-RANSAC: Moisan & Stival 2004; Moulon, Monasse &
  // Marlet 2012): a model's k best-fitting correspondences lie within their k-th residual r_k,
  // and alpha at r_k is smaller than at the full threshold, so a model whose inliers fit to a
  // pixel passes with fewer of them. Such a pass needs this factor of the check's expected
  // false alarms (the fresh or the continued bar): the random null of the bar is further from
  // look-alike corridors at a tight fit, whose repeated doors and lights line up along the
  // epipolar lines. At 1 (the bar's own), 108 runs of the real sequence and its copies gained
  // on 45 and lost on 10 with 22 more false closures; at 1e-2 on 36 and 1; at 1e-3 on 27, none
  // lower, no false closure more (docs/RESULTS.md, "A tight fit"). 0 = off (models written
  // before session 25: their maps replay as stored).
  double tightFitFactor = 1e-3;
  // When both images' features carry descriptor signatures (ObservationFeatures::
  // hasSignatures), correspondences are each query feature's nearest stored feature by Hamming
  // distance, kept when it is nearer than this ratio times the next nearest (Lowe's ratio test),
  // whatever their words; one check at the full bar instead of the two by words. Words split
  // a descriptor's neighbourhood at V boundaries: on a copy of the real sequence whose second
  // traversal is slid, blurred, noisier and darker, true pairs had 16 correspondences by words
  // of which too few fit, and the queries with a passing true place rose from 12 to 29 of 44
  // with signatures. Over 108 runs of the real sequence and its copies (with nearPast and
  // bestOfPassing), recall at 100% precision rose on 64 and fell on 5, +439 points, false loop
  // closures and wrong verified matches 8 -> 5; at 0.7 +487 but 8 -> 19, at 0.8 +521 and 8 -> 22
  // (docs/RESULTS.md, "Signatures"). 0 = words (models written before session 26: their maps
  // replay as stored). Candidates in the robot's near past are checked by words (nearPast).
  double signatureRatio = 0.6;
  // With signatures, a correspondence is kept only when no other query feature is nearer to its
  // stored feature (a cross-check: mutual nearest neighbours, as OpenCV's matchers offer), whether
  // that nearer feature paired elsewhere, failed the ratio test or picked the same one: when
  // several query features pick one stored feature, at most one of them is right, and the rest
  // add chance correspondences, which raise the chance bar more than the inliers. Ties keep every
  // tied pair. Over 162 runs of the real sequence and its copies (at a continued floor of 11, with
  // against without), recall at 100% precision rose on 67 and fell on 14, +222 points, false loop
  // closures and wrong verified matches 9 -> 6; in the held-back regime's copy (c2) loop closure
  // rose by 2-11 points on every seed. With the cross-check, a ratio of 0.7 takes them 9 -> 66
  // ("A cross-check of the signatures" in docs/RESULTS.md). false = every pair that passes the
  // ratio test (models written before session 30: their maps replay as stored).
  bool mutualSignatures = true;
  // A candidate among the places of the robot's last `nearPast` observations (beyond
  // excludeRecent) is checked by words alone: there a passing pair is more often the scene the
  // robot is approaching (a door at the end of a corridor, seen from 4 m back) than a return,
  // and signatures verify such overlaps where words seldom do. 30 (three exclusion windows):
  // with signatures at 0.7, at 20 the denser copies of the real sequence made 194 false loop
  // closures and wrong verified matches over the 108 runs (19 at 30), and at 40 the revisits of
  // the original (40 images apart) lost much of the gain (docs/RESULTS.md). 0 = off.
  std::uint32_t nearPast = 30;
  // Every candidate of the top is checked, and the loop closes with the passing one whose
  // geometry is least likely by chance (lowest ln NFA), not the first by posterior: where the
  // check passes a neighbour of the right place, the right place fits better. false = the
  // first passing (models written before session 26).
  bool bestOfPassing = true;
  // Whether this is a fresh loop closure's check (maxFalseAlarms) or a continued one's
  // (consistentMaxFalseAlarms). Set per check by candidateVerifier, never stored.
  bool chanceBar = true;

  bool enabled() const { return model != VerificationModel::Off; }
  void validate() const;  // throws Error naming the bad setting
};

struct PairVerification {
  std::uint32_t correspondences = 0;  // tentative pairs (see maxOccurrences)
  std::uint32_t inliers = 0;
  bool passed = false;
  // The chance bar for these correspondences (0 when maxFalseAlarms is 0), computed whether or
  // not this check applied it: what the PR ranking's strongest tier asks as well.
  std::uint32_t chanceInliers = 0;
  // The inliers this check needed: minInliers raised to the chance bar it applied (the fresh
  // one, or a continued check's at consistentMaxFalseAlarms).
  std::uint32_t needed = 0;
  // ln NFA of the reported inliers among the reported correspondences (logFalseAlarms below,
  // at the pair's larger alpha): how far beyond chance the check's geometry is, passed or not.
  // 0 when there was no model to judge. A failing check reports its best model; a passing one
  // its refined first model that cleared the bar, so its figure can be below a full run's.
  // With a tight fit (tightFitFactor) it is the lower of that and the lowest of the models the
  // check judged at their own residuals (AC-RANSAC's figure), passed or not.
  // The PR ranking adds -ln NFA to the candidate's log-odds (QueryOutcome::geometry).
  double logFalseAlarms = 0.0;
  // The residual in pixels within which the passing model's inliers fit: the RANSAC threshold,
  // or less for a pass by a tight fit (VerificationOptions::tightFitFactor), which can pass
  // with fewer inliers than `needed`. 0 when the check failed.
  double fitPixels = 0.0;
  bool operator==(const PairVerification&) const = default;
};

// The fewest inliers that are meaningful a contrario (Moisan & Stival 2004, ORSA; Moulon,
// Monasse & Marlet 2012, AC-RANSAC): were the n correspondences random, the expected number of
// k-subsets that one of RANSAC's models explains is
//   NFA(k) = models (n - s) C(n, k) C(k, s) alpha^(k - s),
// s the minimal sample (7 for a fundamental matrix, 4 for a homography), `models` the models a
// sample gives (3, 1), alpha the chance that a random correspondence lies within the RANSAC
// threshold t of a model: 2 t D / A for an epipolar line across an image of diameter D and area
// A, pi t^2 / A for a point. Returns the smallest k with NFA(k) <= maxFalseAlarms, n + 1 when
// none is; s + 1 (no bar beyond a minimal sample) when the size is unknown (0) or
// maxFalseAlarms is 0. Repeated-word pairs count in n and inliers count as features: both make
// the bar stricter, not looser. A fixed bar of 20 inliers is far above chance for 40
// correspondences and at it for 100 on look-alike real scenes (docs/RESULTS.md): this bar grows
// with n as chance does.
std::uint32_t chanceInliers(VerificationModel model, std::uint32_t correspondences,
                            std::uint32_t width, std::uint32_t height, double threshold,
                            double maxFalseAlarms);

// ln NFA(k) above for k = `inliers` of n = `correspondences`: at most 0 when the model is
// meaningful at 1 expected false alarm, the more negative the less chance explains it. 0 when
// there is nothing to judge (k or n at most the minimal sample, or the size unknown).
// chanceInliers(..., m), when it is at most n, is the smallest k > s with
// logFalseAlarms(...) <= ln m.
double logFalseAlarms(VerificationModel model, std::uint32_t correspondences, std::uint32_t inliers,
                      std::uint32_t width, std::uint32_t height, double threshold);

// Correspondences pair the features of each word seen in both images at most
// options.maxOccurrences times in each (with options.secondWords, when this check fails, a
// second one where a feature's second word is a sighting too, never paired with another second
// word, each pair of features once; each check's chance bars at half the false alarms, its ln
// NFA raised by ln 2; the passing one is reported, else the one with the lower ln NFA, words
// alone on a tie); fewer than the model's minimal set, or than
// options.minInliers (raised to the chance bar, above: maxFalseAlarms' when options.chanceBar,
// else consistentMaxFalseAlarms'; the result's `needed`), fail without
// RANSAC. Inliers are counted as features (a feature in
// several inlying pairs counts once). The fundamental-matrix RANSAC stops at the first model
// whose inliers reach the bar (min inliers, or the chance bar when higher) and refines it
// (LO-RANSAC: least-squares refits while they explain more features), so a passing check
// reports about as many inliers as the best model explains, and never fewer than the bar; a
// failing one reports its best model's, found within the iterations a model reaching the bar
// would need to be sampled at 0.999 confidence ((bar / correspondences)^7 per iteration; at
// least 100, at most ransacIterations). The chance bar uses the pair's larger alpha (the image
// whose diameter / area is larger).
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
  // that have features; a passing one is reported before a failing one (each pair has its own
  // chance bar), then the one with the most inliers, then the most correspondences.
  PairVerification verify(const ObservationFeatures& query, PlaceId place,
                          const VerificationOptions& options) const;
  std::size_t places() const { return places_.size(); }
  void clear() { places_.clear(); }

 private:
  std::vector<std::vector<ObservationFeatures>> places_;
};

}  // namespace fabmap
