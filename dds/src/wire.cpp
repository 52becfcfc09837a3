#include "fabmap/wire.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cstddef>

#include "fabmap/dds.hpp"
#include "samples.hpp"

namespace fabmap::wire {

static_assert(kMaxWords == fabmap_wire_MAX_WORDS);
static_assert(kMaxTop == fabmap_wire_MAX_TOP);
static_assert(kMaxFeatures == fabmap_wire_MAX_IMAGE_FEATURES);
static_assert(kBadFeatures == fabmap_wire_STATUS_BAD_FEATURES);
static_assert(sizeof(fabmap_wire_Feature) == sizeof(FeatureMsg));
static_assert(offsetof(fabmap_wire_Feature, signature_low) == offsetof(FeatureMsg, signatureLow));
static_assert(offsetof(fabmap_wire_Feature, signature_high) == offsetof(FeatureMsg, signatureHigh));
static_assert(kLocalizeOnly == fabmap_wire_MODE_LOCALIZE_ONLY);
static_assert(kInternal == fabmap_wire_STATUS_INTERNAL);
static_assert(kLoopClosure == fabmap_wire_DECISION_LOOP_CLOSURE);
static_assert(sizeof(fabmap_wire_Observation::robot) == kMaxName + 1);
static_assert(sizeof(fabmap_wire_Reply::message) == kMaxMessage + 1);

using dds::copyString;
using dds::readString;

std::string statusName(std::int32_t status) {
  switch (status) {
    case kOk:
      return "ok";
    case kWrongVocabulary:
      return "wrong-vocabulary";
    case kBadWords:
      return "bad-words";
    case kBadMode:
      return "bad-mode";
    case kBadSequence:
      return "bad-sequence";
    case kBadRobot:
      return "bad-robot";
    case kBusy:
      return "busy";
    case kInternal:
      return "internal";
    case kBadFeatures:
      return "bad-features";
  }
  return fmt::format("status-{}", status);
}

std::string roleName(std::uint8_t role) {
  switch (role) {
    case kStarting:
      return "starting";
    case kStandby:
      return "standby";
    case kPrimary:
      return "primary";
  }
  return fmt::format("role-{}", role);
}

namespace {

void writeSample(dds_entity_t writer, const void* sample, const char* what) {
  dds::check(dds_write(writer, sample), fmt::format("cannot publish the {}", what));
}

// Takes (or reads) up to everything available, converting valid samples with `convert`.
template <typename Wire, typename Convert>
void drain(dds_entity_t reader, bool take, Convert&& convert) {
  constexpr int kBatch = 64;
  for (;;) {
    void* samples[kBatch] = {};
    dds_sample_info_t infos[kBatch];
    const int n = take ? dds_take(reader, samples, infos, kBatch, kBatch)
                       : dds_read(reader, samples, infos, kBatch, kBatch);
    dds::check(n, "cannot read from DDS");
    for (int i = 0; i < n; ++i)
      if (infos[i].valid_data) convert(*static_cast<const Wire*>(samples[i]));
    dds_return_loan(reader, samples, n);
    if (n < kBatch || !take) return;
  }
}

}  // namespace

ObservationFeatures featuresOf(const ObservationMsg& m) {
  ObservationFeatures f;
  if (m.features.empty()) return f;
  f.width = m.imageWidth;
  f.height = m.imageHeight;
  f.features.reserve(m.features.size());
  for (const auto& w : m.features)
    f.features.push_back({w.word, w.x, w.y, w.secondWord, {w.signatureLow, w.signatureHigh}});
  f.hasSignatures = m.signatures;
  return f;
}

void setFeatures(ObservationMsg& m, const ObservationFeatures& f) {
  m.imageWidth = f.width;
  m.imageHeight = f.height;
  m.features.clear();
  m.features.reserve(f.features.size());
  for (const auto& w : f.features)
    m.features.push_back({w.word, w.x, w.y, w.second, w.signature[0], w.signature[1]});
  m.signatures = f.hasSignatures;
}

ObservationMsg fromSample(const fabmap_wire_Observation& s) {
  ObservationMsg m;
  m.robot = readString(s.robot);
  m.sequence = s.sequence_number;
  m.vocabularyId = s.vocabulary_id;
  m.mode = s.mode;
  m.stampNs = s.stamp_ns;
  if (s.words._length > 0 && s.words._buffer != nullptr)
    m.words.assign(s.words._buffer, s.words._buffer + s.words._length);
  m.imageWidth = s.image_width;
  m.imageHeight = s.image_height;
  if (s.features._length > 0 && s.features._buffer != nullptr) {
    m.features.reserve(s.features._length);
    for (std::uint32_t i = 0; i < s.features._length; ++i)
      m.features.push_back({s.features._buffer[i].word, s.features._buffer[i].x,
                            s.features._buffer[i].y, s.features._buffer[i].second_word,
                            s.features._buffer[i].signature_low,
                            s.features._buffer[i].signature_high});
  }
  m.signatures = s.signatures && !m.features.empty();
  return m;
}

fabmap_wire_Observation toSample(const ObservationMsg& m) {
  fabmap_wire_Observation s{};
  copyString(s.robot, m.robot);
  s.sequence_number = m.sequence;
  s.vocabulary_id = m.vocabularyId;
  s.mode = m.mode;
  s.stamp_ns = m.stampNs;
  s.words._length = s.words._maximum = static_cast<std::uint32_t>(m.words.size());
  s.words._buffer = const_cast<std::uint32_t*>(m.words.data());
  s.words._release = false;
  s.image_width = m.imageWidth;
  s.image_height = m.imageHeight;
  // FeatureMsg has the layout of the generated struct (asserted above): no copy.
  s.features._length = s.features._maximum = static_cast<std::uint32_t>(m.features.size());
  s.features._buffer =
      reinterpret_cast<fabmap_wire_Feature*>(const_cast<FeatureMsg*>(m.features.data()));
  s.features._release = false;
  s.signatures = m.signatures;
  return s;
}

void write(dds_entity_t writer, const ObservationMsg& m) {
  const fabmap_wire_Observation s = toSample(m);
  writeSample(writer, &s, "observation");
}

void write(dds_entity_t writer, const ReplyMsg& m) {
  fabmap_wire_Reply s{};
  copyString(s.robot, m.robot);
  s.sequence_number = m.sequence;
  s.status = m.status;
  copyString(s.message, m.message);
  s.repeated = m.repeated;
  s.decision = m.decision;
  s.place = m.place;
  copyString(s.place_creator, m.placeCreator);
  s.new_place_probability = m.newPlaceProbability;
  s.has_best = m.hasBest;
  s.best_place = m.bestPlace;
  s.best_posterior = m.bestPosterior;
  std::vector<fabmap_wire_PlaceScore> top;
  for (std::size_t i = 0; i < std::min<std::size_t>(m.top.size(), kMaxTop); ++i)
    top.push_back({m.top[i].place, m.top[i].posterior});
  s.top._length = s.top._maximum = static_cast<std::uint32_t>(top.size());
  s.top._buffer = top.data();
  s.top._release = false;
  s.statistics.hypotheses = m.hypotheses;
  s.statistics.survivors = m.survivors;
  s.statistics.mean_features = m.meanFeatures;
  s.statistics.compute_ms = m.computeMs;
  s.statistics.raced = m.raced;
  s.map_places = m.mapPlaces;
  s.server_ms = m.serverMs;
  s.verifiable = m.verifiable;
  s.verified = m.verified;
  std::vector<fabmap_wire_CandidateCheck> checks;
  for (std::size_t i = 0; i < std::min<std::size_t>(m.verification.size(), kMaxTop); ++i) {
    const auto& v = m.verification[i];
    checks.push_back({v.place, v.correspondences, v.inliers, v.passed});
  }
  s.checks._length = s.checks._maximum = static_cast<std::uint32_t>(checks.size());
  s.checks._buffer = checks.data();
  s.checks._release = false;
  writeSample(writer, &s, "reply");
}

void write(dds_entity_t writer, const VocabularyMsg& m) {
  fabmap_wire_Vocabulary s{};
  s.vocabulary_id = m.vocabularyId;
  s.size = m.size;
  s.dimension = m.dimension;
  copyString(s.detector, m.detector);
  copyString(s.quantizer, m.quantizer);
  s.max_image_size = m.maxImageSize;
  s.max_features = m.maxFeatures;
  s.verification_contrast = m.verificationContrast;
  s.verification_below = m.verificationBelow;
  s.centers._length = s.centers._maximum = static_cast<std::uint32_t>(m.centers.size());
  s.centers._buffer = const_cast<float*>(m.centers.data());
  s.centers._release = false;
  writeSample(writer, &s, "vocabulary");
}

void write(dds_entity_t writer, const StatusMsg& m) {
  fabmap_wire_MapStatus s{};
  copyString(s.server, m.server);
  s.vocabulary_id = m.vocabularyId;
  s.vocabulary_size = m.vocabularySize;
  s.places = m.places;
  s.robots = m.robots;
  s.observations = m.observations;
  s.requests = m.requests;
  s.errors = m.errors;
  s.database_bytes = m.databaseBytes;
  copyString(s.database, m.database);
  copyString(s.version, m.version);
  s.uptime_ms = m.uptimeMs;
  writeSample(writer, &s, "map status");
}

void write(dds_entity_t writer, const ServerStateMsg& m) {
  fabmap_wire_ServerState s{};
  copyString(s.server, m.server);
  s.vocabulary_id = m.vocabularyId;
  s.term = m.term;
  s.role = m.role;
  s.priority = m.priority;
  s.log_index = m.logIndex;
  s.log_digest = m.logDigest;
  copyString(s.following, m.following);
  writeSample(writer, &s, "server state");
}

void write(dds_entity_t writer, const LogEntryMsg& m) {
  fabmap_wire_LogEntry s{};
  copyString(s.server, m.server);
  s.term = m.term;
  copyString(s.to, m.to);
  s.kind = m.kind;
  s.index = m.index;
  s.digest = m.digest;
  s.request = toSample(m.observation);
  s.decision = m.decision;
  s.place = m.place;
  writeSample(writer, &s, "log entry");
}

void write(dds_entity_t writer, const CatchUpMsg& m) {
  fabmap_wire_CatchUpRequest s{};
  copyString(s.standby, m.standby);
  copyString(s.primary, m.primary);
  s.from_index = m.fromIndex;
  s.digest = m.digest;
  s.count = m.count;
  writeSample(writer, &s, "catch-up request");
}

std::vector<LogEntryMsg> takeLogEntries(dds_entity_t reader) {
  std::vector<LogEntryMsg> out;
  drain<fabmap_wire_LogEntry>(reader, true, [&](const fabmap_wire_LogEntry& s) {
    LogEntryMsg m;
    m.server = readString(s.server);
    m.term = s.term;
    m.to = readString(s.to);
    m.kind = s.kind;
    m.index = s.index;
    m.digest = s.digest;
    m.observation = fromSample(s.request);
    m.decision = s.decision;
    m.place = s.place;
    out.push_back(std::move(m));
  });
  return out;
}

std::vector<CatchUpMsg> takeCatchUps(dds_entity_t reader) {
  std::vector<CatchUpMsg> out;
  drain<fabmap_wire_CatchUpRequest>(reader, true, [&](const fabmap_wire_CatchUpRequest& s) {
    out.push_back({readString(s.standby), readString(s.primary), s.from_index, s.digest, s.count});
  });
  return out;
}

std::vector<ServerStateSample> takeServerStates(dds_entity_t reader) {
  std::vector<ServerStateSample> out;
  constexpr int kBatch = 64;
  for (;;) {
    void* samples[kBatch] = {};
    dds_sample_info_t infos[kBatch];
    const int n = dds_take(reader, samples, infos, kBatch, kBatch);
    dds::check(n, "cannot read from DDS");
    for (int i = 0; i < n; ++i) {
      ServerStateSample sample;
      sample.handle = infos[i].instance_handle;
      const auto& s = *static_cast<const fabmap_wire_ServerState*>(samples[i]);
      if (infos[i].valid_data) {
        ServerStateMsg& m = sample.state;
        m.server = readString(s.server);
        m.vocabularyId = s.vocabulary_id;
        m.term = s.term;
        m.role = s.role;
        m.priority = s.priority;
        m.logIndex = s.log_index;
        m.logDigest = s.log_digest;
        m.following = readString(s.following);
      }
      // An invalid sample announces a change of instance state: the key is filled in.
      sample.valid = infos[i].valid_data;
      sample.alive = infos[i].instance_state == DDS_IST_ALIVE;
      if (!infos[i].valid_data) sample.state.server = readString(s.server);
      if (infos[i].valid_data || !sample.alive) out.push_back(std::move(sample));
    }
    dds_return_loan(reader, samples, n);
    if (n < kBatch) return out;
  }
}

std::vector<ObservationMsg> takeObservations(dds_entity_t reader) {
  std::vector<ObservationMsg> out;
  drain<fabmap_wire_Observation>(
      reader, true, [&](const fabmap_wire_Observation& s) { out.push_back(fromSample(s)); });
  return out;
}

std::vector<ReplyMsg> takeReplies(dds_entity_t reader) {
  std::vector<ReplyMsg> out;
  drain<fabmap_wire_Reply>(reader, true, [&](const fabmap_wire_Reply& s) {
    ReplyMsg m;
    m.robot = readString(s.robot);
    m.sequence = s.sequence_number;
    m.status = s.status;
    m.message = readString(s.message);
    m.repeated = s.repeated;
    m.decision = s.decision;
    m.place = s.place;
    m.placeCreator = readString(s.place_creator);
    m.newPlaceProbability = s.new_place_probability;
    m.hasBest = s.has_best;
    m.bestPlace = s.best_place;
    m.bestPosterior = s.best_posterior;
    for (std::uint32_t i = 0; i < s.top._length; ++i)
      m.top.push_back({s.top._buffer[i].place, s.top._buffer[i].posterior});
    m.hypotheses = s.statistics.hypotheses;
    m.survivors = s.statistics.survivors;
    m.meanFeatures = s.statistics.mean_features;
    m.computeMs = s.statistics.compute_ms;
    m.raced = s.statistics.raced;
    m.mapPlaces = s.map_places;
    m.serverMs = s.server_ms;
    m.verifiable = s.verifiable;
    m.verified = s.verified;
    for (std::uint32_t i = 0; i < s.checks._length; ++i) {
      const auto& v = s.checks._buffer[i];
      m.verification.push_back({v.place, v.correspondences, v.inliers, v.passed});
    }
    out.push_back(std::move(m));
  });
  return out;
}

std::optional<VocabularyMsg> readVocabulary(dds_entity_t reader) {
  std::optional<VocabularyMsg> out;
  drain<fabmap_wire_Vocabulary>(reader, false, [&](const fabmap_wire_Vocabulary& s) {
    VocabularyMsg m;
    m.vocabularyId = s.vocabulary_id;
    m.size = s.size;
    m.dimension = s.dimension;
    m.detector = readString(s.detector);
    m.quantizer = readString(s.quantizer);
    m.maxImageSize = s.max_image_size;
    m.maxFeatures = s.max_features;
    m.verificationContrast = s.verification_contrast;
    m.verificationBelow = s.verification_below;
    m.centers.assign(s.centers._buffer, s.centers._buffer + s.centers._length);
    out = std::move(m);
  });
  return out;
}

std::optional<StatusMsg> readStatus(dds_entity_t reader) {
  std::optional<StatusMsg> out;
  drain<fabmap_wire_MapStatus>(reader, false, [&](const fabmap_wire_MapStatus& s) {
    StatusMsg m;
    m.server = readString(s.server);
    m.vocabularyId = s.vocabulary_id;
    m.vocabularySize = s.vocabulary_size;
    m.places = s.places;
    m.robots = s.robots;
    m.observations = s.observations;
    m.requests = s.requests;
    m.errors = s.errors;
    m.databaseBytes = s.database_bytes;
    m.database = readString(s.database);
    m.version = readString(s.version);
    m.uptimeMs = s.uptime_ms;
    out = std::move(m);
  });
  return out;
}

}  // namespace fabmap::wire
