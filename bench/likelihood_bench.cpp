// Observation likelihood over a whole map: the dense reference (O(V) per place) against the
// exact sparse calculation, on a seeded synthetic world (V = 10,000, ~300 words per
// observation, places sampled from the Chow-Liu model, a tenth of them seen twice).
// The per_place counter is the time of one place's likelihood.

#include <benchmark/benchmark.h>

#include <map>
#include <memory>

#include "fabmap/dense_likelihood.hpp"
#include "fabmap/place_index.hpp"
#include "fabmap/synthetic.hpp"

namespace {

using namespace fabmap;

struct World {
  std::unique_ptr<ObservationModel> model;
  std::unique_ptr<PlaceIndex> index;
  std::vector<Observation> queries;
};

const World& world(std::uint32_t places) {
  static std::map<std::uint32_t, World> worlds;
  auto it = worlds.find(places);
  if (it != worlds.end()) return it->second;
  constexpr std::uint32_t v = 10000;
  std::mt19937_64 rng(2024);
  ChowLiuTree tree = randomChowLiuTree(v, rng, optionsForWordsPerObservation(v, 300));
  World w;
  w.model =
      std::make_unique<ObservationModel>(tree, DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  w.index = std::make_unique<PlaceIndex>(*w.model);
  const auto observations = sampleObservations(tree, places + places / 10 + 16, rng);
  for (std::uint32_t i = 0; i < places; ++i) w.index->add(placeFromObservation(observations[i]));
  for (std::uint32_t i = 0; i < places / 10; ++i)
    w.index->addObservation(i * 10, observations[places + i]);
  w.queries.assign(observations.end() - 16, observations.end());
  return worlds.emplace(places, std::move(w)).first->second;
}

void Sparse(benchmark::State& state) {
  const World& w = world(static_cast<std::uint32_t>(state.range(0)));
  std::vector<double> out;
  std::size_t q = 0;
  for (auto _ : state) {
    w.index->logLikelihoods(w.queries[q++ % w.queries.size()], out);
    benchmark::DoNotOptimize(out.data());
  }
  state.counters["places"] = static_cast<double>(w.index->size());
  state.counters["per_place"] = benchmark::Counter(
      static_cast<double>(w.index->size()),
      benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  state.counters["bytes_per_place"] =
      static_cast<double>(w.index->memoryBytes()) / static_cast<double>(w.index->size());
}

void Dense(benchmark::State& state) {
  const World& w = world(static_cast<std::uint32_t>(state.range(0)));
  const ObservationModel& m = *w.model;
  std::size_t q = 0;
  for (auto _ : state) {
    const Observation& z = w.queries[q++ % w.queries.size()];
    double sum = 0;
    for (PlaceId i = 0; i < w.index->size(); ++i)
      sum += denseLogLikelihood(m.tree(), m.detector(), m.placePrior(), w.index->place(i), z);
    benchmark::DoNotOptimize(sum);
  }
  state.counters["places"] = static_cast<double>(w.index->size());
  state.counters["per_place"] = benchmark::Counter(
      static_cast<double>(w.index->size()),
      benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}

BENCHMARK(Sparse)
    ->Arg(1000)
    ->Arg(10000)
    ->Arg(100000)
    ->Unit(benchmark::kMillisecond)
    ->Repetitions(5)
    ->ReportAggregatesOnly();
BENCHMARK(Dense)
    ->Arg(1000)
    ->Arg(10000)
    ->Unit(benchmark::kMillisecond)
    ->Iterations(2)
    ->Repetitions(3)
    ->ReportAggregatesOnly();

}  // namespace

BENCHMARK_MAIN();
