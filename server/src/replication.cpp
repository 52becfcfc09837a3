// MapServer's replication: roles, terms, the log and its catch-up (rules in replication.hpp).

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <filesystem>
#include <limits>
#include <optional>
#include <tuple>

#include "fabmap/map_server.hpp"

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
  wire::setFeatures(m, o.features);
  return e;
}

}  // namespace

namespace {

constexpr std::size_t kMaxPendingEntries = 65536;             // ahead of the applied log
constexpr std::size_t kMaxHeldBytes = std::size_t{64} << 20;  // requests held by a standby

std::size_t bytesOf(const wire::ObservationMsg& m) {
  return sizeof m + m.robot.size() + m.words.size() * sizeof(std::uint32_t) +
         m.features.size() * sizeof(wire::FeatureMsg);
}

}  // namespace

void MapServer::startReplication() {
  const ReplicationOptions& o = config_.replication;
  serverStateWriter_ = endpoints_.makeWriter(dds::TopicKind::ServerState, [&](dds_qos_t* q) {
    dds_qset_liveliness(q, DDS_LIVELINESS_AUTOMATIC, DDS_MSECS(o.lease.count()));
  });
  // A server's own states, entries and requests are not for itself.
  auto notLocal = [](dds_qos_t* q) { dds_qset_ignorelocal(q, DDS_IGNORELOCAL_PARTICIPANT); };
  serverStateReader_ = endpoints_.makeReader(dds::TopicKind::ServerState, notLocal);
  logWriter_ = endpoints_.makeWriter(dds::TopicKind::Log);
  logReader_ = endpoints_.makeReader(dds::TopicKind::Log, notLocal);
  catchUpWriter_ = endpoints_.makeWriter(dds::TopicKind::CatchUp);
  catchUpReader_ = endpoints_.makeReader(dds::TopicKind::CatchUp, notLocal);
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

void MapServer::hold(Pending request) {
  heldBytes_ += bytesOf(request.request);
  held_.push_back(std::move(request));
  while (!held_.empty() && (heldBytes_ > kMaxHeldBytes || held_.size() > 4096)) {
    heldBytes_ -= bytesOf(held_.front().request);
    held_.pop_front();
  }
}

wire::ServerStateMsg MapServer::ownState() const {
  wire::ServerStateMsg s;
  s.server = config_.name;
  s.vocabularyId = vocabularyId_;
  s.term = term_;
  s.role = role_;
  s.priority = config_.replication.priority;
  s.logIndex = map_->logSize();
  s.logDigest = map_->lastDigest();
  s.following = barred() ? std::string() : following_;
  return s;
}

void MapServer::announce() {
  const wire::ServerStateMsg s = ownState();
  try {
    wire::write(serverStateWriter_.get(), s);
  } catch (const dds::DdsError& e) {
    spdlog::warn("server state not published: {}", e.what());
  }
  lastAnnounce_ = Clock::now();
}

void MapServer::takeServerStates(bool stalled) {
  const auto now = Clock::now();
  const auto lease = config_.replication.lease;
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
    if (peer.alive && !sample.alive) {
      // Just after this process was frozen (SIGSTOP, a paused VM) its DDS threads find every
      // peer's lease expired before the peer's traffic is read again: such a loss is the
      // freeze's, not the peer's (believed, a standby would take over from a live primary).
      // Silence (below) still catches a peer really gone.
      if (now - stalledAt_ < 2 * lease) {
        spdlog::info(
            "replication: server '{}' reported gone just after this process was "
            "frozen: not believed, its silence decides",
            name);
        continue;
      }
      spdlog::info("replication: server '{}' ({}) is gone", name, wire::roleName(peer.state.role));
    }
    peer.alive = sample.alive;
  }
  // Silence for two leases counts as gone, whatever DDS liveliness says (a hung process);
  // after ten, the server is forgotten. When this server's own loop was what stalled, the
  // silence was its own: the peers are given a fresh lease.
  for (auto it = peers_.begin(); it != peers_.end();) {
    Peer& peer = it->second;
    if (stalled && peer.alive) peer.seen = now;
    if (peer.alive && now - peer.seen > 2 * lease) {
      spdlog::info("replication: nothing from server '{}' for two leases: taken as gone",
                   it->first);
      peer.alive = false;
    }
    if (!peer.alive && now - peer.seen > 10 * lease) {
      std::erase_if(peerHandles_, [&](const auto& h) { return h.second == it->first; });
      it = peers_.erase(it);
    } else {
      ++it;
    }
  }
}

const wire::ServerStateMsg* MapServer::bestPeer(std::uint8_t role) const {
  const wire::ServerStateMsg* best = nullptr;
  for (const auto& [name, peer] : peers_) {
    if (!peer.alive || peer.state.role != role || peer.state.vocabularyId != vocabularyId_)
      continue;
    // A primary of an older term than this server's is stale: never followed.
    if (role == wire::kPrimary && peer.state.term < term_) continue;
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
  const auto now = Clock::now();
  const auto lease = config_.replication.lease;
  const bool stalled = lastStep_ != Clock::time_point{} && now - lastStep_ > lease;
  if (stalled) stalledAt_ = now;
  takeServerStates(stalled);
  if (stalled && role_ == wire::kPrimary && !peers_.empty()) {
    // Frozen for more than a lease (SIGSTOP, a paused VM): a standby may have taken over.
    spdlog::warn(
        "replication: this primary did not run for more than a lease: listening before "
        "it answers again");
    stepDown();
  }
  wire::ServerStateMsg me = ownState();  // ranked against the peers as they see it
  if (role_ == wire::kPrimary) {
    wire::takeLogEntries(logReader_.get());  // a primary follows no log
    const wire::ServerStateMsg* rival = bestPeer(wire::kPrimary);
    std::uint64_t newer = 0;
    for (const auto& [name, peer] : peers_)
      if (peer.alive && peer.state.vocabularyId == vocabularyId_)
        newer = std::max(newer, peer.state.term);
    if (rival != nullptr && primaryRank(*rival) > primaryRank(me)) {
      spdlog::warn(
          "replication: server '{}' is primary under term {} (this one: term {}): stopping "
          "answering and rejoining as its standby",
          rival->server, rival->term, term_);
      becomeStandby(rival->server);
    } else if (newer > term_) {
      spdlog::warn("replication: a server has seen term {} (this primary's: {}): stepping down",
                   newer, term_);
      stepDown();
    } else {
      answerCatchUps();
    }
  } else {
    wire::takeCatchUps(catchUpReader_.get());  // only a primary answers them
    while (!held_.empty() && now - held_.front().received > 2 * lease) {
      heldBytes_ -= bytesOf(held_.front().request);
      held_.pop_front();
    }
    // Ready for a takeover: the reply writer robots will read then.
    if (replyStrength_ != newestTerm() + 1) makeReplyWriter(newestTerm() + 1);
    const wire::ServerStateMsg* primary = bestPeer(wire::kPrimary);
    if (primary != nullptr) {
      primaryLostAt_ = {};
      if (role_ != wire::kStandby || following_ != primary->server) becomeStandby(primary->server);
      followLog();
    } else if (role_ == wire::kStandby && !following_.empty()) {
      // Our primary is gone: the best live standby takes over, with what it holds. The others'
      // states are compared once they announced after the loss (their logs as they ended).
      followLog();
      me.logIndex = map_->logSize();
      if (primaryLostAt_ == Clock::time_point{}) {
        primaryLostAt_ = now;
        announce();
      }
      // With other standbys, their states announced after the loss are waited for (a quarter
      // lease, at most a lease); alone, this one takes over at once.
      bool rivals = false, refreshed = true, best = true;
      for (const auto& [name, peer] : peers_) {
        if (!peer.alive || peer.state.role != wire::kStandby ||
            peer.state.vocabularyId != vocabularyId_ || peer.state.following.empty())
          continue;
        rivals = true;
        refreshed &= peer.seen >= primaryLostAt_;
        if (electionRank(peer.state) > electionRank(me)) best = false;
      }
      const auto waited = now - primaryLostAt_;
      const bool fresh = !rivals || (waited >= lease / 4 && (refreshed || waited >= lease));
      if (fresh && best && !barred() && caughtUp_) {
        spdlog::warn("replication: primary '{}' is gone; taking over with {} log entries",
                     following_, me.logIndex);
        becomePrimary();
      } else if (fresh && best && !barred()) {
        // Never caught up with it (joined or rebuilt late): others may hold more. Listen, and
        // serve only if no better server shows up.
        spdlog::warn(
            "replication: primary '{}' is gone before this standby caught up ({} log "
            "entries): listening for a better server",
            following_, me.logIndex);
        stepDown();
      }
    } else {
      wire::takeLogEntries(logReader_.get());  // no primary to follow yet
    }
    if (role_ == wire::kStarting && primary == nullptr && now >= listenUntil_) {
      // The best of the servers starting, and of the standbys that would take over (they
      // followed a primary), serves.
      bool best = true;
      for (const auto& [name, peer] : peers_) {
        if (!peer.alive || peer.state.vocabularyId != vocabularyId_) continue;
        const bool candidate = peer.state.role == wire::kStarting ||
                               (peer.state.role == wire::kStandby && !peer.state.following.empty());
        if (candidate && electionRank(peer.state) > electionRank(me)) best = false;
      }
      if (best) becomePrimary();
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
  primaryLostAt_ = {};
  becamePrimaryAt_ = Clock::now();
  if (replyStrength_ != term_) makeReplyWriter(term_);
  statusWriter_ = endpoints_.makeWriter(dds::TopicKind::Status);
  announce();
  spdlog::warn(
      "replication: primary under term {} ({} places, log of {} entries); {} held "
      "requests served now",
      term_, map_->filter().places().size(), map_->logSize(), held_.size());
  for (auto& p : held_) enqueue(std::move(p.request), p.topic);
  held_.clear();
  heldBytes_ = 0;
  publishStatus();
}

void MapServer::releaseWithheld() {
  if (role_ != wire::kPrimary) {
    withheld_.clear();  // no longer primary: robots resend, the new primary answers
    return;
  }
  // A standby holds the entries below its announced log length when that log is a prefix of
  // this one (digests equal); one whose log differs holds nothing. Just after a takeover the
  // standbys still announce the old primary: they are waited for (a lease at most) too.
  const auto now = Clock::now();
  const bool takingOver = now - becamePrimaryAt_ < config_.replication.lease;
  bool followed = false;
  std::uint64_t held = 0;
  for (const auto& [name, peer] : peers_) {
    const wire::ServerStateMsg& p = peer.state;
    if (!peer.alive || p.role != wire::kStandby || p.vocabularyId != vocabularyId_ ||
        p.following.empty())
      continue;
    const bool ours = p.following == config_.name && p.term == term_;
    if (!ours && !takingOver) continue;
    followed = true;
    if (ours && p.logIndex <= map_->logSize() &&
        (p.logIndex == 0 || map_->logDigest(p.logIndex - 1) == p.logDigest))
      held = std::max(held, p.logIndex);
  }
  while (!withheld_.empty()) {
    Withheld& w = withheld_.front();
    const bool timedOut = now - w.since > config_.replication.lease;
    // A standby still catching up from far behind is not waited for: a robot's reply would
    // wait for the whole catch-up (the window is open meanwhile, as without a standby).
    const bool inReach = held + config_.replication.catchUpBatch >= w.index;
    if (followed && inReach && w.index >= held && !timedOut) break;
    if (timedOut && followed && ++unacknowledged_ % 100 == 1)
      spdlog::warn(
          "replication: no standby acknowledged log entry {} within a lease: replied anyway "
          "({} such replies)",
          w.index, unacknowledged_);
    reply(std::move(w.reply), w.received, true);
    withheld_.pop_front();
  }
}

void MapServer::stepDown() {
  withheld_.clear();
  role_ = wire::kStarting;
  following_.clear();
  statusWriter_.reset();
  queues_.clear();
  turn_.clear();
  listenUntil_ = Clock::now() + config_.replication.lease;
  announce();
}

void MapServer::becomeStandby(const std::string& primary) {
  withheld_.clear();
  const Peer& peer = peers_.at(primary);
  const bool starting = role_ == wire::kStarting;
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
  verified_ = false;
  if (config_.replication.role == ReplicationRole::Primary && starting)
    spdlog::warn("replication: configured primary, but '{}' is primary under term {}: following it",
                 primary, peer.state.term);
  spdlog::info("replication: standby of '{}' (term {}, its log {} entries, ours {})", primary,
               peer.state.term, peer.state.logIndex, map_->logSize());
  announce();
  requestCatchUp();
}

void MapServer::followLog() {
  bool diverged = false;
  std::optional<std::uint64_t> endOfLog;  // where the primary said its log ends
  for (auto& e : wire::takeLogEntries(logReader_.get())) {
    if (e.server != following_ || (!e.to.empty() && e.to != config_.name)) continue;
    if (!e.to.empty() && catchingUp_) {
      // An answer to our request: the primary found our log a prefix of its own, or not.
      if (e.kind == wire::kLogDiverged && e.index == catchUpFrom_) diverged = true;
      if (e.kind == wire::kLogCaughtUp && e.index >= catchUpFrom_) {
        verified_ = true;
        catchingUp_ = false;
        endOfLog = e.index;
      }
      if (e.kind == wire::kLogEntry && e.index == catchUpFrom_) verified_ = true;
    }
    if (e.kind != wire::kLogEntry) continue;
    const std::uint64_t have = map_->logSize();
    if (e.index >= have && e.index < have + kMaxPendingEntries)
      pendingLog_.emplace(e.index, std::move(e));
  }
  if (diverged && !barred()) {
    rebuildDatabase();
    return;
  }
  const auto now = Clock::now();
  const std::uint64_t before = map_->logSize();
  if (now >= retryAfter_) {
    while (!pendingLog_.empty() && pendingLog_.begin()->first <= map_->logSize()) {
      auto node = pendingLog_.extract(pendingLog_.begin());
      if (node.key() < map_->logSize()) continue;
      if (!applyEntry(node.mapped())) {
        // Dropped: the catch-up from the database brings it again, after a lease (a full disk
        // or a failed map must not make this standby flood the primary). Until the log
        // reaches the primary's end again, it does not take over.
        pendingLog_.clear();
        caughtUp_ = false;
        catchingUp_ = false;
        retryAfter_ = now + config_.replication.lease;
        break;
      }
    }
  }
  const std::uint64_t have = map_->logSize();
  if (have > before) announce();  // the primary's withheld replies wait for this
  if (catchingUp_ && have >= catchUpEnd_) catchingUp_ = false;  // the batch is in: next one
  if (catchingUp_ && now - catchUpSent_ > 2 * config_.replication.lease) catchingUp_ = false;
  if (endOfLog && verified_ && have >= *endOfLog) caughtUp_ = true;
  const auto it = peers_.find(following_);
  bool behind = !pendingLog_.empty();
  if (it != peers_.end()) {
    const wire::ServerStateMsg& p = it->second.state;
    behind |= p.logIndex > have;
    // The primary's announced log must be a prefix of ours where ours reaches it (a barred
    // standby's log differs by now: it only follows).
    if (!barred() && p.logIndex > 0 && p.logIndex <= have) {
      if (map_->logDigest(p.logIndex - 1) != p.logDigest) {
        verified_ = false;
      } else if (verified_ && p.logIndex == have) {
        caughtUp_ = true;
      }
    }
  }
  if (!behind) behindSince_ = {};
  if (behind && behindSince_ == Clock::time_point{}) behindSince_ = now;
  // Live entries in flight arrive within milliseconds; a gap that lasts is caught up, and a
  // log not yet confirmed to be a prefix of the primary's is checked.
  const bool gap = behind && now - behindSince_ >= std::chrono::milliseconds(100);
  if (!catchingUp_ && now >= retryAfter_ && ((!verified_ && !barred()) || gap)) requestCatchUp();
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
    a = map_->process(m.robot, m.sequence, m.words, Association::LoopClosure, wire::featuresOf(m),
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
    spdlog::error(
        "replication: log entry {} (robot '{}', sequence {}) gives {} {}{} here, the primary's "
        "answer is decision {} place {}: the maps differ (same model and settings on both?)",
        e.index, m.robot, m.sequence, toString(r.decision), r.place,
        a.repeated ? " (already stored)" : "", static_cast<int>(e.decision), e.place);
    if (rebuiltAfterMismatch_) {
      // Rebuilt from the primary's log once already and still different: this server cannot
      // replicate it (other filter settings?). It keeps following, never takes over, and
      // nobody waits for it or defers to it.
      if (!barred())
        spdlog::critical(
            "replication: this standby's answers differ from primary '{}' even after a "
            "rebuild: it will never take over (check that both run the same settings)",
            following_);
      ++mismatches_;
    } else if (verified_) {
      // (On a log not yet confirmed a prefix, the difference is the divergence the catch-up
      // is about to report.)
      mismatched_ = true;
      verified_ = false;  // the catch-up finds the digests apart and has the map rebuilt
    }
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
  catchUpFrom_ = r.fromIndex;
  catchUpEnd_ = r.fromIndex + r.count;
  catchUpSent_ = Clock::now();
  spdlog::debug("replication: asked '{}' for its log from entry {}", following_, r.fromIndex);
}

void MapServer::answerCatchUps() {
  // One request per standby per round, the newest: a standby has one outstanding at a time,
  // and a flood of requests costs one answer each round.
  std::map<std::string, wire::CatchUpMsg> requests;
  for (auto& r : wire::takeCatchUps(catchUpReader_.get()))
    if (r.primary == config_.name) requests[r.standby] = std::move(r);
  for (const auto& [standby, r] : requests) {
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
      if (end == have) {
        head.kind = wire::kLogCaughtUp;
        head.index = end;
        wire::write(logWriter_.get(), head);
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
  const fs::path fresh = fs::path(folder.string() + ".rebuilding");
  const fs::path aside =
      fs::path(fmt::format("{}.diverged-{}", folder.string(), unixNowNs() / 1000000000ull));
  spdlog::warn(
      "replication: this database ({} log entries) holds entries primary '{}' does not: it is "
      "set aside as '{}' and rebuilt from the primary's log",
      map_->logSize(), following_, aside.string());
  if (mismatched_) rebuiltAfterMismatch_ = true;
  mismatched_ = false;
  const Model model = map_->store().model();
  const ModelParameters parameters = map_->parameters();
  // The new database is made beside the old one first: a failure here changes nothing.
  fs::remove_all(fresh);
  {
    auto store = PlaceStore::create(fresh, model, config_.store);
    store->setTerm(term_);
    if (store->modelId() != vocabularyId_)
      throw Error(fmt::format("rebuilt database '{}' has model {}, not {}", fresh.string(),
                              formatModelId(store->modelId()), formatModelId(vocabularyId_)));
  }
  map_.reset();
  try {
    fs::rename(folder, aside);
    fs::rename(fresh, folder);
  } catch (const fs::filesystem_error& e) {
    if (!fs::exists(folder) && fs::exists(aside)) fs::rename(aside, folder);
    map_ = std::make_unique<PersistentMap>(PlaceStore::open(folder, config_.store), parameters,
                                           config_.topPlaces);
    map_->setWorkerPool(pool_.get());
    throw Error(fmt::format("cannot swap in the rebuilt database: {}", e.what()));
  }
  map_ = std::make_unique<PersistentMap>(PlaceStore::open(folder, config_.store), parameters,
                                         config_.topPlaces);
  map_->setWorkerPool(pool_.get());
  tracks_.clear();
  if (view_) view_->load(*map_);
  pendingLog_.clear();
  catchingUp_ = false;
  verified_ = false;
  caughtUp_ = false;
  announce();
  requestCatchUp();
}

}  // namespace fabmap
