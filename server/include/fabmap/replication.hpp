#pragma once
// A primary map server and hot standbys, over DDS itself (docs/RELIABILITY.md, "Failover").
//
// - Log shipping: the primary writes every map-changing observation it applied, in its order,
//   on fabmap_log (the observation, its features, the decision, the place, a log index, the
//   primary's term and a chain digest of the log through it). A standby applies the entries in
//   index order to its own place database with the same model (checked by model id) and so
//   holds the same map, answer for answer (the filter is deterministic; the digest checks it).
// - Catch-up: a standby that starts late, was away or sees a gap asks the primary for its log
//   from index k on (fabmap_catchup, with its digest of entry k - 1); the primary answers
//   from its database, and says where its log ends (LOG_CAUGHT_UP). A standby asks again until
//   a request is answered, so its log is always confirmed a prefix of the primary's after it
//   joins or rebuilds; it also checks the primary's announced digest against its own. A
//   standby whose log is not a prefix (a stale primary's entries that never reached anyone)
//   is told so: it swaps in a new, empty database, sets the old one aside
//   (<database>.diverged-<unix seconds>) and refills it from the primary's log. A standby whose
//   own answer to an entry differs from the primary's rebuilds once; if it differs again it
//   keeps following but never takes over, and announces that it follows no one.
// - Roles and terms: every server announces its state on fabmap_server with automatic DDS
//   liveliness of `lease`. A starting server that sees a live primary (of a term not older
//   than its own) becomes its standby; with none for a lease, the best candidate (newest
//   term, longest log, priority, name) among the servers starting and the standbys that would
//   take over becomes primary under a term above every term it has seen, stored before it
//   answers. A standby that sees its primary's liveliness lost (or nothing from it for two
//   leases) takes over the same way when it is the best live standby, once the other
//   standbys' states announced after the loss are in (a quarter lease, at most a lease; at once
//   when it is alone), and only if its log reached the primary's end since it joined (else it
//   listens like a starting server). A primary that sees a better primary (newer term; at the
//   same term, better priority or name) stops answering and rejoins as its standby; one that
//   sees any server of a newer term, or whose own process was frozen for over a lease, steps
//   down and listens again.
// - Replies: fabmap_reply has EXCLUSIVE ownership and the primary writes with strength =
//   term, so robots read the newest primary; a standby writes no reply. Robots resend
//   unanswered requests; a standby keeps the requests it saw (while standby) for two leases and
//   serves them the moment it takes over, and a repeated (robot, sequence) is answered from the
//   replicated log, so nothing is applied twice.
// - Synchronous replies (sync_replies, on by default): the primary answers a new map-changing
//   observation once a live standby of its term announces a log that holds it, so a robot is
//   never told of an observation only the primary has (a standby counts only where its
//   announced digest is the primary's; a resend's stored answer waits behind held replies).
//   With no standby in reach (following it, at most a catch-up batch behind), it answers at
//   once; when none acknowledges within a lease, it answers anyway (logged).
// Not guaranteed: with sync_replies off, or past that lease, an observation the primary
// committed and replied to, whose log sample had not reached a standby when the primary died,
// is lost with it (its robot got an answer the new primary does not hold; the old primary's
// copy is set aside when it rejoins).

#include <chrono>
#include <cstdint>
#include <string>

namespace fabmap {

enum class ReplicationRole {
  Off,      // no replication: a lone server (no fabmap_server, fabmap_log or catch-up)
  Primary,  // as Auto; it warns when it starts as another primary's standby
  Standby,  // serves only when it takes over from a primary it followed
  Auto,     // serves at start when no live primary is seen (the best candidate of those starting)
};
ReplicationRole parseReplicationRole(const std::string& name);  // "primary" | "standby" | "auto"
std::string toString(ReplicationRole role);

struct ReplicationOptions {
  ReplicationRole role = ReplicationRole::Off;
  std::int32_t priority = 0;  // 0..1000; higher wins among equals
  std::chrono::milliseconds lease{1000};
  // A primary replies to a new map-changing observation only once a live standby announces a
  // log holding it (or, with no standby following it, at once; after a lease, anyway).
  bool syncReplies = true;
  std::uint32_t catchUpBatch = 256;  // entries per catch-up answer (not in the YAML)
};

}  // namespace fabmap
