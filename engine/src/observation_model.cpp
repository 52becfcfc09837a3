#include "fabmap/observation_model.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <limits>

namespace fabmap {

void DetectorModel::validate() const {
  if (!(falsePositive >= 0.0 && falsePositive < truePositive && truePositive < 1.0)) {
    throw Error(fmt::format(
        "detector model: need 0 <= p_false_positive < p_true_positive < 1, got D_f = {}, D_t = {}",
        falsePositive, truePositive));
  }
}

PlacePrior parsePlacePrior(const std::string& name) {
  if (name == "marginal") return PlacePrior::Marginal;
  if (name == "corrected") return PlacePrior::Corrected;
  throw Error(fmt::format("unknown place prior '{}' (expected marginal or corrected)", name));
}

std::string toString(PlacePrior prior) {
  return prior == PlacePrior::Marginal ? "marginal" : "corrected";
}

ObservationModel::ObservationModel(ChowLiuTree tree, DetectorModel detector, PlacePrior prior)
    : tree_(std::move(tree)), detector_(detector), placePrior_(prior) {
  tree_.validate();
  detector_.validate();
  children_ = treeChildren(tree_);
  const std::uint32_t v = tree_.size();
  const double dt = detector_.truePositive, df = detector_.falsePositive;
  existencePrior_.resize(v);
  priorLogit_.resize(v);
  factor_.resize(v);
  logitPresent_ = df > 0.0 ? std::log(dt / df) : std::numeric_limits<double>::infinity();
  logitAbsent_ = std::log((1.0 - dt) / (1.0 - df));
  for (WordId q = 0; q < v; ++q) {
    double p = tree_.marginal[q];
    if (prior == PlacePrior::Corrected) p = std::clamp((p - df) / (dt - df), 1e-6, 1.0 - 1e-6);
    existencePrior_[q] = p;
    priorLogit_[q] = std::log(p / (1.0 - p));
    for (int a = 0; a < 2; ++a) {
      for (int b = 0; b < 2; ++b) {
        for (int s = 0; s < 2; ++s) {
          const double zGivenE = s ? (a ? dt : 1.0 - dt) : (a ? df : 1.0 - df);
          double value;
          if (q == tree_.root) {
            value = zGivenE;  // p(z_r | e_r): the root has no parent to condition on
          } else {
            const double pa = a ? tree_.marginal[q] : 1.0 - tree_.marginal[q];
            const double pGivenParent = tree_.pPresentGivenParent(q, b != 0);
            const double aGivenParent = a ? pGivenParent : 1.0 - pGivenParent;
            const double alpha = pa * (1.0 - zGivenE) * (1.0 - aGivenParent);
            const double beta = (1.0 - pa) * zGivenE * aGivenParent;
            value = beta / (alpha + beta);
          }
          factor_[q][a * 2 + b][s] = value;
        }
      }
    }
  }
  common_.resize(v);
  for (WordId q = 0; q < v; ++q) {
    for (int i = 0; i < 4; ++i) {
      const bool a = i >= 2, b = (i & 1) != 0;
      common_[q].unseen[i] = termLog(q, a, b, existence(q, 0, 0));
      common_[q].onceWithout[i] = termLog(q, a, b, existence(q, 1, 0));
      common_[q].onceWith[i] = termLog(q, a, b, existence(q, 1, 1));
      const double p = tree_.pPresentGivenParent(q, b);
      common_[q].informationGain[i] = -std::log(a ? p : 1.0 - p);
    }
  }
}

double ObservationModel::existence(WordId q, std::uint32_t m, std::uint32_t n) const {
  if (n > 0 && detector_.falsePositive == 0.0) return 1.0;
  double logit = priorLogit_[q] + (static_cast<double>(m) - static_cast<double>(n)) * logitAbsent_;
  if (n > 0) logit += n * logitPresent_;
  // Beyond +-700 the probability is 0 or 1 to double precision; clamping keeps it a normal
  // number so that no factor becomes exactly 0.
  logit = std::clamp(logit, -700.0, 700.0);
  return 1.0 / (1.0 + std::exp(-logit));
}

}  // namespace fabmap
