// Soak and kill: four robots stream at 10 Hz to the real `fabmap serve` (Cyclone DDS on
// loopback, a real LMDB database) while the server is killed with SIGKILL at random moments
// and restarted; the clients retry (MapClient resends after each timeout). Afterwards:
//   - every observation a robot got a reply for is in the database exactly once, with the
//     answer the robot got, and nothing else is;
//   - the database passes PlaceStore::check (each place the fold of its observations);
//   - the map equals one built without faults from the same observations in the order the
//     server applied them (places, robot states and every answer).
// FABMAP_SOAK_SECONDS sets the streaming time (CI: 40 s; docs/RELIABILITY.md: the long run).

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <fstream>
#include <map>
#include <random>
#include <stdexcept>
#include <thread>

#include "../cli/statistics.hpp"
#include "fabmap/map_client.hpp"
#include "fabmap/persistent_map.hpp"
#include "server_process.hpp"
#include "store_support.hpp"

namespace fabmap {
namespace {

constexpr dds_domainid_t kDomain = 23;
constexpr int kRobots = 4;
constexpr double kRateHz = 10.0;

struct Got {
  std::uint64_t sequence;
  wire::ReplyMsg reply;
  double ms;
};

TEST(SoakTest, KilledServerLosesAndDuplicatesNothing) {
  const char* env = std::getenv("FABMAP_SOAK_SECONDS");
  const double seconds = env ? std::atof(env) : 40.0;
  const auto perRobot = static_cast<std::uint64_t>(seconds * kRateHz);
  const testing::StoreWorld world = testing::storeWorld(11);
  const auto dir = testing::freshFolder("soak");
  std::filesystem::create_directories(dir);
  saveModel(world.model, dir / "model.fabmap");
  std::ofstream(dir / "server.yaml") << "domain: " << kDomain << "\nmodel: model.fabmap\n"
                                     << "database: map.db\nstatus_period_ms: 200\n";

  // The killer: uptimes uniform in [1, 4] s, downtimes in [0, 0.5] s.
  testing::ServerProcess server(dir / "server.yaml", "error");
  server.start();
  std::atomic<bool> robotsDone{false};
  int kills = 0;
  std::thread killer([&] {
    std::mt19937_64 random(2026);
    std::uniform_real_distribution<double> uptime(1.0, 4.0), downtime(0.0, 0.5);
    for (;;) {
      const auto until =
          std::chrono::steady_clock::now() + std::chrono::duration<double>(uptime(random));
      while (std::chrono::steady_clock::now() < until && !robotsDone)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      if (robotsDone) return;
      server.stop(SIGKILL);
      ++kills;
      std::this_thread::sleep_for(std::chrono::duration<double>(downtime(random)));
      server.start();
    }
  });

  std::vector<std::vector<Got>> got(kRobots);
  std::vector<std::uint64_t> resends(kRobots);
  std::vector<std::string> failures(kRobots);
  std::vector<std::thread> robots;
  for (int r = 0; r < kRobots; ++r) {
    robots.emplace_back([&, r] {
      try {
        ClientOptions o;
        o.domain = kDomain;
        o.robot = "robot-" + std::to_string(r);
        o.timeout = std::chrono::milliseconds(300);
        o.attempts = 200;  // a minute of retries: rides through any restart
        MapClient client(o);
        client.waitForServer(std::chrono::seconds(60));
        const auto period = std::chrono::duration<double>(1.0 / kRateHz);
        auto next = std::chrono::steady_clock::now();
        for (std::uint64_t k = 0; k < perRobot; ++k) {
          std::this_thread::sleep_until(next);
          next += std::chrono::duration_cast<std::chrono::steady_clock::duration>(period);
          const auto sent = std::chrono::steady_clock::now();
          // Robots 0/1 and 2/3 walk the same routes: loops close within and across robots.
          wire::ReplyMsg reply = client.query(k, world.observation(r % 2, k + r / 2 * 7));
          const double ms =
              std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - sent)
                  .count();
          got[r].push_back({k, std::move(reply), ms});
        }
        resends[r] = client.resends();
      } catch (const std::exception& e) {
        failures[r] = e.what();
      }
    });
  }
  for (auto& t : robots) t.join();
  robotsDone = true;
  killer.join();
  {
    // The killer may have just restarted the server: stop it once it serves again.
    ClientOptions o;
    o.domain = kDomain;
    o.robot = "probe";
    o.localizeOnly = true;
    MapClient probe(o);
    probe.waitForServer(std::chrono::seconds(60));
    EXPECT_EQ(probe.query(0, world.observation(0, 0), wire::kLocalizeOnly).status, wire::kOk);
  }
  const int status = server.stop(SIGTERM);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "status " << status;
  for (int r = 0; r < kRobots; ++r) ASSERT_EQ(failures[r], "") << "robot " << r;

  // What the database holds.
  auto store = PlaceStore::open(dir / "map.db");
  std::map<std::pair<std::string, std::uint64_t>, StoredObservation> stored;
  std::size_t duplicates = 0;
  store->forEachObservation([&](const StoredObservation& o) {
    duplicates += !stored.emplace(std::pair{o.robot, o.sequence}, o).second;
  });
  std::size_t requests = 0, repeats = 0, lost = 0, differ = 0, loops = 0, wordsDiffer = 0;
  std::vector<double> ms;
  for (int r = 0; r < kRobots; ++r) {
    const std::string name = "robot-" + std::to_string(r);
    for (const Got& g : got[r]) {
      ++requests;
      ms.push_back(g.ms);
      EXPECT_EQ(g.reply.status, wire::kOk) << name << " " << g.sequence << ": " << g.reply.message;
      repeats += g.reply.repeated;
      loops += g.reply.decision == wire::kLoopClosure;
      auto it = stored.find({name, g.sequence});
      if (it == stored.end()) {
        ++lost;
        continue;
      }
      Observation sent = world.observation(r % 2, g.sequence + r / 2 * 7);
      std::sort(sent.begin(), sent.end());
      sent.erase(std::unique(sent.begin(), sent.end()), sent.end());
      wordsDiffer += it->second.words != sent;
      const StoredResult& s = it->second.result;
      const std::int32_t decision =
          s.decision == Decision::LoopClosure ? wire::kLoopClosure : wire::kNewPlace;
      differ += g.reply.decision != decision || g.reply.place != s.place;
    }
  }
  const std::size_t unreplied = stored.size() - (requests - lost);
  const CheckReport check = store->check();
  for (const auto& p : check.problems) ADD_FAILURE() << p;

  // The same observations, in the order the server applied them, without faults.
  std::vector<StoredObservation> history;
  for (auto& [key, o] : stored) history.push_back(o);
  std::sort(history.begin(), history.end(),
            [](const auto& a, const auto& b) { return a.index < b.index; });
  PersistentMap reference(PlaceStore::create(dir / "reference.db", store->model()),
                          store->model().parameters);
  std::size_t answersDiffer = 0;
  for (const StoredObservation& o : history) {
    const MapAnswer a =
        reference.process(o.robot, o.sequence, o.words, o.mode, o.features, o.stampNs);
    answersDiffer += a.observation.result.decision != o.result.decision ||
                     a.observation.result.place != o.result.place ||
                     a.observation.result.top != o.result.top;
  }
  std::vector<StoredPlace> places, referencePlaces;
  store->forEachPlace([&](StoredPlace& p) { places.push_back(p); });
  reference.store().forEachPlace([&](StoredPlace& p) { referencePlaces.push_back(p); });
  ASSERT_EQ(places.size(), referencePlaces.size());
  std::size_t placesDiffer = 0;
  for (std::size_t i = 0; i < places.size(); ++i)
    placesDiffer += places[i].creator != referencePlaces[i].creator ||
                    !(places[i].model == referencePlaces[i].model);
  std::size_t robotsDiffer = 0;
  store->forEachRobot([&](const StoredRobot& r) {
    const auto ref = reference.store().findRobot(r.name);
    robotsDiffer += !ref || !(ref->state == r.state) || ref->lastSequence != r.lastSequence;
  });

  std::sort(ms.begin(), ms.end());
  std::printf(
      "soak: %d robots x %llu observations at %.0f Hz, %d SIGKILLs; %zu requests answered "
      "(%zu resends, %zu repeated replies), %zu loop closures; stored %zu observations, "
      "%zu places; lost %zu, duplicates %zu, stored without a reply %zu, replies differing "
      "from the database %zu; fault-free rebuild: %zu answers, %zu places, %zu robot states "
      "differ; round trip median %.2f ms, p99 %.1f ms, max %.0f ms\n",
      kRobots, static_cast<unsigned long long>(perRobot), kRateHz, kills, requests,
      static_cast<std::size_t>(resends[0] + resends[1] + resends[2] + resends[3]), repeats, loops,
      stored.size(), places.size(), lost, duplicates, unreplied, differ, answersDiffer,
      placesDiffer, robotsDiffer, cli::median(ms), cli::quantile(ms, 0.99), ms.back());
  EXPECT_GT(kills, 0);
  EXPECT_EQ(requests, static_cast<std::size_t>(kRobots) * perRobot);
  EXPECT_EQ(lost, 0u);
  EXPECT_EQ(duplicates, 0u);
  EXPECT_EQ(unreplied, 0u);
  EXPECT_EQ(differ, 0u);
  EXPECT_EQ(wordsDiffer, 0u) << "stored words differ from what the robots sent";
  EXPECT_EQ(answersDiffer, 0u);
  EXPECT_EQ(placesDiffer, 0u);
  EXPECT_EQ(robotsDiffer, 0u);
  EXPECT_GT(loops, 0u);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace fabmap
