// fabmap bench-service: the service under load. Builds a map of K places (seeded synthetic
// world), starts the real `fabmap serve` on it as a child process, then for each robot count
// runs that many clients (each its own DDS participant) at a fixed rate and measures the
// round trip, the server's time, the filter's compute time, and the DDS overhead alone
// (round trip minus the server's time). Needs CYCLONEDDS_URI (loopback only).
// --web-poll 0,10 runs each robot count twice: once with the server's web view unpolled,
// once with a viewer loading what the page loads (status, robots, recent, history, graph)
// that many times a second, over HTTP on loopback.

#include <arpa/inet.h>
#include <fmt/format.h>
#include <httplib.h>
#include <netinet/in.h>
#include <signal.h>
#include <spdlog/spdlog.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <mutex>
#include <random>
#include <thread>

#include "bench_world.hpp"
#include "commands.hpp"
#include "fabmap/chow_liu_tree.hpp"
#include "fabmap/map_client.hpp"
#include "fabmap/persistent_map.hpp"
#include "fabmap/synthetic.hpp"
#include "statistics.hpp"

namespace fabmap::cli {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

struct ServiceBenchOptions {
  std::vector<std::uint32_t> robots = {1, 4, 16};
  std::uint32_t places = 10000, vocabularySize = 10000, training = 5000, samples = 2000;
  double words = 300, rate = 10, seconds = 20;
  std::uint32_t domain = 30;
  std::string dir = "out/bench-service", method = "bailout";
  std::uint64_t seed = 1;
  bool features = false;  // send features with every observation (geometric verification)
  std::vector<double> webPoll = {0};  // page loads per second of a viewer, per setting
};

// A loopback port nobody listens on now.
std::uint16_t freeLoopbackPort() {
  const int s = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t n = sizeof a;
  const bool ok = s >= 0 && ::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0 &&
                  ::getsockname(s, reinterpret_cast<sockaddr*>(&a), &n) == 0;
  if (s >= 0) ::close(s);
  if (!ok) throw Error("no free loopback port for the web view");
  return ntohs(a.sin_port);
}

// A viewer with the page open: every period, the requests one refresh of the page makes.
class WebPoller {
 public:
  WebPoller(std::uint16_t port, double hz) : port_(port), hz_(hz) {
    if (hz_ > 0) thread_ = std::thread([this] { poll(); });
  }
  ~WebPoller() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }
  std::size_t requests() const { return requests_; }
  std::size_t failures() const { return failures_; }

 private:
  void poll() {
    const auto period =
        std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / hz_));
    auto next = Clock::now();
    while (!stop_) {
      std::this_thread::sleep_until(next);
      next += period;
      for (const char* path : {"/api/status", "/api/robots", "/api/recent?n=10", "/api/history",
                               "/api/graph?limit=1000"}) {
        httplib::Client c("127.0.0.1", port_);
        const auto r = c.Get(path);
        ++requests_;
        failures_ += !r || r->status != 200;
      }
    }
  }
  std::uint16_t port_;
  double hz_;
  std::atomic<bool> stop_{false};
  std::atomic<std::size_t> requests_{0}, failures_{0};
  std::thread thread_;
};

// Synthetic features of an observation: every word sits at a fixed place of a 640 x 480
// "scene" (a hash of its id), seen with 1 px of noise; a third of them land anywhere
// instead (outliers). A revisit then passes the check as a real one does (most of its
// shared words agree); the positions say nothing about which place it is. Each feature also
// carries a second word (another word of the vocabulary, fixed per word), as a robot's client
// sends: where words alone fail, the check runs again with them. And a signature: its word's own
// 128 bits (a hash of the id) with 8 of them flipped at random, so that signatures pair the
// features words would, at the cost of the matching a robot's real features take.
ObservationFeatures syntheticFeatures(const Observation& z, std::uint64_t seed,
                                      std::uint32_t vocabularySize) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> noise(0.0f, 1.0f);
  std::uniform_real_distribution<float> x(0.0f, 639.0f), y(0.0f, 479.0f);
  std::bernoulli_distribution outlier(1.0 / 3.0);
  ObservationFeatures f{640, 480, {}};
  for (WordId q : z) {
    const std::uint64_t h = (q + 1) * 0x9E3779B97F4A7C15ull;
    float px = static_cast<float>(h % 600) + 20.0f + noise(rng);
    float py = static_cast<float>((h >> 20) % 440) + 20.0f + noise(rng);
    if (outlier(rng)) px = x(rng), py = y(rng);
    const WordId second = static_cast<WordId>((q + 1 + (h >> 40) % 97) % vocabularySize);
    Signature signature{h ^ 0xD1B54A32D192ED03ull, (h >> 7) * 0xABC98388FB8FAC03ull};
    for (int flip = 0; flip < 8; ++flip) {
      const unsigned bit = static_cast<unsigned>(rng() % 128);
      signature[bit / 64] ^= std::uint64_t{1} << (bit % 64);
    }
    f.features.push_back({q, px, py, second == q ? kNoWord : second, signature});
  }
  f.hasSignatures = true;
  return f;
}

void buildMap(const World& world, const Model& model, const fs::path& db, bool features) {
  fs::remove_all(db);
  StoreOptions batched;
  batched.durability = Durability::Batched;
  auto store = PlaceStore::create(db, model, batched);
  std::vector<MapChange> batch;
  for (PlaceId id = 0; id < world.map.size(); ++id) {
    batch.push_back(newPlaceChange("surveyor", id, world.map[id], id));
    if (features)
      batch.back().observation.features =
          syntheticFeatures(world.map[id], ~id, model.vocabularySize());
    if (batch.size() == 1000 || id + 1 == world.map.size()) {
      store->commit(batch);
      batch.clear();
    }
  }
}

struct Sample {
  double rtt, server, compute;
};

void run(const ServiceBenchOptions& o) {
  const char* uri = std::getenv("CYCLONEDDS_URI");
  if (uri == nullptr || std::string(uri).empty())
    throw Error(
        "set CYCLONEDDS_URI to a loopback configuration first (file://$PWD/deploy/"
        "cyclonedds-loopback.xml): the benchmark must not send beyond this machine");
  const std::uint32_t maxRobots = *std::max_element(o.robots.begin(), o.robots.end());
  WorldOptions w;
  w.vocabularySize = o.vocabularySize;
  w.wordsPerObservation = o.words;
  w.training = o.training;
  w.places = o.places;
  w.queries = static_cast<std::uint32_t>(std::max(1.0, o.rate * o.seconds * 2));
  w.seed = o.seed;
  spdlog::info("making the world and its map of {} places", o.places);
  const World world = makeWorld(w);
  const Model model = worldModel(world, o.vocabularySize, o.samples,
                                 parseLikelihoodMethod(o.method), "bench-service synthetic world");
  const fs::path dir = fs::absolute(o.dir);
  fs::create_directories(dir);
  buildMap(world, model, dir / "map.db", o.features);
  const bool web =
      std::any_of(o.webPoll.begin(), o.webPoll.end(), [](double hz) { return hz > 0; });
  const std::uint16_t webPort = web ? freeLoopbackPort() : 0;
  {
    std::ofstream config(dir / "server.yaml");
    config << "domain: " << o.domain << "\ndatabase: map.db\nname: bench-server\n";
    // The viewer's 5 requests a refresh stay under the rate limit.
    if (web) config << "http: {port: " << webPort << ", rate_per_second: 10000, burst: 10000}\n";
  }
  const pid_t server = ::fork();
  if (server == 0) {
    const std::string config = (dir / "server.yaml").string();
    ::execl("/proc/self/exe", "fabmap", "--log-level", "warn", "serve", "--config", config.c_str(),
            nullptr);
    ::_exit(127);
  }
  auto stopServer = [&] {
    ::kill(server, SIGTERM);
    int status = 0;
    ::waitpid(server, &status, 0);
  };
  try {
    fmt::print(
        "## Service under load: map of {} places (V = {}, ~{} words, {} sampling places, "
        "method {}, {}), {} Hz per robot, {} s per setting, Cyclone DDS on loopback\n\n",
        o.places, o.vocabularySize, o.words, o.samples, o.method,
        o.features ? "features on the wire, verified" : "words only", o.rate, o.seconds);
    fmt::print(
        "| robots | {}requests | lost | error replies | resends | round trip median ms | p99 ms | "
        "server median "
        "ms | compute median ms | DDS overhead median ms | p99 ms | map places after |\n"
        "|---|{}---|---|---|---|---|---|---|---|---|---|---|\n",
        web ? "page loads/s (HTTP requests, failed) | " : "", web ? "---|" : "");
    std::uint64_t sequenceBase = 0;
    for (std::uint32_t n : o.robots)
      for (double pollHz : o.webPoll) {
        std::vector<std::unique_ptr<MapClient>> clients;
        for (std::uint32_t i = 0; i < n; ++i) {
          ClientOptions c;
          c.domain = static_cast<dds_domainid_t>(o.domain);
          c.robot = fmt::format("robot-{}", i);
          c.timeout = std::chrono::milliseconds(2000);
          c.attempts = 3;
          clients.push_back(std::make_unique<MapClient>(c));
        }
        for (auto& c : clients) c->waitForServer(std::chrono::seconds(60));
        std::mutex mutex;
        std::vector<Sample> samples;
        std::vector<double> overhead;
        std::size_t lost = 0, errors = 0, sent = 0, resendsBefore = 0, places = 0;
        for (auto& c : clients) resendsBefore += c->resends();
        const auto count = static_cast<std::size_t>(o.rate * o.seconds);
        const auto period = std::chrono::duration<double>(1.0 / o.rate);
        std::vector<std::thread> threads;
        const auto start = Clock::now() + std::chrono::milliseconds(200);
        std::optional<WebPoller> poller;
        if (pollHz > 0) poller.emplace(webPort, pollHz);
        for (std::uint32_t i = 0; i < n; ++i) {
          threads.emplace_back([&, i] {
            // Robots are spread over the period so that they do not all arrive at once.
            auto next = start + std::chrono::duration_cast<Clock::duration>(period * i / n);
            for (std::size_t k = 0; k < count; ++k) {
              std::this_thread::sleep_until(next);
              next += std::chrono::duration_cast<Clock::duration>(period);
              const std::size_t index = (k * maxRobots + i) % world.queries.size();
              Vocabulary::ImageWords image;
              image.words = world.queries[index];
              if (o.features)
                image.features = syntheticFeatures(image.words, index, o.vocabularySize);
              const auto t0 = Clock::now();
              try {
                const wire::ReplyMsg r = clients[i]->query(sequenceBase + k, image);
                const double rtt =
                    std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
                std::lock_guard lock(mutex);
                ++sent;
                if (r.status != wire::kOk) {
                  ++errors;
                  continue;
                }
                samples.push_back({rtt, r.serverMs, r.computeMs});
                overhead.push_back(rtt - r.serverMs);
                places = std::max<std::size_t>(places, r.mapPlaces);
              } catch (const Error&) {
                std::lock_guard lock(mutex);
                ++sent;
                ++lost;
              }
            }
          });
        }
        for (auto& t : threads) t.join();
        std::string webColumn;
        if (web) {
          webColumn =
              poller ? fmt::format("{} ({}, {}) | ", pollHz, poller->requests(), poller->failures())
                     : "0 | ";
          poller.reset();
        }
        std::size_t resends = 0;
        for (auto& c : clients) resends += c->resends();
        std::vector<double> rtt, serverMs, compute;
        for (const auto& s : samples) {
          rtt.push_back(s.rtt);
          serverMs.push_back(s.server);
          compute.push_back(s.compute);
        }
        fmt::print(
            "| {} | {}{} | {} | {} | {} | {:.3f} | {:.3f} | {:.3f} | {:.3f} | {:.3f} | {:.3f} | {} "
            "|\n",
            n, webColumn, sent, lost, errors, resends - resendsBefore, quantile(rtt, 0.5),
            quantile(rtt, 0.99), quantile(serverMs, 0.5), quantile(compute, 0.5),
            quantile(overhead, 0.5), quantile(overhead, 0.99), places);
        std::fflush(stdout);
        sequenceBase += count;
      }
    fmt::print("\n");
  } catch (...) {
    stopServer();
    throw;
  }
  stopServer();
}

}  // namespace

void addBenchServiceCommand(CLI::App& app) {
  auto o = std::make_shared<ServiceBenchOptions>();
  auto* c = app.add_subcommand("bench-service",
                               "the service under load: round trip with 1, 4, 16 robots at 10 Hz");
  c->add_option("--robots", o->robots, "robot counts")->delimiter(',')->capture_default_str();
  c->add_option("--places", o->places, "places in the map at start")->capture_default_str();
  c->add_option("--rate", o->rate, "requests per second per robot")->capture_default_str();
  c->add_option("--seconds", o->seconds, "duration of each setting")->capture_default_str();
  c->add_option("--domain", o->domain, "DDS domain id")->capture_default_str();
  c->add_option("--dir", o->dir, "folder for the map and the server configuration")
      ->capture_default_str();
  c->add_option("--method", o->method, "likelihood method of the server")
      ->check(CLI::IsMember({"full", "bailout"}))
      ->capture_default_str();
  c->add_option("--vocab-size", o->vocabularySize, "V")->capture_default_str();
  c->add_option("--words", o->words, "mean words per observation")->capture_default_str();
  c->add_flag("--features", o->features,
              "synthetic features with every observation, the map's too: requests carry them on "
              "the wire and loop closures are verified geometrically");
  c->add_option("--web-poll", o->webPoll,
                "page loads per second of a web viewer, one setting each (0 = none; any other "
                "turns the server's web view on)")
      ->delimiter(',')
      ->check(CLI::Range(0.0, 100.0))
      ->capture_default_str();
  c->callback([o] { run(*o); });
}

}  // namespace fabmap::cli
