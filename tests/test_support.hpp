#pragma once
// Random models and places for the engine tests.

#include <random>
#include <vector>

#include "fabmap/chow_liu_tree.hpp"
#include "fabmap/observation_model.hpp"
#include "fabmap/place_model.hpp"
#include "fabmap/synthetic.hpp"

namespace fabmap::testing {

inline Observation randomObservation(std::uint32_t v, double density, std::mt19937_64& rng) {
  std::bernoulli_distribution present(density);
  Observation z;
  for (WordId q = 0; q < v; ++q)
    if (present(rng)) z.push_back(q);
  return z;
}

// A place model built from `m` random observations.
inline PlaceModel randomPlace(std::uint32_t v, std::uint32_t m, std::mt19937_64& rng) {
  PlaceModel p;
  for (std::uint32_t k = 0; k < m; ++k) p.add(randomObservation(v, 0.3, rng));
  return p;
}

inline DetectorModel randomDetector(std::mt19937_64& rng, bool zeroFalsePositive) {
  std::uniform_real_distribution<double> tp(0.2, 0.9), fp(0.001, 0.15);
  DetectorModel d;
  d.truePositive = tp(rng);
  d.falsePositive = zeroFalsePositive ? 0.0 : std::min(fp(rng), d.truePositive / 2);
  return d;
}

inline ChowLiuTree randomTree(std::uint32_t v, std::mt19937_64& rng) {
  SyntheticTreeOptions o;
  o.minMarginal = 0.02;
  o.maxMarginal = 0.6;
  o.maxCoupling = 0.9;
  return randomChowLiuTree(v, rng, o);
}

}  // namespace fabmap::testing
