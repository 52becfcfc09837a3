# fabmap serve --config deploy/server.yaml
# Relative paths are taken from this file's folder. Every key but `database` is optional.
domain: 0                 # DDS domain id (robots use the same: fabmap stream --domain)
partition: fabmap         # DDS partition of the four topics
name: fabmap-server       # shown in the map status
model: ../out/demo/model.fabmap   # creates the database when there is none; checked otherwise
database: ../out/map.db   # the place database (LMDB folder)
durability: synced        # synced: fsync per observation; batched: fsync every batch_interval_ms
batch_interval_ms: 100
status_period_ms: 1000    # MapStatus on fabmap_status
top_places: 10            # places per reply (at most 32)
localize_tracks: 1024     # localize-only robots whose belief carries to their next query, in
                          # memory (the least recently served dropped beyond); 0 = none
threads: 0                # threads of the likelihood pass and the checks (0 = every core)
limits:
  max_words: 8192         # words per observation (wire bound 16384)
  queue_per_robot: 64     # requests waiting per robot; beyond, the reply is `busy`
detector:
  p_true_positive: 0.39
  p_false_positive: 0
filter:                   # absent keys keep the model's values
  method: bailout         # dense | full | bailout
  p_new: 0.9
  motion_weight: 0.5
  neighbour_bias: 0.5
  loop_threshold: 0.99    # without verification (with it: verification.gate_threshold, or
                          # this for models trained before session 27)
  exclude_recent: 10
  new_place: sampling     # sampling | mean-field
bailout:
  epsilon: 1.0e-5
  margin: 15
  bound: auto             # bennett | hoeffding | auto
  order: information-gain
  learn_when_to_race: true  # false: race whenever the postings could pay, without the cost model
  exact_leader_cut: true    # false: Bennett's two-hypothesis cut alone (before session 32)
# Geometric verification of loop closures; absent keys keep the model's values (README).
# verification:
#   model: fundamental        # fundamental | homography | off
#   min_inliers: 16
#   top: 10                   # candidates tried, best posterior first (older models: 5)
#   gate: revisit             # the posterior that must reach gate_threshold: a revisit's
#                             # (candidates = the candidates' own share, as older models)
#   gate_threshold: 0.001     # candidates checked from this posterior on; 0 = the filter's
#                             # loop_threshold (older models), not "always" (use 1e-12)
#   ransac_threshold: 3       # pixels
#   consistent_min_inliers: 10  # a candidate continuing a loop closure of the robot's last
#   consistent_steps: 3         # 3 observations, within 3 places of it (0 = none)
#   max_false_alarms: 0.001     # a fresh loop closure needs more inliers than chance gives
#                               # its correspondences (a contrario; 0 = a fixed bar only)
#   consistent_max_false_alarms: 1  # the same for a continued loop closure: its fewer
#                               # inliers must still be above chance (0 = consistent_min_inliers only)
#   second_words: true        # correspondences also through each feature's second-nearest
#                             # word (robots send it since session 24; older models: false)
#   tight_fit_factor: 0.001   # inliers fitting well within ransac_threshold pass with fewer
#                             # of them, at this factor of the bar's false alarms (0 = none)
#   signature_ratio: 0.6      # features carrying descriptor signatures (robots send them since
#                             # session 26) pair by nearest signature, ratio-tested (0 = by words)
#   near_past: 30             # candidates of the robot's last 30 observations: by words alone
#   best_of_passing: true     # every candidate checked; the loop closes with the best passing one
#   mutual_signatures: true   # a signature correspondence only when no other query feature is
#                             # nearer to its stored one (older models: false)
# The read-only web view and Prometheus metrics (docs/WEB.md); off without this section.
# http:
#   address: 127.0.0.1      # keep it on loopback; TLS termination in front for anything else
#   port: 8080              # 0: any free port (the log says which)
#   token_file: web-token   # optional: the bearer token, >= 16 of A-Z a-z 0-9 - . _ ~
#   max_connections: 4      # requests served at once; max_queued more wait, then 503
#   max_queued: 32
#   rate_per_second: 50     # per client address (token bucket of `burst`); beyond, 429
#   burst: 100
#   recent: 50              # replies kept for /api/recent and the page
# A primary and hot standbys (docs/RELIABILITY.md, "Failover"); off without this section.
# Give every server of the partition its own `name` and database.
# replication:
#   role: auto              # primary | standby | auto (primary/auto: may serve at start when no
#                           # live primary is seen for a lease; standby: only takes over)
#   priority: 0             # 0..1000: higher wins among servers of the same term and log
#   lease_ms: 1000          # DDS liveliness lease: a standby takes over within about this
#   sync_replies: true      # reply to a new observation once a standby holds it (at once with
#                           # no standby; after a lease anyway)
