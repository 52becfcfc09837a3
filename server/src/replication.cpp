// MapServer's replication: roles, terms, the log and its catch-up (rules in replication.hpp).

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <filesystem>
#include <limits>
#include <tuple>

#include "fabmap/map_server.hpp"
#include "requests.hpp"

namespace fabmap {

ReplicationRole parseReplicationRole(const std::string& name) {
  if (name == "primary") return ReplicationRole::Primary;
  if (name == "standby") return ReplicationRole::Standby;
  if (name == "auto") return ReplicationRole::Auto;
  throw Error(fmt::format("unknown replication role '{}' (primary, standby or auto)", name));
}

std::string toString(ReplicationRole role) {
  switch (role) {
    case ReplicationRole::Off:
      return "off";
    case ReplicationRole::Primary:
      return "primary";
    case ReplicationRole::Standby:
      return "standby";
    case ReplicationRole::Auto:
      return "auto";
  }
  return "?";
}

namespace {

using Clock = std::chrono::steady_clock;

// Elections: larger is better. Every server computes the same order from the same states.
auto electionRank(const wire::ServerStateMsg& s) {
  return std::tie(s.term, s.logIndex, s.priority, s.server);
}
// Between two primaries: the newer term, then priority, then name.
auto primaryRank(const wire::ServerStateMsg& s) {
  return std::tie(s.term, s.priority, s.server);
}

std::uint8_t wireDecision(Decision d) {
  return d == Decision::NewPlace      ? wire::kNewPlace
         : d == Decision::LoopClosure ? wire::kLoopClosure
                                      : wire::kNone;
}

wire::LogEntryMsg entryOf(const StoredObservation& o, std::uint64_t modelId) {
  wire::LogEntryMsg e;
  e.index = o.index;
  e.decision = wireDecision(o.result.decision);
  e.place = o.result.place;
  wire::ObservationMsg& m = e.observation;
  m.robot = o.robot;
  m.sequence = o.sequence;
  m.vocabularyId = modelId;
  m.mode = wire::kLocalizeAndAdd;
  m.stampNs = o.stampNs;
  m.words = o.words;
  m.imageWidth = o.features.width;
  m.imageHeight = o.features.height;
  m.features.reserve(o.features.features.size());
  for (const auto& f : o.features.features) m.features.push_back({f.word, f.x, f.y});
  return e;
}

}  // namespace

void MapServer::startReplication() {
  const ReplicationOptions& o = config_.replication;
  serverStateWriter_ = endpoints_.makeWriter(dds::TopicKind::ServerState, [&](dds_qos_t* q) {
    dds_qset_liveliness(q, DDS_LIVELINESS_AUTOMATIC, DDS_MSECS(o.lease.count()));
  });
  serverStateReader_ = endpoints_.makeReader(dds::TopicKind::ServerState);
  logWriter_ = endpoints_.makeWriter(dds::TopicKind::Log);
  logReader_ = endpoints_.makeReader(dds::TopicKind::Log);
  catchUpWriter_ = endpoints_.makeWriter(dds::TopicKind::CatchUp);
  catchUpReader_ = endpoints_.makeReader(dds::TopicKind::CatchUp);
  auto attach = [&](dds::Entity& condition, const dds::Entity& reader, dds_attach_t id) {
    condition = dds::Entity(
        dds::check(dds_create_readcondition(reader.get(), DDS_ANY_STATE), "read condition"));
    dds::check(dds_waitset_attach(waitset_.get(), condition.get(), id), "waitset attach");
  };
  attach(serverStatesReady_, serverStateReader_, 2);
  attach(logReady_, logReader_, 3);
  attach(catchUpReady_, catchUpReader_, 4);
  term_ = map_->store().term();
  role_ = o.role == ReplicationRole::Standby ? wire::kStandby : wire::kStarting;
  listenUntil_ = Clock::now() + o.lease;
  // Made now so that robots have matched it by the time this server takes over.
  makeReplyWriter(term_ + 1);
  announce();
  spdlog::info(
      "replication: role {}, priority {}, lease {} ms; term {}, log of {} entries; listening "
      "for a primary",
      toString(o.role), o.priority, o.lease.count(), term_, map_->logSize());
}

void MapServer::makeReplyWriter(std::uint64_t strength) {
  replyWriter_.reset();
  const auto s = static_cast<std::int32_t>(
      std::min<std::uint64_t>(strength, std::numeric_limits<std::int32_t>::max()));
  replyWriter_ = endpoints_.makeWriter(dds::TopicKind::Reply,
                                       [&](dds_qos_t* q) { dds_qset_ownership_strength(q, s); });
  replyStrength_ = strength;
}

void MapServer::announce() {
  wire::ServerStateMsg s;
  s.server = config_.name;
  s.vocabularyId = vocabularyId_;
  s.term = term_;
  s.role = role_;
  s.priority = config_.replication.priority;
  s.logIndex = map_->logSize();
  s.logDigest = map_->lastDigest();
  s.following = following_;
  try {
    wire::write(serverStateWriter_.get(), s);
  } catch (const dds::DdsError& e) {
    spdlog::warn("server state not published: {}", e.what());
  }
  lastAnnounce_ = Clock::now();
}

void MapServer::takeServerStates() {
  const auto now = Clock::now();
  for (auto& sample : wire::takeServerStates(serverStateReader_.get())) {
    std::string name = sample.state.server;
    if (sample.valid) {
      peerHandles_[sample.handle] = name;
    } else if (const auto h = peerHandles_.find(sample.handle); h != peerHandles_.end()) {
      name = h->second;  // in case the invalid sample's key was not filled in
    }
    if (name.empty() || name == config_.name) continue;
    Peer& peer = peers_[name];
    if (sample.valid) {
      peer.state = sample.state;
      peer.seen = now;
    }
    if (peer.alive && !sample.alive)
      spdlog::info("replication: server '{}' ({}) is gone", name, wire::roleName(peer.state.role));
    peer.alive = sample.alive;
  }
  // Silence for two leases counts as gone, whatever DDS liveliness says (a hung process).
  for (auto& [name, peer] : peers_)
    if (peer.alive && now - peer.seen > 2 * config_.replication.lease) {
      spdlog::info("replication: nothing from server '{}' for two leases: taken as gone", name);
      peer.alive = false;
    }
}

const wire::ServerStateMsg* MapServer::bestPeer(std::uint8_t role) const {
  const wire::ServerStateMsg* best = nullptr;
  for (const auto& [name, peer] : peers_) {
    if (!peer.alive || peer.state.role != role || peer.state.vocabularyId != vocabularyId_)
      continue;
    if (best == nullptr ||
        (role == wire::kPrimary ? primaryRank(peer.state) > primaryRank(*best)
                                : electionRank(peer.state) > electionRank(*best)))
      best = &peer.state;
  }
  return best;
}

std::uint64_t MapServer::newestTerm() const {
  std::uint64_t t = std::max(term_, map_->store().term());
  for (const auto& [name, peer] : peers_) t = std::max(t, peer.state.term);
  return t;
}

void MapServer::replicationStep() {
  takeServerStates();
  const auto now = Clock::now();
  const auto lease = config_.replication.lease;
  wire::ServerStateMsg me;
  me.server = config_.name;
  me.term = term_;
  me.priority = config_.replication.priority;
  me.logIndex = map_->logSize();
  const wire::ServerStateMsg* primary = bestPeer(wire::kPrimary);
  if (role_ == wire::kPrimary) {
    if (primary != nullptr && primaryRank(*primary) > primaryRank(me)) {
      spdlog::warn(
          "replication: server '{}' is primary under term {} (this one: term {}): stopping "
          "answering and rejoining as its standby",
          primary->server, primary->term, term_);
      becomeStandby(primary->server);
    } else {
      answerCatchUps();
    }
  } else {
    while (!held_.empty() && (now - held_.front().received > 2 * lease || held_.size() > 4096))
      held_.pop_front();
    if (primary != nullptr) {
      if (role_ != wire::kStandby || following_ != primary->server) becomeStandby(primary->server);
      followLog();
    } else if (role_ == wire::kStandby && !following_.empty()) {
      // Our primary is gone: the best live standby takes over, with what it holds.
      followLog();
      me.logIndex = map_->logSize();
      const wire::ServerStateMsg* rival = bestPeer(wire::kStandby);
      if (rival == nullptr || electionRank(me) > electionRank(*rival)) {
        spdlog::warn("replication: primary '{}' is gone; taking over with {} log entries",
                     following_, me.logIndex);
        becomePrimary();
      }
    } else if (role_ == wire::kStarting && now >= listenUntil_) {
      const wire::ServerStateMsg* rival = bestPeer(wire::kStarting);
      if (rival == nullptr || electionRank(me) > electionRank(*rival)) becomePrimary();
    }
  }
  if (now - lastAnnounce_ >= lease / 4) announce();
}

void MapServer::becomePrimary() {
  const std::uint64_t term = newestTerm() + 1;
  map_->store().setTerm(term);  // before the first answer: a restart never reuses it
  term_ = term;
  role_ = wire::kPrimary;
  following_.clear();
  pendingLog_.clear();
  catchingUp_ = false;
  if (replyStrength_ != term_) makeReplyWriter(term_);
  statusWriter_ = endpoints_.makeWriter(dds::TopicKind::Status);
  announce();
  spdlog::warn(
      "replication: primary under term {} ({} places, log of {} entries); {} held "
      "requests served now",
      term_, map_->filter().places().size(), map_->logSize(), held_.size());
  for (auto& p : held_) enqueue(std::move(p.request), p.topic);
  held_.clear();
  publishStatus();
}

void MapServer::becomeStandby(const std::string& primary) {
  const Peer& peer = peers_.at(primary);
  role_ = wire::kStandby;
  following_ = primary;
  term_ = std::max(term_, peer.state.term);
  map_->store().setTerm(term_);
  statusWriter_.reset();
  // Requests queued here are answered by the primary (robots resend what it missed).
  queues_.clear();
  turn_.clear();
  if (replyStrength_ != term_ + 1) makeReplyWriter(term_ + 1);
  pendingLog_.clear();
  catchingUp_ = false;
  spdlog::info("replication: standby of '{}' (term {}, its log {} entries, ours {})", primary,
               peer.state.term, peer.state.logIndex, map_->logSize());
  announce();
  requestCatchUp();
}

void MapServer::followLog() {
  for (auto& e : wire::takeLogEntries(logReader_.get())) {
    if (e.server != following_ || (!e.to.empty() && e.to != config_.name)) continue;
    if (e.kind == wire::kLogDiverged) {
      rebuildDatabase();
      return;
    }
    if (e.index >= map_->logSize()) pendingLog_.emplace(e.index, std::move(e));
  }
  while (!pendingLog_.empty() && pendingLog_.begin()->first <= map_->logSize()) {
    auto node = pendingLog_.extract(pendingLog_.begin());
    if (node.key() < map_->logSize()) continue;
    if (!applyEntry(node.mapped())) {
      pendingLog_.insert(std::move(node));  // tried again next round
      break;
    }
  }
  const auto now = Clock::now();
  const auto it = peers_.find(following_);
  const std::uint64_t have = map_->logSize();
  const bool behind =
      !pendingLog_.empty() || (it != peers_.end() && it->second.state.logIndex > have);
  if (catchingUp_ && now - catchUpSent_ > 2 * config_.replication.lease) catchingUp_ = false;
  if (!behind) {
    behindSince_ = {};
    catchingUp_ = false;
    return;
  }
  if (behindSince_ == Clock::time_point{}) behindSince_ = now;
  // Live entries in flight arrive within milliseconds; a gap that lasts is caught up.
  if (!catchingUp_ && now - behindSince_ >= std::chrono::milliseconds(100)) requestCatchUp();
}

bool MapServer::applyEntry(const wire::LogEntryMsg& e) {
  const wire::ObservationMsg& m = e.observation;
  if (m.vocabularyId != vocabularyId_) {
    spdlog::error("replication: log entry {} is for model {}, this server's is {}: not applied",
                  e.index, formatModelId(m.vocabularyId), formatModelId(vocabularyId_));
    return false;
  }
  MapAnswer a;
  try {
    a = map_->process(m.robot, m.sequence, m.words, Association::LoopClosure, featuresOf(m),
                      m.stampNs);
  } catch (const std::exception& ex) {
    spdlog::error("replication: log entry {} (robot '{}', sequence {}) not applied: {}", e.index,
                  m.robot, m.sequence, ex.what());
    return false;
  }
  ++applied_;
  const StoredResult& r = a.observation.result;
  if (a.repeated || wireDecision(r.decision) != e.decision || r.place != e.place ||
      map_->lastDigest() != e.digest) {
    ++mismatches_;
    spdlog::error(
        "replication: log entry {} (robot '{}', sequence {}) gives {} {}{} here, the primary's "
        "answer is decision {} place {}: the maps differ (same model and settings on both?)",
        e.index, m.robot, m.sequence, toString(r.decision), r.place,
        a.repeated ? " (already stored)" : "", static_cast<int>(e.decision), e.place);
  }
  return true;
}

void MapServer::requestCatchUp() {
  if (following_.empty()) return;
  wire::CatchUpMsg r;
  r.standby = config_.name;
  r.primary = following_;
  r.fromIndex = map_->logSize();
  r.digest = map_->lastDigest();
  r.count = config_.replication.catchUpBatch;
  try {
    wire::write(catchUpWriter_.get(), r);
  } catch (const dds::DdsError& e) {
    spdlog::warn("catch-up request not sent: {}", e.what());
    return;
  }
  catchingUp_ = true;
  catchUpSent_ = Clock::now();
  spdlog::debug("replication: asked '{}' for its log from entry {}", following_, r.fromIndex);
}

void MapServer::answerCatchUps() {
  for (const auto& r : wire::takeCatchUps(catchUpReader_.get())) {
    if (r.primary != config_.name) continue;
    const std::uint64_t have = map_->logSize();
    wire::LogEntryMsg head;
    head.server = config_.name;
    head.term = term_;
    head.to = r.standby;
    try {
      if (r.fromIndex > have || (r.fromIndex > 0 && map_->logDigest(r.fromIndex - 1) != r.digest)) {
        spdlog::warn(
            "replication: the log of standby '{}' ({} entries) is not a prefix of this one ({}): "
            "told to rebuild",
            r.standby, r.fromIndex, have);
        head.kind = wire::kLogDiverged;
        head.index = r.fromIndex;
        wire::write(logWriter_.get(), head);
        continue;
      }
      const std::uint64_t count =
          std::min<std::uint64_t>(r.count == 0 ? 1 : r.count, config_.replication.catchUpBatch);
      const std::uint64_t end = std::min(have, r.fromIndex + count);
      for (std::uint64_t i = r.fromIndex; i < end; ++i) {
        wire::LogEntryMsg e = entryOf(map_->logEntry(i), vocabularyId_);
        e.server = head.server;
        e.term = head.term;
        e.to = head.to;
        e.digest = map_->logDigest(i);
        wire::write(logWriter_.get(), e);
      }
    } catch (const std::exception& e) {
      spdlog::error("replication: catch-up of standby '{}' from entry {} failed: {}", r.standby,
                    r.fromIndex, e.what());
    }
  }
}

void MapServer::publishLog(const MapAnswer& answer, const wire::ObservationMsg& request) {
  if (role_ != wire::kPrimary) return;
  wire::LogEntryMsg e;
  e.server = config_.name;
  e.term = term_;
  e.index = answer.observation.index;
  e.digest = map_->lastDigest();
  e.observation = request;
  e.decision = wireDecision(answer.observation.result.decision);
  e.place = answer.observation.result.place;
  try {
    wire::write(logWriter_.get(), e);
  } catch (const dds::DdsError& ex) {
    // The standbys see the gap at the next entry and catch up from the database.
    spdlog::warn("log entry {} not published: {}", e.index, ex.what());
  }
}

void MapServer::rebuildDatabase() {
  namespace fs = std::filesystem;
  const fs::path folder = config_.database;
  const fs::path aside = fs::path(folder.string() + ".diverged");
  spdlog::warn(
      "replication: this database ({} log entries) holds entries primary '{}' does not: it is "
      "set aside as '{}' and rebuilt from the primary's log",
      map_->logSize(), following_, aside.string());
  const Model model = map_->store().model();
  const ModelParameters parameters = map_->parameters();
  map_.reset();
  std::error_code ec;
  fs::remove_all(aside, ec);
  fs::rename(folder, aside);
  auto store = PlaceStore::create(folder, model, config_.store);
  store->setTerm(term_);
  if (store->modelId() != vocabularyId_)
    throw Error(fmt::format("rebuilt database '{}' has model {}, not {}", folder.string(),
                            formatModelId(store->modelId()), formatModelId(vocabularyId_)));
  map_ = std::make_unique<PersistentMap>(std::move(store), parameters, config_.topPlaces);
  map_->setWorkerPool(pool_.get());
  pendingLog_.clear();
  catchingUp_ = false;
  announce();
  requestCatchUp();
}

}  // namespace fabmap
