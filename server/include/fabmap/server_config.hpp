#pragma once
// The map server's configuration file (YAML; deploy/server.yaml is a commented example).
//
//   domain: 0                  # DDS domain id
//   partition: fabmap          # DDS partition of all four topics
//   name: fabmap-server        # in the map status
//   model: model.fabmap        # needed to create the database; checked against it otherwise
//   database: map.db           # the place database folder (required)
//   durability: synced         # synced | batched
//   batch_interval_ms: 100
//   status_period_ms: 1000
//   top_places: 10             # places per reply, at most 32
//   localize_tracks: 1024      # localize-only robots tracked query to query (0 = none)
//   limits: {max_words: 8192, max_features: 2048, queue_per_robot: 64}
//   detector: {p_true_positive: 0.39, p_false_positive: 0}
//   filter: {method: bailout, p_new: 0.9, motion_weight: 0.5, neighbour_bias: 0.5,
//            loop_threshold: 0.99, exclude_recent: 10, new_place: sampling, samples: 0,
//            samples_seed: 1}
//   bailout: {epsilon: 1e-5, margin: 15, bound: auto, order: information-gain,
//             always_race: false, learn_when_to_race: true}
//   verification: {model: fundamental, min_inliers: 16, top: 10, ransac_threshold: 3,
//                  consistent_min_inliers: 10, consistent_steps: 3, max_false_alarms: 1e-3,
//                  consistent_max_false_alarms: 1, gate: revisit, gate_threshold: 1e-3,
//                  second_words: true,
//                  tight_fit_factor: 1e-3, signature_ratio: 0.6, near_past: 30,
//                  best_of_passing: true, mutual_signatures: true}
//   http: {enabled: true, address: 127.0.0.1, port: 8080, token_file: token,
//          max_connections: 4, max_queued: 32, rate_per_second: 50, burst: 100, recent: 50}
//                              # the read-only web view (http_view.hpp); off without `http`
//   replication: {role: auto, priority: 0, lease_ms: 1000, sync_replies: true}
//                              # a primary and hot standbys (replication.hpp); off without it
// Every key is optional but `database`; absent filter keys keep the model's values. An
// unknown key, a value of the wrong type or out of range is an Error naming the file and key.

#include <dds/dds.h>

#include <chrono>
#include <filesystem>
#include <optional>
#include <string>

#include "fabmap/http_view.hpp"
#include "fabmap/model_io.hpp"
#include "fabmap/place_store.hpp"
#include "fabmap/replication.hpp"

namespace fabmap {

struct ServerConfig {
  dds_domainid_t domain = 0;
  std::string partition = "fabmap";
  std::string name = "fabmap-server";
  std::filesystem::path model;     // empty: the database must exist
  std::filesystem::path database;  // required
  StoreOptions store;
  std::chrono::milliseconds statusPeriod{1000};
  std::size_t topPlaces = 10;
  // Localize-only robots whose filter state (LocalizationTrack) is kept between their queries,
  // in memory: the least recently served is dropped beyond it. 0 = every localize-only query
  // is answered on its own.
  std::size_t localizeTracks = 1024;
  std::uint32_t maxWords = 8192;
  // Per observation. Real clients send the vocabulary's feature count (500 by default); the
  // limit bounds what one request can make the geometric check cost.
  std::uint32_t maxFeatures = 2048;
  std::size_t queuePerRobot = 64;
  // Threads of the likelihood pass (exact, or the bail-out's postings walks) and of a
  // request's geometric checks when every candidate is checked, the worker's included
  // (0 = every core).
  unsigned threads = 0;
  ParameterOverrides parameters;
  HttpOptions http;                // off unless the file has an `http` section
  ReplicationOptions replication;  // off unless the file has a `replication` section
};

// Relative paths in the file are taken relative to the file's folder.
ServerConfig loadServerConfig(const std::filesystem::path& file);
// The same from the file's text; `file` names it in messages and anchors relative paths.
ServerConfig parseServerConfig(const std::string& text, const std::filesystem::path& file);

}  // namespace fabmap
