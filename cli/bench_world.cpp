#include "bench_world.hpp"

#include <algorithm>

#include "fabmap/chow_liu_tree.hpp"

namespace fabmap::cli {

Model worldModel(const World& world, std::uint32_t vocabularySize, std::size_t samples,
                 LikelihoodMethod method, const std::string& description) {
  Model model;
  model.tree = learnChowLiuTree(world.training, vocabularySize);
  model.samplingSet.assign(world.training.begin(),
                           world.training.begin() + static_cast<std::ptrdiff_t>(
                                                        std::min(samples, world.training.size())));
  model.parameters.detector = DetectorModel{0.39, 0.0};
  model.parameters.filter.method = method;
  model.description = description;
  return model;
}

MapChange newPlaceChange(const std::string& robot, PlaceId id, const Observation& z,
                         std::uint64_t sequence) {
  MapChange c;
  const std::uint64_t now = unixNowNs();
  c.observation.robot = c.place.creator = c.robot.name = robot;
  c.observation.sequence = c.observation.index = c.robot.lastSequence = sequence;
  c.observation.words = z;
  c.observation.receivedNs = now;
  c.observation.result.decision = Decision::NewPlace;
  c.observation.result.place = c.place.id = id;
  c.observation.result.placeCreator = robot;
  c.place.model = placeFromObservation(z);
  c.place.createdNs = c.place.updatedNs = now;
  c.robot.observations = sequence + 1;
  c.robot.state.hasCreated = true;
  c.robot.state.lastCreated = id;
  c.robot.state.belief = {{id, 1.0}};
  return c;
}

}  // namespace fabmap::cli
