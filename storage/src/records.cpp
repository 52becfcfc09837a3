#include "records.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <cmath>
#include <cstring>

namespace fabmap::records {

namespace {

void putBigEndian(std::string& out, std::uint64_t value, int bytes) {
  for (int i = bytes - 1; i >= 0; --i) out.push_back(static_cast<char>((value >> (8 * i)) & 0xff));
}

std::uint64_t getBigEndian(std::string_view in) {
  std::uint64_t value = 0;
  for (char c : in) value = (value << 8) | static_cast<unsigned char>(c);
  return value;
}

[[noreturn]] void bad(const std::string& where, const std::string& what) {
  throw StoreError(fmt::format("{}: {}", where, what));
}

Observation readWords(const google::protobuf::RepeatedField<std::uint32_t>& words,
                      std::uint32_t vocabularySize, const std::string& where) {
  Observation z(words.begin(), words.end());
  try {
    validateObservation(z, vocabularySize, "its words");
  } catch (const Error& e) {
    bad(where, e.what());
  }
  return z;
}

}  // namespace

void validateRobotName(const std::string& name) {
  fabmap::validateRobotName(name);
}

std::string placeKey(PlaceId id) {
  std::string key;
  putBigEndian(key, id, 4);
  return key;
}

std::string observationPrefix(const std::string& robot) {
  return robot + '\0';
}

std::string observationKey(const std::string& robot, std::uint64_t sequence) {
  std::string key = observationPrefix(robot);
  putBigEndian(key, sequence, 8);
  return key;
}

std::string describeKey(std::string_view table, std::string_view key) {
  if (table == "places" && key.size() == 4) return fmt::format("place {}", getBigEndian(key));
  if (table == "observations" && key.size() >= 9 && key[key.size() - 9] == '\0') {
    return fmt::format("observation (robot '{}', sequence {})", key.substr(0, key.size() - 9),
                       getBigEndian(key.substr(key.size() - 8)));
  }
  if (table == "robots") return fmt::format("robot '{}'", key);
  std::string hex;
  for (unsigned char c : key.substr(0, 32)) hex += fmt::format("{:02x}", c);
  return fmt::format("{} record with key 0x{}", table, hex);
}

std::string seal(const google::protobuf::MessageLite& message) {
  std::string bytes;
  if (!message.SerializeToString(&bytes)) throw StoreError("cannot serialize a record");
  const std::uint64_t sum = fnv1a64(bytes.data(), bytes.size());
  for (int i = 0; i < 8; ++i) bytes.push_back(static_cast<char>((sum >> (8 * i)) & 0xff));
  return bytes;
}

void unseal(std::string_view table, std::string_view key, std::string_view value,
            google::protobuf::MessageLite& message) {
  // The key is described only for an error: every record of a reload comes through here.
  if (value.size() < 8)
    bad(describeKey(table, key), fmt::format("record of {} bytes is truncated", value.size()));
  const std::size_t n = value.size() - 8;
  std::uint64_t sum = 0;
  for (int i = 7; i >= 0; --i) sum = (sum << 8) | static_cast<unsigned char>(value[n + i]);
  if (fnv1a64(value.data(), n) != sum)
    bad(describeKey(table, key), "record is damaged (its checksum does not match its bytes)");
  if (!message.ParseFromArray(value.data(), static_cast<int>(n)))
    bad(describeKey(table, key), "record does not parse as its Protobuf message");
}

proto::Mode toProto(Association mode) {
  switch (mode) {
    case Association::LoopClosure:
      return proto::MODE_LOOP_CLOSURE;
    case Association::AlwaysNewPlace:
      return proto::MODE_NEW_PLACE;
    case Association::LocalizeOnly:
      return proto::MODE_LOCALIZE;
  }
  return proto::MODE_UNSPECIFIED;
}

proto::Decision toProto(Decision decision) {
  switch (decision) {
    case Decision::NewPlace:
      return proto::DECISION_NEW_PLACE;
    case Decision::LoopClosure:
      return proto::DECISION_LOOP_CLOSURE;
    case Decision::None:
      return proto::DECISION_NONE;
  }
  return proto::DECISION_UNSPECIFIED;
}

proto::PlaceRecord toProto(const StoredPlace& place) {
  proto::PlaceRecord r;
  r.set_id(place.id);
  r.set_creator(place.creator);
  r.set_observations(place.model.observations);
  r.mutable_words()->Reserve(static_cast<int>(place.model.counts.size()));
  r.mutable_counts()->Reserve(static_cast<int>(place.model.counts.size()));
  for (const auto& c : place.model.counts) {
    r.add_words(c.word);
    r.add_counts(c.count);
  }
  r.set_created_unix_ns(place.createdNs);
  r.set_updated_unix_ns(place.updatedNs);
  return r;
}

proto::ObservationRecord toProto(const StoredObservation& o) {
  proto::ObservationRecord r;
  r.set_robot(o.robot);
  r.set_sequence(o.sequence);
  r.set_mode(toProto(o.mode));
  r.mutable_words()->Add(o.words.begin(), o.words.end());
  r.set_stamp_unix_ns(o.stampNs);
  r.set_received_unix_ns(o.receivedNs);
  r.set_index(o.index);
  if (!o.features.empty()) {
    auto& f = *r.mutable_features();
    f.set_width(o.features.width);
    f.set_height(o.features.height);
    for (const auto& w : o.features.features) {
      f.add_words(w.word);
      f.add_x(w.x);
      f.add_y(w.y);
    }
    const bool seconds = std::any_of(o.features.features.begin(), o.features.features.end(),
                                     [](const WordFeature& w) { return w.second != kNoWord; });
    if (seconds)
      for (const auto& w : o.features.features) f.add_second_words(w.second);
    if (o.features.hasSignatures)
      for (const auto& w : o.features.features) {
        f.add_signatures(w.signature[0]);
        f.add_signatures(w.signature[1]);
      }
  }
  proto::ResultRecord& res = *r.mutable_result();
  const StoredResult& s = o.result;
  res.set_decision(toProto(s.decision));
  res.set_place(s.place);
  res.set_place_creator(s.placeCreator);
  res.set_has_best(s.hasBest);
  res.set_best_place(s.best);
  res.set_best_posterior(s.bestPosterior);
  res.set_best_log_odds(s.bestLogOdds);
  res.set_new_place_posterior(s.newPlacePosterior);
  for (const auto& [place, p] : s.top) {
    auto* t = res.add_top();
    t->set_place(place);
    t->set_posterior(p);
  }
  res.set_hypotheses(s.hypotheses);
  res.set_survivors(s.survivors);
  res.set_mean_features(s.meanFeatures);
  res.set_milliseconds(s.milliseconds);
  res.set_raced(s.raced);
  res.set_race_asked(s.race.asked);
  res.set_race_cost_share(s.race.costShare);
  res.set_race_hypotheses(s.race.hypotheses);
  for (const auto& a : s.verification) {
    auto* v = res.add_verification();
    v->set_place(a.place);
    v->set_posterior(a.posterior);
    v->set_correspondences(a.check.correspondences);
    v->set_inliers(a.check.inliers);
    v->set_passed(a.check.passed);
    v->set_needed(a.needed);
    v->set_consistent(a.consistent);
    v->set_chance_inliers(a.check.chanceInliers);
    v->set_check_needed(a.check.needed);
    v->set_log_false_alarms(a.check.logFalseAlarms);
    v->set_fit_pixels(a.check.fitPixels);
  }
  res.set_verified(s.verified);
  res.set_verifiable(s.verifiable);
  return r;
}

proto::RobotRecord toProto(const StoredRobot& robot) {
  proto::RobotRecord r;
  r.set_name(robot.name);
  r.set_last_sequence(robot.lastSequence);
  r.set_observations(robot.observations);
  for (const auto& [place, mass] : robot.state.belief) {
    r.add_belief_places(place);
    r.add_belief_mass(mass);
  }
  r.mutable_recent()->Add(robot.state.recent.begin(), robot.state.recent.end());
  r.set_has_created(robot.state.hasCreated);
  r.set_last_created(robot.state.lastCreated);
  r.set_updated_unix_ns(robot.updatedNs);
  r.mutable_near_past()->Add(robot.state.nearPast.begin(), robot.state.nearPast.end());
  return r;
}

StoredPlace fromProto(const proto::PlaceRecord& r, std::uint32_t vocabularySize,
                      const std::string& where) {
  StoredPlace p;
  p.id = r.id();
  p.creator = r.creator();
  if (p.creator.empty()) bad(where, "place has no creator");
  p.model.observations = r.observations();
  if (p.model.observations == 0) bad(where, "place has no observations (m = 0)");
  if (r.words_size() != r.counts_size())
    bad(where, fmt::format("{} words but {} counts", r.words_size(), r.counts_size()));
  p.model.counts.reserve(static_cast<std::size_t>(r.words_size()));
  for (int i = 0; i < r.words_size(); ++i) {
    const WordId q = r.words(i);
    const std::uint32_t n = r.counts(i);
    if (q >= vocabularySize)
      bad(where, fmt::format("word id {} is out of range (V = {})", q, vocabularySize));
    if (i > 0 && q <= r.words(i - 1)) bad(where, "word ids are not ascending and unique");
    if (n == 0 || n > p.model.observations)
      bad(where, fmt::format("word {} has count {} with m = {}", q, n, p.model.observations));
    p.model.counts.push_back({q, n});
  }
  p.createdNs = r.created_unix_ns();
  p.updatedNs = r.updated_unix_ns();
  return p;
}

StoredObservation fromProto(const proto::ObservationRecord& r, std::uint32_t vocabularySize,
                            const std::string& where) {
  StoredObservation o;
  o.robot = r.robot();
  o.sequence = r.sequence();
  switch (r.mode()) {
    case proto::MODE_LOOP_CLOSURE:
      o.mode = Association::LoopClosure;
      break;
    case proto::MODE_NEW_PLACE:
      o.mode = Association::AlwaysNewPlace;
      break;
    default:
      bad(where, fmt::format("mode {} is not a map-changing mode", static_cast<int>(r.mode())));
  }
  o.words = readWords(r.words(), vocabularySize, where);
  o.stampNs = r.stamp_unix_ns();
  o.receivedNs = r.received_unix_ns();
  o.index = r.index();
  if (r.has_features()) {
    const auto& f = r.features();
    if (f.words_size() != f.x_size() || f.words_size() != f.y_size() ||
        (f.second_words_size() != 0 && f.second_words_size() != f.words_size()) ||
        (f.signatures_size() != 0 && f.signatures_size() != 2 * f.words_size()))
      bad(where, fmt::format("features have {} words, {} x, {} y, {} second words and {} "
                             "signature halves",
                             f.words_size(), f.x_size(), f.y_size(), f.second_words_size(),
                             f.signatures_size()));
    o.features.width = f.width();
    o.features.height = f.height();
    o.features.hasSignatures = f.signatures_size() != 0;
    for (int i = 0; i < f.words_size(); ++i) {
      Signature signature{};
      if (o.features.hasSignatures) signature = {f.signatures(2 * i), f.signatures(2 * i + 1)};
      o.features.features.push_back({f.words(i), f.x(i), f.y(i),
                                     f.second_words_size() ? f.second_words(i) : kNoWord,
                                     signature});
    }
    try {
      validateFeatures(o.features, vocabularySize, 0, "features");
    } catch (const Error& e) {
      bad(where, e.what());
    }
  }
  const proto::ResultRecord& res = r.result();
  StoredResult& s = o.result;
  switch (res.decision()) {
    case proto::DECISION_NEW_PLACE:
      s.decision = Decision::NewPlace;
      break;
    case proto::DECISION_LOOP_CLOSURE:
      s.decision = Decision::LoopClosure;
      break;
    default:
      bad(where, fmt::format("decision {} is not a map change", static_cast<int>(res.decision())));
  }
  s.place = res.place();
  s.placeCreator = res.place_creator();
  s.hasBest = res.has_best();
  s.best = res.best_place();
  s.bestPosterior = res.best_posterior();
  s.bestLogOdds = res.best_log_odds();
  s.newPlacePosterior = res.new_place_posterior();
  for (const auto& t : res.top()) s.top.emplace_back(t.place(), t.posterior());
  s.hypotheses = res.hypotheses();
  s.survivors = res.survivors();
  s.meanFeatures = res.mean_features();
  s.milliseconds = res.milliseconds();
  s.raced = res.raced();
  s.race = {res.race_asked(), res.raced(), res.race_cost_share(), res.race_hypotheses()};
  for (const auto& v : res.verification())
    s.verification.push_back({v.place(),
                              v.posterior(),
                              v.needed(),
                              v.consistent(),
                              {v.correspondences(), v.inliers(), v.passed(), v.chance_inliers(),
                               v.check_needed(), v.log_false_alarms(), v.fit_pixels()}});
  s.verified = res.verified();
  s.verifiable = res.verifiable();
  return o;
}

StoredRobot fromProto(const proto::RobotRecord& r, const std::string& where) {
  StoredRobot robot;
  robot.name = r.name();
  robot.lastSequence = r.last_sequence();
  robot.observations = r.observations();
  if (r.belief_places_size() != r.belief_mass_size())
    bad(where, fmt::format("{} belief places but {} masses", r.belief_places_size(),
                           r.belief_mass_size()));
  for (int i = 0; i < r.belief_places_size(); ++i) {
    const double mass = r.belief_mass(i);
    if (!(mass > 0.0 && mass <= 1.0))
      bad(where, fmt::format("belief mass {} is not in (0, 1]", mass));
    robot.state.belief.emplace_back(r.belief_places(i), mass);
  }
  robot.state.recent.assign(r.recent().begin(), r.recent().end());
  robot.state.hasCreated = r.has_created();
  robot.state.lastCreated = r.last_created();
  robot.updatedNs = r.updated_unix_ns();
  robot.state.nearPast.assign(r.near_past().begin(), r.near_past().end());
  return robot;
}

}  // namespace fabmap::records
