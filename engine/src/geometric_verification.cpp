#include "fabmap/geometric_verification.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numeric>
#include <opencv2/calib3d.hpp>
#include <optional>
#include <random>
#include <tuple>
#include <unordered_set>
#include <utility>

namespace fabmap {

VerificationModel parseVerificationModel(const std::string& name) {
  if (name == "fundamental") return VerificationModel::Fundamental;
  if (name == "homography") return VerificationModel::Homography;
  if (name == "off") return VerificationModel::Off;
  throw Error(
      fmt::format("unknown verification '{}' (expected fundamental, homography or off)", name));
}

VerificationGate parseVerificationGate(const std::string& name) {
  if (name == "revisit") return VerificationGate::Revisit;
  if (name == "candidates") return VerificationGate::Candidates;
  throw Error(fmt::format("unknown verification gate '{}' (expected revisit or candidates)", name));
}

std::string toString(VerificationGate gate) {
  return gate == VerificationGate::Revisit ? "revisit" : "candidates";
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
  // Above min inliers it is min inliers (a check never asks for more).
  if (consistentMinInliers != 0 && (consistentMinInliers < 8 || consistentMinInliers > 100000))
    throw Error(fmt::format("consistent min inliers {} is outside 8..100000, or 0 for none",
                            consistentMinInliers));
  if (consistentSteps > 16)
    throw Error(fmt::format("consistent steps {} is outside 0..16", consistentSteps));
  if (maxOccurrences < 1 || maxOccurrences > 4)
    throw Error(fmt::format("max occurrences {} is outside 1..4", maxOccurrences));
  if (!(maxFalseAlarms >= 0.0 && maxFalseAlarms <= 1e6))
    throw Error(
        fmt::format("max false alarms {} is outside 0..1e6 (0 = no chance bar)", maxFalseAlarms));
  if (!(tightFitFactor >= 0.0 && tightFitFactor <= 1.0))
    throw Error(fmt::format("tight fit factor {} is outside 0..1 (0 = no pass by a tight fit)",
                            tightFitFactor));
  if (!(consistentMaxFalseAlarms >= 0.0 && consistentMaxFalseAlarms <= 1e6))
    throw Error(fmt::format(
        "consistent max false alarms {} is outside 0..1e6 (0 = no chance bar on a continued "
        "loop closure)",
        consistentMaxFalseAlarms));
  if (!(signatureRatio >= 0.0 && signatureRatio <= 1.0))
    throw Error(fmt::format(
        "signature ratio {} is outside 0..1 (0 = correspondences by words alone)", signatureRatio));
  if (!(gateThreshold >= 0.0 && gateThreshold <= 1.0))
    throw Error(fmt::format("gate threshold {} is outside 0..1 (0 = the filter's loop threshold)",
                            gateThreshold));
  if (nearPast > kNearPastKept)
    throw Error(fmt::format("near past {} is outside 0..{}", nearPast, kNearPastKept));
}

namespace {

// The chance that a random correspondence lies within `threshold` of a model: 2 t D / A for an
// epipolar line across an image of diameter D and area A, pi t^2 / A for a point.
double chanceAlpha(bool fundamental, double width, double height, double threshold) {
  const double area = width * height;
  return std::min(1.0, fundamental ? 2.0 * threshold * std::hypot(width, height) / area
                                   : M_PI * threshold * threshold / area);
}

// ln Γ(x) without std::lgamma's write of the global `signgam` (glibc): the checks of one update
// run on several threads (LocationFilter::verify). The same values as std::lgamma.
double logGamma(double x) {
  int sign = 0;
  return lgamma_r(x, &sign);
}

}  // namespace

std::uint32_t chanceInliers(VerificationModel model, std::uint32_t correspondences,
                            std::uint32_t width, std::uint32_t height, double threshold,
                            double maxFalseAlarms) {
  const std::uint32_t n = correspondences;
  const bool fundamental = model == VerificationModel::Fundamental;
  const std::uint32_t s = fundamental ? 7 : 4;
  if (n <= s || width == 0 || height == 0 || !(maxFalseAlarms > 0.0)) return s + 1;
  const double alpha = chanceAlpha(fundamental, width, height, threshold);
  // ln NFA(k), k = s + 1, ..., n, by the ratio of consecutive terms:
  // NFA(k + 1) / NFA(k) = (n - k) / (k + 1 - s) * alpha.
  const double bar = std::log(maxFalseAlarms), logAlpha = std::log(alpha);
  double logNfa = std::log((fundamental ? 3.0 : 1.0) * (n - s)) + logGamma(n + 1.0) -
                  logGamma(s + 2.0) - logGamma(n - s + 0.0) + std::log(s + 1.0) + logAlpha;
  for (std::uint32_t k = s + 1; k <= n; ++k) {
    if (logNfa <= bar) return k;
    logNfa +=
        std::log(static_cast<double>(n - k)) - std::log(static_cast<double>(k + 1 - s)) + logAlpha;
  }
  return n + 1;
}

double logFalseAlarms(VerificationModel model, std::uint32_t correspondences, std::uint32_t inliers,
                      std::uint32_t width, std::uint32_t height, double threshold) {
  const std::uint32_t n = correspondences, k = inliers;
  const bool fundamental = model == VerificationModel::Fundamental;
  const std::uint32_t s = fundamental ? 7 : 4;
  if (model == VerificationModel::Off || n <= s || k <= s || k > n || width == 0 || height == 0)
    return 0.0;
  const double alpha = chanceAlpha(fundamental, width, height, threshold);
  auto logChoose = [](double a, double b) {
    return logGamma(a + 1.0) - logGamma(b + 1.0) - logGamma(a - b + 1.0);
  };
  return std::log((fundamental ? 3.0 : 1.0) * (n - s)) + logChoose(n, k) + logChoose(k, s) +
         (k - s) * std::log(alpha);
}

namespace {

constexpr double kFinestResidual = 0.5;  // pixels (VerificationOptions::tightFitFactor)

// A sighting of a word in an image: a feature's word, or (with second words) its second word.
struct Sighting {
  WordId word;
  std::uint32_t feature;  // index in ObservationFeatures::features
  bool second;
};

// The sightings of an image sorted by word (in feature order within a word, each feature's own
// word before its second).
std::vector<Sighting> byWord(const ObservationFeatures& f, bool secondWords) {
  std::vector<Sighting> all;
  all.reserve(f.features.size() * (secondWords ? 2 : 1));
  for (std::uint32_t i = 0; i < f.features.size(); ++i) {
    all.push_back({f.features[i].word, i, false});
    if (secondWords && f.features[i].second != kNoWord)
      all.push_back({f.features[i].second, i, true});
  }
  std::stable_sort(all.begin(), all.end(),
                   [](const Sighting& a, const Sighting& b) { return a.word < b.word; });
  return all;
}

// --- The fundamental-matrix RANSAC (Hartley & Zisserman, Multiple View Geometry, 11.1.2 and
// 11.6): 7-point minimal samples on Hartley-normalised points, inliers by the larger of the
// two point-to-epipolar-line distances (what OpenCV's FM_RANSAC measures), adaptive
// iterations at 99.9% confidence. Written here rather than called from OpenCV because a check
// only needs to know whether some model explains min_inliers features: it stops at the first
// that does, which is what a passing check costs (then refines that one model, below, for an
// inlier count worth ranking by); OpenCV's runs on to the best model.

using Mat3 = std::array<double, 9>;  // row-major

double det3(const Mat3& m) {
  return m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6]) +
         m[2] * (m[3] * m[7] - m[4] * m[6]);
}

// Real roots of a x^3 + b x^2 + c x + d (a may vanish: then the quadratic or linear case).
int realCubicRoots(double a, double b, double c, double d, double roots[3]) {
  constexpr double kTiny = 1e-14;
  const double scale = std::max({std::abs(a), std::abs(b), std::abs(c), std::abs(d)});
  if (scale == 0.0) return 0;
  if (std::abs(a) <= kTiny * scale) {
    if (std::abs(b) <= kTiny * scale) {
      if (std::abs(c) <= kTiny * scale) return 0;
      roots[0] = -d / c;
      return 1;
    }
    const double disc = c * c - 4 * b * d;
    if (disc < 0) return 0;
    const double r = std::sqrt(disc);
    roots[0] = (-c + r) / (2 * b);
    roots[1] = (-c - r) / (2 * b);
    return 2;
  }
  // Depressed cubic t^3 + p t + q with x = t - b / 3a.
  const double B = b / a, C = c / a, D = d / a;
  const double p = C - B * B / 3, q = 2 * B * B * B / 27 - B * C / 3 + D;
  const double shift = -B / 3;
  const double disc = q * q / 4 + p * p * p / 27;
  if (disc > 0) {
    const double r = std::sqrt(disc);
    roots[0] = std::cbrt(-q / 2 + r) + std::cbrt(-q / 2 - r) + shift;
    return 1;
  }
  if (p == 0) {
    roots[0] = shift;
    return 1;
  }
  const double m = 2 * std::sqrt(-p / 3);
  const double theta = std::acos(std::clamp(3 * q / (p * m), -1.0, 1.0)) / 3;
  for (int k = 0; k < 3; ++k) roots[k] = m * std::cos(theta - 2 * M_PI * k / 3) + shift;
  return 3;
}

// The null space of the 7 x 9 system of a 7-point sample, by Gauss-Jordan elimination with
// full pivoting: returns the system's rank r and writes its 9 - r null vectors (r = 7 for a
// sample in general position; 6 when every model of a family fits it, as for a camera that
// did not move or only rotated).
int nullSpace7x9(std::array<std::array<double, 9>, 7> a, Mat3 kernel[3]) {
  std::array<int, 9> col{};
  std::iota(col.begin(), col.end(), 0);
  int rank = 0;
  for (; rank < 7; ++rank) {
    const int r = rank;
    int pr = r, pc = r;
    double best = 0.0;
    for (int i = r; i < 7; ++i)
      for (int j = r; j < 9; ++j)
        if (std::abs(a[i][col[j]]) > best) best = std::abs(a[i][col[j]]), pr = i, pc = j;
    if (best < 1e-10) break;  // the remaining rows vanish (coordinates are normalised)
    std::swap(a[r], a[pr]);
    std::swap(col[r], col[pc]);
    const double pivot = a[r][col[r]];
    for (int j = 0; j < 9; ++j) a[r][j] /= pivot;
    for (int i = 0; i < 7; ++i) {
      if (i == r) continue;
      const double factor = a[i][col[r]];
      if (factor == 0.0) continue;
      for (int j = 0; j < 9; ++j) a[i][j] -= factor * a[r][j];
    }
  }
  if (rank < 6) return rank;
  // Reduced form: x_col[r] = -sum of a[r][free] x_free over the free columns.
  for (int k = 0; k < 9 - rank; ++k) {
    Mat3& f = kernel[k];
    f.fill(0.0);
    f[col[rank + k]] = 1.0;
    for (int r = 0; r < rank; ++r) f[col[r]] = -a[r][col[rank + k]];
  }
  return rank;
}

// The nearest matrix of rank 2 (a fundamental matrix's rank), by its SVD.
Mat3 rankTwo(const Mat3& f) {
  cv::Matx33d m(f.data()), u, vt;
  cv::Matx31d w;
  cv::SVD::compute(m, w, u, vt);
  const cv::Matx33d r = u * cv::Matx33d(w.val[0], 0, 0, 0, w.val[1], 0, 0, 0, 0) * vt;
  Mat3 out;
  for (int k = 0; k < 9; ++k) out[k] = r.val[k];
  return out;
}

// Up to three fundamental matrices through 7 normalised correspondences (x2^T F x1 = 0).
int sevenPoint(const cv::Point2d* x1, const cv::Point2d* x2, Mat3 out[3]) {
  std::array<std::array<double, 9>, 7> a{};
  for (int i = 0; i < 7; ++i) {
    const double u1 = x1[i].x, v1 = x1[i].y, u2 = x2[i].x, v2 = x2[i].y;
    a[i] = {u2 * u1, u2 * v1, u2, v2 * u1, v2 * v1, v2, u1, v1, 1.0};
  }
  Mat3 kernel[3];
  const int rank = nullSpace7x9(a, kernel);
  if (rank < 6) return 0;  // fewer than 6 independent constraints: the sample says nothing
  if (rank == 6) {
    // A family of models fits: its basis, each made rank 2, are the candidates.
    for (int k = 0; k < 3; ++k) out[k] = rankTwo(kernel[k]);
    return 3;
  }
  const Mat3 &f1 = kernel[0], &f2 = kernel[1];
  // det(l f1 + (1 - l) f2) = c3 l^3 + c2 l^2 + c1 l + c0, from its values at -1, 0, 1, 2.
  auto detAt = [&](double l) {
    Mat3 m;
    for (int k = 0; k < 9; ++k) m[k] = l * f1[k] + (1 - l) * f2[k];
    return det3(m);
  };
  const double d0 = detAt(0), d1 = detAt(1), dm = detAt(-1), d2 = detAt(2);
  const double c0 = d0;
  const double c2 = (d1 + dm) / 2 - d0;
  const double c3 = (d2 - 2 * d1 + d0 - 2 * c2) / 6;  // from d(2) = 8c3 + 4c2 + 2c1 + c0
  const double c1 = d1 - c0 - c2 - c3;
  double roots[3];
  const int n = realCubicRoots(c3, c2, c1, c0, roots);
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < 9; ++j) out[k][j] = roots[k] * f1[j] + (1 - roots[k]) * f2[j];
  return n;
}

// Hartley normalisation: centroid to the origin, mean distance sqrt(2). x' = s (x - c).
struct Normalisation {
  double s = 1, cx = 0, cy = 0;
};
Normalisation normalise(const std::vector<cv::Point2f>& p, std::vector<cv::Point2d>& out) {
  Normalisation t;
  for (const auto& q : p) t.cx += q.x, t.cy += q.y;
  t.cx /= static_cast<double>(p.size());
  t.cy /= static_cast<double>(p.size());
  double mean = 0;
  for (const auto& q : p) mean += std::hypot(q.x - t.cx, q.y - t.cy);
  mean /= static_cast<double>(p.size());
  t.s = mean > 0 ? std::sqrt(2.0) / mean : 1.0;
  out.resize(p.size());
  for (std::size_t i = 0; i < p.size(); ++i)
    out[i] = {t.s * (p[i].x - t.cx), t.s * (p[i].y - t.cy)};
  return t;
}

// F in pixel coordinates from F' of normalised ones: F = T2^T F' T1.
Mat3 denormalise(const Mat3& f, const Normalisation& t1, const Normalisation& t2) {
  auto T = [](const Normalisation& t) {
    return Mat3{t.s, 0, -t.s * t.cx, 0, t.s, -t.s * t.cy, 0, 0, 1};
  };
  const Mat3 a = T(t1), b = T(t2);
  Mat3 fa{}, out{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) fa[3 * i + j] += f[3 * i + k] * a[3 * k + j];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) out[3 * i + j] += b[3 * k + i] * fa[3 * k + j];
  return out;
}

// The square of the larger of the distances of x2 from F x1's line and of x1 from F^T x2's.
double epipolarResidual2(const Mat3& f, const cv::Point2f& x1, const cv::Point2f& x2) {
  const double a = f[0] * x1.x + f[1] * x1.y + f[2];
  const double b = f[3] * x1.x + f[4] * x1.y + f[5];
  const double c = f[6] * x1.x + f[7] * x1.y + f[8];
  const double d = x2.x * a + x2.y * b + c;  // x2^T F x1
  const double a2 = f[0] * x2.x + f[3] * x2.y + f[6];
  const double b2 = f[1] * x2.x + f[4] * x2.y + f[7];
  const double line = std::min(a * a + b * b, a2 * a2 + b2 * b2);
  return line > 0.0 ? d * d / line : std::numeric_limits<double>::infinity();
}

// Whether x2 lies within `threshold` pixels of F x1's line and x1 of F^T x2's.
bool epipolarInlier(const Mat3& f, const cv::Point2f& x1, const cv::Point2f& x2,
                    double threshold2) {
  const double a = f[0] * x1.x + f[1] * x1.y + f[2];
  const double b = f[3] * x1.x + f[4] * x1.y + f[5];
  const double c = f[6] * x1.x + f[7] * x1.y + f[8];
  const double d = x2.x * a + x2.y * b + c;  // x2^T F x1
  if (d * d > threshold2 * (a * a + b * b)) return false;
  const double a2 = f[0] * x2.x + f[3] * x2.y + f[6];
  const double b2 = f[1] * x2.x + f[4] * x2.y + f[7];
  return d * d <= threshold2 * (a2 * a2 + b2 * b2);
}

// The least-squares fundamental matrix through the correspondences `mask` marks (the
// normalised 8-point algorithm, Hartley & Zisserman 11.2), in pixel coordinates; false when
// fewer than 8 are marked.
// Buffers of the refits, kept across the calls of one refinement.
struct FitScratch {
  std::vector<cv::Point2f> ia, ib;
  std::vector<cv::Point2d> na, nb;
};

bool leastSquaresFundamental(const std::vector<cv::Point2f>& pa, const std::vector<cv::Point2f>& pb,
                             const std::vector<std::uint8_t>& mask, FitScratch& scratch, Mat3& f) {
  auto& [ia, ib, na, nb] = scratch;
  ia.clear();
  ib.clear();
  for (std::size_t i = 0; i < mask.size(); ++i)
    if (mask[i]) ia.push_back(pa[i]), ib.push_back(pb[i]);
  if (ia.size() < 8) return false;
  const Normalisation ta = normalise(ia, na), tb = normalise(ib, nb);
  cv::Matx<double, 9, 9> ata = cv::Matx<double, 9, 9>::zeros();
  for (std::size_t i = 0; i < na.size(); ++i) {
    const double u1 = na[i].x, v1 = na[i].y, u2 = nb[i].x, v2 = nb[i].y;
    const double row[9] = {u2 * u1, u2 * v1, u2, v2 * u1, v2 * v1, v2, u1, v1, 1.0};
    for (int r = 0; r < 9; ++r)
      for (int c = 0; c < 9; ++c) ata(r, c) += row[r] * row[c];
  }
  cv::Mat values, vectors;
  if (!cv::eigen(cv::Mat(ata), values, vectors)) return false;
  Mat3 g;
  for (int k = 0; k < 9; ++k) g[k] = vectors.at<double>(8, k);  // smallest eigenvalue's
  f = denormalise(rankTwo(g), ta, tb);
  return true;
}

// Local optimisation of a found model (LO-RANSAC, Chum, Matas & Kittler 2003): refits F by
// least squares to its inliers and to random halves of them (the inner RANSAC on non-minimal
// samples), keeps whichever explains the most features, and repeats while that grows. The first
// model to reach min_inliers is found from 7 points and usually explains fewer features than
// the scene's best: the count a passing check reports is evidence (the PR ranking of
// verified loop closures uses it), so it should not depend on which sample came first.
template <typename FeatureCount>
void refineInliers(const std::vector<cv::Point2f>& pa, const std::vector<cv::Point2f>& pb,
                   double threshold2, FeatureCount features, std::vector<std::uint8_t>& mask,
                   std::mt19937_64& rng) {
  constexpr int kRounds = 4, kInner = 10;
  std::uint32_t best = features(mask);
  std::vector<std::uint8_t> current(mask.size()), subset(mask.size());
  std::vector<std::size_t> in;
  FitScratch scratch;
  auto tryModel = [&](const std::vector<std::uint8_t>& fitOn) {
    Mat3 f;
    if (!leastSquaresFundamental(pa, pb, fitOn, scratch, f)) return false;
    for (std::size_t i = 0; i < pa.size(); ++i)
      current[i] = epipolarInlier(f, pa[i], pb[i], threshold2);
    const std::uint32_t count = features(current);
    if (count <= best) return false;
    best = count;
    mask = current;
    return true;
  };
  for (int round = 0; round < kRounds; ++round) {
    bool better = tryModel(mask);
    // Inner RANSAC on non-minimal samples of the inliers (half of them, at least 8).
    in.clear();
    for (std::size_t i = 0; i < mask.size(); ++i)
      if (mask[i]) in.push_back(i);
    const std::size_t take = std::max<std::size_t>(8, in.size() / 2);
    if (in.size() > take) {
      for (int k = 0; k < kInner; ++k) {
        std::shuffle(in.begin(), in.end(), rng);
        std::fill(subset.begin(), subset.end(), 0);
        for (std::size_t t = 0; t < take; ++t) subset[in[t]] = 1;
        better = tryModel(subset) || better;
      }
    }
    if (!better) return;
  }
}

// The RANSAC itself: fills `mask` with the inliers of the first model whose inliers, counted
// by `features`, reach `needed`, or that `judge` (ln NFA - ln bar of a tight fit) passes at
// most 0 (then refined, see refineInliers), or of the best model when none does. Only models
// explaining at least `fewest` features are judged; `bestJudged` gets the lowest judgement.
// A model passing either way explains at least min(needed, fewest) features: the iterations
// start at those that sample such a model at 0.999 confidence, and stop earlier once the best
// model so far would have been sampled at it.
template <typename FeatureCount, typename Judge>
void fundamentalRansac(const std::vector<cv::Point2f>& pa, const std::vector<cv::Point2f>& pb,
                       double threshold, int maxIterations, std::uint32_t needed,
                       std::uint32_t fewest, FeatureCount features, Judge judge,
                       std::vector<std::uint8_t>& mask, double& bestJudged) {
  const std::size_t n = pa.size();
  std::vector<cv::Point2d> na, nb;
  const Normalisation ta = normalise(pa, na), tb = normalise(pb, nb);
  const double threshold2 = threshold * threshold;
  std::mt19937_64 rng(1);  // deterministic: a check gives the same answer every time
  std::vector<std::uint8_t> current(n);
  std::size_t bestCount = 0;
  mask.assign(n, 0);
  constexpr double kConfidence = 0.999;
  double iterations = maxIterations;
  // The check asks whether some model explains `needed` features: were there one, a sample of
  // 7 of its inliers comes at least as often as (needed / n)^7 per iteration, so after the
  // iterations below it is found with the same confidence. At least 100: a sample of noisy
  // inliers does not always give a model explaining the others, which matters where the bar is
  // near n. A failing check, whose best model explains fewer, would otherwise run to the cap;
  // with second words it has just enough correspondences to try (rtabmap-samples: median check
  // 1.7-2.1 -> 0.44 ms; docs/RESULTS.md, "Second words").
  {
    constexpr double kFewest = 100;
    const double w =
        std::min(1.0, static_cast<double>(std::min(needed, fewest)) / static_cast<double>(n));
    const double miss = 1.0 - std::pow(w, 7);
    const double enough =
        miss <= 0.0 ? kFewest : std::ceil(std::log(1.0 - kConfidence) / std::log(miss));
    iterations = std::min<double>(iterations, std::max(kFewest, enough));
  }
  for (int it = 0; it < iterations; ++it) {
    std::size_t sample[7];
    for (int k = 0; k < 7; ++k) {
      bool fresh;
      do {
        sample[k] = std::uniform_int_distribution<std::size_t>(0, n - 1)(rng);
        fresh = std::find(sample, sample + k, sample[k]) == sample + k;
      } while (!fresh);
    }
    cv::Point2d sa[7], sb[7];
    for (int k = 0; k < 7; ++k) sa[k] = na[sample[k]], sb[k] = nb[sample[k]];
    Mat3 models[3];
    const int found = sevenPoint(sa, sb, models);
    for (int m = 0; m < found; ++m) {
      const Mat3 f = denormalise(models[m], ta, tb);
      std::size_t count = 0;
      for (std::size_t i = 0; i < n; ++i) {
        current[i] = epipolarInlier(f, pa[i], pb[i], threshold2);
        count += current[i];
      }
      // A model explaining fewer than `fewest` features at the full threshold cannot pass at a
      // tighter one either. Minimal-sample models only, as AC-RANSAC judges: their
      // least-squares refits fit look-alike corridors' structured correspondences tighter too,
      // and made more false loop closures on the real sequence's copies (docs/RESULTS.md).
      if (count >= fewest && features(current) >= fewest) {
        const double judged = judge(f, current);
        bestJudged = std::min(bestJudged, judged);
        if (judged <= 0.0) {
          mask = current;
          refineInliers(pa, pb, threshold2, features, mask, rng);
          return;
        }
      }
      if (count <= bestCount) continue;
      bestCount = count;
      mask = current;
      if (count >= needed && features(mask) >= needed) {
        refineInliers(pa, pb, threshold2, features, mask, rng);
        return;
      }
      // The standard adaptive stop: the best model so far would have been sampled at this
      // confidence. A model passing by a tight fit with fewer features than that one may then
      // go unsampled. Searching on for one of `fewest` features (min(count, fewest) here)
      // verified more revisits on the real sequence's copies, and made 5 more false loop
      // closures or wrong verified matches (docs/RESULTS.md, "A tight fit").
      const double w = static_cast<double>(count) / static_cast<double>(n);
      const double miss = 1.0 - std::pow(w, 7);
      if (miss <= 0.0) return;
      iterations =
          std::min<double>(iterations, std::ceil(std::log(1.0 - kConfidence) / std::log(miss)));
    }
  }
}

enum class Pairing { Words, SecondWords, Signatures };

// Correspondences: (feature of the query, feature of the stored image).
using FeaturePairs = std::vector<std::pair<std::uint32_t, std::uint32_t>>;

// The correspondences of words (`secondWords`: and of second words): feature of the query, of
// the stored image.
FeaturePairs wordPairs(const ObservationFeatures& query, const ObservationFeatures& stored,
                       const VerificationOptions& options, bool secondWords) {
  const auto a = byWord(query, secondWords), b = byWord(stored, secondWords);
  // Tentative correspondences: every pair of features of a word seen at most
  // options.maxOccurrences times in each image (a word seen more often, on a repeated
  // texture, says nothing about where), a feature's second word counting as a sighting; two
  // second words never pair (neither feature is that word's), and a pair of features found
  // through two words counts once.
  FeaturePairs index;  // feature of query, of stored
  std::unordered_set<std::uint64_t> paired;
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
            if (a[x].second && b[y].second) continue;
            const std::uint32_t fa = a[x].feature, fb = b[y].feature;
            if (secondWords && !paired.insert((std::uint64_t{fa} << 32) | fb).second) continue;
            index.emplace_back(fa, fb);
          }
        }
      }
      i = ie;
      j = je;
    }
  }
  return index;
}

// Each query feature with the stored feature whose signature is nearest, when it is nearer than
// `ratio` times the next nearest (Lowe's ratio test, on Hamming distances): the matching RTAB-Map
// and ORB-SLAM verify with, on descriptors rather than words. A pair whose words differ matches
// too: a revisit seen through blur, noise or from a few metres aside moves many descriptors
// across word boundaries (docs/RESULTS.md, "Signatures"). With `mutual`, a pair is kept only
// when no other query feature is nearer to its stored one (a cross-check: mutual nearest
// neighbours), whether that feature paired elsewhere, failed the ratio test or picked the same
// one; ties keep every tied pair. Of several query features that pick one stored feature at
// most one is right, and the others only raise the chance bar
// (VerificationOptions::mutualSignatures).
// The ratio-tested nearest neighbours of `query` among `stored` (contiguous: the inner loop is
// the check's hottest on the map server). Inlined into each caller below, so the x86 one
// compiles its popcounts to the POPCNT instruction; without it GCC calls libgcc's
// __popcountdi2, which took a tenth of the map server's time at 16 robots. The cross-check's
// nearest query distance per stored feature comes from the same distances, in the same loop; a
// template argument, so that the loop without it has no branch or store more.
template <bool kMutual>
[[gnu::always_inline]] inline void nearestSignaturesOf(const ObservationFeatures& query,
                                                       const std::vector<Signature>& stored,
                                                       double ratio, FeaturePairs& index) {
  std::vector<int> nearestQuery(kMutual ? stored.size() : 0, std::numeric_limits<int>::max());
  std::vector<int> distance;  // of each pair in `index`
  if constexpr (kMutual) distance.reserve(query.features.size());
  for (std::uint32_t i = 0; i < query.features.size(); ++i) {
    const Signature s = query.features[i].signature;
    int best = std::numeric_limits<int>::max(), next = best;
    std::uint32_t at = 0;
    for (std::uint32_t j = 0; j < stored.size(); ++j) {
      const int d = hammingDistance(s, stored[j]);
      if constexpr (kMutual) nearestQuery[j] = std::min(nearestQuery[j], d);
      if (d < best) {
        next = best;
        best = d;
        at = j;
      } else if (d < next) {
        next = d;
      }
    }
    if (best < ratio * next) {
      index.emplace_back(i, at);
      if constexpr (kMutual) distance.push_back(best);
    }
  }
  if constexpr (kMutual) {
    std::size_t kept = 0;
    for (std::size_t k = 0; k < index.size(); ++k)
      if (distance[k] <= nearestQuery[index[k].second]) index[kept++] = index[k];
    index.resize(kept);
  }
}

[[gnu::always_inline]] inline void nearestSignatures(const ObservationFeatures& query,
                                                     const std::vector<Signature>& stored,
                                                     double ratio, bool mutual,
                                                     FeaturePairs& index) {
  if (mutual)
    nearestSignaturesOf<true>(query, stored, ratio, index);
  else
    nearestSignaturesOf<false>(query, stored, ratio, index);
}

#if defined(__x86_64__) || defined(__i386__)
[[gnu::target("popcnt")]] void nearestSignaturesPopcnt(const ObservationFeatures& query,
                                                       const std::vector<Signature>& stored,
                                                       double ratio, bool mutual,
                                                       FeaturePairs& index) {
  nearestSignatures(query, stored, ratio, mutual, index);
}
#endif

FeaturePairs signaturePairs(const ObservationFeatures& query, const ObservationFeatures& stored,
                            double ratio, bool mutual) {
  FeaturePairs index;
  if (stored.features.size() < 2) return index;
  std::vector<Signature> signatures(stored.features.size());
  for (std::size_t j = 0; j < signatures.size(); ++j) signatures[j] = stored.features[j].signature;
#if defined(__x86_64__) || defined(__i386__)
  static const bool popcnt = __builtin_cpu_supports("popcnt");
  if (popcnt) {
    nearestSignaturesPopcnt(query, signatures, ratio, mutual, index);
    return index;
  }
#endif
  nearestSignatures(query, signatures, ratio, mutual, index);
  return index;
}

// One check: correspondences by words alone, through second words too, or by signatures
// (`pairing`), each chance bar at `share` of its expected false alarms. Returns nothing when there
// are exactly `unless` correspondences (second words that pair nothing new: the check would
// repeat).
std::optional<PairVerification> checkPair(const ObservationFeatures& query,
                                          const ObservationFeatures& stored,
                                          const VerificationOptions& options, Pairing pairing,
                                          double share,
                                          std::optional<std::uint32_t> unless = std::nullopt) {
  PairVerification result;
  const FeaturePairs index =
      pairing == Pairing::Signatures
          ? signaturePairs(query, stored, options.signatureRatio, options.mutualSignatures)
          : wordPairs(query, stored, options, pairing == Pairing::SecondWords);
  std::vector<cv::Point2f> pa, pb;
  pa.reserve(index.size());
  pb.reserve(index.size());
  for (const auto& [fa, fb] : index) {
    pa.emplace_back(query.features[fa].x, query.features[fa].y);
    pb.emplace_back(stored.features[fb].x, stored.features[fb].y);
  }
  result.correspondences = static_cast<std::uint32_t>(pa.size());
  if (unless && result.correspondences == *unless) return std::nullopt;
  // Each image's alpha differs with its size: the higher bar of the two is the safer.
  auto pairBar = [&](double falseAlarms, double threshold) {
    std::uint32_t bar = 0;
    falseAlarms *= share;
    if (falseAlarms > 0.0)
      for (const ObservationFeatures* image : {&query, &stored})
        bar = std::max(bar, chanceInliers(options.model, result.correspondences, image->width,
                                          image->height, threshold, falseAlarms));
    return bar;
  };
  result.chanceInliers = pairBar(options.maxFalseAlarms, options.ransacThreshold);
  // A continued check's bar is never above the fresh one's (a lower bar for more false
  // alarms; none when the fresh check has none), so its allowance never turns into a penalty.
  const std::uint32_t needed = std::max(
      options.minInliers,
      options.chanceBar ? result.chanceInliers
                        : std::min(result.chanceInliers, pairBar(options.consistentMaxFalseAlarms,
                                                                 options.ransacThreshold)));
  result.needed = needed;
  const std::size_t minimal = options.model == VerificationModel::Fundamental ? 8 : 4;
  if (pa.size() < std::max<std::size_t>(minimal, needed)) return result;
  // Inliers are features, not pairs: a feature of a repeated word counts once on each side.
  auto featureInliers = [&](const std::vector<std::uint8_t>& mask) {
    std::vector<std::uint8_t> usedA(query.features.size(), 0), usedB(stored.features.size(), 0);
    std::uint32_t inA = 0, inB = 0;
    for (std::size_t k = 0; k < mask.size(); ++k) {
      if (!mask[k]) continue;
      inA += !usedA[index[k].first];
      inB += !usedB[index[k].second];
      usedA[index[k].first] = usedB[index[k].second] = 1;
    }
    return std::min(inA, inB);
  };
  std::vector<std::uint8_t> mask;
  // The chance bar at the model's own precision (VerificationOptions::tightFitFactor): the k
  // best-fitting correspondences of a model lie within their k-th residual r_k, so NFA(k) may
  // take alpha at r_k rather than at the full threshold. A true pair's inliers fit to a pixel or
  // so where chance ones spread over the whole threshold. r_k is at least kFinestResidual,
  // SIFT's keypoint precision at this image size, so that points a model fits exactly (its
  // sample's own) earn no more than that.
  const double falseAlarms =
      options.chanceBar ? options.maxFalseAlarms
                        : std::max(options.maxFalseAlarms, options.consistentMaxFalseAlarms);
  const bool adaptive = options.tightFitFactor > 0.0 && options.maxFalseAlarms > 0.0 &&
                        options.ransacThreshold > kFinestResidual;
  const double logBar =
      adaptive ? std::log(falseAlarms * share) + std::log(options.tightFitFactor) : 0.0;
  double bestJudged = std::numeric_limits<double>::infinity(), passedPixels = 0.0;
  std::vector<std::pair<double, std::uint32_t>> residuals;
  std::vector<std::uint8_t> usedA(query.features.size()), usedB(stored.features.size());
  // ln NFA - ln bar of the best k of `f`'s inliers with at least minInliers features; when it
  // passes, passedPixels gets the residual they fit within.
  auto judge = [&](const Mat3& f, const std::vector<std::uint8_t>& inlier) {
    residuals.clear();
    for (std::uint32_t k = 0; k < inlier.size(); ++k)
      if (inlier[k]) residuals.emplace_back(epipolarResidual2(f, pa[k], pb[k]), k);
    std::sort(residuals.begin(), residuals.end());
    std::fill(usedA.begin(), usedA.end(), 0);
    std::fill(usedB.begin(), usedB.end(), 0);
    std::uint32_t inA = 0, inB = 0;
    double best = std::numeric_limits<double>::infinity(), pixels = 0.0;
    for (const auto& [r2, k] : residuals) {
      inA += !usedA[index[k].first];
      inB += !usedB[index[k].second];
      usedA[index[k].first] = usedB[index[k].second] = 1;
      const std::uint32_t m = std::min(inA, inB);
      if (m < options.minInliers) continue;
      const double r = std::max(kFinestResidual, std::sqrt(r2));
      double logNfa = -std::numeric_limits<double>::infinity();
      for (const ObservationFeatures* image : {&query, &stored})
        logNfa = std::max(logNfa, logFalseAlarms(options.model, result.correspondences, m,
                                                 image->width, image->height, r));
      if (logNfa - logBar < best) best = logNfa - logBar, pixels = r;
    }
    if (best <= 0.0) passedPixels = pixels;
    return best;
  };
  if (options.model == VerificationModel::Fundamental) {
    // The fewest features a model passing by a tight fit explains: it fits no better than
    // kFinestResidual.
    const std::uint32_t fewest =
        adaptive ? std::max(options.minInliers,
                            pairBar(falseAlarms * options.tightFitFactor, kFinestResidual))
                 : std::numeric_limits<std::uint32_t>::max();
    fundamentalRansac(pa, pb, options.ransacThreshold, options.ransacIterations, needed, fewest,
                      featureInliers, judge, mask, bestJudged);
  } else {
    try {
      const cv::Mat model = cv::findHomography(pa, pb, cv::RANSAC, options.ransacThreshold, mask,
                                               options.ransacIterations, 0.999);
      if (model.empty()) mask.clear();
    } catch (const cv::Exception&) {
      mask.clear();  // degenerate configurations (all points on a line, say): no model
    }
  }
  result.inliers = featureInliers(mask);
  result.passed = result.inliers >= needed || bestJudged <= 0.0;
  if (result.passed)
    result.fitPixels = result.inliers >= needed ? options.ransacThreshold : passedPixels;
  // The smaller alpha makes a model look less likely by chance: the larger is the safer.
  auto logNfaIn = [&](const ObservationFeatures& image) {
    return logFalseAlarms(options.model, result.correspondences, result.inliers, image.width,
                          image.height, options.ransacThreshold);
  };
  result.logFalseAlarms = std::max(logNfaIn(query), logNfaIn(stored));
  if (result.logFalseAlarms != 0.0) result.logFalseAlarms -= std::log(share);
  // AC-RANSAC's figure: the lowest ln NFA of any model the check judged at its own residuals,
  // when lower than its reported model's at the full threshold. For a failed check it is
  // evidence the PR ranking uses (QueryOutcome::geometry); reporting the reported model's
  // alone there gained 12 points on the real sequence's copies where this gains 41
  // (docs/RESULTS.md, "A tight fit").
  if (std::isfinite(bestJudged))
    result.logFalseAlarms = std::min(result.logFalseAlarms, bestJudged + logBar - std::log(share));
  return result;
}

}  // namespace

PairVerification verifyPair(const ObservationFeatures& query, const ObservationFeatures& stored,
                            const VerificationOptions& options) {
  if (!options.enabled() || query.empty() || stored.empty()) return {};
  // Signatures on both sides match features whatever their words: one check, at the full bar.
  if (options.signatureRatio > 0.0 && query.hasSignatures && stored.hasSignatures)
    return *checkPair(query, stored, options, Pairing::Signatures, 1.0);
  if (!options.secondWords) return *checkPair(query, stored, options, Pairing::Words, 1.0);
  // Two tests, each at half the false alarms (Bonferroni), so both together expect no more than
  // one alone. Words alone first: where the nearest words already match (a revisit seen much as
  // before), second words add mostly chance correspondences, which raise the bar more than the
  // inliers (two warped views of building.jpg: 33 inliers of 112 correspondences, of 147 with
  // second words). Second words then rescue the revisits whose words split.
  const PairVerification byWords = *checkPair(query, stored, options, Pairing::Words, 0.5);
  if (byWords.passed) return byWords;
  // Its correspondences include those by words alone: as many means the same ones.
  const std::optional<PairVerification> both =
      checkPair(query, stored, options, Pairing::SecondWords, 0.5, byWords.correspondences);
  if (both && (both->passed || both->logFalseAlarms < byWords.logFalseAlarms)) return *both;
  return byWords;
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
    // Each pair has its own chance bar: a pass is not the one with the most inliers.
    auto rank = [](const PairVerification& p) {
      return std::tuple(p.passed, p.inliers, p.correspondences);
    };
    if (tried == 1 || rank(v) > rank(best)) best = v;
  }
  return best;
}

}  // namespace fabmap
