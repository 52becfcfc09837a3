#pragma once
// The map server: one PersistentMap (storage/) served over DDS (dds/).
//
// - Requests of each robot are answered in the order they arrive; every map-changing one is
//   committed to the database before its reply is written (PersistentMap).
// - Fairness: arriving requests go to a queue per robot (limits.queue_per_robot; a full
//   queue gets a `busy` reply), and the worker takes one request per robot in turn. A robot
//   that floods the server therefore delays each other robot by at most one of its own
//   requests per round. One thread suffices: the map is one shared state that every update
//   writes, and an update takes about a millisecond at 10,000 places (docs/BENCHMARKS.md),
//   against the 160 requests/s of 16 robots at 10 Hz.
// - Every malformed request gets a reply with an error status naming the problem (wrong
//   vocabulary id, word id >= V, unsorted or repeated ids, more than limits.max_words,
//   unknown mode, a map-changing request on fabmap_localize, a sequence number going back,
//   a bad robot name); nothing is changed.

#include <atomic>
#include <chrono>
#include <deque>
#include <map>
#include <memory>
#include <string>
#include <unordered_map>

#include "fabmap/dds.hpp"
#include "fabmap/http_view.hpp"
#include "fabmap/map_view.hpp"
#include "fabmap/persistent_map.hpp"
#include "fabmap/server_config.hpp"
#include "fabmap/wire.hpp"
#include "fabmap/worker_pool.hpp"

namespace fabmap {

struct ServerCounters {
  std::uint64_t requests = 0, errors = 0, repeats = 0;
};

class MapServer {
 public:
  // Opens (or creates) the map, joins the DDS domain, publishes the vocabulary and status.
  explicit MapServer(const ServerConfig& config);

  // Serves until `stop` becomes true (checked at least every 100 ms).
  void run(const std::atomic<bool>& stop);

  // Validates and answers one request now (what run() does for each). `topic` is the one it
  // came on: fabmap_localize takes localize-only requests only. A primary of a replicated
  // map writes each new map-changing observation on fabmap_log before it returns.
  wire::ReplyMsg handle(const wire::ObservationMsg& request,
                        dds::TopicKind topic = dds::TopicKind::Observation);

  const PersistentMap& map() const { return *map_; }
  const ServerCounters& counters() const { return counters_; }
  // Replication (replication.hpp): wire::kPrimary for a lone server.
  std::uint8_t role() const { return role_; }
  std::uint64_t term() const { return term_; }
  // The web view's port (the configured one, or the one chosen for port 0); 0 when it is off.
  std::uint16_t httpPort() const { return http_ ? http_->port() : 0; }

 private:
  struct Pending {
    wire::ObservationMsg request;
    dds::TopicKind topic;
    std::chrono::steady_clock::time_point received;
  };
  // Error status and message of a request that must not reach the map, or kOk.
  std::pair<std::int32_t, std::string> validate(const wire::ObservationMsg& request,
                                                dds::TopicKind topic) const;
  void enqueue(wire::ObservationMsg request, dds::TopicKind topic);
  void serveRound();
  void reply(wire::ReplyMsg reply, std::chrono::steady_clock::time_point received, bool changesMap);
  void publishStatus();
  void publishView();                   // a snapshot for the web view, when it is on
  std::uint64_t uptimeMs() const;       // since the server started
  std::uint64_t databaseBytes() const;  // of the LMDB data file; 0 when it cannot be read

  // Replication (replication.cpp; the rules are in replication.hpp).
  bool replicating() const { return config_.replication.role != ReplicationRole::Off; }
  void startReplication();
  void replicationStep();               // states, elections, the log, catch-up: once per loop
  void takeServerStates(bool stalled);  // stalled: this process did not run for a lease
  wire::ServerStateMsg ownState() const;
  void announce();
  void becomePrimary();
  void becomeStandby(const std::string& primary);
  void followLog();
  bool applyEntry(const wire::LogEntryMsg& entry);  // false: the entry was refused
  void requestCatchUp();
  void answerCatchUps();
  void rebuildDatabase();
  void publishLog(const MapAnswer& answer, const wire::ObservationMsg& request);
  void makeReplyWriter(std::uint64_t strength);
  // The best live server of `role` (nullptr: none), ranked by term, log length, priority, name.
  const wire::ServerStateMsg* bestPeer(std::uint8_t role) const;
  std::uint64_t newestTerm() const;  // of this server and every server seen

  ServerConfig config_;
  // Before map_ (the map uses it until it is destroyed), but started after it: opening the map
  // reads the database in a forked child (verifyReadable), and a process forked while other
  // threads run may inherit a lock one of them held (the sanitizers' allocator's, say).
  std::unique_ptr<WorkerPool> pool_;
  std::unique_ptr<PersistentMap> map_;
  std::uint64_t vocabularyId_ = 0;
  dds::Endpoints endpoints_;
  dds::Entity requestReader_, localizeReader_, replyWriter_, vocabularyWriter_, statusWriter_;
  dds::Entity waitset_, requestsReady_, localizeReady_;
  std::unordered_map<std::string, std::deque<Pending>> queues_;
  // Localize-only robots' filter state, in memory only (a restart starts them afresh).
  struct Tracked {
    LocalizationTrack track;
    LocalizationTrack before;  // the track ahead of lastSequence's query: a resend gets it
    std::uint64_t lastSequence = 0;
    std::uint64_t lastUsed = 0;
  };
  // The track a localize-only query of `robot` numbered `sequence` uses (nullptr: none, for
  // a sequence before the robot's last or with tracking off).
  LocalizationTrack* trackFor(const std::string& robot, std::uint64_t sequence);
  std::unordered_map<std::string, Tracked> tracks_;
  std::uint64_t trackClock_ = 0;
  std::deque<std::string> turn_;  // robots with queued requests, in serving order
  ServerCounters counters_;
  std::chrono::steady_clock::time_point started_, lastStatus_, lastView_;
  // The web view (config http): the worker records into view_ and publishes to snapshots_,
  // which http_ reads from its own threads; http_ goes first when the server is destroyed.
  std::unique_ptr<MapView> view_;
  bool viewChanged_ = false;
  SnapshotBox snapshots_;
  std::unique_ptr<HttpView> http_;

  std::uint8_t role_ = wire::kPrimary;
  std::uint64_t term_ = 0;
  std::uint64_t replyStrength_ = 0;  // of replyWriter_
  std::string following_;            // a standby's primary
  struct Peer {
    wire::ServerStateMsg state;
    bool alive = true;
    std::chrono::steady_clock::time_point seen;
  };
  std::map<std::string, Peer> peers_;
  std::unordered_map<dds_instance_handle_t, std::string> peerHandles_;
  dds::Entity serverStateWriter_, serverStateReader_, logWriter_, logReader_, catchUpWriter_,
      catchUpReader_, serverStatesReady_, logReady_, catchUpReady_;
  std::map<std::uint64_t, wire::LogEntryMsg> pendingLog_;  // received, not yet applied
  // The outstanding catch-up request: entries [catchUpFrom_, catchUpEnd_).
  bool catchingUp_ = false;
  std::uint64_t catchUpFrom_ = 0, catchUpEnd_ = 0;
  // A catch-up answer confirmed that this standby's log is a prefix of its primary's.
  bool verified_ = false;
  // The log reached the primary's end once since this standby joined or rebuilt: it may take
  // over. Cleared when an entry cannot be applied.
  bool caughtUp_ = false;
  bool mismatched_ = false, rebuiltAfterMismatch_ = false;
  // Barred: its answers differ from the primary's even after a rebuild; it never takes over
  // and announces that it follows no one (so nobody waits for it or defers to it).
  bool barred() const { return mismatches_ > 0; }
  std::chrono::steady_clock::time_point retryAfter_, lastStep_, becamePrimaryAt_;
  std::chrono::steady_clock::time_point stalledAt_;  // when this process last found itself frozen
  std::chrono::steady_clock::time_point catchUpSent_, behindSince_, listenUntil_, lastAnnounce_,
      primaryLostAt_;
  std::deque<Pending> held_;  // requests seen while not primary, served on taking over
  std::size_t heldBytes_ = 0;
  std::uint64_t applied_ = 0, mismatches_ = 0;
  void stepDown();  // a primary that sees a newer term: stops answering, listens again
  // Replies to new map-changing observations, until a live standby of this primary's term
  // announces a log that holds them (replication.syncReplies), or a lease has passed.
  struct Withheld {
    std::uint64_t index;
    wire::ReplyMsg reply;
    std::chrono::steady_clock::time_point received, since;
  };
  std::deque<Withheld> withheld_;
  void releaseWithheld();
  std::uint64_t unacknowledged_ = 0;  // replies released on the timeout
  void hold(Pending request);
};

}  // namespace fabmap
