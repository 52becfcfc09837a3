#include "fabmap/server_config.hpp"

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include <cctype>
#include <cmath>
#include <fstream>
#include <set>
#include <sstream>

namespace fabmap {

namespace {

namespace fs = std::filesystem;

class Reader {
 public:
  Reader(const fs::path& file) : file_(file) {}

  [[noreturn]] void fail(const std::string& key, const std::string& what) const {
    throw Error(fmt::format("server configuration '{}': {}: {}", file_.string(), key, what));
  }

  void allowOnly(const YAML::Node& map, const std::string& prefix,
                 const std::set<std::string>& keys) const {
    if (!map.IsMap()) fail(prefix.empty() ? "(top level)" : prefix, "must be a mapping");
    for (const auto& entry : map) {
      if (!entry.first.IsScalar())
        fail(prefix.empty() ? "(top level)" : prefix, "keys must be plain names");
      const std::string key = entry.first.as<std::string>();
      if (!keys.count(key))
        fail(prefix.empty() ? key : prefix + "." + key, "unknown key (misspelt?)");
    }
  }

  template <typename T>
  std::optional<T> get(const YAML::Node& map, const std::string& prefix,
                       const std::string& key) const {
    const YAML::Node node = map[key];
    if (!node) return std::nullopt;
    const std::string name = prefix.empty() ? key : prefix + "." + key;
    try {
      if constexpr (std::is_unsigned_v<T> && !std::is_same_v<T, bool>) {
        // yaml-cpp reads "-1" into an unsigned as a huge value: refuse it here.
        const auto value = node.as<long long>();
        if (value < 0) fail(name, fmt::format("must not be negative (got {})", value));
        if (static_cast<unsigned long long>(value) > std::numeric_limits<T>::max())
          fail(name, fmt::format("is too large (got {})", value));
        return static_cast<T>(value);
      } else {
        const T value = node.as<T>();
        if constexpr (std::is_floating_point_v<T>)
          if (!std::isfinite(value)) fail(name, "must be a finite number");
        return value;
      }
    } catch (const YAML::Exception&) {
      fail(name, fmt::format("'{}' is not a valid {}", node.Scalar(), typeName<T>()));
    }
  }

 private:
  template <typename T>
  static const char* typeName() {
    if constexpr (std::is_same_v<T, std::string>) return "string";
    if constexpr (std::is_floating_point_v<T>) return "number";
    if constexpr (std::is_same_v<T, bool>) return "boolean";
    return "integer";
  }
  fs::path file_;
};

ServerConfig fromDocument(const YAML::Node& root, const fs::path& file);

}  // namespace

ServerConfig loadServerConfig(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw Error(fmt::format("cannot read server configuration '{}'", file.string()));
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw Error(fmt::format("cannot read server configuration '{}'", file.string()));
  return parseServerConfig(text.str(), file);
}

ServerConfig parseServerConfig(const std::string& text, const fs::path& file) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw Error(
        fmt::format("server configuration '{}' is not valid YAML: {}", file.string(), e.what()));
  }
  if (root.IsNull()) root = YAML::Node(YAML::NodeType::Map);
  try {
    return fromDocument(root, file);
  } catch (const YAML::Exception& e) {
    // What the checks below do not name (a key that is itself a list, say) still says where.
    throw Error(fmt::format("server configuration '{}': {}", file.string(), e.what()));
  }
}

namespace {

ServerConfig fromDocument(const YAML::Node& root, const fs::path& file) {
  const Reader r(file);
  r.allowOnly(
      root, "",
      {"domain", "partition", "name", "model", "database", "durability", "batch_interval_ms",
       "status_period_ms", "top_places", "limits", "detector", "filter", "bailout", "verification",
       "threads", "http", "localize_tracks", "replication"});
  ServerConfig c;
  const fs::path base = fs::absolute(file).parent_path();
  auto path = [&](const std::string& value) {
    const fs::path p(value);
    return p.is_absolute() ? p : base / p;
  };
  if (auto v = r.get<std::uint32_t>(root, "", "domain")) {
    if (*v > 232) r.fail("domain", fmt::format("must be in [0, 232] (got {})", *v));
    c.domain = static_cast<dds_domainid_t>(*v);
  }
  if (auto v = r.get<std::string>(root, "", "partition")) {
    if (v->empty()) r.fail("partition", "must not be empty");
    c.partition = *v;
  }
  if (auto v = r.get<std::string>(root, "", "name")) c.name = *v;
  if (auto v = r.get<std::string>(root, "", "model")) c.model = path(*v);
  const auto database = r.get<std::string>(root, "", "database");
  if (!database || database->empty()) r.fail("database", "is required (the place database folder)");
  c.database = path(*database);
  if (auto v = r.get<std::string>(root, "", "durability")) {
    try {
      c.store.durability = parseDurability(*v);
    } catch (const Error& e) {
      r.fail("durability", e.what());
    }
  }
  if (auto v = r.get<std::uint32_t>(root, "", "batch_interval_ms")) {
    if (*v == 0) r.fail("batch_interval_ms", "must be at least 1");
    c.store.batchInterval = std::chrono::milliseconds(*v);
  }
  if (auto v = r.get<std::uint32_t>(root, "", "status_period_ms")) {
    if (*v < 10) r.fail("status_period_ms", fmt::format("must be at least 10 (got {})", *v));
    c.statusPeriod = std::chrono::milliseconds(*v);
  }
  if (auto v = r.get<std::uint32_t>(root, "", "threads")) {
    if (*v > 256)
      r.fail("threads", fmt::format("must be in [0, 256], 0 = every core (got {})", *v));
    c.threads = *v;
  }
  if (auto v = r.get<std::uint32_t>(root, "", "localize_tracks")) {
    if (*v > 1000000)
      r.fail("localize_tracks", fmt::format("must be at most 1000000 (got {})", *v));
    c.localizeTracks = *v;
  }
  if (auto v = r.get<std::uint32_t>(root, "", "top_places")) {
    if (*v > 32) r.fail("top_places", fmt::format("must be at most 32 (got {})", *v));
    c.topPlaces = *v;
  }
  if (const YAML::Node limits = root["limits"]) {
    r.allowOnly(limits, "limits", {"max_words", "max_features", "queue_per_robot"});
    if (auto v = r.get<std::uint32_t>(limits, "limits", "max_features")) {
      if (*v == 0 || *v > 16384)
        r.fail("limits.max_features", fmt::format("must be in [1, 16384] (got {})", *v));
      c.maxFeatures = *v;
    }
    if (auto v = r.get<std::uint32_t>(limits, "limits", "max_words")) {
      if (*v == 0 || *v > 16384)
        r.fail("limits.max_words", fmt::format("must be in [1, 16384] (got {})", *v));
      c.maxWords = *v;
    }
    if (auto v = r.get<std::uint32_t>(limits, "limits", "queue_per_robot")) {
      if (*v == 0) r.fail("limits.queue_per_robot", "must be at least 1");
      c.queuePerRobot = *v;
    }
  }
  if (const YAML::Node rep = root["replication"]) {
    r.allowOnly(rep, "replication", {"role", "priority", "lease_ms", "sync_replies"});
    // Servers name each other on the wire (string<64>): a longer name would be cut there.
    if (c.name.empty() || c.name.size() > 64)
      r.fail("name", fmt::format("a replicating server's name must be 1 to 64 bytes (got {})",
                                 c.name.size()));
    ReplicationOptions& o = c.replication;
    if (auto v = r.get<bool>(rep, "replication", "sync_replies")) o.syncReplies = *v;
    o.role = ReplicationRole::Auto;
    if (auto v = r.get<std::string>(rep, "replication", "role")) {
      try {
        o.role = parseReplicationRole(*v);
      } catch (const Error& e) {
        r.fail("replication.role", e.what());
      }
    }
    if (auto v = r.get<int>(rep, "replication", "priority")) {
      if (*v < 0 || *v > 1000)
        r.fail("replication.priority", fmt::format("must be in [0, 1000] (got {})", *v));
      o.priority = *v;
    }
    if (auto v = r.get<std::uint32_t>(rep, "replication", "lease_ms")) {
      if (*v < 100 || *v > 60000)
        r.fail("replication.lease_ms", fmt::format("must be in [100, 60000] (got {})", *v));
      o.lease = std::chrono::milliseconds(*v);
    }
  }
  if (const YAML::Node h = root["http"]) {
    r.allowOnly(h, "http",
                {"enabled", "address", "port", "token_file", "max_connections", "max_queued",
                 "rate_per_second", "burst", "recent"});
    HttpOptions& o = c.http;
    o.enabled = r.get<bool>(h, "http", "enabled").value_or(true);
    if (auto v = r.get<std::string>(h, "http", "address")) {
      if (v->empty()) r.fail("http.address", "must not be empty (127.0.0.1 keeps it on loopback)");
      o.address = *v;
    }
    if (auto v = r.get<std::uint32_t>(h, "http", "port")) {
      if (*v > 65535) r.fail("http.port", fmt::format("must be in [0, 65535] (got {})", *v));
      o.port = static_cast<std::uint16_t>(*v);
    }
    if (auto v = r.get<std::string>(h, "http", "token_file")) {
      // A file, not the YAML: the token stays out of a configuration that gets copied around.
      std::ifstream in(path(*v));
      if (!in) r.fail("http.token_file", fmt::format("cannot read '{}'", path(*v).string()));
      std::getline(in, o.token);
      while (!o.token.empty() && std::isspace(static_cast<unsigned char>(o.token.back())))
        o.token.pop_back();
      if (o.token.size() < 16)
        r.fail("http.token_file", "the token must be at least 16 characters long");
      // Characters that no URL or header decoding changes (`openssl rand -hex 24` makes one).
      for (const char ch : o.token)
        if (!std::isalnum(static_cast<unsigned char>(ch)) && ch != '-' && ch != '.' && ch != '_' &&
            ch != '~')
          r.fail("http.token_file",
                 "the token may hold letters, digits and - . _ ~ only (openssl rand -hex 24)");
    }
    if (auto v = r.get<std::uint32_t>(h, "http", "max_connections")) {
      if (*v == 0 || *v > 64)
        r.fail("http.max_connections", fmt::format("must be in [1, 64] (got {})", *v));
      o.maxConnections = *v;
    }
    if (auto v = r.get<std::uint32_t>(h, "http", "max_queued")) {
      if (*v > 4096) r.fail("http.max_queued", fmt::format("must be at most 4096 (got {})", *v));
      o.maxQueued = *v;
    }
    if (auto v = r.get<double>(h, "http", "rate_per_second")) {
      if (!(*v > 0.0 && *v <= 100000.0))
        r.fail("http.rate_per_second", fmt::format("must be in (0, 100000] (got {})", *v));
      o.ratePerSecond = *v;
    }
    if (auto v = r.get<double>(h, "http", "burst")) {
      if (!(*v >= 1.0 && *v <= 100000.0))
        r.fail("http.burst", fmt::format("must be in [1, 100000] (got {})", *v));
      o.burst = *v;
    }
    if (auto v = r.get<std::uint32_t>(h, "http", "recent")) {
      if (*v == 0 || *v > 1000)
        r.fail("http.recent", fmt::format("must be in [1, 1000] (got {})", *v));
      o.recent = *v;
    }
  }
  ParameterOverrides& p = c.parameters;
  if (const YAML::Node d = root["detector"]) {
    r.allowOnly(d, "detector", {"p_true_positive", "p_false_positive", "place_prior"});
    p.pTruePositive = r.get<double>(d, "detector", "p_true_positive");
    p.pFalsePositive = r.get<double>(d, "detector", "p_false_positive");
    p.placePrior = r.get<std::string>(d, "detector", "place_prior");
  }
  if (const YAML::Node f = root["filter"]) {
    r.allowOnly(f, "filter",
                {"method", "p_new", "motion_weight", "neighbour_bias", "loop_threshold",
                 "exclude_recent", "new_place", "samples", "samples_seed"});
    p.method = r.get<std::string>(f, "filter", "method");
    p.pNew = r.get<double>(f, "filter", "p_new");
    p.motionWeight = r.get<double>(f, "filter", "motion_weight");
    p.neighbourBias = r.get<double>(f, "filter", "neighbour_bias");
    p.loopThreshold = r.get<double>(f, "filter", "loop_threshold");
    p.excludeRecent = r.get<std::uint32_t>(f, "filter", "exclude_recent");
    p.newPlace = r.get<std::string>(f, "filter", "new_place");
    p.samples = r.get<std::uint32_t>(f, "filter", "samples");
    p.samplesSeed = r.get<std::uint64_t>(f, "filter", "samples_seed");
  }
  if (const YAML::Node b = root["bailout"]) {
    r.allowOnly(b, "bailout",
                {"epsilon", "margin", "bound", "order", "always_race", "learn_when_to_race",
                 "exact_leader_cut"});
    p.epsilon = r.get<double>(b, "bailout", "epsilon");
    p.margin = r.get<double>(b, "bailout", "margin");
    p.bound = r.get<std::string>(b, "bailout", "bound");
    p.order = r.get<std::string>(b, "bailout", "order");
    p.alwaysRace = r.get<bool>(b, "bailout", "always_race");
    p.learnWhenToRace = r.get<bool>(b, "bailout", "learn_when_to_race");
    p.exactLeaderCut = r.get<bool>(b, "bailout", "exact_leader_cut");
  }
  if (const YAML::Node v = root["verification"]) {
    r.allowOnly(v, "verification",
                {"model", "min_inliers", "top", "ransac_threshold", "consistent_min_inliers",
                 "consistent_steps", "max_false_alarms", "consistent_max_false_alarms", "gate",
                 "second_words", "tight_fit_factor", "signature_ratio", "near_past",
                 "best_of_passing", "mutual_signatures", "gate_threshold"});
    p.verify = r.get<std::string>(v, "verification", "model");
    p.minInliers = r.get<std::uint32_t>(v, "verification", "min_inliers");
    p.verifyTop = r.get<std::uint32_t>(v, "verification", "top");
    p.ransacThreshold = r.get<double>(v, "verification", "ransac_threshold");
    p.consistentMinInliers = r.get<std::uint32_t>(v, "verification", "consistent_min_inliers");
    p.consistentSteps = r.get<std::uint32_t>(v, "verification", "consistent_steps");
    p.maxFalseAlarms = r.get<double>(v, "verification", "max_false_alarms");
    p.consistentMaxFalseAlarms = r.get<double>(v, "verification", "consistent_max_false_alarms");
    p.verifyGate = r.get<std::string>(v, "verification", "gate");
    p.gateThreshold = r.get<double>(v, "verification", "gate_threshold");
    p.secondWords = r.get<bool>(v, "verification", "second_words");
    p.tightFitFactor = r.get<double>(v, "verification", "tight_fit_factor");
    p.signatureRatio = r.get<double>(v, "verification", "signature_ratio");
    p.nearPast = r.get<std::uint32_t>(v, "verification", "near_past");
    p.bestOfPassing = r.get<bool>(v, "verification", "best_of_passing");
    p.mutualSignatures = r.get<bool>(v, "verification", "mutual_signatures");
  }
  // The parameters are checked again against the model's when the server starts; checking
  // them here on defaults names a bad value before anything is opened.
  try {
    p.applyTo(ModelParameters{});
  } catch (const Error& e) {
    throw Error(fmt::format("server configuration '{}': {}", file.string(), e.what()));
  }
  return c;
}

}  // namespace

}  // namespace fabmap
