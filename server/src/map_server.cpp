#include "fabmap/map_server.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <filesystem>

namespace fabmap {

namespace {

using Clock = std::chrono::steady_clock;

std::unique_ptr<PersistentMap> openMap(const ServerConfig& config) {
  std::optional<Model> model;
  if (!config.model.empty()) model = loadModel(config.model);
  auto store = openOrCreateStore(config.database, model, config.store);
  const ModelParameters parameters = config.parameters.applyTo(store->model().parameters);
  return std::make_unique<PersistentMap>(std::move(store), parameters, config.topPlaces);
}

wire::VocabularyMsg vocabularyMessage(const Model& model, std::uint64_t id) {
  wire::VocabularyMsg m;
  m.vocabularyId = id;
  m.size = model.vocabularySize();
  if (model.vocabulary) {
    const Vocabulary& v = *model.vocabulary;
    m.dimension = static_cast<std::uint32_t>(v.dimension());
    m.detector = toString(v.features().type);
    m.quantizer = toString(v.quantizer());
    m.maxImageSize = static_cast<std::uint32_t>(v.features().maxImageSize);
    m.maxFeatures = static_cast<std::uint32_t>(v.features().maxFeatures);
    m.verificationContrast = v.features().verificationContrast;
    m.verificationBelow = static_cast<std::uint32_t>(v.features().verificationBelow);
    const cv::Mat centers = v.centers().isContinuous() ? v.centers() : v.centers().clone();
    const auto* data = centers.ptr<float>(0);
    m.centers.assign(data, data + centers.total());
  }
  return m;
}

wire::ReplyMsg errorReply(const wire::ObservationMsg& request, std::int32_t status,
                          std::string message) {
  wire::ReplyMsg r;
  r.robot = request.robot.substr(0, wire::kMaxName);
  r.sequence = request.sequence;
  r.status = status;
  r.message = std::move(message);
  if (r.message.size() > wire::kMaxMessage) r.message.resize(wire::kMaxMessage);
  return r;
}

wire::ReplyMsg okReply(const MapAnswer& a, std::size_t mapPlaces) {
  const StoredObservation& o = a.observation;
  const StoredResult& s = o.result;
  wire::ReplyMsg r;
  r.robot = o.robot;
  r.sequence = o.sequence;
  r.status = wire::kOk;
  r.repeated = a.repeated;
  r.decision = s.decision == Decision::NewPlace      ? wire::kNewPlace
               : s.decision == Decision::LoopClosure ? wire::kLoopClosure
                                                     : wire::kNone;
  r.place = s.place;
  r.placeCreator = s.placeCreator;
  r.newPlaceProbability = s.newPlacePosterior;
  r.hasBest = s.hasBest;
  r.bestPlace = s.best;
  r.bestPosterior = s.bestPosterior;
  for (const auto& [place, p] : s.top) r.top.push_back({place, p});
  r.hypotheses = static_cast<std::uint32_t>(s.hypotheses);
  r.survivors = static_cast<std::uint32_t>(s.survivors);
  r.meanFeatures = s.meanFeatures;
  r.computeMs = s.milliseconds;
  r.raced = s.raced;
  r.mapPlaces = static_cast<std::uint32_t>(mapPlaces);
  r.verifiable = s.verifiable;
  r.verified = s.verified;
  for (const auto& v : s.verification)
    r.verification.push_back({v.place, v.check.correspondences, v.check.inliers, v.check.passed});
  return r;
}

}  // namespace

MapServer::MapServer(const ServerConfig& config)
    : config_(config),
      map_(openMap(config)),
      vocabularyId_(map_->store().modelId()),
      endpoints_(config.domain, config.partition) {
  pool_ = std::make_unique<WorkerPool>(config.threads);
  map_->setWorkerPool(pool_.get());
  spdlog::info("likelihood pass and checks on {} thread{}", pool_->threads(),
               pool_->threads() == 1 ? "" : "s");
  requestReader_ = endpoints_.makeReader(dds::TopicKind::Observation);
  try {
    localizeReader_ = endpoints_.makeReader(dds::TopicKind::Localize);
  } catch (const dds::DdsError& e) {
    // A secured server whose permissions predate fabmap_localize still serves the rest.
    spdlog::warn("{}: localize-only clients on it will not be served", e.what());
  }
  vocabularyWriter_ = endpoints_.makeWriter(dds::TopicKind::Vocabulary);
  if (!replicating()) {
    makeReplyWriter(0);
    statusWriter_ = endpoints_.makeWriter(dds::TopicKind::Status);
  }
  waitset_ = dds::Entity(dds::check(dds_create_waitset(endpoints_.participant()), "waitset"));
  requestsReady_ = dds::Entity(
      dds::check(dds_create_readcondition(requestReader_.get(), DDS_ANY_STATE), "read condition"));
  dds::check(dds_waitset_attach(waitset_.get(), requestsReady_.get(), 0), "waitset attach");
  if (localizeReader_.get() > 0) {
    localizeReady_ = dds::Entity(dds::check(
        dds_create_readcondition(localizeReader_.get(), DDS_ANY_STATE), "read condition"));
    dds::check(dds_waitset_attach(waitset_.get(), localizeReady_.get(), 1), "waitset attach");
  }
  wire::write(vocabularyWriter_.get(), vocabularyMessage(map_->store().model(), vocabularyId_));
  started_ = Clock::now();
  if (replicating()) startReplication();
  if (config_.http.enabled) {
    view_ = std::make_unique<MapView>(
        config_.name, config_.database.string(), formatModelId(vocabularyId_),
        map_->store().model().vocabularySize(), pool_->threads(),
        toString(map_->parameters().filter.method), config_.http.recent);
    view_->load(*map_);
    publishView();
    http_ = std::make_unique<HttpView>(config_.http, snapshots_);
  }
  publishStatus();
  spdlog::info("serving map '{}' ({} places, model {}, V = {}) on DDS domain {}, partition '{}'",
               config_.database.string(), map_->filter().places().size(),
               formatModelId(vocabularyId_), map_->store().model().vocabularySize(), config_.domain,
               config_.partition);
}

std::pair<std::int32_t, std::string> MapServer::validate(const wire::ObservationMsg& m,
                                                         dds::TopicKind topic) const {
  try {
    validateRobotName(m.robot);
  } catch (const Error& e) {
    return {wire::kBadRobot, e.what()};
  }
  if (m.vocabularyId != vocabularyId_) {
    return {wire::kWrongVocabulary,
            fmt::format("vocabulary id {} is not the server's {}: quantize with the vocabulary "
                        "published on fabmap_vocabulary",
                        formatModelId(m.vocabularyId), formatModelId(vocabularyId_))};
  }
  if (m.mode != wire::kLocalizeAndAdd && m.mode != wire::kLocalizeOnly) {
    return {wire::kBadMode, fmt::format("unknown mode {} (0 = localize and add, 1 = localize only)",
                                        static_cast<int>(m.mode))};
  }
  if (topic == dds::TopicKind::Localize && m.mode != wire::kLocalizeOnly) {
    return {wire::kBadMode, fmt::format("{} carries localize-only requests (mode 1) only: send "
                                        "map-changing ones on {}",
                                        dds::topicName(dds::TopicKind::Localize),
                                        dds::topicName(dds::TopicKind::Observation))};
  }
  if (m.words.size() > config_.maxWords) {
    return {wire::kBadWords, fmt::format("{} words, more than the server's limit of {}",
                                         m.words.size(), config_.maxWords)};
  }
  const std::uint32_t v = map_->store().model().vocabularySize();
  for (std::size_t i = 0; i < m.words.size(); ++i) {
    if (m.words[i] >= v)
      return {wire::kBadWords,
              fmt::format("word id {} (position {}) is out of range (V = {})", m.words[i], i, v)};
    if (i > 0 && m.words[i] == m.words[i - 1])
      return {wire::kBadWords, fmt::format("word id {} appears twice", m.words[i])};
    if (i > 0 && m.words[i] < m.words[i - 1])
      return {wire::kBadWords,
              fmt::format("word ids are not ascending ({} after {})", m.words[i], m.words[i - 1])};
  }
  if (m.features.size() > config_.maxFeatures) {
    return {wire::kBadFeatures, fmt::format("{} features, more than the server's limit of {}",
                                            m.features.size(), config_.maxFeatures)};
  }
  try {
    validateFeatures(wire::featuresOf(m), v, config_.maxFeatures, "features");
  } catch (const Error& e) {
    return {wire::kBadFeatures, e.what()};
  }
  return {wire::kOk, {}};
}

wire::ReplyMsg MapServer::handle(const wire::ObservationMsg& m, dds::TopicKind topic) {
  ++counters_.requests;
  if (auto [status, message] = validate(m, topic); status != wire::kOk) {
    ++counters_.errors;
    return errorReply(m, status, std::move(message));
  }
  const Association mode =
      m.mode == wire::kLocalizeOnly ? Association::LocalizeOnly : Association::LoopClosure;
  try {
    LocalizationTrack* track =
        mode == Association::LocalizeOnly ? trackFor(m.robot, m.sequence) : nullptr;
    const MapAnswer a =
        map_->process(m.robot, m.sequence, m.words, mode, wire::featuresOf(m), m.stampNs, track);
    counters_.repeats += a.repeated;
    if (replicating() && mode != Association::LocalizeOnly && !a.repeated) publishLog(a, m);
    return okReply(a, map_->filter().places().size());
  } catch (const StoreError& e) {
    ++counters_.errors;
    spdlog::error("robot '{}' sequence {}: {}", m.robot, m.sequence, e.what());
    return errorReply(m, wire::kInternal,
                      fmt::format("storage failed, nothing changed: {}", e.what()));
  } catch (const lmdb::LmdbError& e) {
    ++counters_.errors;
    spdlog::error("robot '{}' sequence {}: {}", m.robot, m.sequence, e.what());
    return errorReply(m, wire::kInternal,
                      fmt::format("storage failed, nothing changed: {}", e.what()));
  } catch (const SequenceError& e) {
    ++counters_.errors;
    return errorReply(m, wire::kBadSequence, e.what());
  } catch (const std::exception& e) {
    // Nothing a client sends may stop the server: whatever else fails is reported.
    ++counters_.errors;
    spdlog::error("robot '{}' sequence {}: {}", m.robot, m.sequence, e.what());
    return errorReply(m, wire::kInternal, fmt::format("the request failed: {}", e.what()));
  }
}

LocalizationTrack* MapServer::trackFor(const std::string& robot, std::uint64_t sequence) {
  if (config_.localizeTracks == 0) return nullptr;
  auto it = tracks_.find(robot);
  if (it == tracks_.end()) {
    if (tracks_.size() >= config_.localizeTracks) {
      auto oldest = std::min_element(
          tracks_.begin(), tracks_.end(),
          [](const auto& a, const auto& b) { return a.second.lastUsed < b.second.lastUsed; });
      tracks_.erase(oldest);
    }
    it = tracks_.emplace(robot, Tracked{}).first;
    it->second.lastSequence = sequence;
    it->second.lastUsed = ++trackClock_;
    return &it->second.track;
  }
  Tracked& t = it->second;
  t.lastUsed = ++trackClock_;
  if (sequence > t.lastSequence) {
    t.before = t.track;
    t.lastSequence = sequence;
    return &t.track;
  }
  if (sequence == t.lastSequence) {
    t.track = t.before;  // a resend: the answer it first got
    return &t.track;
  }
  return nullptr;  // older than its last: answered on its own, the track left as it is
}

void MapServer::reply(wire::ReplyMsg r, Clock::time_point received, bool changesMap) {
  r.serverMs = std::chrono::duration<double, std::milli>(Clock::now() - received).count();
  try {
    wire::write(replyWriter_.get(), r);
  } catch (const dds::DdsError& e) {
    spdlog::warn("reply to robot '{}' sequence {} not sent: {}", r.robot, r.sequence, e.what());
  }
  if (view_) {
    std::uint32_t words = 0, observations = 0;
    const PlaceIndex& places = map_->filter().places();
    if (r.status == wire::kOk && changesMap && r.place < places.size()) {
      words = static_cast<std::uint32_t>(places.wordsOf(r.place));
      observations = places.observationCounts()[r.place];
    }
    view_->recordReply(r, uptimeMs(), changesMap, r.serverMs, words, observations);
    viewChanged_ = true;
  }
  if (r.status != wire::kOk) {
    spdlog::info("robot '{}' sequence {}: {} ({})", r.robot, r.sequence, wire::statusName(r.status),
                 r.message);
  } else if (r.decision == wire::kLoopClosure && !r.repeated) {
    spdlog::info("robot '{}' sequence {}: loop closure with place {} of robot '{}', p = {:.4f}",
                 r.robot, r.sequence, r.place, r.placeCreator, r.bestPosterior);
  }
}

void MapServer::enqueue(wire::ObservationMsg request, dds::TopicKind topic) {
  auto& queue = queues_[request.robot];
  if (queue.size() >= config_.queuePerRobot) {
    ++counters_.requests;
    ++counters_.errors;
    reply(errorReply(request, wire::kBusy,
                     fmt::format("robot '{}' has {} requests queued, the limit: retry later",
                                 request.robot, queue.size())),
          Clock::now(), false);
    return;
  }
  if (queue.empty()) turn_.push_back(request.robot);
  if (view_) view_->setQueueDepth(request.robot, queue.size() + 1);
  queue.push_back({std::move(request), topic, Clock::now()});
}

void MapServer::serveRound() {
  // One request of each robot that has one, in turn; robots with more go to the back.
  for (std::size_t n = turn_.size(); n > 0; --n) {
    const std::string robot = std::move(turn_.front());
    turn_.pop_front();
    auto it = queues_.find(robot);
    Pending p = std::move(it->second.front());
    it->second.pop_front();
    if (view_) view_->setQueueDepth(robot, it->second.size());
    if (it->second.empty()) {
      queues_.erase(it);
    } else {
      turn_.push_back(robot);
    }
    const bool changesMap = p.request.mode == wire::kLocalizeAndAdd;
    wire::ReplyMsg r = handle(p.request, p.topic);
    // A new map-changing answer is held until a standby holds its entry (releaseWithheld), so
    // a robot is never told of an observation only this server has; so is the stored answer
    // to a resend while entries are held (it may be one of them: it waits for them all).
    if (replicating() && config_.replication.syncReplies && role_ == wire::kPrimary && changesMap &&
        r.status == wire::kOk && (!r.repeated || !withheld_.empty())) {
      withheld_.push_back({map_->logSize() - 1, std::move(r), p.received, Clock::now()});
    } else {
      reply(std::move(r), p.received, changesMap);
    }
  }
}

void MapServer::publishStatus() {
  lastStatus_ = Clock::now();
  if (statusWriter_.get() <= 0) return;  // a standby: the primary's status is the map's
  wire::StatusMsg s;
  s.server = config_.name;
  s.vocabularyId = vocabularyId_;
  s.vocabularySize = map_->store().model().vocabularySize();
  s.places = static_cast<std::uint32_t>(map_->filter().places().size());
  s.robots = static_cast<std::uint32_t>(map_->filter().robotNames().size());
  s.observations = map_->observations();
  s.requests = counters_.requests;
  s.errors = counters_.errors;
  s.databaseBytes = databaseBytes();
  s.database = config_.database.string();
  s.version = "fabmap 0.1.0";
  s.uptimeMs = uptimeMs();
  try {
    wire::write(statusWriter_.get(), s);
  } catch (const dds::DdsError& e) {
    spdlog::warn("map status not published: {}", e.what());
  }
}

std::uint64_t MapServer::uptimeMs() const {
  return static_cast<std::uint64_t>(
      std::chrono::duration_cast<std::chrono::milliseconds>(Clock::now() - started_).count());
}

std::uint64_t MapServer::databaseBytes() const {
  std::error_code ec;
  const auto bytes = std::filesystem::file_size(config_.database / "data.mdb", ec);
  return ec ? 0 : bytes;
}

void MapServer::publishView() {
  view_->setTotals(map_->observations(), databaseBytes());
  snapshots_.publish(view_->snapshot(uptimeMs()));
  lastView_ = Clock::now();
  viewChanged_ = false;
}

void MapServer::run(const std::atomic<bool>& stop) {
  while (!stop.load()) {
    // A replicating server also wakes for its lease checks and announcements.
    const dds_duration_t idle = replicating() ? DDS_MSECS(20) : DDS_MSECS(100);
    const dds_duration_t timeout = turn_.empty() ? idle : 0;
    dds::check(dds_waitset_wait(waitset_.get(), nullptr, 0, timeout), "waitset wait");
    auto take = [&](dds_entity_t reader, dds::TopicKind topic) {
      for (auto& request : wire::takeObservations(reader)) {
        if (role_ == wire::kPrimary) {
          enqueue(std::move(request), topic);
        } else {
          hold({std::move(request), topic, Clock::now()});
        }
      }
    };
    take(requestReader_.get(), dds::TopicKind::Observation);
    if (localizeReader_.get() > 0) take(localizeReader_.get(), dds::TopicKind::Localize);
    if (replicating()) {
      try {
        replicationStep();
      } catch (const std::exception& e) {
        // What a peer sends or a failed write must not stop the server: the next round retries.
        // Without a map (a rebuild that could not reopen one) there is nothing to serve.
        if (!map_) throw;
        spdlog::error("replication: {}", e.what());
      }
    }
    if (role_ == wire::kPrimary) serveRound();
    if (!withheld_.empty()) releaseWithheld();
    // The end of a round: a replication step that finds this more than a lease ago knows the
    // process was frozen (answering requests is not counted).
    lastStep_ = Clock::now();
    if (Clock::now() - lastStatus_ >= config_.statusPeriod) publishStatus();
    // A snapshot at most every 100 ms while replies go out, every second when idle (uptime).
    if (view_) {
      const auto since = Clock::now() - lastView_;
      if ((viewChanged_ && since >= std::chrono::milliseconds(100)) ||
          since >= std::chrono::seconds(1))
        publishView();
    }
  }
  publishStatus();
  spdlog::info("stopping: {} requests answered ({} errors, {} repeats), {} places",
               counters_.requests, counters_.errors, counters_.repeats,
               map_->filter().places().size());
}

}  // namespace fabmap
