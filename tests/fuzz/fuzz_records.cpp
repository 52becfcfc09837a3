// libFuzzer target: the place database's record decoders (storage/src/records.cpp) and what a
// decoded record feeds (restoring a place or a robot into a filter). The first byte picks the
// record and whether the checksum is checked (sealed) or the bytes go to Protobuf directly
// (which reaches the field checks a random checksum would stop). Anything but a record or a
// StoreError/Error naming the problem is a finding.

#include <cstdint>

#include "fabmap/location_filter.hpp"
#include "fuzz_support.hpp"
#include "records.hpp"

namespace {

using namespace fabmap;

struct Filter {
  ObservationModel model{fuzz::world().model.tree, fuzz::world().model.parameters.detector,
                         fuzz::world().model.parameters.placePrior};
};

const Filter& filterModel() {
  static const Filter f;
  return f;
}

template <typename Message>
bool decode(bool sealed, std::string_view table, std::string_view bytes, Message& m) {
  if (sealed) {
    records::unseal(table, "fuzz", bytes, m);
    return true;
  }
  return m.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()));
}

// A filter with three places, so that restored robots can name places that exist.
LocationFilter makeFilter() {
  const auto& w = fuzz::world();
  LocationFilter filter(filterModel().model, w.model.samplingSet, w.model.parameters.filter);
  for (int i = 0; i < 3; ++i) filter.addPlace("seed", w.stream[static_cast<std::size_t>(i)]);
  return filter;
}

void use(const StoredPlace& p) {
  LocationFilter filter = makeFilter();
  filter.restorePlace(p.creator, p.model);
  filter.process("fuzz", fuzz::world().stream[5], Association::LoopClosure);
}

void use(const StoredRobot& r) {
  LocationFilter filter = makeFilter();
  filter.restoreRobot(r.name, r.state);
  filter.process(r.name, fuzz::world().stream[5], Association::LoopClosure);
}

void run(std::uint8_t selector, std::string_view bytes) {
  const std::uint32_t v = fuzz::world().model.vocabularySize();
  const bool sealed = selector & 0x80;
  switch (selector % 4) {
    case 0: {
      proto::PlaceRecord m;
      if (decode(sealed, "places", bytes, m)) use(records::fromProto(m, v, "fuzz place"));
      break;
    }
    case 1: {
      proto::ObservationRecord m;
      if (decode(sealed, "observations", bytes, m)) records::fromProto(m, v, "fuzz observation");
      break;
    }
    case 2: {
      proto::RobotRecord m;
      if (decode(sealed, "robots", bytes, m)) use(records::fromProto(m, "fuzz robot"));
      break;
    }
    case 3: {
      // A record of an export file (fabmap db import): decoded as importStore does.
      proto::ExportRecord m;
      if (!m.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()))) break;
      if (m.has_place()) use(records::fromProto(m.place(), v, "fuzz export place"));
      if (m.has_observation()) records::fromProto(m.observation(), v, "fuzz export observation");
      if (m.has_robot()) use(records::fromProto(m.robot(), "fuzz export robot"));
      break;
    }
  }
}

std::string withSelector(std::uint8_t selector, const std::string& bytes) {
  return std::string(1, static_cast<char>(selector)) + bytes;
}

// A record as raw Protobuf (selector `kind`) and sealed with its checksum (high bit set).
void seedRawAndSealed(const std::string& name, std::uint8_t kind,
                      const google::protobuf::MessageLite& record) {
  fuzz::writeSeed(name, withSelector(kind, record.SerializeAsString()));
  fuzz::writeSeed(name + "-sealed", withSelector(kind | 0x80, records::seal(record)));
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  fuzz::quietLogs();
  const auto& w = fuzz::world();
  StoredPlace place;
  place.id = 3;
  place.creator = "robot-1";
  place.model.observations = 2;
  for (WordId q : w.stream[1]) place.model.counts.push_back({q, 2});
  place.createdNs = 1;
  const auto placeRecord = records::toProto(place);
  seedRawAndSealed("place", 0, placeRecord);

  StoredObservation o;
  o.robot = "robot-1";
  o.sequence = 9;
  o.words = w.stream[1];
  o.result.decision = Decision::LoopClosure;
  o.result.place = 1;
  o.result.placeCreator = "seed";
  o.result.top = {{1, 0.9}, {2, 0.05}};
  seedRawAndSealed("observation", 1, records::toProto(o));

  StoredRobot r;
  r.name = "robot-1";
  r.lastSequence = 9;
  r.observations = 4;
  r.state.belief = {{0, 0.25}, {2, 0.5}};
  r.state.recent = {1, 2};
  r.state.hasCreated = true;
  r.state.lastCreated = 2;
  const auto robotRecord = records::toProto(r);
  seedRawAndSealed("robot", 2, robotRecord);

  proto::ExportRecord e;
  *e.mutable_place() = placeRecord;
  fuzz::writeSeed("export-place", withSelector(3, e.SerializeAsString()));
  *e.mutable_robot() = robotRecord;
  fuzz::writeSeed("export-robot", withSelector(3, e.SerializeAsString()));
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  try {
    run(data[0], fuzz::view(data + 1, size - 1));
  } catch (const Error&) {
    // StoreError (a damaged record, named) or Error (a record the filter refuses, named).
  }
  return 0;
}
