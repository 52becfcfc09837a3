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
threads: 0                # threads of the exact likelihood pass (0 = every core)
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
  loop_threshold: 0.99
  exclude_recent: 10
  new_place: sampling     # sampling | mean-field
bailout:
  epsilon: 1.0e-5
  margin: 15
  bound: auto             # bennett | hoeffding | auto
  order: information-gain
