#pragma once
// The map server's persistent state: an LMDB environment of Protobuf records (layout in
// idl/store.proto) holding the model, the places, every map-changing observation with the
// answer it got, and each robot's filter state.
//
// Contract
// - create() refuses an existing database; open() refuses a missing one, a newer schema, a
//   model whose id differs from the one asked for, and a file shorter than LMDB's last page.
// - commit() writes one change (an observation, the place it made or updated, the robot's new
//   state) in one write transaction: all of it is there after a crash, or none of it.
//   Durability::Synced: commit() returns once the transaction is on disk (fsync).
//   Durability::Batched (LMDB's MDB_NOMETASYNC): commit() flushes the transaction's data
//   pages but not the meta page that makes it current; a background mdb_env_sync does that
//   every `batchInterval`. A killed process loses nothing; an OS crash or power loss keeps
//   the database intact but may undo the commits of the last interval (docs/BENCHMARKS.md
//   measures the trade). (MDB_NOSYNC, faster still, could corrupt the file on an OS crash,
//   so it is not offered.)
// - check, stats, export and backup each read one consistent snapshot, and may run in other
//   processes while a server writes (PersistentMap's load reads places, then robots: it is
//   the writer itself).
// - A record that does not parse or fails its checksum is a StoreError naming its table and
//   key; nothing is silently skipped.

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include "fabmap/lmdb.hpp"
#include "fabmap/location_filter.hpp"
#include "fabmap/model_io.hpp"

namespace fabmap {

class StoreError : public Error {
 public:
  using Error::Error;
};

inline constexpr std::uint32_t kStoreSchemaVersion = 2;
inline constexpr std::size_t kMaxRobotName = 64;

// Robot names key the observations and robots tables and travel in Protobuf strings: 1 to
// 64 bytes of well-formed UTF-8 without control characters. Throws Error naming the problem.
void validateRobotName(const std::string& name);

enum class Durability { Synced, Batched };
Durability parseDurability(const std::string& name);  // "synced" | "batched"
std::string toString(Durability durability);

struct StoreOptions {
  Durability durability = Durability::Synced;
  std::chrono::milliseconds batchInterval{100};
  bool readOnly = false;
  std::size_t mapSize = std::size_t{1} << 36;  // most the database may grow to: 64 GiB
  // openOrCreateStore: read every record in a child process before opening (see
  // checkInChildProcess), so that damaged pages are an error rather than a crash.
  bool verifyInChild = true;
};

struct StoredPlace {
  PlaceId id = 0;
  std::string creator;
  PlaceModel model;
  std::uint64_t createdNs = 0, updatedNs = 0;
  bool operator==(const StoredPlace&) const = default;
};

struct StoredResult {
  Decision decision = Decision::None;
  PlaceId place = 0;
  std::string placeCreator;
  bool hasBest = false;
  PlaceId best = 0;
  double bestPosterior = 0.0;
  double bestLogOdds = 0.0;  // FilterResult::bestLogOdds
  double newPlacePosterior = 1.0;
  std::vector<std::pair<PlaceId, double>> top;  // descending posterior
  std::uint64_t hypotheses = 0, survivors = 0;
  double meanFeatures = 0.0, milliseconds = 0.0;
  bool raced = false;
  RaceCostEntry race;                             // SearchStatistics::costModel
  std::vector<VerificationAttempt> verification;  // FilterResult::verification
  bool verified = false;
  bool verifiable = false;  // the observation had features and verification was on
  bool operator==(const StoredResult&) const = default;
};

struct StoredObservation {
  std::string robot;
  std::uint64_t sequence = 0;
  Association mode = Association::LoopClosure;
  Observation words;
  ObservationFeatures features;  // empty when sent without
  std::uint64_t stampNs = 0, receivedNs = 0;
  StoredResult result;
  std::uint64_t index = 0;  // position among all map-changing observations: replay order
  bool operator==(const StoredObservation&) const = default;
};

struct StoredRobot {
  std::string name;
  std::uint64_t lastSequence = 0;
  std::uint64_t observations = 0;
  RobotSnapshot state;
  std::uint64_t updatedNs = 0;
  bool operator==(const StoredRobot&) const = default;
};

// Everything one map-changing observation changes.
struct MapChange {
  StoredObservation observation;
  StoredPlace place;  // the place made or updated, whole
  StoredRobot robot;  // the robot's state after it
};

struct StoreStats {
  std::filesystem::path path;
  std::uint32_t schemaVersion = 0;
  std::uint64_t modelId = 0;
  std::uint64_t createdNs = 0;
  std::string createdBy;
  std::uint32_t vocabularySize = 0;
  std::size_t places = 0, observations = 0, robots = 0;
  std::uint64_t placeObservations = 0;  // sum of m
  std::size_t fileBytes = 0, usedBytes = 0;
  std::size_t transactionId = 0;
  std::uint64_t term = 0;  // replication: the newest term the server served or followed
};

struct RecordCounts {
  std::size_t places = 0, observations = 0, robots = 0;
};

struct CheckReport {
  std::vector<std::string> problems;  // empty when the database is consistent
  RecordCounts counts;
  bool ok() const { return problems.empty(); }
};

class PlaceStore {
 public:
  static constexpr const char* kCreatedBy = "fabmap";

  // A new database in `folder` (made if missing; must not hold a database) for `model`.
  static std::unique_ptr<PlaceStore> create(const std::filesystem::path& folder, const Model& model,
                                            const StoreOptions& options = {});
  // An existing database. With `expectedModelId`, refuses one built for another model.
  static std::unique_ptr<PlaceStore> open(const std::filesystem::path& folder,
                                          const StoreOptions& options = {},
                                          std::optional<std::uint64_t> expectedModelId = {});
  static bool exists(const std::filesystem::path& folder);

  // Takes a database of an older schema to this build's, in one transaction (all or
  // nothing). From 1 to 2: the stored model gains its feature count, `maxFeatures` (1500, the
  // count every image of a version-1 map was quantized with whatever the training used), so
  // its id changes; observations stored before carry no features, and their places cannot
  // be verified geometrically. Returns what it did, for the log; throws StoreError for a
  // newer or damaged database.
  static std::string upgrade(const std::filesystem::path& folder, std::uint32_t maxFeatures = 1500);

  ~PlaceStore();
  PlaceStore(const PlaceStore&) = delete;
  PlaceStore& operator=(const PlaceStore&) = delete;

  const Model& model() const { return model_; }
  std::uint64_t modelId() const { return modelId_; }
  const std::filesystem::path& path() const { return path_; }
  const StoreOptions& options() const { return options_; }

  // Writes the changes in one transaction; returns when they are committed (see Durability).
  void commit(std::span<const MapChange> changes);
  void commit(const MapChange& change) { commit(std::span<const MapChange>(&change, 1)); }
  // Makes every commit so far durable (Batched mode; a no-op cost in Synced mode).
  void sync();

  // Replication (server/include/fabmap/replication.hpp): the newest term this database's
  // server served or followed, 0 for one never replicated. setTerm commits (synced) before
  // it returns, so a restarted server never serves an old term again; it refuses to go back.
  std::uint64_t term() const;
  void setTerm(std::uint64_t term);

  std::optional<StoredObservation> findObservation(const std::string& robot,
                                                   std::uint64_t sequence) const;
  std::optional<StoredRobot> findRobot(const std::string& robot) const;

  // One snapshot each; places in id order, observations by (robot, sequence).
  // Visitors may move from the record they are given.
  void forEachPlace(const std::function<void(StoredPlace&)>& visit) const;
  void forEachObservation(const std::function<void(const StoredObservation&)>& visit) const;
  void forEachRobot(const std::function<void(const StoredRobot&)>& visit) const;
  // All three tables, in that order, in one read transaction: one consistent snapshot even
  // while a server writes (check, stats and export use it).
  void forEachRecord(const std::function<void(StoredPlace&)>& places,
                     const std::function<void(const StoredObservation&)>& observations,
                     const std::function<void(const StoredRobot&)>& robots) const;

  StoreStats stats() const;
  // Parses every record and cross-checks them: ids contiguous, each place equal to the fold
  // of the observations that made and updated it, each robot's last sequence and count
  // equal to its observations', states naming existing places, word ids below V.
  CheckReport check() const;
  // A consistent, compacted copy into `folder` (made if missing; must be empty).
  void backup(const std::filesystem::path& folder) const;
  // Writes records as they are (importStore), in one transaction.
  void importRecords(const std::vector<StoredPlace>& places,
                     const std::vector<StoredObservation>& observations,
                     const std::vector<StoredRobot>& robots);

 private:
  PlaceStore(const std::filesystem::path& folder, const StoreOptions& options);
  void openTables(bool create);
  void visitPlaces(const lmdb::Txn& txn, const std::function<void(StoredPlace&)>& visit) const;
  void visitObservations(const lmdb::Txn& txn,
                         const std::function<void(const StoredObservation&)>& visit) const;
  void visitRobots(const lmdb::Txn& txn,
                   const std::function<void(const StoredRobot&)>& visit) const;
  void startFlusher();
  std::uint64_t readTerm(const lmdb::Txn& txn) const;

  std::filesystem::path path_;
  StoreOptions options_;
  std::unique_ptr<lmdb::Env> env_;
  MDB_dbi meta_ = 0, places_ = 0, observations_ = 0, robots_ = 0;
  Model model_;
  std::uint64_t modelId_ = 0;
  std::mutex writeMutex_;
  // Batched mode: a thread makes commits durable every batchInterval.
  std::mutex flushMutex_;
  std::condition_variable flushWake_;
  bool stopping_ = false;
  std::atomic<bool> dirty_{false};
  std::thread flusher_;
};

// Portable copies of a database: a stream of checksummed records (idl/store.proto).
// Export is one read snapshot; import builds a new database and refuses to overwrite one.
enum class ExportFormat { Binary, JsonLines };
ExportFormat parseExportFormat(const std::string& name);  // "binary" | "jsonl"
RecordCounts exportStore(const PlaceStore& store, const std::filesystem::path& file,
                         ExportFormat format);
// Reads a binary export (a truncated or damaged file is an Error naming the record).
RecordCounts importStore(const std::filesystem::path& file, const std::filesystem::path& folder,
                         const StoreOptions& options = {});

std::uint64_t unixNowNs();

}  // namespace fabmap

namespace fabmap {

// LMDB trusts its pages: a database whose B-tree pages are damaged (a bad disk, a flipped
// bit in a copy) can make it read outside its map and fault, which no error code reports.
// These run the reading in a child process, so that such a database yields a report naming
// the signal instead of taking the caller down. Call them before this process opens the
// database, and before it starts threads: the child is forked, and a lock another thread held
// at that moment (an allocator's) would never be released in it. The child dies with the
// caller (PR_SET_PDEATHSIG).
//   full = true:  PlaceStore::check();  full = false: parse every record (what loading does).
CheckReport checkInChildProcess(const std::filesystem::path& folder, bool full);
// Throws StoreError with the first problem when checkInChildProcess(folder, false) finds any.
void verifyReadable(const std::filesystem::path& folder);

}  // namespace fabmap
