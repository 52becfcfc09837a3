#include "fabmap/place_store.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <algorithm>
#include <map>

#include <fcntl.h>
#include <unistd.h>

#include "model.pb.h"
#include "records.hpp"

namespace fabmap {

namespace fs = std::filesystem;

namespace {

constexpr const char* kInfoKey = "info";
constexpr const char* kModelKey = "model";
constexpr const char* kTermKey = "term";  // 8 bytes, little-endian

std::size_t fileSize(const fs::path& file) {
  std::error_code ec;
  const auto size = fs::file_size(file, ec);
  return ec ? 0 : static_cast<std::size_t>(size);
}

}  // namespace

std::uint64_t unixNowNs() {
  return static_cast<std::uint64_t>(std::chrono::duration_cast<std::chrono::nanoseconds>(
                                        std::chrono::system_clock::now().time_since_epoch())
                                        .count());
}

namespace {

// Length of the UTF-8 sequence starting at s[i], or 0 when it is not well formed (overlong
// forms, surrogates and code points above U+10FFFF included).
std::size_t utf8Length(const std::string& s, std::size_t i) {
  const auto byte = [&](std::size_t k) { return static_cast<unsigned char>(s[k]); };
  const unsigned char c = byte(i);
  if (c < 0x80) return 1;
  std::size_t n = 0;
  std::uint32_t cp = 0;
  if ((c & 0xe0) == 0xc0) {
    n = 2;
    cp = c & 0x1f;
  } else if ((c & 0xf0) == 0xe0) {
    n = 3;
    cp = c & 0x0f;
  } else if ((c & 0xf8) == 0xf0) {
    n = 4;
    cp = c & 0x07;
  } else {
    return 0;
  }
  if (i + n > s.size()) return 0;
  for (std::size_t k = 1; k < n; ++k) {
    if ((byte(i + k) & 0xc0) != 0x80) return 0;
    cp = (cp << 6) | (byte(i + k) & 0x3f);
  }
  static constexpr std::uint32_t kMinimum[] = {0, 0, 0x80, 0x800, 0x10000};
  if (cp < kMinimum[n] || cp > 0x10ffff || (cp >= 0xd800 && cp <= 0xdfff)) return 0;
  return n;
}

}  // namespace

void validateRobotName(const std::string& name) {
  if (name.empty()) throw Error("robot name is empty");
  if (name.size() > kMaxRobotName)
    throw Error(
        fmt::format("robot name of {} bytes is longer than {}", name.size(), kMaxRobotName));
  for (std::size_t i = 0; i < name.size();) {
    const std::size_t n = utf8Length(name, i);
    if (n == 0) throw Error(fmt::format("robot name is not valid UTF-8 (at byte {})", i));
    if (n == 1 && (static_cast<unsigned char>(name[i]) < 0x20 || name[i] == 0x7f))
      throw Error(fmt::format("robot name has a control character (at byte {})", i));
    i += n;
  }
}

Durability parseDurability(const std::string& name) {
  if (name == "synced") return Durability::Synced;
  if (name == "batched") return Durability::Batched;
  throw Error(fmt::format("unknown durability '{}' (expected synced or batched)", name));
}

std::string toString(Durability durability) {
  return durability == Durability::Synced ? "synced" : "batched";
}

bool PlaceStore::exists(const fs::path& folder) {
  return fs::exists(folder / "data.mdb");
}

PlaceStore::PlaceStore(const fs::path& folder, const StoreOptions& options)
    : path_(folder), options_(options) {
  if (options.readOnly && !exists(folder))
    throw StoreError(fmt::format("no place database in '{}' (no data.mdb)", folder.string()));
  // LMDB starts every file with two meta pages; anything shorter is no database (and LMDB
  // would try to initialise it as a new one).
  if (exists(folder) && fileSize(folder / "data.mdb") < 2 * 4096) {
    throw StoreError(fmt::format(
        "place database '{}' is truncated: data.mdb has {} bytes, less than LMDB's two meta "
        "pages; restore it from a backup (fabmap db backup) or an export",
        folder.string(), fileSize(folder / "data.mdb")));
  }
  lmdb::EnvOptions env;
  env.readOnly = options.readOnly;
  env.noMetaSync = options.durability == Durability::Batched;
  env.mapSize = options.mapSize;
  try {
    env_ = std::make_unique<lmdb::Env>(folder, env);
  } catch (const lmdb::LmdbError& e) {
    if (e.code() == MDB_INVALID || e.code() == MDB_VERSION_MISMATCH || e.code() == MDB_CORRUPTED)
      throw StoreError(
          fmt::format("'{}' is not a usable place database: {}", folder.string(), e.what()));
    throw;
  }
  // LMDB trusts its file: a copy cut short would be read past its end (SIGBUS). Refuse it.
  const MDB_envinfo info = env_->info();
  const MDB_stat stat = env_->stat();
  const std::size_t needed = (info.me_last_pgno + 1) * static_cast<std::size_t>(stat.ms_psize);
  const std::size_t have = fileSize(folder / "data.mdb");
  if (have < needed) {
    throw StoreError(fmt::format(
        "place database '{}' is truncated: data.mdb has {} bytes, its last page ends at {}; "
        "restore it from a backup (fabmap db backup) or an export",
        folder.string(), have, needed));
  }
}

PlaceStore::~PlaceStore() {
  if (flusher_.joinable()) {
    {
      std::lock_guard lock(flushMutex_);
      stopping_ = true;
    }
    flushWake_.notify_all();
    flusher_.join();
  }
  if (env_ && !options_.readOnly && options_.durability == Durability::Batched) {
    try {
      env_->sync();
    } catch (const Error& e) {
      spdlog::error("place database '{}': last sync failed: {}", path_.string(), e.what());
    }
  }
}

void PlaceStore::openTables(bool create) {
  lmdb::Txn txn(*env_, !create);
  try {
    meta_ = txn.open("meta", create);
    places_ = txn.open("places", create);
    observations_ = txn.open("observations", create);
    robots_ = txn.open("robots", create);
  } catch (const lmdb::LmdbError& e) {
    if (e.code() == MDB_NOTFOUND)
      throw StoreError(fmt::format("'{}' is an LMDB database but not a place database ({})",
                                   path_.string(), e.what()));
    throw;
  }
  txn.commit();
}

std::unique_ptr<PlaceStore> PlaceStore::create(const fs::path& folder, const Model& model,
                                               const StoreOptions& options) {
  if (options.readOnly) throw Error("cannot create a database read-only");
  if (exists(folder))
    throw StoreError(fmt::format("'{}' already holds a place database", folder.string()));
  std::error_code ec;
  if (fs::exists(folder) && !fs::is_empty(folder, ec))
    throw StoreError(
        fmt::format("'{}' is not empty and holds no place database: choose an empty "
                    "or new folder",
                    folder.string()));
  // Built beside its final place and renamed into it, so that a crash while creating leaves
  // either no database or a complete one (never one without its model).
  const fs::path absolute = fs::absolute(folder).lexically_normal();
  const fs::path staging =
      absolute.parent_path() /
      fmt::format(".{}.creating-{}", absolute.filename().string(), static_cast<long>(::getpid()));
  fs::remove_all(staging, ec);
  fs::create_directories(staging, ec);
  if (ec)
    throw StoreError(fmt::format("cannot create folder '{}': {}", staging.string(), ec.message()));
  const std::string payload = serializeModel(model);
  const std::uint64_t id = fnv1a64(payload.data(), payload.size());
  {
    StoreOptions synced = options;
    synced.durability = Durability::Synced;
    PlaceStore store(staging, synced);
    store.openTables(true);
    proto::StoreInfo info;
    info.set_schema_version(kStoreSchemaVersion);
    info.set_model_id(id);
    info.set_created_unix_ns(unixNowNs());
    info.set_created_by(kCreatedBy);
    lmdb::Txn txn(*store.env_, false);
    txn.put(store.meta_, kModelKey, payload);
    txn.put(store.meta_, kInfoKey, records::seal(info));
    txn.commit();
  }
  fs::remove(staging / "lock.mdb", ec);
  // The folder's entries (data.mdb) must be on disk before the rename makes them visible.
  if (const int dir = ::open(staging.c_str(), O_RDONLY | O_DIRECTORY); dir >= 0) {
    ::fsync(dir);
    ::close(dir);
  }
  fs::rename(staging, absolute, ec);  // replaces an empty folder
  if (ec) {
    fs::remove_all(staging);
    throw StoreError(
        fmt::format("cannot move the new database into '{}': {}", folder.string(), ec.message()));
  }
  // The rename itself is durable once the parent folder is synced.
  if (const int dir = ::open(absolute.parent_path().c_str(), O_RDONLY | O_DIRECTORY); dir >= 0) {
    ::fsync(dir);
    ::close(dir);
  }
  spdlog::info("created place database '{}' for model {}", folder.string(), formatModelId(id));
  return open(folder, options, id);
}

std::unique_ptr<PlaceStore> PlaceStore::open(const fs::path& folder, const StoreOptions& options,
                                             std::optional<std::uint64_t> expectedModelId) {
  if (!exists(folder))
    throw StoreError(fmt::format("no place database in '{}' (no data.mdb)", folder.string()));
  std::unique_ptr<PlaceStore> store(new PlaceStore(folder, options));
  store->openTables(false);
  lmdb::Txn txn(*store->env_, true);
  const auto infoBytes = txn.get(store->meta_, kInfoKey);
  if (!infoBytes)
    throw StoreError(fmt::format("place database '{}' has no info record", folder.string()));
  proto::StoreInfo info;
  records::unseal("meta", kInfoKey, *infoBytes, info);
  if (info.schema_version() > kStoreSchemaVersion) {
    throw StoreError(fmt::format(
        "place database '{}' has schema version {}, newer than this build's {}: use the "
        "fabmap that wrote it, or export with it and import here",
        folder.string(), info.schema_version(), kStoreSchemaVersion));
  }
  if (info.schema_version() < 1)
    throw StoreError(fmt::format("place database '{}' has no schema version", folder.string()));
  if (info.schema_version() < kStoreSchemaVersion) {
    throw StoreError(fmt::format(
        "place database '{}' has schema version {}, older than this build's {}: upgrade it with "
        "'fabmap db upgrade {}' (its observations carry no features, so loop closures onto its "
        "places need verification off)",
        folder.string(), info.schema_version(), kStoreSchemaVersion, folder.string()));
  }
  const auto payload = txn.get(store->meta_, kModelKey);
  if (!payload)
    throw StoreError(fmt::format("place database '{}' has no model record", folder.string()));
  const std::uint64_t id = fnv1a64(payload->data(), payload->size());
  if (id != info.model_id()) {
    throw StoreError(fmt::format(
        "place database '{}': the model record is damaged (hash {} but the info says {})",
        folder.string(), formatModelId(id), formatModelId(info.model_id())));
  }
  if (expectedModelId && *expectedModelId != id) {
    throw StoreError(fmt::format(
        "place database '{}' was built with model {}, not the given model {}: word ids would "
        "mean different things; use that model or another database",
        folder.string(), formatModelId(id), formatModelId(*expectedModelId)));
  }
  store->model_ = parseModel(*payload, fmt::format("model in database '{}'", folder.string()));
  store->modelId_ = id;
  txn.abort();
  store->startFlusher();
  return store;
}

std::string PlaceStore::upgrade(const fs::path& folder, std::uint32_t maxFeatures) {
  if (!exists(folder))
    throw StoreError(fmt::format("no place database in '{}' (no data.mdb)", folder.string()));
  std::unique_ptr<PlaceStore> store(new PlaceStore(folder, StoreOptions{}));
  store->openTables(false);
  lmdb::Txn txn(*store->env_, false);
  const auto infoBytes = txn.get(store->meta_, kInfoKey);
  if (!infoBytes)
    throw StoreError(fmt::format("place database '{}' has no info record", folder.string()));
  proto::StoreInfo info;
  records::unseal("meta", kInfoKey, *infoBytes, info);
  const std::uint32_t from = info.schema_version();
  if (from == kStoreSchemaVersion)
    return fmt::format("place database '{}' already has schema version {}", folder.string(), from);
  if (from > kStoreSchemaVersion || from < 1)
    throw StoreError(
        fmt::format("place database '{}' has schema version {}: this build upgrades "
                    "1 to {} only",
                    folder.string(), from, kStoreSchemaVersion));
  const auto payload = txn.get(store->meta_, kModelKey);
  if (!payload)
    throw StoreError(fmt::format("place database '{}' has no model record", folder.string()));
  if (fnv1a64(payload->data(), payload->size()) != info.model_id())
    throw StoreError(
        fmt::format("place database '{}': the model record is damaged", folder.string()));
  proto::Model model;
  if (!model.ParseFromArray(payload->data(), static_cast<int>(payload->size())))
    throw StoreError(
        fmt::format("place database '{}': the model record does not parse", folder.string()));
  std::string what = fmt::format("place database '{}': schema {} -> {}", folder.string(), from,
                                 kStoreSchemaVersion);
  if (model.has_vocabulary() && !model.vocabulary().has_max_features()) {
    model.mutable_vocabulary()->set_max_features(maxFeatures);
    what += fmt::format(", the model's vocabulary records {} features per image", maxFeatures);
  }
  const std::string upgraded = model.SerializeAsString();
  parseModel(upgraded, fmt::format("upgraded model of '{}'", folder.string()));  // must load
  const std::uint64_t id = fnv1a64(upgraded.data(), upgraded.size());
  what += fmt::format(", model id {} -> {} (clients fetch the new vocabulary id from the server)",
                      formatModelId(info.model_id()), formatModelId(id));
  info.set_schema_version(kStoreSchemaVersion);
  info.set_model_id(id);
  txn.put(store->meta_, kModelKey, upgraded);
  txn.put(store->meta_, kInfoKey, records::seal(info));
  txn.commit();
  return what +
         "; observations stored before carry no features: their places cannot be "
         "verified (open with verification off to close loops onto them)";
}

void PlaceStore::startFlusher() {
  if (options_.readOnly || options_.durability != Durability::Batched) return;
  flusher_ = std::thread([this] {
    std::unique_lock lock(flushMutex_);
    while (!stopping_) {
      flushWake_.wait_for(lock, options_.batchInterval, [this] { return stopping_; });
      if (dirty_.exchange(false)) {
        try {
          env_->sync();
        } catch (const Error& e) {
          spdlog::error("place database '{}': background sync failed: {}", path_.string(),
                        e.what());
        }
      }
    }
  });
}

void PlaceStore::commit(std::span<const MapChange> changes) {
  if (options_.readOnly) throw Error("the place database is open read-only");
  std::lock_guard lock(writeMutex_);
  lmdb::Txn txn(*env_, false);
  for (const MapChange& c : changes) {
    txn.put(places_, records::placeKey(c.place.id), records::seal(records::toProto(c.place)));
    txn.put(observations_, records::observationKey(c.observation.robot, c.observation.sequence),
            records::seal(records::toProto(c.observation)));
    txn.put(robots_, c.robot.name, records::seal(records::toProto(c.robot)));
  }
  txn.commit();  // with MDB_NOSYNC off, this fsyncs before returning
  if (options_.durability == Durability::Batched) dirty_ = true;
}

void PlaceStore::importRecords(const std::vector<StoredPlace>& places,
                               const std::vector<StoredObservation>& observations,
                               const std::vector<StoredRobot>& robots) {
  std::lock_guard lock(writeMutex_);
  lmdb::Txn txn(*env_, false);
  for (const auto& p : places)
    txn.put(places_, records::placeKey(p.id), records::seal(records::toProto(p)));
  for (const auto& o : observations)
    txn.put(observations_, records::observationKey(o.robot, o.sequence),
            records::seal(records::toProto(o)));
  for (const auto& r : robots) txn.put(robots_, r.name, records::seal(records::toProto(r)));
  txn.commit();
  env_->sync();
}

void PlaceStore::sync() {
  if (!options_.readOnly) env_->sync();
}

std::uint64_t PlaceStore::term() const {
  const lmdb::Txn txn(*env_, true);
  return readTerm(txn);
}

std::uint64_t PlaceStore::readTerm(const lmdb::Txn& txn) const {
  const auto value = txn.get(meta_, kTermKey);
  if (!value) return 0;
  if (value->size() != 8)
    throw StoreError(fmt::format("place database '{}': meta record '{}' has {} bytes, not 8",
                                 path_.string(), kTermKey, value->size()));
  std::uint64_t term = 0;
  for (int i = 7; i >= 0; --i) term = (term << 8) | static_cast<unsigned char>((*value)[i]);
  return term;
}

void PlaceStore::setTerm(std::uint64_t term) {
  const std::uint64_t current = this->term();
  if (term < current)
    throw StoreError(fmt::format("place database '{}': term {} is older than its term {}",
                                 path_.string(), term, current));
  if (term == current) return;
  std::string bytes(8, '\0');
  for (int i = 0; i < 8; ++i) bytes[i] = static_cast<char>((term >> (8 * i)) & 0xff);
  std::lock_guard lock(writeMutex_);
  lmdb::Txn txn(*env_, false);
  txn.put(meta_, kTermKey, bytes);
  txn.commit();
  env_->sync();
}

std::optional<StoredObservation> PlaceStore::findObservation(const std::string& robot,
                                                             std::uint64_t sequence) const {
  lmdb::Txn txn(*env_, true);
  const std::string key = records::observationKey(robot, sequence);
  const auto value = txn.get(observations_, key);
  if (!value) return std::nullopt;
  proto::ObservationRecord r;
  records::unseal("observations", key, *value, r);
  return records::fromProto(r, model_.vocabularySize(), records::describeKey("observations", key));
}

std::optional<StoredRobot> PlaceStore::findRobot(const std::string& robot) const {
  lmdb::Txn txn(*env_, true);
  const auto value = txn.get(robots_, robot);
  if (!value) return std::nullopt;
  proto::RobotRecord r;
  records::unseal("robots", robot, *value, r);
  return records::fromProto(r, records::describeKey("robots", robot));
}

void PlaceStore::visitPlaces(const lmdb::Txn& txn,
                             const std::function<void(StoredPlace&)>& visit) const {
  proto::PlaceRecord r;
  for (lmdb::Cursor c(txn, places_); c.valid(); c.next()) {
    records::unseal("places", c.key(), c.value(), r);
    const std::string where = records::describeKey("places", c.key());
    if (c.key() != records::placeKey(r.id()))
      throw StoreError(fmt::format("{}: the record says it is place {}", where, r.id()));
    StoredPlace place = records::fromProto(r, model_.vocabularySize(), where);
    visit(place);
  }
}

void PlaceStore::visitObservations(
    const lmdb::Txn& txn, const std::function<void(const StoredObservation&)>& visit) const {
  proto::ObservationRecord r;
  for (lmdb::Cursor c(txn, observations_); c.valid(); c.next()) {
    records::unseal("observations", c.key(), c.value(), r);
    const std::string where = records::describeKey("observations", c.key());
    if (c.key() != records::observationKey(r.robot(), r.sequence()))
      throw StoreError(fmt::format("{}: the record says robot '{}', sequence {}", where, r.robot(),
                                   r.sequence()));
    visit(records::fromProto(r, model_.vocabularySize(), where));
  }
}

void PlaceStore::visitRobots(const lmdb::Txn& txn,
                             const std::function<void(const StoredRobot&)>& visit) const {
  proto::RobotRecord r;
  for (lmdb::Cursor c(txn, robots_); c.valid(); c.next()) {
    records::unseal("robots", c.key(), c.value(), r);
    const std::string where = records::describeKey("robots", c.key());
    if (c.key() != r.name())
      throw StoreError(fmt::format("{}: the record says robot '{}'", where, r.name()));
    visit(records::fromProto(r, where));
  }
}

void PlaceStore::forEachPlace(const std::function<void(StoredPlace&)>& visit) const {
  const lmdb::Txn txn(*env_, true);
  visitPlaces(txn, visit);
}

void PlaceStore::forEachObservation(
    const std::function<void(const StoredObservation&)>& visit) const {
  const lmdb::Txn txn(*env_, true);
  visitObservations(txn, visit);
}

void PlaceStore::forEachRobot(const std::function<void(const StoredRobot&)>& visit) const {
  const lmdb::Txn txn(*env_, true);
  visitRobots(txn, visit);
}

void PlaceStore::forEachRecord(const std::function<void(StoredPlace&)>& places,
                               const std::function<void(const StoredObservation&)>& observations,
                               const std::function<void(const StoredRobot&)>& robots) const {
  const lmdb::Txn txn(*env_, true);
  visitPlaces(txn, places);
  visitObservations(txn, observations);
  visitRobots(txn, robots);
}

StoreStats PlaceStore::stats() const {
  StoreStats s;
  s.path = path_;
  s.modelId = modelId_;
  s.vocabularySize = model_.vocabularySize();
  const lmdb::Txn txn(*env_, true);
  proto::StoreInfo info;
  const auto infoBytes = txn.get(meta_, kInfoKey);
  if (!infoBytes)
    throw StoreError(fmt::format("place database '{}' has no info record", path_.string()));
  records::unseal("meta", kInfoKey, *infoBytes, info);
  s.schemaVersion = info.schema_version();
  s.createdNs = info.created_unix_ns();
  s.createdBy = info.created_by();
  s.places = txn.entries(places_);
  s.observations = txn.entries(observations_);
  s.robots = txn.entries(robots_);
  visitPlaces(txn, [&](const StoredPlace& p) { s.placeObservations += p.model.observations; });
  const MDB_envinfo info2 = env_->info();
  const MDB_stat stat = env_->stat();
  s.fileBytes = fileSize(path_ / "data.mdb");
  s.usedBytes = (info2.me_last_pgno + 1) * static_cast<std::size_t>(stat.ms_psize);
  s.transactionId = info2.me_last_txnid;
  s.term = readTerm(txn);
  return s;
}

CheckReport PlaceStore::check() const {
  CheckReport report;
  auto problem = [&](std::string text) {
    if (report.problems.size() < 100) report.problems.push_back(std::move(text));
  };
  // Each place as stored, and as rebuilt from the observations that made and updated it.
  std::vector<StoredPlace> places;
  std::vector<PlaceModel> rebuilt;
  std::vector<std::uint32_t> made;
  std::map<std::string, std::pair<std::uint64_t, std::uint64_t>> robotSeen;  // count, last seq
  std::vector<std::uint64_t> indexes;
  std::vector<StoredRobot> robots;
  try {
    // One snapshot; the cross-checks run once everything is read.
    forEachRecord(
        [&](StoredPlace& p) {
          if (p.id != places.size()) {
            problem(fmt::format("place {} follows place {}: ids must be contiguous from 0", p.id,
                                places.empty() ? -1 : static_cast<long>(places.back().id)));
          }
          places.push_back(std::move(p));
        },
        [&](const StoredObservation& o) {
          if (rebuilt.size() != places.size()) {
            rebuilt.resize(places.size());
            made.resize(places.size(), 0);
          }
          ++report.counts.observations;
          auto& [count, last] = robotSeen[o.robot];
          ++count;
          last = std::max(last, o.sequence);
          const std::string where =
              fmt::format("observation (robot '{}', sequence {})", o.robot, o.sequence);
          indexes.push_back(o.index);
          const PlaceId id = o.result.place;
          if (id >= places.size()) {
            problem(fmt::format("{}: names place {}, which does not exist", where, id));
            return;
          }
          if (o.result.decision == Decision::NewPlace) {
            ++made[id];
            if (places[id].creator != o.robot)
              problem(fmt::format("{}: made place {}, whose record says robot '{}' made it", where,
                                  id, places[id].creator));
          }
          rebuilt[id].add(o.words);
        },
        [&](const StoredRobot& r) { robots.push_back(r); });
    report.counts.places = places.size();
    rebuilt.resize(places.size());
    made.resize(places.size(), 0);
    std::sort(indexes.begin(), indexes.end());
    for (std::size_t i = 0; i < indexes.size(); ++i) {
      if (indexes[i] != i) {
        problem(fmt::format("history indexes of the observations are not 0..{} (found {} at {})",
                            indexes.size() - 1, indexes[i], i));
        break;
      }
    }
    for (std::size_t i = 0; i < places.size(); ++i) {
      if (made[i] != 1)
        problem(fmt::format("place {} was made by {} observations (expected 1)", i, made[i]));
      else if (!(rebuilt[i] == places[i].model))
        problem(fmt::format("place {} (m = {}) differs from the fold of its {} stored observations",
                            i, places[i].model.observations, rebuilt[i].observations));
    }
    for (const StoredRobot& r : robots) {
      ++report.counts.robots;
      const auto it = robotSeen.find(r.name);
      const std::uint64_t count = it == robotSeen.end() ? 0 : it->second.first;
      const std::uint64_t last = it == robotSeen.end() ? 0 : it->second.second;
      if (count != r.observations || (count > 0 && last != r.lastSequence)) {
        problem(fmt::format(
            "robot '{}': its record says {} observations up to sequence {}, the table has {} "
            "up to {}",
            r.name, r.observations, r.lastSequence, count, last));
      }
      const std::size_t k = places.size();
      for (const auto& [place, mass] : r.state.belief)
        if (place >= k)
          problem(fmt::format("robot '{}': belief on missing place {}", r.name, place));
      for (PlaceId place : r.state.recent)
        if (place >= k)
          problem(fmt::format("robot '{}': recent place {} is missing", r.name, place));
      for (PlaceId place : r.state.nearPast)
        if (place >= k)
          problem(fmt::format("robot '{}': place {} of its near past is missing", r.name, place));
      if (r.state.hasCreated &&
          (r.state.lastCreated >= k || places[r.state.lastCreated].creator != r.name))
        problem(fmt::format("robot '{}': last created place {} is missing or not its own", r.name,
                            r.state.lastCreated));
      if (it != robotSeen.end()) robotSeen.erase(it);
    }
    for (const auto& [name, seen] : robotSeen)
      problem(fmt::format("robot '{}' has {} observations but no robot record", name, seen.first));
  } catch (const Error& e) {
    problem(e.what());
  }
  return report;
}

void PlaceStore::backup(const fs::path& folder) const {
  std::error_code ec;
  fs::create_directories(folder, ec);
  if (ec)
    throw StoreError(fmt::format("cannot create folder '{}': {}", folder.string(), ec.message()));
  if (!fs::is_empty(folder))
    throw StoreError(fmt::format("backup folder '{}' is not empty", folder.string()));
  env_->copyTo(folder);
}

}  // namespace fabmap
