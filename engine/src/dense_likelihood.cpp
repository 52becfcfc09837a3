#include "fabmap/dense_likelihood.hpp"

#include <algorithm>
#include <cmath>

namespace fabmap {

namespace {

// p(e = 1) after one Bayes update with observation value `present`.
double bayesUpdate(double existence, bool present, const DetectorModel& d) {
  const double ifExists = present ? d.truePositive : 1.0 - d.truePositive;
  const double ifNot = present ? d.falsePositive : 1.0 - d.falsePositive;
  return ifExists * existence / (ifExists * existence + ifNot * (1.0 - existence));
}

}  // namespace

double denseLogLikelihood(const ChowLiuTree& tree, const DetectorModel& detector, PlacePrior prior,
                          const PlaceModel& place, const Observation& z) {
  const std::uint32_t v = tree.size();
  std::vector<std::uint8_t> present(v, 0);
  for (WordId q : z) present[q] = 1;
  std::vector<std::uint32_t> seen(v, 0);
  for (const auto& c : place.counts) seen[c.word] = c.count;
  const double dt = detector.truePositive, df = detector.falsePositive;

  double logLikelihood = 0.0;
  for (WordId q = 0; q < v; ++q) {
    // p(e_q = 1 | L): the prior, then one update per observation of the place.
    double existence = tree.marginal[q];
    if (prior == PlacePrior::Corrected) {
      existence = std::clamp((existence - df) / (dt - df), 1e-6, 1.0 - 1e-6);
    }
    for (std::uint32_t k = 0; k < seen[q]; ++k) existence = bayesUpdate(existence, true, detector);
    for (std::uint32_t k = seen[q]; k < place.observations; ++k)
      existence = bayesUpdate(existence, false, detector);

    const bool a = present[q] != 0;
    double p = 0.0;
    for (int s = 0; s < 2; ++s) {
      const double weight = s ? existence : 1.0 - existence;
      const double zGivenE = s ? (a ? dt : 1.0 - dt) : (a ? df : 1.0 - df);
      double factor;
      if (q == tree.root) {
        factor = zGivenE;
      } else {
        const bool b = present[tree.parent[q]] != 0;
        const double pz1 = b ? tree.givenParent1[q] : tree.givenParent0[q];
        const double pa = a ? tree.marginal[q] : 1.0 - tree.marginal[q];
        const double aGivenParent = a ? pz1 : 1.0 - pz1;
        // alpha/beta formula of ALGORITHM.md section 4
        const double alpha = pa * (1.0 - zGivenE) * (1.0 - aGivenParent);
        const double beta = (1.0 - pa) * zGivenE * aGivenParent;
        factor = beta / (alpha + beta);
      }
      p += weight * factor;
    }
    logLikelihood += std::log(p);
  }
  return logLikelihood;
}

}  // namespace fabmap

namespace fabmap {

std::vector<std::uint8_t> DenseScorer::presence(const Observation& z) const {
  std::vector<std::uint8_t> present(model_.vocabularySize(), 0);
  for (WordId q : z) present[q] = 1;
  return present;
}

const std::vector<double>& DenseScorer::absentExistence(std::uint32_t m) const {
  auto it = absentExistence_.find(m);
  if (it == absentExistence_.end()) {
    std::vector<double> theta(model_.vocabularySize());
    for (WordId q = 0; q < theta.size(); ++q) theta[q] = model_.existence(q, m, 0);
    it = absentExistence_.emplace(m, std::move(theta)).first;
  }
  return it->second;
}

double DenseScorer::logLikelihood(const PlaceModel& place,
                                  const std::vector<std::uint8_t>& present) const {
  const std::vector<double>& theta0 = absentExistence(place.observations);
  const WordId root = model_.root();
  auto next = place.counts.begin();
  double sum = 0.0;
  for (WordId q = 0; q < model_.vocabularySize(); ++q) {
    double theta = theta0[q];
    if (next != place.counts.end() && next->word == q) {
      theta = model_.existence(q, place.observations, next->count);
      ++next;
    }
    const bool parentPresent = q != root && present[model_.parent(q)] != 0;
    sum += model_.termLog(q, present[q] != 0, parentPresent, theta);
  }
  return sum;
}

}  // namespace fabmap
