// Uses the installed engine, storage and client libraries: builds a small seeded world,
// keeps its map in a place database, reopens it, and names a wire status.

#include <cstdio>
#include <filesystem>

#include "fabmap/chow_liu_tree.hpp"
#include "fabmap/map_client.hpp"
#include "fabmap/persistent_map.hpp"
#include "fabmap/synthetic.hpp"

int main(int argc, char** argv) {
  if (argc != 2) return 2;
  fabmap::WorldOptions w;
  w.vocabularySize = 300;
  w.wordsPerObservation = 10;
  w.training = 400;
  w.places = 0;
  w.queries = 60;
  w.sequence = true;
  const fabmap::World world = fabmap::makeWorld(w);
  fabmap::Model model;
  model.tree = fabmap::learnChowLiuTree(world.training, w.vocabularySize);
  model.samplingSet.assign(world.training.begin(), world.training.begin() + 50);
  std::size_t loops = 0;
  {
    fabmap::PersistentMap map(fabmap::openOrCreateStore(argv[1], model), model.parameters);
    for (std::uint64_t s = 0; s < world.queries.size(); ++s) {
      const auto a = map.process("consumer", s, world.queries[s], fabmap::Association::LoopClosure);
      loops += a.observation.result.decision == fabmap::Decision::LoopClosure;
    }
  }
  fabmap::PersistentMap reopened(fabmap::openOrCreateStore(argv[1], model), model.parameters);
  std::printf("consumer ok: %zu places, %zu loop closures, reopened with %zu places; status 0 is '%s'\n",
              reopened.filter().places().size(), loops, reopened.filter().places().size(),
              fabmap::wire::statusName(0).c_str());
  return reopened.store().check().ok() ? 0 : 1;
}
