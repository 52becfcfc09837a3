// libFuzzer target: the model loader (the bytes of a .fabmap file -> Model). A model it
// accepts must be usable: the fuzzer builds the observation model and a filter from it and
// processes an observation. Anything but a Model or an fabmap::Error is a finding.

#include <cstdint>

#include "fabmap/location_filter.hpp"
#include "fabmap/model_io.hpp"
#include "fuzz_support.hpp"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  fabmap::fuzz::quietLogs();
  const fabmap::Model& m = fabmap::fuzz::world().model;
  fabmap::fuzz::writeSeed("world.fabmap", fabmap::serializeModel(m));
  fabmap::Model small = m;
  small.samplingSet.resize(3);
  small.parameters.filter.method = fabmap::LikelihoodMethod::Full;
  small.description.clear();
  fabmap::fuzz::writeSeed("small.fabmap", fabmap::serializeModel(small));
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace fabmap;
  std::optional<Model> model;
  try {
    model = parseModel(fuzz::view(data, size), "fuzz input");
  } catch (const Error&) {
    return 0;
  }
  try {
    const ObservationModel observationModel(model->tree, model->parameters.detector,
                                            model->parameters.placePrior);
    LocationFilter filter(observationModel, model->samplingSet, model->parameters.filter);
    Observation z;
    for (WordId w = 0; w < model->vocabularySize() && z.size() < 8; w += 3) z.push_back(w);
    filter.process("fuzz", z, Association::LoopClosure);
    filter.process("fuzz", z, Association::LoopClosure);
  } catch (const Error&) {
    // A parsed model that cannot serve must say so: acceptable, if it says it clearly.
  }
  return 0;
}
