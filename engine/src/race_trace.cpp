#include "fabmap/race_trace.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>

namespace fabmap {

RaceTrace traceRace(const ObservationModel& model, const std::vector<PlaceModel>& hypotheses,
                    const Observation& z, const BailoutOptions& options,
                    const std::vector<std::size_t>& traced) {
  const std::uint32_t v = model.vocabularySize();
  const std::size_t h = hypotheses.size();
  std::vector<std::uint8_t> present(v, 0);
  for (WordId q : z) present[q] = 1;
  auto parentPresent = [&](WordId q) { return q != model.root() && present[model.parent(q)] != 0; };

  RaceTrace t;
  t.order.resize(v);
  std::iota(t.order.begin(), t.order.end(), 0);
  if (options.order == FeatureOrder::InformationGain) {
    std::vector<double> gain(v);
    for (WordId q = 0; q < v; ++q)
      gain[q] =
          model.commonTerms(q).informationGain[(present[q] ? 2 : 0) + (parentPresent(q) ? 1 : 0)];
    std::stable_sort(t.order.begin(), t.order.end(),
                     [&](WordId a, WordId b) { return gain[a] > gain[b]; });
  } else {
    std::mt19937_64 rng(options.seed);
    std::shuffle(t.order.begin(), t.order.end(), rng);
  }

  // Dense counts n_q of every hypothesis, as a word -> count table per hypothesis.
  std::vector<std::vector<std::uint32_t>> counts(h, std::vector<std::uint32_t>(v, 0));
  for (std::size_t i = 0; i < h; ++i)
    for (const auto& c : hypotheses[i].counts) counts[i][c.word] = c.count;

  // d_q^i in order, with the per-feature spread over the hypotheses.
  std::vector<double> variance(v), range(v), d(h);
  std::vector<std::vector<double>> values(v);
  for (std::uint32_t n = 0; n < v; ++n) {
    const WordId q = t.order[n];
    double sum = 0, sum2 = 0, lo = INFINITY, hi = -INFINITY;
    values[n].resize(h);
    for (std::size_t i = 0; i < h; ++i) {
      const double x = model.termLog(q, present[q] != 0, parentPresent(q),
                                     hypotheses[i].observations, counts[i][q]);
      values[n][i] = x;
      sum += x;
      sum2 += x * x;
      lo = std::min(lo, x);
      hi = std::max(hi, x);
    }
    const double mean = sum / static_cast<double>(std::max<std::size_t>(h, 1));
    variance[n] =
        2.0 * std::max(0.0, sum2 / static_cast<double>(std::max<std::size_t>(h, 1)) - mean * mean);
    range[n] = h ? hi - lo : 0.0;
  }
  std::vector<double> sufV(v + 1, 0), sufM(v + 1, 0), sufR(v + 1, 0);
  for (std::uint32_t n = v; n-- > 0;) {
    sufV[n] = sufV[n + 1] + variance[n];
    sufM[n] = std::max(sufM[n + 1], range[n]);
    sufR[n] = sufR[n + 1] + range[n] * range[n];
  }

  std::vector<double> partial(h, 0.0);
  t.partial.assign(traced.size(), std::vector<double>(v + 1, 0.0));
  t.threshold.assign(v + 1, 0.0);
  t.discardedAt.assign(traced.size(), v);
  for (std::uint32_t n = 0; n <= v; ++n) {
    if (n > 0)
      for (std::size_t i = 0; i < h; ++i) partial[i] += values[n - 1][i];
    const double leader = h ? *std::max_element(partial.begin(), partial.end()) : 0.0;
    const double delta =
        bailoutThreshold(options.policy, options.epsilon, h, sufM[n], sufV[n], sufR[n]);
    t.threshold[n] = leader - delta - options.margin;
    for (std::size_t k = 0; k < traced.size(); ++k) {
      t.partial[k][n] = partial[traced[k]];
      if (t.discardedAt[k] == v && n < v && partial[traced[k]] < t.threshold[n])
        t.discardedAt[k] = n;
    }
  }
  t.finalLogLikelihood = partial;
  return t;
}

}  // namespace fabmap
