#include "fabmap/http_view.hpp"

#include <fmt/format.h>
#include <httplib.h>
#include <spdlog/spdlog.h>

#include <sys/resource.h>
#include <unistd.h>

#include <charconv>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <map>

#include "fabmap/types.hpp"

namespace fabmap {

extern const char* const kWebPage;  // web_page.cpp, generated from server/web/index.html

namespace {

// ---- JSON -------------------------------------------------------------------------------

// Bytes of the valid UTF-8 sequence at s[i] (1..4), or 0.
std::size_t utf8Sequence(std::string_view s, std::size_t i) {
  const auto c = static_cast<unsigned char>(s[i]);
  std::size_t n = c < 0x80           ? 1
                  : (c >> 5) == 0x6  ? 2
                  : (c >> 4) == 0xe  ? 3
                  : (c >> 3) == 0x1e ? 4
                                     : 0;
  if (n == 0 || i + n > s.size()) return 0;
  for (std::size_t k = 1; k < n; ++k)
    if ((static_cast<unsigned char>(s[i + k]) >> 6) != 0x2) return 0;
  return n;
}

// `s` with every byte that does not start a valid UTF-8 sequence replaced by U+FFFD: JSON
// and Prometheus both require UTF-8, and names come from configuration and robots.
std::string validUtf8(std::string_view s) {
  std::string out;
  out.reserve(s.size());
  for (std::size_t i = 0; i < s.size();) {
    if (const std::size_t n = utf8Sequence(s, i)) {
      out.append(s.substr(i, n));
      i += n;
    } else {
      out += "\xEF\xBF\xBD";
      ++i;
    }
  }
  return out;
}

void appendString(std::string& out, std::string_view raw) {
  const std::string s = validUtf8(raw);
  out += '"';
  for (const char c : s) {
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\r':
        out += "\\r";
        break;
      case '\t':
        out += "\\t";
        break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          out += fmt::format("\\u{:04x}", static_cast<unsigned>(static_cast<unsigned char>(c)));
        } else {
          out += c;
        }
    }
  }
  out += '"';
}

std::string number(double v) {
  return std::isfinite(v) ? fmt::format("{}", v) : std::string("null");
}

// A JSON object or array written field by field.
class JsonOut {
 public:
  explicit JsonOut(std::string& out) : out_(out) {}
  JsonOut& open(char bracket) {
    comma();
    out_ += bracket;
    first_ = true;
    return *this;
  }
  JsonOut& close(char bracket) {
    out_ += bracket;
    first_ = false;
    return *this;
  }
  JsonOut& key(std::string_view k) {
    comma();
    appendString(out_, k);
    out_ += ':';
    first_ = true;  // the value follows without a comma
    return *this;
  }
  JsonOut& str(std::string_view v) {
    comma();
    appendString(out_, v);
    return *this;
  }
  JsonOut& num(double v) { return raw(number(v)); }
  JsonOut& num(std::uint64_t v) { return raw(fmt::format("{}", v)); }
  JsonOut& num(std::uint32_t v) { return raw(fmt::format("{}", v)); }
  JsonOut& num(std::int32_t v) { return raw(fmt::format("{}", v)); }
  JsonOut& boolean(bool v) { return raw(v ? "true" : "false"); }
  JsonOut& null() { return raw("null"); }
  template <class T>
  JsonOut& field(std::string_view k, T v) {
    key(k);
    if constexpr (std::is_same_v<T, bool>) {
      return boolean(v);
    } else if constexpr (std::is_convertible_v<T, std::string_view>) {
      return str(v);
    } else if constexpr (std::is_floating_point_v<T>) {
      return num(static_cast<double>(v));
    } else if constexpr (std::is_signed_v<T>) {
      return num(static_cast<std::int32_t>(v));
    } else {
      return num(static_cast<std::uint64_t>(v));
    }
  }

 private:
  JsonOut& raw(std::string_view v) {
    comma();
    out_ += v;
    return *this;
  }
  void comma() {
    if (!first_) out_ += ',';
    first_ = false;
  }
  std::string& out_;
  bool first_ = true;
};

std::string_view robotName(const ViewSnapshot& s, std::uint32_t index) {
  return index < s.robots.size() ? std::string_view(s.robots[index].name) : "(other robots)";
}

std::string decisionName(std::uint8_t d) {
  return d == wire::kNewPlace ? "new-place" : d == wire::kLoopClosure ? "loop-closure" : "none";
}

void percentiles(JsonOut& j, std::string_view name, const Percentiles& p) {
  j.key(name).open('{');
  j.field("p50", p.p50).field("p90", p.p90).field("p99", p.p99).field("max", p.max);
  j.field("samples", p.samples).close('}');
}

// ---- Prometheus text format ---------------------------------------------------------------

std::string labelValue(std::string_view raw) {
  const std::string v = validUtf8(raw);
  std::string out;
  for (const char c : v) {
    if (c == '\\') {
      out += "\\\\";
    } else if (c == '"') {
      out += "\\\"";
    } else if (c == '\n') {
      out += "\\n";
    } else {
      out += c;
    }
  }
  return out;
}

void family(std::string& out, std::string_view name, std::string_view type, std::string_view help) {
  out += fmt::format("# HELP {} {}\n# TYPE {} {}\n", name, help, name, type);
}

// A family of one unlabelled sample.
template <class T>
void single(std::string& out, std::string_view name, std::string_view type, std::string_view help,
            T value) {
  family(out, name, type, help);
  out += fmt::format("{} {}\n", name, value);
}

void histogram(std::string& out, std::string_view name, std::string_view help,
               const LatencyHistogram& h) {
  family(out, name, "histogram", help);
  for (std::size_t i = 0; i < h.kBounds.size(); ++i)
    out += fmt::format("{}_bucket{{le=\"{}\"}} {}\n", name, h.kBounds[i], h.counts[i]);
  out += fmt::format("{}_bucket{{le=\"+Inf\"}} {}\n{}_sum {}\n{}_count {}\n", name, h.count, name,
                     number(h.sum), name, h.count);
}

// ---- limits -------------------------------------------------------------------------------

thread_local bool tOverflow = false;

// Views yield to robots: the serving threads run at the lowest priority (nice 19, which Linux
// sets per thread), so that on a busy machine a page load waits, not a likelihood pass.
void lowerThisThreadsPriority() {
  if (::setpriority(PRIO_PROCESS, static_cast<id_t>(::gettid()), 19) != 0)
    spdlog::debug("web view: could not lower a thread's priority");
}  // set while the overflow thread turns a connection away

// httplib's task queue with a bound: `served` threads, `queued` waiting connections; a
// connection beyond that is handed to one overflow thread, which answers it 503 at once.
class BoundedQueue : public httplib::TaskQueue {
 public:
  BoundedQueue(std::size_t served, std::size_t queued) : served_(served), queued_(queued) {
    for (std::size_t i = 0; i < served; ++i) threads_.emplace_back([this] { work(false); });
    threads_.emplace_back([this] { work(true); });
  }
  void enqueue(std::function<void()> fn) override {
    {
      std::unique_lock lock(mutex_);
      // Served or waiting, however far the (low-priority) threads have got.
      if (jobs_.size() + active_ < served_ + queued_) {
        jobs_.push_back(std::move(fn));
      } else {
        // Beyond kMaxOverflow the accepting thread waits: connections then stay in the
        // kernel's backlog (and are refused there), so a flood cannot exhaust descriptors.
        room_.wait(lock, [&] { return overflow_.size() < kMaxOverflow || shutdown_; });
        overflow_.push_back(std::move(fn));
      }
    }
    cond_.notify_all();
  }
  void shutdown() override {
    {
      std::lock_guard lock(mutex_);
      shutdown_ = true;
    }
    cond_.notify_all();
    room_.notify_all();
    for (auto& t : threads_) t.join();
  }

 private:
  void work(bool overflow) {
    lowerThisThreadsPriority();
    tOverflow = overflow;
    auto& jobs = overflow ? overflow_ : jobs_;
    for (;;) {
      std::function<void()> fn;
      {
        std::unique_lock lock(mutex_);
        cond_.wait(lock, [&] { return !jobs.empty() || shutdown_; });
        if (jobs.empty()) return;  // shut down, nothing left
        fn = std::move(jobs.front());
        jobs.pop_front();
        if (!overflow) ++active_;
      }
      if (overflow) room_.notify_one();
      fn();  // each job serves one connection and closes its socket
      if (!overflow) {
        std::lock_guard lock(mutex_);
        --active_;
      }
    }
  }
  static constexpr std::size_t kMaxOverflow = 256;
  std::size_t served_, queued_, active_ = 0;
  std::vector<std::thread> threads_;
  std::deque<std::function<void()>> jobs_, overflow_;
  bool shutdown_ = false;
  std::mutex mutex_;
  std::condition_variable cond_, room_;
};

void jsonError(httplib::Response& res, int status, std::string_view message) {
  std::string body;
  JsonOut j(body);
  j.open('{').field("status", static_cast<std::uint64_t>(status)).field("error", message);
  j.close('}');
  res.status = status;
  res.set_content(body, "application/json");
}

std::string reasonOf(int status) {
  switch (status) {
    case 400:
      return "bad request (malformed request line or headers, or a header over 8 KiB)";
    case 413:
      return "request body over 1 KiB: the view takes none";
    case 414:
      return "request line over 8 KiB";
    default:
      return fmt::format("HTTP status {}", status);
  }
}

// Parses a decimal id below 2^32; nullopt for anything else.
std::optional<std::uint32_t> parseId(const std::string& s) {
  if (s.empty() || s.size() > 10) return std::nullopt;
  std::uint64_t v = 0;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || end != s.data() + s.size() || v > 0xffffffffu) return std::nullopt;
  return static_cast<std::uint32_t>(v);
}

std::size_t sizeParameter(const httplib::Request& req, const char* name, std::size_t fallback,
                          std::size_t most) {
  if (!req.has_param(name)) return fallback;
  const auto v = parseId(req.get_param_value(name));
  if (!v) throw std::invalid_argument(fmt::format("'{}' must be a whole number", name));
  return std::min<std::size_t>(*v, most);
}

}  // namespace

// ---- renderings ----------------------------------------------------------------------------

std::string metricsText(const ViewSnapshot& s) {
  std::string out;
  out.reserve(4096 + 128 * s.robots.size());
  family(out, "fabmap_build_info", "gauge", "The server, its version and its model (always 1).");
  out += fmt::format("fabmap_build_info{{server=\"{}\",version=\"{}\",model=\"{}\"}} 1\n",
                     labelValue(s.server), labelValue(s.version), labelValue(s.modelId));
  single(out, "fabmap_requests_total", "counter",
         "Requests answered since the server started (error replies included).", s.replies);
  family(out, "fabmap_replies_total", "counter", "Replies written, by status.");
  for (const auto& [status, n] : s.repliesByStatus)
    out += fmt::format("fabmap_replies_total{{status=\"{}\"}} {}\n", labelValue(status), n);
  single(out, "fabmap_loop_closures_total", "counter", "Loop closures decided.", s.loopClosures);
  single(out, "fabmap_verified_loop_closures_total", "counter",
         "Loop closures that passed the geometric check.", s.verifiedLoopClosures);
  single(out, "fabmap_new_places_total", "counter", "Places made.", s.newPlaces);
  single(out, "fabmap_localizations_total", "counter", "Localize-only requests answered.",
         s.localizations);
  single(out, "fabmap_repeated_requests_total", "counter",
         "Requests seen before, answered from the database.", s.repeats);
  single(out, "fabmap_hypotheses_total", "counter", "Place hypotheses scored, over all queries.",
         s.hypotheses);
  single(out, "fabmap_bailout_survivors_total", "counter",
         "Hypotheses that survived the bail-out to an exact likelihood, over all queries.",
         s.survivors);
  single(out, "fabmap_raced_queries_total", "counter", "Queries the bail-out raced.", s.raced);
  single(out, "fabmap_places", "gauge", "Places in the map.", s.places.size());
  single(out, "fabmap_robots", "gauge", "Robots known to the server.", s.robots.size());
  single(out, "fabmap_observations", "gauge", "Map-changing observations stored.", s.observations);
  single(out, "fabmap_database_bytes", "gauge", "Size of the place database file.",
         s.databaseBytes);
  single(out, "fabmap_uptime_seconds", "gauge", "Time since the server started.",
         number(static_cast<double>(s.uptimeMs) / 1e3));
  family(out, "fabmap_queue_depth", "gauge", "Requests of a robot waiting for the worker.");
  for (const RobotView& r : s.robots)
    out += fmt::format("fabmap_queue_depth{{robot=\"{}\"}} {}\n", labelValue(r.name), r.queueDepth);
  family(out, "fabmap_robot_requests_total", "counter", "Requests answered, by robot.");
  for (const RobotView& r : s.robots)
    out += fmt::format("fabmap_robot_requests_total{{robot=\"{}\"}} {}\n", labelValue(r.name),
                       r.requests);
  histogram(out, "fabmap_update_seconds",
            "Time the filter took for one answered query (likelihoods, posterior, checks).",
            s.updateSeconds);
  histogram(out, "fabmap_server_seconds",
            "From a request's arrival to its reply being written (queueing included).",
            s.serverSeconds);
  return out;
}

std::string statusJson(const ViewSnapshot& s) {
  std::string out;
  JsonOut j(out);
  j.open('{');
  j.field("server", s.server).field("version", s.version).field("database", s.database);
  j.field("model", s.modelId).field("vocabulary_size", s.vocabularySize);
  j.field("method", s.method).field("threads", s.threads);
  j.field("uptime_ms", s.uptimeMs).field("places", s.places.size());
  j.field("loop_closure_edges", s.edges.size()).field("robots", s.robots.size());
  j.field("observations", s.observations).field("database_bytes", s.databaseBytes);
  j.field("requests", s.replies).field("loop_closures", s.loopClosures);
  j.field("verified_loop_closures", s.verifiedLoopClosures).field("new_places", s.newPlaces);
  j.field("localizations", s.localizations).field("repeats", s.repeats);
  j.field("hypotheses", s.hypotheses).field("survivors", s.survivors).field("raced", s.raced);
  j.key("replies_by_status").open('{');
  for (const auto& [status, n] : s.repliesByStatus) j.field(status, n);
  j.close('}');
  j.key("latency_ms").open('{');
  percentiles(j, "update", s.updateMs);
  percentiles(j, "server", s.serverMs);
  j.close('}');
  j.close('}');
  return out;
}

std::string robotsJson(const ViewSnapshot& s) {
  std::string out;
  JsonOut j(out);
  j.open('[');
  for (const RobotView& r : s.robots) {
    j.open('{').field("name", r.name).field("requests", r.requests).field("errors", r.errors);
    j.field("new_places", r.newPlaces).field("loop_closures", r.loopClosures);
    j.field("localizations", r.localizations).field("last_sequence", r.lastSequence);
    j.field("last_reply_uptime_ms", r.lastReplyUptimeMs).field("queue_depth", r.queueDepth);
    j.key("last_place_made");
    if (r.lastPlaceMade == kNoPlace) {
      j.null();
    } else {
      j.num(r.lastPlaceMade);
    }
    j.close('}');
  }
  j.close(']');
  return out;
}

std::optional<std::string> placeJson(const ViewSnapshot& s, std::uint32_t id) {
  if (id >= s.places.size()) return std::nullopt;
  const PlaceView& p = s.places[id];
  std::string out;
  JsonOut j(out);
  j.open('{').field("id", id).field("creator", robotName(s, p.creator));
  j.field("observations", p.observations).field("words", p.words);
  // Every loop closure that touches the place, either way: a scan of the edges, on the
  // HTTP thread (a million edges take a few milliseconds).
  j.key("loop_closures").open('[');
  for (std::size_t e = 0; e < s.edges.size(); ++e) {
    const LoopEdge& edge = s.edges[e];
    if (edge.to != id && edge.from != id) continue;
    j.open('{').field("robot", s.robots[edge.robot].name);
    if (edge.to == id) {
      j.field("direction", "revisited");
      j.key("from");
      if (edge.from == kNoPlace) {
        j.null();
      } else {
        j.num(edge.from);
      }
    } else {
      j.field("direction", "revisiting").field("to", edge.to);
    }
    j.close('}');
  }
  j.close(']').close('}');
  return out;
}

std::string recentJson(const ViewSnapshot& s, std::size_t n) {
  std::string out;
  JsonOut j(out);
  j.open('[');
  const std::size_t first = s.recent.size() > n ? s.recent.size() - n : 0;
  for (std::size_t i = first; i < s.recent.size(); ++i) {
    const ReplyView& v = s.recent[i];
    const wire::ReplyMsg& r = v.reply;
    j.open('{').field("uptime_ms", v.uptimeMs).field("robot", r.robot);
    j.field("sequence", r.sequence).field("status", wire::statusName(r.status));
    if (r.status != wire::kOk) j.field("message", r.message);
    j.field("repeated", r.repeated).field("decision", decisionName(r.decision));
    j.field("place", r.place).field("new_place_probability", r.newPlaceProbability);
    j.key("best");
    if (r.hasBest) {
      j.open('{').field("place", r.bestPlace).field("posterior", r.bestPosterior).close('}');
    } else {
      j.null();
    }
    j.key("top").open('[');
    for (const auto& t : r.top)
      j.open('{').field("place", t.place).field("posterior", t.posterior).close('}');
    j.close(']');
    j.key("search").open('{').field("hypotheses", r.hypotheses).field("survivors", r.survivors);
    j.field("raced", r.raced).field("compute_ms", r.computeMs).field("server_ms", v.serverMs);
    j.close('}');
    j.field("verifiable", r.verifiable).field("verified", r.verified);
    j.key("verification").open('[');
    for (const auto& c : r.verification) {
      j.open('{').field("place", c.place).field("correspondences", c.correspondences);
      j.field("inliers", c.inliers).field("passed", c.passed).close('}');
    }
    j.close(']').close('}');
  }
  j.close(']');
  return out;
}

std::string graphJson(const ViewSnapshot& s, std::size_t limit) {
  constexpr std::size_t kEdgesPerPlace = 4;
  const std::size_t k = s.places.size();
  const std::size_t first = k > limit ? k - limit : 0;
  std::string out;
  JsonOut j(out);
  j.open('{').field("places", k).field("first", first);
  j.key("robots").open('[');
  for (const RobotView& r : s.robots) j.str(r.name);
  j.str("(other robots)");  // the creator index of places of robots not shown
  j.close(']');
  const auto other = static_cast<std::uint32_t>(s.robots.size());
  // Nodes as [id, creator index]: compact, the page holds thousands.
  j.key("nodes").open('[');
  for (std::size_t id = first; id < k; ++id) {
    const std::uint32_t creator = s.places[id].creator;
    j.open('[')
        .num(static_cast<std::uint64_t>(id))
        .num(creator < other ? creator : other)
        .close(']');
  }
  j.close(']');
  // The newest loop closures among the shown places, at most kEdgesPerPlace per place: a
  // robot patrolling one route adds them without end.
  const std::size_t most = kEdgesPerPlace * (k - first);
  std::vector<std::size_t> shown;
  for (std::size_t e = s.edges.size(); e-- > 0 && shown.size() < most;) {
    const LoopEdge& edge = s.edges[e];
    if (edge.to < first || (edge.from != kNoPlace && edge.from < first)) continue;
    shown.push_back(e);
  }
  std::reverse(shown.begin(), shown.end());
  std::size_t loops = 0;
  j.key("edges").open('[');
  for (const std::size_t e : shown) {
    const LoopEdge& edge = s.edges[e];
    ++loops;
    // [robot index, from (null: the robot had made no place yet), to]
    j.open('[').num(edge.robot);
    if (edge.from == kNoPlace) {
      j.null();
    } else {
      j.num(edge.from);
    }
    j.num(edge.to).close(']');
  }
  j.close(']');
  j.field("loop_closures_shown", loops).field("loop_closures", s.edges.size());
  j.close('}');
  return out;
}

std::string historyJson(const ViewSnapshot& s) {
  std::string out;
  JsonOut j(out);
  j.open('{').key("robots").open('[');
  for (const RobotView& r : s.robots) j.str(r.name);
  j.close(']').key("points").open('[');
  for (const auto& h : s.history) {
    j.open('[').num(h->uptimeMs);
    for (std::uint32_t n : h->places) j.num(n);
    j.close(']');
  }
  j.close(']').close('}');
  return out;
}

bool constantTimeEqual(const std::string& a, const std::string& b) {
  // Every byte of the longer is looked at whatever differs; only the lengths leak.
  const std::size_t n = std::max(a.size(), b.size());
  unsigned diff = a.size() == b.size() ? 0u : 1u;
  for (std::size_t i = 0; i < n; ++i) {
    const auto x = i < a.size() ? static_cast<unsigned char>(a[i]) : 0u;
    const auto y = i < b.size() ? static_cast<unsigned char>(b[i]) : 0u;
    diff |= x ^ y;
  }
  return diff == 0;
}

// ---- the server ----------------------------------------------------------------------------

// Token buckets per client address (at most kClients remembered; the stalest goes first).
class HttpView::Limits {
 public:
  Limits(double rate, double burst) : rate_(rate), burst_(burst) {}
  bool admit(const std::string& client) {
    using Clock = std::chrono::steady_clock;
    const auto now = Clock::now();
    std::lock_guard lock(mutex_);
    auto it = buckets_.find(client);
    if (it == buckets_.end()) {
      if (buckets_.size() >= kClients) {
        auto stalest = buckets_.begin();
        for (auto b = buckets_.begin(); b != buckets_.end(); ++b)
          if (b->second.last < stalest->second.last) stalest = b;
        buckets_.erase(stalest);
      }
      it = buckets_.emplace(client, Bucket{burst_, now}).first;
    }
    Bucket& b = it->second;
    const double elapsed = std::chrono::duration<double>(now - b.last).count();
    b.tokens = std::min(burst_, b.tokens + elapsed * rate_);
    b.last = now;
    if (b.tokens < 1.0) return false;
    b.tokens -= 1.0;
    return true;
  }

 private:
  static constexpr std::size_t kClients = 1024;
  struct Bucket {
    double tokens;
    std::chrono::steady_clock::time_point last;
  };
  double rate_, burst_;
  std::mutex mutex_;
  std::map<std::string, Bucket> buckets_;
};

HttpView::HttpView(const HttpOptions& options, const SnapshotBox& snapshots)
    : options_(options),
      snapshots_(snapshots),
      limits_(std::make_unique<Limits>(options.ratePerSecond, options.burst)),
      server_(std::make_unique<httplib::Server>()) {
  auto& svr = *server_;
  const std::size_t served = std::max<std::size_t>(1, options_.maxConnections);
  const std::size_t queued = options_.maxQueued;
  svr.new_task_queue = [served, queued] { return new BoundedQueue(served, queued); };
  svr.set_keep_alive_max_count(1);
  // The wait for a connection's first request is the keep-alive timeout in this version
  // (5 s by default): an idle connection holds a serving thread that long.
  svr.set_keep_alive_timeout(1);
  svr.set_read_timeout(std::chrono::seconds(2));
  svr.set_write_timeout(std::chrono::seconds(2));
  svr.set_payload_max_length(1024);

  svr.set_pre_routing_handler([this](const httplib::Request& req, httplib::Response& res) {
    res.set_header("Cache-Control", "no-store");
    res.set_header("X-Content-Type-Options", "nosniff");
    if (tOverflow) {
      res.set_header("Retry-After", "1");
      jsonError(res, 503, "too many connections: retry later");
      return httplib::Server::HandlerResponse::Handled;
    }
    if (!limits_->admit(req.remote_addr)) {
      res.set_header("Retry-After", "1");
      jsonError(res, 429, "too many requests from this address: retry later");
      return httplib::Server::HandlerResponse::Handled;
    }
    if (req.method != "GET" && req.method != "HEAD") {
      res.set_header("Allow", "GET, HEAD");
      jsonError(res, 405, fmt::format("{} is not served: the view is read-only", req.method));
      return httplib::Server::HandlerResponse::Handled;
    }
    if (!options_.token.empty() && req.path != "/") {
      const std::string expected = "Bearer " + options_.token;
      if (!constantTimeEqual(req.get_header_value("Authorization"), expected)) {
        res.set_header("WWW-Authenticate", "Bearer realm=\"fabmap\"");
        jsonError(res, 401, "missing or wrong bearer token");
        return httplib::Server::HandlerResponse::Handled;
      }
    }
    if (!snapshots_.latest()) {
      jsonError(res, 503, "the map is still loading");
      return httplib::Server::HandlerResponse::Handled;
    }
    return httplib::Server::HandlerResponse::Unhandled;
  });

  auto json = [this](auto render) {
    return [this, render](const httplib::Request& req, httplib::Response& res) {
      const auto s = snapshots_.latest();
      try {
        res.set_content(render(*s, req), "application/json");
      } catch (const std::invalid_argument& e) {
        jsonError(res, 400, e.what());
      }
    };
  };
  svr.Get("/", [](const httplib::Request&, httplib::Response& res) {
    // Everything is in the page: scripts and styles inline, data from this server only.
    res.set_header("Content-Security-Policy",
                   "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; "
                   "connect-src 'self'; img-src 'self' data:; base-uri 'none'; "
                   "frame-ancestors 'none'");
    res.set_header("Referrer-Policy", "no-referrer");
    res.set_content(kWebPage, "text/html; charset=utf-8");
  });
  svr.Get("/metrics", [this](const httplib::Request&, httplib::Response& res) {
    res.set_content(metricsText(*snapshots_.latest()), "text/plain; version=0.0.4; charset=utf-8");
  });
  svr.Get("/api/status",
          json([](const ViewSnapshot& s, const httplib::Request&) { return statusJson(s); }));
  svr.Get("/api/robots",
          json([](const ViewSnapshot& s, const httplib::Request&) { return robotsJson(s); }));
  svr.Get("/api/history",
          json([](const ViewSnapshot& s, const httplib::Request&) { return historyJson(s); }));
  const std::size_t recentLimit = options_.recent;
  svr.Get("/api/recent", json([recentLimit](const ViewSnapshot& s, const httplib::Request& req) {
            return recentJson(s, sizeParameter(req, "n", 10, recentLimit));
          }));
  svr.Get("/api/graph", json([](const ViewSnapshot& s, const httplib::Request& req) {
            return graphJson(s, sizeParameter(req, "limit", 1000, 20000));
          }));
  svr.Get(R"(/api/places/([^/]*))", [this](const httplib::Request& req, httplib::Response& res) {
    const auto s = snapshots_.latest();
    const std::string text = req.matches[1];
    const auto id = parseId(text);
    if (!id) return jsonError(res, 400, "a place id is a whole number (0, 1, ...)");
    if (auto body = placeJson(*s, *id)) {
      res.set_content(*body, "application/json");
    } else {
      jsonError(res, 404, fmt::format("no place {}: the map has {} places", *id, s->places.size()));
    }
  });

  // What the library itself refuses (a bad request line, a header over its limit, a body over
  // the payload limit) still gets a JSON body.
  svr.set_error_handler([](const httplib::Request& req, httplib::Response& res) {
    if (!res.body.empty()) return;
    if (res.status == 404) {
      jsonError(res, 404, fmt::format("no such path: {}", req.path.substr(0, 200)));
    } else {
      jsonError(res, res.status, reasonOf(res.status));
    }
  });
  svr.set_exception_handler(
      [](const httplib::Request& req, httplib::Response& res, std::exception_ptr ep) {
        std::string what = "unknown error";
        try {
          std::rethrow_exception(std::move(ep));
        } catch (const std::exception& e) {
          what = e.what();
        } catch (...) {
        }
        spdlog::error("web view: {} {}: {}", req.method, req.path.substr(0, 200), what);
        jsonError(res, 500, "internal error");
      });

  if (options_.port == 0) {
    const int port = svr.bind_to_any_port(options_.address);
    if (port <= 0) throw Error(fmt::format("web view: cannot bind {}", options_.address));
    port_ = static_cast<std::uint16_t>(port);
  } else {
    if (!svr.bind_to_port(options_.address, options_.port))
      throw Error(
          fmt::format("web view: cannot bind {}:{} (in use, or not an address of this "
                      "machine)",
                      options_.address, options_.port));
    port_ = options_.port;
  }
  // The accepting thread keeps its priority: it only accepts and queues, and a connection
  // beyond the limits must reach the overflow thread's 503 at once.
  thread_ = std::thread([this] { server_->listen_after_bind(); });
  // stop() does nothing before the listener runs: wait for it, so that the destructor
  // always ends it.
  for (int i = 0; i < 5000 && !server_->is_running(); ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  spdlog::info("web view on http://{}:{}/{}", options_.address, port_,
               options_.token.empty() ? "" : " (bearer token required)");
}

HttpView::~HttpView() {
  server_->stop();
  if (thread_.joinable()) thread_.join();
}

}  // namespace fabmap
