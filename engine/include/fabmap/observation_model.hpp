#pragma once
// The per-word factors of p(Z | L) (ALGORITHM.md sections 3-4), precomputed from the
// Chow-Liu tree and the detector model so that a factor costs one log.

#include <array>
#include <cmath>
#include <cstdint>
#include <span>
#include <string>

#include "fabmap/chow_liu_tree.hpp"
#include "fabmap/types.hpp"

namespace fabmap {

// p(z = 1 | e = 1) and p(z = 1 | e = 0). Must satisfy 0 <= falsePositive < truePositive < 1.
struct DetectorModel {
  double truePositive = 0.39;  // D_t, the anchor's (openFABMAP) default
  double falsePositive = 0.0;  // D_f, the anchor's default
  void validate() const;       // throws Error
};

// Where a new place's word-existence probabilities p(e_q = 1) start.
enum class PlacePrior {
  Marginal,   // p(z_q = 1) from training, as the anchor implementation does
  Corrected,  // (p(z_q = 1) - D_f) / (D_t - D_f): the existence rate that explains the
              // observed rate through the detector, clamped to [1e-6, 1 - 1e-6]
};
PlacePrior parsePlacePrior(const std::string& name);  // "marginal" | "corrected"
std::string toString(PlacePrior prior);

class ObservationModel {
 public:
  ObservationModel(ChowLiuTree tree, DetectorModel detector, PlacePrior prior);

  std::uint32_t vocabularySize() const { return tree_.size(); }
  const ChowLiuTree& tree() const { return tree_; }
  const DetectorModel& detector() const { return detector_; }
  PlacePrior placePrior() const { return placePrior_; }
  WordId parent(WordId q) const { return tree_.parent[q]; }
  WordId root() const { return tree_.root; }
  std::span<const WordId> children(WordId q) const { return children_.of(q); }

  // p(e_q = 1) of a place with no observations.
  double existencePrior(WordId q) const { return existencePrior_[q]; }

  // p(e_q = 1 | place seen m times, n of them with word q), closed form of m Bayes updates:
  // logit = logit(prior) + n ln(D_t / D_f) + (m - n) ln((1 - D_t) / (1 - D_f)).
  // With D_f = 0 any n > 0 gives exactly 1.
  double existence(WordId q, std::uint32_t m, std::uint32_t n) const;

  // ln p(z_q = a | z_parent = b, L) for a place whose p(e_q = 1 | L) is theta.
  double termLog(WordId q, bool a, bool b, double theta) const {
    const auto& t = factor_[q][(a ? 2 : 0) + (b ? 1 : 0)];
    return std::log(theta * t[1] + (1.0 - theta) * t[0]);
  }

  // ln p(z_q = a | z_parent = b, L) for the three place states that make up nearly every
  // hypothesis, precomputed: a place never seen (m = 0, the mean-field place), and a place
  // seen once without (m = 1, n = 0) or with (m = 1, n = 1) the word. Index 2a + b.
  struct CommonTerms {
    std::array<double, 4> unseen, onceWithout, onceWith;
    std::array<double, 4> informationGain;  // -ln p(z_q = a | z_parent = b), Eq. 13
  };
  const CommonTerms& commonTerms(WordId q) const { return common_[q]; }
  // termLog for a place with (m, n), through the table when it has the value.
  double termLog(WordId q, bool a, bool b, std::uint32_t m, std::uint32_t n) const {
    const int i = (a ? 2 : 0) + (b ? 1 : 0);
    if (m == 1) return n == 0 ? common_[q].onceWithout[i] : common_[q].onceWith[i];
    if (m == 0) return common_[q].unseen[i];
    return termLog(q, a, b, existence(q, m, n));
  }

  // p(z_q = a | e_q = s, z_parent = b) (ALGORITHM.md section 4, the alpha/beta formula).
  double factor(WordId q, bool a, bool b, bool s) const {
    return factor_[q][(a ? 2 : 0) + (b ? 1 : 0)][s ? 1 : 0];
  }

 private:
  ChowLiuTree tree_;
  DetectorModel detector_;
  PlacePrior placePrior_;
  TreeChildren children_;
  std::vector<double> existencePrior_;
  std::vector<double> priorLogit_;
  double logitPresent_ = 0;  // ln(D_t / D_f), +inf when D_f = 0
  double logitAbsent_ = 0;   // ln((1 - D_t) / (1 - D_f))
  // factor_[q][2a + b][s]
  std::vector<std::array<std::array<double, 2>, 4>> factor_;
  std::vector<CommonTerms> common_;
};

}  // namespace fabmap
