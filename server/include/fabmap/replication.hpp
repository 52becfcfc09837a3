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
//   from its database. A standby whose log is not a prefix of the primary's (a stale primary's
//   entries that never reached anyone) is told so: it sets its database aside
//   (<database>.diverged) and rebuilds from the primary's log.
// - Roles and terms: every server announces its state on fabmap_server with automatic DDS
//   liveliness of `lease`. A starting server that sees a live primary becomes its standby;
//   with none for a lease, the best candidate (newest term, longest log, priority, name)
//   becomes primary under a term above every term it has seen, stored before it answers. A
//   standby that sees its primary's liveliness lost (or nothing from it for two leases)
//   promotes itself the same way when it is the best live standby. A primary that sees a
//   better primary (newer term; at the same term, better rank) stops answering and rejoins as
//   its standby.
// - Replies: fabmap_reply has EXCLUSIVE ownership and the primary writes with strength =
//   term, so robots read the newest primary; a standby writes no reply. Robots resend
//   unanswered requests; a standby keeps the requests it saw (while standby) for two leases and
//   serves them the moment it takes over, and a repeated (robot, sequence) is answered from the
//   replicated log, so nothing is applied twice.
// Not guaranteed: an observation the primary committed and replied to, whose log sample had not
// reached a standby when the primary died, is lost with it (its robot got an answer the new
// primary does not hold; the old primary's copy is set aside when it rejoins).

#include <chrono>
#include <cstdint>
#include <string>

namespace fabmap {

enum class ReplicationRole {
  Off,      // no replication: a lone server (no fabmap_server, fabmap_log or catch-up)
  Primary,  // serves at start unless a live primary is seen
  Standby,  // serves only when it takes over from a primary it followed
  Auto,     // serves at start when no live primary is seen (the best candidate of those starting)
};
ReplicationRole parseReplicationRole(const std::string& name);  // "primary" | "standby" | "auto"
std::string toString(ReplicationRole role);

struct ReplicationOptions {
  ReplicationRole role = ReplicationRole::Off;
  std::int32_t priority = 0;  // 0..1000; higher wins among equals
  std::chrono::milliseconds lease{1000};
  std::uint32_t catchUpBatch = 256;  // entries per catch-up answer
};

}  // namespace fabmap
