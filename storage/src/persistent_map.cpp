#include "fabmap/persistent_map.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <algorithm>
#include <chrono>
#include <tuple>

#include "records.hpp"

namespace fabmap {

std::unique_ptr<PlaceStore> openOrCreateStore(const std::filesystem::path& folder,
                                              const std::optional<Model>& model,
                                              const StoreOptions& options) {
  if (PlaceStore::exists(folder)) {
    if (options.verifyInChild) verifyReadable(folder);
    std::optional<std::uint64_t> expected;
    if (model) expected = modelId(*model);
    return PlaceStore::open(folder, options, expected);
  }
  if (!model)
    throw StoreError(
        fmt::format("no place database in '{}', and no model to create one with (give --model)",
                    folder.string()));
  return PlaceStore::create(folder, *model, options);
}

CheckReport replayStore(const PlaceStore& store, const ModelParameters& parameters) {
  std::vector<StoredObservation> history;
  store.forEachObservation([&](const StoredObservation& o) { history.push_back(o); });
  std::sort(history.begin(), history.end(),
            [](const auto& a, const auto& b) { return a.index < b.index; });
  const ObservationModel model(store.model().tree, parameters.detector, parameters.placePrior);
  LocationFilter filter(model, store.model().samplingSet, parameters.filter);
  PlaceFeatures features;
  CheckReport report;
  for (std::size_t i = 0; i < history.size(); ++i) {
    const StoredObservation& o = history[i];
    const std::string where =
        fmt::format("observation (robot '{}', sequence {})", o.robot, o.sequence);
    if (o.index != i) {
      report.problems.push_back(
          fmt::format("{} has history index {}, expected {}", where, o.index, i));
      break;
    }
    const CandidateVerifier verifier =
        candidateVerifier(features, o.features, parameters.verification);
    const bool verifiable = parameters.verification.enabled() && !o.features.empty();
    // The bail-out decides whether to race as the stored query did: with the cost model when
    // its record says so, else (records from before the model) by the postings volume alone.
    filter.useRaceCost(o.result.race.asked);
    const FilterResult r =
        filter.process(o.robot, o.words, o.mode, verifiable ? &verifier : nullptr);
    features.add(r.place, o.features);
    if (r.decision != o.result.decision || r.place != o.result.place) {
      report.problems.push_back(fmt::format("{}: replay gives {} {}, the stored answer is {} {}",
                                            where, toString(r.decision), r.place,
                                            toString(o.result.decision), o.result.place));
      if (report.problems.size() >= 100) break;
    }
  }
  report.counts = {filter.places().size(), history.size(), filter.robotNames().size()};
  return report;
}

PersistentMap::PersistentMap(std::unique_ptr<PlaceStore> store, const ModelParameters& parameters,
                             std::size_t topPlaces)
    : store_(std::move(store)), parameters_(parameters), topPlaces_(topPlaces) {
  model_ = std::make_unique<ObservationModel>(store_->model().tree, parameters_.detector,
                                              parameters_.placePrior);
  load();
}

void PersistentMap::load() {
  const auto start = std::chrono::steady_clock::now();
  auto filter =
      std::make_unique<LocationFilter>(*model_, store_->model().samplingSet, parameters_.filter);
  filter->setWorkerPool(pool_);
  const double filterMs =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  std::vector<std::uint64_t> created;
  // Places go into the index in batches (PlaceIndex::add of a span builds it a word at a
  // time, several times faster than place by place); a batch bounds the memory it takes.
  constexpr std::size_t kBatch = 8192;
  std::vector<std::string> creators;
  std::vector<PlaceModel> models;
  double indexMs = 0;
  auto flush = [&] {
    const auto t0 = std::chrono::steady_clock::now();
    try {
      filter->restorePlaces(creators, models);
    } catch (const Error& e) {
      throw StoreError(fmt::format("place database '{}', {}", store_->path().string(), e.what()));
    }
    creators.clear();
    models.clear();
    indexMs +=
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  };
  store_->forEachPlace([&](StoredPlace& p) {
    if (p.id != created.size())
      throw StoreError(fmt::format("place database '{}': place {} is missing (next is {})",
                                   store_->path().string(), created.size(), p.id));
    creators.push_back(std::move(p.creator));
    models.push_back(std::move(p.model));
    created.push_back(p.createdNs);
    if (models.size() == kBatch) flush();
  });
  if (!models.empty()) flush();
  const auto placesDone = std::chrono::steady_clock::now();
  std::unordered_map<std::string, RobotProgress> robots;
  std::uint64_t total = 0;
  store_->forEachRobot([&](const StoredRobot& r) {
    try {
      filter->restoreRobot(r.name, r.state);
    } catch (const Error& e) {
      throw StoreError(fmt::format("place database '{}': {}", store_->path().string(), e.what()));
    }
    robots[r.name] = {r.lastSequence, r.observations};
    total += r.observations;
  });
  // The features of every stored observation, per place, in history order (newest last), and
  // the replication log.
  PlaceFeatures placeFeatures;
  std::size_t withFeatures = 0, stored = 0;
  const bool verifying = parameters_.verification.enabled();
  std::vector<LogPosition> log;
  std::vector<std::string> names;
  std::unordered_map<std::string, std::uint32_t> ids;
  {
    struct Entry {
      std::uint64_t index;
      PlaceId place;
      ObservationFeatures features;
      std::uint32_t robot;
      std::uint64_t sequence, hash;
      RaceCostEntry race;
    };
    std::vector<Entry> history;
    store_->forEachObservation([&](const StoredObservation& o) {
      if (o.result.place >= created.size())
        throw StoreError(fmt::format(
            "place database '{}': observation (robot '{}', sequence {}) "
            "names place {}, but the map has {}",
            store_->path().string(), o.robot, o.sequence, o.result.place, created.size()));
      auto [it, added] = ids.try_emplace(o.robot, static_cast<std::uint32_t>(names.size()));
      if (added) names.push_back(o.robot);
      history.push_back({o.index, o.result.place, verifying ? o.features : ObservationFeatures{},
                         it->second, o.sequence, entryHash(o), o.result.race});
    });
    std::sort(history.begin(), history.end(),
              [](const auto& a, const auto& b) { return a.index < b.index; });
    log.reserve(history.size());
    bool replaying = true;  // the bail-out's RaceCostModel, rebuilt in the queries' order
    filter->setRaceCostQuiet(true);
    for (auto& e : history) {
      if (replaying && !filter->replayRaceCost(e.race)) {
        replaying = false;
        spdlog::warn(
            "place database '{}': observation {} records a bail-out decision (race or exact "
            "pass) this engine would not have made (stored by another version?); whether "
            "racing pays is learned from there on without the rest of the history",
            store_->path().string(), e.index);
      }
      if (e.index != log.size())
        throw StoreError(
            fmt::format("place database '{}': observation index {} is missing (next "
                        "is {}): run fabmap db check",
                        store_->path().string(), log.size(), e.index));
      log.push_back(
          {e.robot, e.sequence, chainDigest(log.empty() ? 0 : log.back().digest, e.hash)});
      if (!verifying) continue;
      withFeatures += !e.features.empty();
      placeFeatures.add(e.place, std::move(e.features));
    }
    stored = verifying ? history.size() : 0;
    filter->setRaceCostQuiet(false);
  }
  if (stored > withFeatures) {
    spdlog::warn(
        "{} of {} stored observations have no features (sent without, or stored before "
        "schema 2): their places cannot be verified, so loop closures onto them need "
        "verification off (--verify off, or verification: {{model: off}} in the server's "
        "configuration)",
        stored - withFeatures, stored);
  }
  filter_ = std::move(filter);
  log_ = std::move(log);
  logRobots_ = std::move(names);
  logRobotIds_ = std::move(ids);
  placeFeatures_ = std::move(placeFeatures);
  placeCreatedNs_ = std::move(created);
  robots_ = std::move(robots);
  observations_ = total;
  load_.places = placeCreatedNs_.size();
  load_.robots = robots_.size();
  load_.milliseconds =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  const double placesMs =
      std::chrono::duration<double, std::milli>(placesDone - start).count() - filterMs;
  spdlog::info(
      "loaded {} places and {} robots from '{}' in {:.0f} ms ({:.0f} ms making the filter and "
      "its new-place models, {:.0f} ms reading the places and {:.0f} ms indexing them, {:.0f} "
      "ms the robots and the observations' features)",
      load_.places, load_.robots, store_->path().string(), load_.milliseconds, filterMs,
      placesMs - indexMs, indexMs, load_.milliseconds - placesMs - filterMs);
}

std::uint64_t entryHash(const StoredObservation& o) {
  // A value at a time (a reload hashes every stored observation: ~300 words each), with the
  // lengths so that no two different entries run together alike.
  std::uint64_t h = 0xcbf29ce484222325ull;
  auto add = [&](std::uint64_t v) {
    h = (h ^ v) * 0x9E3779B97F4A7C15ull;
    h ^= h >> 32;
  };
  add(o.robot.size());
  add(fnv1a64(o.robot.data(), o.robot.size()));
  add(o.sequence);
  add(o.words.size());
  for (const WordId w : o.words) add(w);
  add(static_cast<std::uint64_t>(o.result.decision));
  add(o.result.place);
  return h;
}

std::uint64_t chainDigest(std::uint64_t previous, std::uint64_t entryHash) {
  // splitmix64 of the pair: order matters, and a zero digest means an empty log in practice.
  std::uint64_t x = previous * 0x9E3779B97F4A7C15ull ^ entryHash;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

void PersistentMap::appendLog(const StoredObservation& o) {
  auto [it, added] =
      logRobotIds_.try_emplace(o.robot, static_cast<std::uint32_t>(logRobots_.size()));
  if (added) logRobots_.push_back(o.robot);
  log_.push_back({it->second, o.sequence, chainDigest(lastDigest(), entryHash(o))});
}

StoredObservation PersistentMap::logEntry(std::uint64_t index) const {
  const LogPosition& p = log_.at(index);
  auto o = store_->findObservation(logRobots_[p.robot], p.sequence);
  if (!o)
    throw StoreError(
        fmt::format("place database '{}': log entry {} (robot '{}', sequence {}) "
                    "is not stored",
                    store_->path().string(), index, logRobots_[p.robot], p.sequence));
  return std::move(*o);
}

std::optional<std::uint64_t> PersistentMap::lastSequence(const std::string& robot) const {
  const auto it = robots_.find(robot);
  if (it == robots_.end()) return std::nullopt;
  return it->second.lastSequence;
}

MapAnswer PersistentMap::process(const std::string& robot, std::uint64_t sequence,
                                 const Observation& z, Association mode,
                                 const ObservationFeatures& features, std::uint64_t stampNs,
                                 LocalizationTrack* track) {
  if (!failed_.empty()) throw StoreError(failed_);
  validateRobotName(robot);
  validateObservation(z, store_->model().vocabularySize(), "observation");
  validateFeatures(features, store_->model().vocabularySize(), 0, "observation features");
  MapAnswer answer;
  const bool changesMap = mode != Association::LocalizeOnly;
  const auto known = robots_.find(robot);
  if (changesMap && known != robots_.end() && sequence <= known->second.lastSequence) {
    if (auto stored = store_->findObservation(robot, sequence)) {
      if (stored->words != z)
        spdlog::warn(
            "robot '{}' repeated sequence {} with different words: the stored answer "
            "stands",
            robot, sequence);
      answer.observation = std::move(*stored);
      answer.repeated = true;
      return answer;
    }
    throw SequenceError(fmt::format(
        "robot '{}': sequence number {} is not after its last ({}) and was never stored", robot,
        sequence, known->second.lastSequence));
  }

  const VerificationOptions& verification = parameters_.verification;
  const CandidateVerifier verifier = candidateVerifier(placeFeatures_, features, verification);
  const bool verifiable = verification.enabled() && !features.empty();
  FilterResult r = filter_->process(robot, z, mode, verifiable ? &verifier : nullptr, track);
  StoredObservation& o = answer.observation;
  o.features = features;
  o.robot = robot;
  o.sequence = sequence;
  o.mode = mode;
  o.words = z;
  o.stampNs = stampNs;
  o.receivedNs = unixNowNs();
  o.index = observations_;
  StoredResult& s = o.result;
  s.decision = r.decision;
  s.place = r.place;
  s.hasBest = r.hasBest;
  s.best = r.best;
  s.bestPosterior = r.bestPosterior;
  s.bestLogOdds = r.bestLogOdds;
  s.newPlacePosterior = r.newPlacePosterior;
  s.hypotheses = r.statistics.hypotheses;
  s.survivors = r.statistics.survivors;
  s.meanFeatures = r.statistics.meanFeatures;
  s.milliseconds = r.statistics.milliseconds;
  s.raced = r.statistics.raced;
  s.race = r.statistics.costModel;
  s.verification = r.verification;
  s.verified = r.verified;
  s.verifiable = verifiable;
  {
    // The topPlaces_ most likely places, kept sorted while scanning (no copy of the map).
    auto before = [](const std::pair<PlaceId, double>& a, const std::pair<PlaceId, double>& b) {
      return a.second != b.second ? a.second > b.second : a.first < b.first;
    };
    for (PlaceId j = 0; j < r.posterior.size() && topPlaces_ > 0; ++j) {
      const std::pair<PlaceId, double> entry{j, r.posterior[j]};
      if (entry.second <= 0.0) continue;
      if (s.top.size() == topPlaces_ && !before(entry, s.top.back())) continue;
      s.top.insert(std::upper_bound(s.top.begin(), s.top.end(), entry, before), entry);
      if (s.top.size() > topPlaces_) s.top.pop_back();
    }
  }
  if (r.decision != Decision::None) s.placeCreator = filter_->creatorOf(r.place);

  if (changesMap) {
    MapChange change;
    change.observation = o;
    change.place.id = r.place;
    change.place.creator = s.placeCreator;
    change.place.model = filter_->places().place(r.place);
    change.place.updatedNs = o.receivedNs;
    change.place.createdNs =
        r.place < placeCreatedNs_.size() ? placeCreatedNs_[r.place] : o.receivedNs;
    RobotProgress progress = known != robots_.end() ? known->second : RobotProgress{};
    progress.lastSequence = sequence;
    ++progress.observations;
    change.robot.name = robot;
    change.robot.lastSequence = progress.lastSequence;
    change.robot.observations = progress.observations;
    change.robot.state = filter_->robot(robot).value();
    change.robot.updatedNs = o.receivedNs;
    try {
      store_->commit(change);
    } catch (const Error& e) {
      spdlog::error("commit of robot '{}' sequence {} failed ({}); reloading the map from '{}'",
                    robot, sequence, e.what(), store_->path().string());
      try {
        load();  // the filter already holds the change: take it back
      } catch (const std::exception& reload) {
        failed_ = fmt::format(
            "the map is out of step with database '{}' (a commit failed: {}; reloading failed: "
            "{}): restart the server",
            store_->path().string(), e.what(), reload.what());
        spdlog::critical("{}", failed_);
      }
      throw;
    }
    if (r.place >= placeCreatedNs_.size()) placeCreatedNs_.push_back(o.receivedNs);
    if (verification.enabled()) placeFeatures_.add(r.place, features);
    robots_[robot] = progress;
    ++observations_;
    appendLog(o);
  }
  answer.result = std::move(r);
  return answer;
}

}  // namespace fabmap
