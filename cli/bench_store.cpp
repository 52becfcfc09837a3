// fabmap bench-store: the place database's costs on seeded synthetic maps: how long a map
// of K places takes to reload (the child-process verification and the rebuild of the
// filter), its size on disk, and commits per second synced and batched.
// One run prints the whole table (markdown); timings are medians of one run.

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <algorithm>
#include <chrono>
#include <filesystem>

#include "bench_world.hpp"
#include "commands.hpp"
#include "fabmap/chow_liu_tree.hpp"
#include "fabmap/persistent_map.hpp"
#include "fabmap/synthetic.hpp"
#include "statistics.hpp"

namespace fabmap::cli {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

struct StoreBenchOptions {
  std::string dir = "out/bench-store";
  std::vector<std::uint32_t> places = {10000, 100000};
  std::uint32_t vocabularySize = 10000, training = 5000, samples = 2000, commits = 2000;
  double words = 300;
  int repeats = 3;
  std::uint64_t seed = 1;
};

double ms(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

void run(const StoreBenchOptions& o) {
  fmt::print(
      "## Place database: V = {}, ~{} words per observation, sampling set {}, seed {}, "
      "folder {}\n\n",
      o.vocabularySize, o.words, o.samples, o.seed, o.dir);
  fmt::print(
      "| places | data.mdb MiB | build (batched, 1000 per txn) s | verify in child ms | "
      "load ms | reopen total ms | in-memory build ms |\n|---|---|---|---|---|---|---|\n");
  fs::path commitDb;
  Model commitModel;
  std::vector<Observation> commitObservations;
  for (std::uint32_t k : o.places) {
    WorldOptions w;
    w.vocabularySize = o.vocabularySize;
    w.wordsPerObservation = o.words;
    w.training = o.training;
    w.places = k;
    w.queries = std::max<std::uint32_t>(o.commits, 1);
    w.seed = o.seed;
    const World world = makeWorld(w);
    const Model model = worldModel(world, o.vocabularySize, o.samples, LikelihoodMethod::Bailout,
                                   "bench-store synthetic world");
    const fs::path db = fs::path(o.dir) / fmt::format("map-{}", k);
    fs::remove_all(db);
    StoreOptions batched;
    batched.durability = Durability::Batched;
    const auto buildStart = Clock::now();
    {
      auto store = PlaceStore::create(db, model, batched);
      std::vector<MapChange> batch;
      for (PlaceId id = 0; id < k; ++id) {
        batch.push_back(newPlaceChange("mapper", id, world.map[id], id));
        if (batch.size() == 1000 || id + 1 == k) {
          store->commit(batch);
          batch.clear();
        }
      }
      store->sync();
    }
    const double buildS = ms(buildStart, Clock::now()) / 1000.0;

    std::vector<double> verify, load, total;
    for (int r = 0; r < o.repeats; ++r) {
      const auto t0 = Clock::now();
      verifyReadable(db);
      const auto t1 = Clock::now();
      StoreOptions plain;
      plain.verifyInChild = false;
      PersistentMap map(openOrCreateStore(db, model, plain), model.parameters);
      const auto t2 = Clock::now();
      if (map.filter().places().size() != k) throw Error("reloaded map has the wrong size");
      verify.push_back(ms(t0, t1));
      load.push_back(ms(t1, t2));
      total.push_back(ms(t0, t2));
    }
    std::vector<double> memory;
    {
      const ObservationModel om(model.tree, model.parameters.detector, model.parameters.placePrior);
      for (int r = 0; r < o.repeats; ++r) {
        const auto t0 = Clock::now();
        LocationFilter filter(om, model.samplingSet, model.parameters.filter);
        // In batches, as a reload does (PlaceIndex::add of a span).
        std::vector<std::string> creators;
        std::vector<PlaceModel> batch;
        for (std::size_t i = 0; i < world.map.size(); ++i) {
          validateObservation(world.map[i], model.vocabularySize(), "observation");
          batch.push_back(placeFromObservation(world.map[i]));
          creators.emplace_back("mapper");
          if (batch.size() == 8192 || i + 1 == world.map.size()) {
            filter.restorePlaces(creators, batch);
            batch.clear();
            creators.clear();
          }
        }
        memory.push_back(ms(t0, Clock::now()));
      }
    }
    fmt::print("| {} | {:.1f} | {:.2f} | {:.0f} | {:.0f} | {:.0f} | {:.0f} |\n", k,
               static_cast<double>(fs::file_size(db / "data.mdb")) / (1 << 20), buildS,
               median(verify), median(load), median(total), median(memory));
    if (commitDb.empty()) {
      commitDb = db;
      commitModel = model;
      commitObservations = world.queries;
    }
  }

  // Commit throughput on the first (smallest) map: one observation per transaction, each
  // a new place with its observation and robot records, as the server writes them.
  fmt::print(
      "\n| durability | observations | observations/s | median commit ms | p99 commit ms |\n"
      "|---|---|---|---|---|\n");
  struct Setting {
    Durability durability;
    std::size_t group;  // observations per transaction
  };
  for (const Setting setting : {Setting{Durability::Synced, 1}, Setting{Durability::Batched, 1},
                                Setting{Durability::Synced, 16}}) {
    StoreOptions options;
    options.durability = setting.durability;
    options.verifyInChild = false;
    auto store = openOrCreateStore(commitDb, commitModel, options);
    const auto first = static_cast<PlaceId>(store->stats().places);
    std::vector<double> latency;
    std::vector<MapChange> group;
    const auto start = Clock::now();
    for (std::uint32_t i = 0; i < o.commits; ++i) {
      group.push_back(newPlaceChange("mapper", first + i,
                                     commitObservations[i % commitObservations.size()], first + i));
      if (group.size() < setting.group && i + 1 < o.commits) continue;
      const auto t0 = Clock::now();
      store->commit(group);
      latency.push_back(ms(t0, Clock::now()));
      group.clear();
    }
    const double seconds = ms(start, Clock::now()) / 1000.0;
    fmt::print("| {}{} | {} | {:.0f} | {:.3f} | {:.3f} |\n", toString(setting.durability),
               setting.group > 1 ? fmt::format(", {} per transaction", setting.group) : "",
               o.commits, o.commits / seconds, median(latency), quantile(latency, 0.99));
  }
  fmt::print("\n");
}

}  // namespace

void addBenchStoreCommand(CLI::App& app) {
  auto o = std::make_shared<StoreBenchOptions>();
  auto* c = app.add_subcommand(
      "bench-store", "place database: reload time, size on disk, commits/s synced and batched");
  c->add_option("--dir", o->dir, "folder for the benchmark databases (on the disk to measure)")
      ->capture_default_str();
  c->add_option("--places", o->places, "map sizes")->delimiter(',')->capture_default_str();
  c->add_option("--vocab-size", o->vocabularySize, "V")->capture_default_str();
  c->add_option("--words", o->words, "mean present words per observation")->capture_default_str();
  c->add_option("--commits", o->commits, "commits timed per durability")->capture_default_str();
  c->add_option("--repeats", o->repeats, "reloads timed per map size")->capture_default_str();
  c->add_option("--seed", o->seed, "world seed")->capture_default_str();
  c->callback([o] { run(*o); });
}

}  // namespace fabmap::cli
