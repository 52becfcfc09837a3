// The web view of the real `fabmap serve` process (http: in its YAML) while two robots stream
// to it over loopback DDS through MapClient: /metrics checked by Prometheus' own parser
// (promtool) against the replies the robots got, the JSON API, bad HTTP input, and the page
// rendered by headless Chromium (its graph counted from the DOM, a screenshot saved).

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <httplib.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <regex>
#include <thread>

#include "fabmap/map_client.hpp"
#include "server_process.hpp"
#include "store_support.hpp"

namespace fabmap {
namespace {

constexpr dds_domainid_t kDomain = 26;
const std::string kToken = "web-view-test-token-0123456789";

std::uint16_t freePort() {
  const int s = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  ::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t n = sizeof a;
  ::getsockname(s, reinterpret_cast<sockaddr*>(&a), &n);
  ::close(s);
  return ntohs(a.sin_port);
}

// The whole output of a shell command, and its exit status.
std::pair<int, std::string> run(const std::string& command) {
  std::string out;
  FILE* p = ::popen((command + " 2>&1").c_str(), "r");
  if (!p) return {-1, "popen failed"};
  char buffer[4096];
  while (std::size_t n = std::fread(buffer, 1, sizeof buffer, p)) out.append(buffer, n);
  const int status = ::pclose(p);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

// A number field of a flat JSON text ("key":123), or -1.
long long jsonNumber(const std::string& json, const std::string& key) {
  std::smatch m;
  if (!std::regex_search(json, m, std::regex("\"" + key + "\":(-?[0-9]+)"))) return -1;
  return std::stoll(m[1]);
}

// A sample of the Prometheus text (`name` with its labels as written), or -1.
double metric(const std::string& text, const std::string& name) {
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    if (line.rfind(name + " ", 0) == 0) return std::stod(line.substr(name.size() + 1));
  }
  return -1;
}

// A TCP connection to the view that sends nothing (it holds a serving thread until the
// server's read timeout, or until closed).
int idleConnection(std::uint16_t port) {
  const int s = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(port);
  EXPECT_EQ(::connect(s, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  return s;
}

// Matches of `pattern` in `text`.
std::ptrdiff_t occurrences(const std::string& text, const std::string& pattern) {
  const std::regex re(pattern);
  return std::distance(std::sregex_iterator(text.begin(), text.end(), re), std::sregex_iterator());
}

struct Tally {
  std::uint64_t ok = 0, newPlaces = 0, loopClosures = 0, errors = 0;
};

class WebViewTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    world_ = new testing::StoreWorld(testing::storeWorld());
    dir_ = testing::freshFolder("web-view");
    std::filesystem::create_directories(dir_);
    saveModel(world_->model, dir_ / "model.fabmap");
    std::ofstream(dir_ / "token") << kToken << "\n";
    port_ = freePort();
    std::ofstream(dir_ / "server.yaml")
        << "domain: " << kDomain << "\nmodel: model.fabmap\ndatabase: map.db\n"
        << "status_period_ms: 100\n"
        << "http: {port: " << port_ << ", token_file: token, rate_per_second: 100, burst: 200}\n";
    server_ = new testing::ServerProcess(dir_ / "server.yaml");
    startServer();
  }
  static void TearDownTestSuite() {
    stopServer();
    delete server_;
    delete world_;
  }

  static void startServer() {
    server_->start();
    // Ready when the view answers (it starts after the map has loaded).
    for (int i = 0; i < 300; ++i) {
      if (auto r = get("/api/status"); r && r->status == 200) return;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    FAIL() << "the web view did not answer on port " << port_;
  }
  static void stopServer() {
    const int status = server_->stop(SIGTERM);
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0)
        << "the server did not stop cleanly on SIGTERM (status " << status << ")";
  }

  static httplib::Result get(const std::string& path, const std::string& token = kToken) {
    httplib::Client c("127.0.0.1", port_);
    c.set_connection_timeout(std::chrono::seconds(2));
    c.set_read_timeout(std::chrono::seconds(5));
    httplib::Headers h;
    if (!token.empty()) h.emplace("Authorization", "Bearer " + token);
    return c.Get(path, h);
  }

  static std::string body(const std::string& path) {
    auto r = get(path);
    EXPECT_TRUE(r) << path << ": " << (r ? "" : httplib::to_string(r.error()));
    if (!r) return {};
    EXPECT_EQ(r->status, 200) << path << ": " << r->body;
    return r->body;
  }

  // Two robots at once, as fast as replies come: `bravo` walks the stream `alpha` walks,
  // started later, so that it closes loops on alpha's places.
  static Tally streamTwoRobots(std::uint64_t n) {
    Tally tally;
    std::mutex mutex;
    auto robot = [&](const std::string& name, std::chrono::milliseconds delay) {
      ClientOptions o;
      o.domain = kDomain;
      o.robot = name;
      o.timeout = std::chrono::milliseconds(2000);
      MapClient c(o);
      c.waitForServer(std::chrono::seconds(30));
      std::this_thread::sleep_for(delay);
      for (std::uint64_t s = 0; s < n; ++s) {
        const wire::ReplyMsg r = c.query(s, world_->stream[s]);
        std::lock_guard lock(mutex);
        if (r.status != wire::kOk) {
          ++tally.errors;
          ADD_FAILURE() << name << " " << s << ": " << r.message;
          continue;
        }
        ++tally.ok;
        tally.newPlaces += r.decision == wire::kNewPlace;
        tally.loopClosures += r.decision == wire::kLoopClosure;
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
      }
    };
    std::thread a(robot, "alpha", std::chrono::milliseconds(0));
    std::thread b(robot, "bravo", std::chrono::milliseconds(600));
    a.join();
    b.join();
    return tally;
  }

  // Waits until the view has published every reply (the worker publishes every 100 ms).
  static std::string statusAfter(std::uint64_t replies) {
    std::string s;
    for (int i = 0; i < 50; ++i) {
      s = body("/api/status");
      if (jsonNumber(s, "requests") >= static_cast<long long>(replies)) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return s;
  }

  static testing::StoreWorld* world_;
  static std::filesystem::path dir_;
  static testing::ServerProcess* server_;
  static std::uint16_t port_;
};

testing::StoreWorld* WebViewTest::world_ = nullptr;
std::filesystem::path WebViewTest::dir_;
testing::ServerProcess* WebViewTest::server_ = nullptr;
std::uint16_t WebViewTest::port_ = 0;

TEST_F(WebViewTest, MetricsAndApiAgreeWithTheRepliesTheRobotsGot) {
  const Tally t = streamTwoRobots(120);
  ASSERT_EQ(t.errors, 0u);
  ASSERT_GT(t.loopClosures, 20u) << "the world should make the robots close loops";
  const std::string status = statusAfter(t.ok);
  EXPECT_EQ(jsonNumber(status, "requests"), static_cast<long long>(t.ok)) << status;
  EXPECT_EQ(jsonNumber(status, "places"), static_cast<long long>(t.newPlaces)) << status;
  EXPECT_EQ(jsonNumber(status, "new_places"), static_cast<long long>(t.newPlaces));
  EXPECT_EQ(jsonNumber(status, "loop_closures"), static_cast<long long>(t.loopClosures));
  EXPECT_EQ(jsonNumber(status, "loop_closure_edges"), static_cast<long long>(t.loopClosures));
  EXPECT_EQ(jsonNumber(status, "robots"), 2);

  const std::string metrics = body("/metrics");
  // Prometheus' own parser and linter.
  const auto file = dir_ / "metrics.txt";
  std::ofstream(file) << metrics;
  const auto [rc, out] = run("promtool check metrics < '" + file.string() + "'");
  EXPECT_EQ(rc, 0) << "promtool check metrics: " << out;
  EXPECT_EQ(metric(metrics, "fabmap_requests_total"), static_cast<double>(t.ok));
  EXPECT_EQ(metric(metrics, "fabmap_replies_total{status=\"ok\"}"), static_cast<double>(t.ok));
  EXPECT_EQ(metric(metrics, "fabmap_loop_closures_total"), static_cast<double>(t.loopClosures));
  EXPECT_EQ(metric(metrics, "fabmap_new_places_total"), static_cast<double>(t.newPlaces));
  EXPECT_EQ(metric(metrics, "fabmap_places"), static_cast<double>(t.newPlaces));
  EXPECT_EQ(metric(metrics, "fabmap_robots"), 2.0);
  EXPECT_EQ(metric(metrics, "fabmap_update_seconds_count"), static_cast<double>(t.ok));
  EXPECT_EQ(metric(metrics, "fabmap_server_seconds_count"), static_cast<double>(t.ok));
  EXPECT_EQ(metric(metrics, "fabmap_queue_depth{robot=\"alpha\"}"), 0.0);
  EXPECT_GT(metric(metrics, "fabmap_database_bytes"), 0.0);
  EXPECT_EQ(metric(metrics, "fabmap_robot_requests_total{robot=\"alpha\"}") +
                metric(metrics, "fabmap_robot_requests_total{robot=\"bravo\"}"),
            static_cast<double>(t.ok));

  const std::string robots = body("/api/robots");
  EXPECT_NE(robots.find("\"name\":\"alpha\",\"requests\":120"), std::string::npos) << robots;
  EXPECT_NE(robots.find("\"name\":\"bravo\",\"requests\":120"), std::string::npos) << robots;

  // Some place of alpha's that bravo came back to.
  const std::string graph = body("/api/graph?limit=100000");
  std::smatch m;
  ASSERT_TRUE(std::regex_search(graph, m, std::regex("\\[1,[0-9]+,([0-9]+)\\]"))) << graph;
  const std::string place = body("/api/places/" + m[1].str());
  EXPECT_NE(place.find("\"direction\":\"revisited\""), std::string::npos) << place;
  EXPECT_NE(place.find("\"robot\":\"bravo\""), std::string::npos) << place;
  EXPECT_GE(jsonNumber(place, "observations"), 2) << place;
  EXPECT_GT(jsonNumber(place, "words"), 0) << place;

  const std::string recent = body("/api/recent?n=5");
  EXPECT_EQ(occurrences(recent, "\"sequence\":"), 5) << recent;
  EXPECT_NE(recent.find("\"new_place_probability\""), std::string::npos) << recent;
  EXPECT_NE(body("/api/history").find("\"robots\":[\"alpha\",\"bravo\"]"), std::string::npos);
}

TEST_F(WebViewTest, BadRequestsGetJsonErrorsWhileTheRobotsAreServed) {
  std::atomic<bool> done{false};
  Tally t;
  std::thread robots([&] {
    t = streamTwoRobots(60);
    done = true;
  });
  auto expectError = [](const httplib::Result& r, int status, const std::string& text) {
    ASSERT_TRUE(r) << httplib::to_string(r.error());
    EXPECT_EQ(r->status, status) << r->body;
    EXPECT_EQ(r->get_header_value("Content-Type"), "application/json");
    EXPECT_NE(r->body.find("\"error\":"), std::string::npos) << r->body;
    EXPECT_NE(r->body.find(text), std::string::npos) << r->body;
  };
  int rounds = 0;
  while (!done || rounds == 0) {
    ++rounds;
    if (rounds == 1) {
      // 4 connections being served (the default max_connections) and 32 waiting
      // (max_queued), all idle: the next one is turned away at once, not left to wait.
      // Timing on a loaded machine can let the probe in ahead of an idle connection (then it
      // waits for read timeouts instead): the flood is tried up to three times.
      bool turnedAway = false;
      for (int attempt = 0; attempt < 3 && !turnedAway; ++attempt) {
        std::vector<int> idle;
        // One at a time, so that the server accepts them in this order (its listen backlog
        // is 5: connections completed beyond it would be accepted in any order).
        for (int i = 0; i < 4 + 32; ++i) {
          idle.push_back(idleConnection(port_));
          std::this_thread::sleep_for(std::chrono::milliseconds(10));
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(500));
        const auto start = std::chrono::steady_clock::now();
        const auto r = get("/api/status");
        turnedAway = r && r->status == 503 &&
                     r->body.find("too many connections") != std::string::npos &&
                     std::chrono::steady_clock::now() - start < std::chrono::seconds(1);
        for (int fd : idle) ::close(fd);
        // Served again once the serving threads have seen the idle connections close.
        int status = 0;
        for (int i = 0; i < 100 && status != 200; ++i) {
          if (auto again = get("/api/status")) status = again->status;
          if (status != 200) std::this_thread::sleep_for(std::chrono::milliseconds(100));
        }
        EXPECT_EQ(status, 200) << "the view did not recover from the connection flood";
      }
      EXPECT_TRUE(turnedAway) << "a connection beyond max_connections + max_queued waited";
    }
    expectError(get("/no/such/path"), 404, "no such path");
    expectError(get("/api/places/abc"), 400, "whole number");
    expectError(get("/api/places/-1"), 400, "whole number");
    expectError(get("/api/places/99999999"), 404, "no place 99999999");
    expectError(get("/api/places/4294967296"), 400, "whole number");
    expectError(get("/api/recent?n=lots"), 400, "'n' must be a whole number");
    expectError(get("/api/status", "wrong-token-wrong-token-wrong"), 401, "bearer token");
    expectError(get("/metrics", ""), 401, "bearer token");
    {
      httplib::Client c("127.0.0.1", port_);
      expectError(c.Post("/api/status", "x", "text/plain"), 405, "read-only");
    }
    {
      // A header far over the library's 8 KiB line limit: refused, nothing else happens.
      httplib::Client c("127.0.0.1", port_);
      httplib::Headers h{{"Authorization", "Bearer " + kToken},
                         {"X-Huge", std::string(64 * 1024, 'a')}};
      const auto r = c.Get("/api/status", h);
      if (r) {
        EXPECT_GE(r->status, 400) << "a 64 KiB header was accepted";
      }
    }
    // ~10 requests a round, well under the rate limit of 100/s (tested below).
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  robots.join();
  EXPECT_EQ(t.errors, 0u);
  EXPECT_EQ(t.ok, 120u);
  // The page itself needs no token (it holds no data).
  const auto page = get("/", "");
  ASSERT_TRUE(page);
  EXPECT_EQ(page->status, 200);
  EXPECT_NE(page->body.find("graph-summary"), std::string::npos);
  EXPECT_FALSE(page->get_header_value("Content-Security-Policy").empty());

  // A client that goes over its rate is told to slow down, then served again.
  std::size_t limited = 0;
  for (int i = 0; i < 400 && limited == 0; ++i) {
    const auto r = get("/api/status");
    ASSERT_TRUE(r);
    if (r->status == 429) {
      ++limited;
      EXPECT_NE(r->body.find("too many requests"), std::string::npos);
      EXPECT_EQ(r->get_header_value("Retry-After"), "1");
    }
  }
  EXPECT_EQ(limited, 1u) << "400 requests at once should exceed a burst of 200";
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  EXPECT_EQ(get("/api/status")->status, 200);
}

TEST_F(WebViewTest, ThePageDrawsEveryPlaceAndLoopClosureInChromium) {
  const auto [which, path] = run("command -v chromium");
  ASSERT_EQ(which, 0) << "chromium is not installed (tools/setup.sh installs it)";
  const Tally t = streamTwoRobots(120);
  ASSERT_EQ(t.errors, 0u);
  const std::string status = statusAfter(t.ok);
  const auto places = jsonNumber(status, "places");
  const auto loops = jsonNumber(status, "loop_closure_edges");
  ASSERT_GT(places, 0);
  ASSERT_GT(loops, 0);

  const std::string url = "http://127.0.0.1:" + std::to_string(port_) + "/#token=" + kToken;
  const std::string chromium =
      "chromium --headless --no-sandbox --disable-gpu --hide-scrollbars "
      "--user-data-dir='" +
      (dir_ / "chromium").string() +
      "' "
      "--window-size=1400,1100 --virtual-time-budget=8000 ";
  const auto [rc, dom] = run(chromium + "--dump-dom '" + url + "'");
  ASSERT_EQ(rc, 0) << dom;
  EXPECT_NE(dom.find("data-ready=\"true\""), std::string::npos) << "the page never loaded its data";
  std::smatch m;
  ASSERT_TRUE(std::regex_search(
      dom, m,
      std::regex(
          "id=\"graph-summary\"[^>]*data-places=\"([0-9-]+)\" data-loop-closures=\"([0-9-]+)\"")))
      << dom.substr(0, 4000);
  EXPECT_EQ(std::stoll(m[1]), places);
  EXPECT_EQ(std::stoll(m[2]), loops);
  EXPECT_EQ(occurrences(dom, "class=\"place\""), places);
  EXPECT_EQ(occurrences(dom, "class=\"loop\""), loops);

  // The screenshot: a CI artefact (build/artifacts/web-view.png).
  const std::filesystem::path shotDir = FABMAP_ARTIFACTS;
  std::filesystem::create_directories(shotDir);
  const auto shot = shotDir / "web-view.png";
  const auto [src, sout] = run(chromium + "--screenshot='" + shot.string() + "' '" + url + "'");
  EXPECT_EQ(src, 0) << sout;
  EXPECT_GT(std::filesystem::exists(shot) ? std::filesystem::file_size(shot) : 0u, 20000u)
      << "no screenshot at " << shot;
}

TEST_F(WebViewTest, AReopenedMapShowsTheSamePlacesAndLoopClosures) {
  const Tally t = streamTwoRobots(80);
  ASSERT_EQ(t.errors, 0u);
  const std::string before = statusAfter(t.ok);
  const std::string graphBefore = body("/api/graph?limit=100000");
  stopServer();
  startServer();
  const std::string after = body("/api/status");
  EXPECT_EQ(jsonNumber(after, "places"), jsonNumber(before, "places"));
  EXPECT_EQ(jsonNumber(after, "loop_closure_edges"), jsonNumber(before, "loop_closure_edges"));
  EXPECT_EQ(jsonNumber(after, "requests"), 0) << "counters are since the server started";
  // The same places and edges (edges come back by robot, not in arrival order).
  auto edges = [](const std::string& g) {
    std::vector<std::string> e;
    const std::string list = g.substr(g.find("\"edges\":"));
    const std::regex edge("\\[[0-9]+,(null|[0-9]+),[0-9]+\\]");
    for (std::sregex_iterator it(list.begin(), list.end(), edge), end; it != end; ++it)
      e.push_back(it->str());
    std::sort(e.begin(), e.end());
    return e;
  };
  const std::string graphAfter = body("/api/graph?limit=100000");
  EXPECT_EQ(edges(graphAfter), edges(graphBefore));
  EXPECT_EQ(graphAfter.substr(0, graphAfter.find("\"edges\":")),
            graphBefore.substr(0, graphBefore.find("\"edges\":")));
}

}  // namespace
}  // namespace fabmap
