// libFuzzer target: the server configuration parser (YAML text -> ServerConfig). Any input
// must give a ServerConfig or an fabmap::Error naming the problem; anything else (another
// exception, a crash, a sanitizer report) is a finding.

#include <cstdint>

#include "fabmap/server_config.hpp"
#include "fuzz_support.hpp"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  fabmap::fuzz::quietLogs();
  using fabmap::fuzz::writeSeed;
  writeSeed("minimal.yaml", "database: map.db\n");
  writeSeed("full.yaml",
            "domain: 7\npartition: fleet\nname: depot\nmodel: model.fabmap\ndatabase: /var/map.db\n"
            "durability: batched\nbatch_interval_ms: 50\nstatus_period_ms: 500\ntop_places: 12\n"
            "limits: {max_words: 4096, queue_per_robot: 16}\n"
            "detector: {p_true_positive: 0.39, p_false_positive: 0.001, place_prior: model}\n"
            "filter: {method: bailout, p_new: 0.9, motion_weight: 0.5, neighbour_bias: 0.5,\n"
            "         loop_threshold: 0.99, exclude_recent: 10, new_place: sampling,\n"
            "         samples: 0, samples_seed: 1}\n"
            "bailout: {epsilon: 1e-5, margin: 15, bound: auto, order: information-gain,\n"
            "          always_race: false}\n");
  writeSeed("block.yaml",
            "database: map.db\nfilter:\n  method: exact\n  p_new: 0.5\nbailout:\n  margin: 3\n");
  writeSeed("bad-nan.yaml", "database: map.db\nfilter: {p_new: .nan}\n");
  writeSeed("bad-key.yaml", "database: map.db\nlimits: {max_wrods: 3}\n");
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
    const fabmap::ServerConfig c =
        fabmap::parseServerConfig(std::string(fabmap::fuzz::view(data, size)), "/fuzz/server.yaml");
    // What the parser accepts, the server relies on.
    if (c.database.empty() || c.topPlaces > 32 || c.maxWords == 0 || c.maxWords > 16384 ||
        c.queuePerRobot == 0)
      __builtin_trap();
  } catch (const fabmap::Error&) {
  }
  return 0;
}
