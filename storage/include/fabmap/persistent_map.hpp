#pragma once
// The engine's map kept in a PlaceStore: every map-changing observation is committed before
// its answer is returned, and opening the store rebuilds the filter (places, robot states)
// so that the next query is answered exactly as by a map that was never closed.
//
// Sequence rule: a robot's map-changing observations carry increasing sequence numbers.
// A repeated (robot, sequence) returns the stored answer and changes nothing (so clients
// may retry); a sequence number at or below the robot's last that was never stored is an
// Error. Localize-only queries are neither stored nor sequence-checked.
// Not thread-safe: one caller at a time (the server serialises requests).

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <unordered_map>

#include "fabmap/place_store.hpp"

namespace fabmap {

// A sequence number at or below the robot's last that was never stored.
class SequenceError : public Error {
 public:
  using Error::Error;
};

struct MapAnswer {
  StoredObservation observation;       // as stored (localize-only: as it would have been)
  bool repeated = false;               // the stored answer of an earlier identical request
  std::optional<FilterResult> result;  // the whole PDF, when computed by this call
};

struct MapLoadStatistics {
  std::size_t places = 0, robots = 0;
  double milliseconds = 0.0;
};

// Opens the database in `folder`; creates it for `model` when there is none. When both
// exist, the database's model must be `model` (same id).
std::unique_ptr<PlaceStore> openOrCreateStore(const std::filesystem::path& folder,
                                              const std::optional<Model>& model,
                                              const StoreOptions& options = {});

// Re-runs every stored observation, in history order, through a fresh filter with
// `parameters` and reports each one whose decision or place differs from the stored answer
// (a map built without faults from the same observations must be the stored one).
CheckReport replayStore(const PlaceStore& store, const ModelParameters& parameters);

// The replication log (server/include/fabmap/replication.hpp) is the map-changing
// observations in the order they were applied; entry k is the observation with index k.
// Two logs are equal up to entry k when their digests of entry k are: the digest chains each
// entry's robot, sequence, words, decision and place onto the digest of the one before.
std::uint64_t entryHash(const StoredObservation& o);
std::uint64_t chainDigest(std::uint64_t previous, std::uint64_t entryHash);

class PersistentMap {
 public:
  // The filter uses `parameters` (usually the stored model's, with overrides applied).
  PersistentMap(std::unique_ptr<PlaceStore> store, const ModelParameters& parameters,
                std::size_t topPlaces = 10);

  // `features` (optional: empty = words only) are checked against `z` and stored with the
  // observation; with verification on (parameters.verification) loop closures need a passing
  // geometric check against the candidate's stored features. Without features the answer is
  // FAB-MAP's alone, marked unverifiable. `track`: see LocationFilter::process (LocalizeOnly).
  MapAnswer process(const std::string& robot, std::uint64_t sequence, const Observation& z,
                    Association mode, const ObservationFeatures& features = {},
                    std::uint64_t stampNs = 0, LocalizationTrack* track = nullptr);

  const LocationFilter& filter() const { return *filter_; }
  LocationFilter& filter() { return *filter_; }
  // Threads for the filter's likelihood pass and checks (LocationFilter::setWorkerPool), kept
  // across reloads; the pool must outlive the map.
  void setWorkerPool(WorkerPool* pool) {
    pool_ = pool;
    filter_->setWorkerPool(pool);
  }
  PlaceStore& store() { return *store_; }
  const PlaceStore& store() const { return *store_; }
  const ModelParameters& parameters() const { return parameters_; }
  const MapLoadStatistics& loadStatistics() const { return load_; }
  std::uint64_t observations() const { return observations_; }  // map-changing ones stored
  // The last stored sequence number of `robot`, if it has stored any.
  std::optional<std::uint64_t> lastSequence(const std::string& robot) const;

  // The replication log: its length, the digest through entry `index` (< logSize()), the
  // digest of the whole log (0 when empty), and entry `index` as stored.
  std::uint64_t logSize() const { return log_.size(); }
  std::uint64_t logDigest(std::uint64_t index) const { return log_.at(index).digest; }
  std::uint64_t lastDigest() const { return log_.empty() ? 0 : log_.back().digest; }
  StoredObservation logEntry(std::uint64_t index) const;

 private:
  struct RobotProgress {
    std::uint64_t lastSequence = 0;
    std::uint64_t observations = 0;
  };
  // Builds the filter from the store (at open, and after a failed commit so that memory
  // never holds what the disk does not).
  void load();

  std::unique_ptr<PlaceStore> store_;
  ModelParameters parameters_;
  std::size_t topPlaces_;
  std::unique_ptr<ObservationModel> model_;
  std::unique_ptr<LocationFilter> filter_;
  WorkerPool* pool_ = nullptr;
  PlaceFeatures placeFeatures_;  // the stored observations' features, per place
  std::vector<std::uint64_t> placeCreatedNs_;
  std::unordered_map<std::string, RobotProgress> robots_;
  std::uint64_t observations_ = 0;  // map-changing observations stored
  struct LogPosition {
    std::uint32_t robot;  // in logRobots_
    std::uint64_t sequence, digest;
  };
  std::vector<LogPosition> log_;
  std::vector<std::string> logRobots_;
  std::unordered_map<std::string, std::uint32_t> logRobotIds_;
  void appendLog(const StoredObservation& o);
  // Set when a commit failed and the map could not be reloaded: memory may hold what the
  // database does not, so every later call refuses until the map is opened again.
  std::string failed_;
  MapLoadStatistics load_;
};

}  // namespace fabmap
