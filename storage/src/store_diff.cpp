#include "fabmap/store_diff.hpp"

#include <fmt/format.h>

#include <map>
#include <unordered_map>

#include "records.hpp"

namespace fabmap {

namespace {

std::uint64_t fnv(const std::string& bytes) {
  return fnv1a64(bytes.data(), bytes.size());
}

// The comparable part of each record, hashed through its Protobuf form (deterministic for one
// build) with the fields replicas may differ in cleared.
std::uint64_t comparableHash(StoredPlace p) {
  p.createdNs = p.updatedNs = 0;
  return fnv(records::toProto(p).SerializeAsString());
}

StoredObservation comparable(StoredObservation o) {
  o.receivedNs = 0;
  o.result.milliseconds = 0;
  // A check's bars, its ln NFA and its fit follow from its correspondences, inliers and the
  // model, and records written before they were stored hold 0: a replica rebuilt by a newer
  // build would differ in them alone.
  for (VerificationAttempt& a : o.result.verification) {
    a.check.chanceInliers = a.check.needed = 0;
    a.check.logFalseAlarms = a.check.fitPixels = 0.0;
  }
  return o;
}

std::uint64_t comparableHash(const StoredObservation& o) {
  return fnv(records::toProto(comparable(o)).SerializeAsString());
}

std::uint64_t comparableHash(StoredRobot r) {
  r.updatedNs = 0;
  return fnv(records::toProto(r).SerializeAsString());
}

// Which fields of two observations with the same key differ, for the report.
std::string observationDifference(const StoredObservation& x, const StoredObservation& y) {
  std::vector<std::string> fields;
  if (x.words != y.words) fields.push_back("words");
  if (x.features != y.features) fields.push_back("features");
  if (x.mode != y.mode) fields.push_back("mode");
  if (x.stampNs != y.stampNs) fields.push_back("stamp");
  if (x.index != y.index) fields.push_back(fmt::format("log index {} vs {}", x.index, y.index));
  const StoredResult &a = x.result, &b = y.result;
  if (a.decision != b.decision || a.place != b.place)
    fields.push_back(fmt::format("answer {} {} vs {} {}", toString(a.decision), a.place,
                                 toString(b.decision), b.place));
  if (a.bestPosterior != b.bestPosterior || a.newPlacePosterior != b.newPlacePosterior ||
      a.top != b.top)
    fields.push_back("posteriors");
  if (a.verification != b.verification || a.verified != b.verified) fields.push_back("checks");
  if (fields.empty()) fields.push_back("search statistics");
  std::string out;
  for (const auto& f : fields) out += (out.empty() ? "" : ", ") + f;
  return out;
}

}  // namespace

StoreDiff diffStores(const PlaceStore& a, const PlaceStore& b, std::size_t limit) {
  StoreDiff d;
  auto differ = [&](std::string what) {
    if (d.differences.size() < limit) d.differences.push_back(std::move(what));
    ++d.count;
  };
  if (a.modelId() != b.modelId())
    differ(fmt::format("model {} vs {}", formatModelId(a.modelId()), formatModelId(b.modelId())));

  struct PlaceSummary {
    std::uint64_t hash;
    std::uint32_t observations;
    std::size_t words;
  };
  std::unordered_map<PlaceId, PlaceSummary> places;
  a.forEachPlace([&](StoredPlace& p) {
    places[p.id] = {comparableHash(p), p.model.observations, p.model.counts.size()};
  });
  d.a.places = places.size();
  b.forEachPlace([&](StoredPlace& p) {
    ++d.b.places;
    const auto it = places.find(p.id);
    if (it == places.end()) {
      differ(fmt::format("place {}: only in the second", p.id));
      return;
    }
    if (it->second.hash != comparableHash(p))
      differ(fmt::format("place {}: {} observations and {} words vs {} and {}", p.id,
                         it->second.observations, it->second.words, p.model.observations,
                         p.model.counts.size()));
    places.erase(it);
  });
  for (const auto& [id, summary] : std::map<PlaceId, PlaceSummary>(places.begin(), places.end()))
    differ(fmt::format("place {}: only in the first", id));

  using Key = std::pair<std::string, std::uint64_t>;
  std::map<Key, std::uint64_t> observations;
  a.forEachObservation([&](const StoredObservation& o) {
    observations[{o.robot, o.sequence}] = comparableHash(o);
  });
  d.a.observations = observations.size();
  b.forEachObservation([&](const StoredObservation& o) {
    ++d.b.observations;
    const auto it = observations.find({o.robot, o.sequence});
    const std::string name =
        fmt::format("observation (robot '{}', sequence {})", o.robot, o.sequence);
    if (it == observations.end()) {
      differ(name + ": only in the second");
      return;
    }
    if (it->second != comparableHash(o)) {
      const auto other = a.findObservation(o.robot, o.sequence);
      differ(fmt::format(
          "{}: {}", name,
          other ? observationDifference(comparable(*other), comparable(o)) : "unreadable"));
    }
    observations.erase(it);
  });
  for (const auto& [key, hash] : observations)
    differ(fmt::format("observation (robot '{}', sequence {}): only in the first", key.first,
                       key.second));

  std::map<std::string, std::uint64_t> robots;
  a.forEachRobot([&](const StoredRobot& r) { robots[r.name] = comparableHash(r); });
  d.a.robots = robots.size();
  b.forEachRobot([&](const StoredRobot& r) {
    ++d.b.robots;
    const auto it = robots.find(r.name);
    if (it == robots.end()) {
      differ(fmt::format("robot '{}': only in the second", r.name));
      return;
    }
    if (it->second != comparableHash(r))
      differ(fmt::format("robot '{}': last sequence, count or filter state differ", r.name));
    robots.erase(it);
  });
  for (const auto& [name, hash] : robots)
    differ(fmt::format("robot '{}': only in the first", name));
  return d;
}

}  // namespace fabmap
