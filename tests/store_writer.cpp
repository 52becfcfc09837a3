// The child of the crash test: resumes the map in DB and adds observations of two robots as
// fast as it can, printing "robot sequence decision place" on stdout after each one is
// committed (the parent kills it with SIGKILL at a random moment).
// Usage: store_writer DB synced|batched

#include <spdlog/spdlog.h>
#include <unistd.h>

#include <cstdio>
#include <string>

#include "fabmap/persistent_map.hpp"
#include "store_support.hpp"

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: store_writer DB synced|batched\n");
    return 2;
  }
  spdlog::set_level(spdlog::level::warn);
  try {
    const auto world = fabmap::testing::storeWorld();
    fabmap::StoreOptions options;
    options.durability = fabmap::parseDurability(argv[2]);
    fabmap::PersistentMap map(fabmap::openOrCreateStore(argv[1], world.model, options),
                              world.model.parameters);
    const char* robots[] = {"alpha", "beta"};
    std::uint64_t next[2];
    for (int r = 0; r < 2; ++r) {
      const auto last = map.lastSequence(robots[r]);
      next[r] = last ? *last + 1 : 0;
    }
    for (int step = 0; step < 200000; ++step) {
      const int r = step % 2;
      const std::uint64_t s = next[r]++;
      const auto a =
          map.process(robots[r], s, world.observation(r, s), fabmap::Association::LoopClosure);
      // Reported only now that process() returned: the change is committed.
      const std::string line = std::string(robots[r]) + " " + std::to_string(s) + " " +
                               fabmap::toString(a.observation.result.decision) + " " +
                               std::to_string(a.observation.result.place) + "\n";
      if (::write(1, line.data(), line.size()) != static_cast<ssize_t>(line.size())) return 3;
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "store_writer: %s\n", e.what());
    return 1;
  }
  return 0;
}
