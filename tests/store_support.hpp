#pragma once
// A small seeded world for the storage tests: a model (tree learned from training
// observations, a sampling set) and a stream of observations with revisits, so that
// sequences close loops; two robots walk it from different starting points.

#include <unistd.h>

#include <filesystem>
#include <string>
#include <vector>

#include "fabmap/chow_liu_tree.hpp"
#include "fabmap/model_io.hpp"
#include "fabmap/synthetic.hpp"

namespace fabmap::testing {

struct StoreWorld {
  Model model;
  std::vector<Observation> stream;

  // The observation robot `robot` (0 or 1) makes at sequence number `sequence`.
  const Observation& observation(int robot, std::uint64_t sequence) const {
    const std::size_t n = stream.size();
    return stream[(sequence + static_cast<std::size_t>(robot) * n / 2) % n];
  }
};

inline StoreWorld storeWorld(std::uint64_t seed = 7,
                             LikelihoodMethod method = LikelihoodMethod::Bailout) {
  WorldOptions w;
  w.vocabularySize = 400;
  w.wordsPerObservation = 12;
  w.training = 800;
  w.places = 0;
  w.queries = 400;
  w.revisitShare = 0.5;
  w.sequence = true;
  w.seed = seed;
  World world = makeWorld(w);
  StoreWorld s;
  s.model.tree = learnChowLiuTree(world.training, w.vocabularySize);
  s.model.samplingSet.assign(world.training.begin(), world.training.begin() + 100);
  s.model.parameters.detector = DetectorModel{0.39, 0.0};
  s.model.parameters.filter.method = method;
  s.model.parameters.filter.loopThreshold = 0.9;
  s.model.description = "storage test world";
  s.stream = std::move(world.queries);
  return s;
}

inline std::filesystem::path freshFolder(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("fabmap-" + name + "-" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  return dir;
}

}  // namespace fabmap::testing
