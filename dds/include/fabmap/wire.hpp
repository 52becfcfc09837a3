#pragma once
// The service's messages as C++ values, and their writing to and taking from DDS (the wire
// types are generated from idl/fabmap.idl; nothing outside dds/ sees the C structs).

#include <dds/dds.h>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "fabmap/types.hpp"

namespace fabmap::wire {

// Mirrors of the IDL constants (checked against the generated ones in wire.cpp).
inline constexpr std::uint32_t kMaxWords = 16384;
inline constexpr std::uint32_t kMaxTop = 32;
inline constexpr std::uint32_t kMaxFeatures = 16384;
inline constexpr std::size_t kMaxName = 64;
inline constexpr std::size_t kMaxMessage = 256;

enum Mode : std::uint8_t { kLocalizeAndAdd = 0, kLocalizeOnly = 1 };
enum Status : std::int32_t {
  kOk = 0,
  kWrongVocabulary = 1,
  kBadWords = 2,
  kBadMode = 3,
  kBadSequence = 4,
  kBadRobot = 5,
  kBusy = 6,
  kInternal = 7,
  kBadFeatures = 8,
};
enum WireDecision : std::uint8_t { kNone = 0, kNewPlace = 1, kLoopClosure = 2 };
std::string statusName(std::int32_t status);  // "ok", "wrong-vocabulary", ...

struct FeatureMsg {
  std::uint32_t word = 0;
  float x = 0.0f, y = 0.0f;
  std::uint32_t secondWord = 0xFFFFFFFFu;             // fabmap::kNoWord: none
  std::uint64_t signatureLow = 0, signatureHigh = 0;  // when ObservationMsg::signatures
};

struct ObservationMsg {
  std::string robot;
  std::uint64_t sequence = 0;
  std::uint64_t vocabularyId = 0;
  std::uint8_t mode = kLocalizeAndAdd;
  std::uint64_t stampNs = 0;
  std::vector<std::uint32_t> words;
  std::uint32_t imageWidth = 0, imageHeight = 0;
  std::vector<FeatureMsg> features;  // empty: words only (unverifiable)
  bool signatures = false;           // every feature carries its signature
};

// The engine's features of a request (none when it carries none), and a request's features from
// the engine's: every path that sends or takes features (the client, the server, replication)
// converts through these, so a field added to a feature reaches all of them.
ObservationFeatures featuresOf(const ObservationMsg& m);
void setFeatures(ObservationMsg& m, const ObservationFeatures& f);

struct VerificationMsg {
  std::uint32_t place = 0, correspondences = 0, inliers = 0;
  bool passed = false;
  bool operator==(const VerificationMsg&) const = default;
};

struct PlaceScoreMsg {
  std::uint32_t place = 0;
  double posterior = 0.0;
  bool operator==(const PlaceScoreMsg&) const = default;
};

struct ReplyMsg {
  std::string robot;
  std::uint64_t sequence = 0;
  std::int32_t status = kOk;
  std::string message;
  bool repeated = false;
  std::uint8_t decision = kNone;
  std::uint32_t place = 0;
  std::string placeCreator;
  double newPlaceProbability = 0.0;
  bool hasBest = false;
  std::uint32_t bestPlace = 0;
  double bestPosterior = 0.0;
  std::vector<PlaceScoreMsg> top;
  std::uint32_t hypotheses = 0, survivors = 0;
  double meanFeatures = 0.0, computeMs = 0.0;
  bool raced = false;
  std::uint32_t mapPlaces = 0;
  double serverMs = 0.0;
  bool verifiable = false, verified = false;
  std::vector<VerificationMsg> verification;
};

struct VocabularyMsg {
  std::uint64_t vocabularyId = 0;
  std::uint32_t size = 0, dimension = 0;
  std::string detector, quantizer;
  std::uint32_t maxImageSize = 0, maxFeatures = 0;
  double verificationContrast = 0.0;    // FeatureOptions::verificationContrast
  std::uint32_t verificationBelow = 0;  // FeatureOptions::verificationBelow
  std::vector<float> centers;           // size x dimension
};

struct StatusMsg {
  std::string server;
  std::uint64_t vocabularyId = 0;
  std::uint32_t vocabularySize = 0, places = 0, robots = 0;
  std::uint64_t observations = 0, requests = 0, errors = 0, databaseBytes = 0;
  std::string database, version;
  std::uint64_t uptimeMs = 0;
};

enum Role : std::uint8_t { kStarting = 0, kStandby = 1, kPrimary = 2 };
std::string roleName(std::uint8_t role);  // "starting", "standby", "primary"

struct ServerStateMsg {
  std::string server;
  std::uint64_t vocabularyId = 0, term = 0;
  std::uint8_t role = kStarting;
  std::int32_t priority = 0;
  std::uint64_t logIndex = 0, logDigest = 0;
  std::string following;
};

enum LogKind : std::uint8_t { kLogEntry = 0, kLogDiverged = 1, kLogCaughtUp = 2 };

struct LogEntryMsg {
  std::string server;
  std::uint64_t term = 0;
  std::string to;  // empty: the live log
  std::uint8_t kind = kLogEntry;
  std::uint64_t index = 0, digest = 0;
  ObservationMsg observation;
  std::uint8_t decision = kNone;
  std::uint32_t place = 0;
};

struct CatchUpMsg {
  std::string standby, primary;
  std::uint64_t fromIndex = 0, digest = 0;
  std::uint32_t count = 0;
};

// Throw dds::DdsError when the write fails (bounds are the caller's to respect: a message
// over them is refused by the serializer).
void write(dds_entity_t writer, const ObservationMsg& m);
void write(dds_entity_t writer, const ReplyMsg& m);
void write(dds_entity_t writer, const VocabularyMsg& m);
void write(dds_entity_t writer, const StatusMsg& m);
void write(dds_entity_t writer, const ServerStateMsg& m);
void write(dds_entity_t writer, const LogEntryMsg& m);
void write(dds_entity_t writer, const CatchUpMsg& m);

// Every sample with data available now, removed from the reader.
std::vector<ObservationMsg> takeObservations(dds_entity_t reader);
std::vector<ReplyMsg> takeReplies(dds_entity_t reader);
std::vector<LogEntryMsg> takeLogEntries(dds_entity_t reader);
std::vector<CatchUpMsg> takeCatchUps(dds_entity_t reader);
// Server states taken now: a valid sample's state, or (valid false: for a server whose writer
// is gone, its liveliness lost or its instance disposed) `alive` false with only `server`.
struct ServerStateSample {
  ServerStateMsg state;
  bool valid = true;
  bool alive = true;
  dds_instance_handle_t handle = 0;
};
std::vector<ServerStateSample> takeServerStates(dds_entity_t reader);
// The latest sample (left in the reader), if any.
std::optional<VocabularyMsg> readVocabulary(dds_entity_t reader);
std::optional<StatusMsg> readStatus(dds_entity_t reader);

}  // namespace fabmap::wire
