// Failover: a primary and a hot standby (`fabmap serve` with `replication:`, real processes,
// Cyclone DDS on loopback, real LMDB databases), four robots at 10 Hz through MapClient, and
// the primary SIGKILLed at random moments; the killed server is restarted and rejoins as
// standby. Afterwards:
//   - no robot got an error reply, and every observation a robot got a reply for is in the
//     surviving database exactly once, with the answer the robot got; nothing else is;
//   - the two databases are equal (diffStores, what `fabmap db diff` runs) and pass check();
//   - the time from each kill to the first reply after it (the new primary's), median and p99.
// Also: two servers started as primary at once: the lower priority yields, one map results.
// FABMAP_FAILOVER_KILLS sets the number of kills (default 20).

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>

#include <algorithm>
#include <atomic>
#include <fstream>
#include <map>
#include <mutex>
#include <random>
#include <thread>

#include "../cli/statistics.hpp"
#include "fabmap/map_client.hpp"
#include "fabmap/persistent_map.hpp"
#include "fabmap/store_diff.hpp"
#include "server_process.hpp"
#include "store_support.hpp"

namespace fabmap {
namespace {

using Clock = std::chrono::steady_clock;
constexpr int kRobots = 4;
constexpr double kRateHz = 10.0;

// What the servers announce on fabmap_server, as the test sees it.
class ServerWatch {
 public:
  explicit ServerWatch(dds_domainid_t domain)
      : endpoints_(domain, "fabmap"), reader_(endpoints_.makeReader(dds::TopicKind::ServerState)) {}

  struct Seen {
    wire::ServerStateMsg state;
    bool alive = false;
  };
  std::map<std::string, Seen> poll() {
    for (auto& s : wire::takeServerStates(reader_.get())) {
      std::string name = s.state.server;
      if (s.valid) {
        handles_[s.handle] = name;
        seen_[name].state = s.state;
      } else if (const auto it = handles_.find(s.handle); it != handles_.end()) {
        name = it->second;
      }
      if (!name.empty()) seen_[name].alive = s.alive;
    }
    return seen_;
  }
  // The live primary of the newest term, once it has one live standby caught up with it.
  std::optional<std::string> settledPrimary() {
    const auto seen = poll();
    const Seen* primary = nullptr;
    for (const auto& [name, s] : seen)
      if (s.alive && s.state.role == wire::kPrimary &&
          (primary == nullptr || s.state.term > primary->state.term))
        primary = &s;
    if (primary == nullptr) return std::nullopt;
    for (const auto& [name, s] : seen)
      if (s.alive && s.state.role == wire::kStandby && s.state.following == primary->state.server &&
          s.state.logIndex + 8 >= primary->state.logIndex)
        return primary->state.server;
    return std::nullopt;
  }

 private:
  dds::Endpoints endpoints_;
  dds::Entity reader_;
  std::map<std::string, Seen> seen_;
  std::map<dds_instance_handle_t, std::string> handles_;
};

std::filesystem::path writeConfig(const std::filesystem::path& dir, const std::string& name,
                                  dds_domainid_t domain, const std::string& role, int priority) {
  const auto file = dir / (name + ".yaml");
  std::ofstream(file) << "domain: " << domain << "\nname: " << name
                      << "\nmodel: model.fabmap\ndatabase: " << name << ".db\n"
                      << "status_period_ms: 200\nreplication: {role: " << role
                      << ", priority: " << priority << ", lease_ms: 1000}\n";
  return file;
}

// A fresh folder holding the world's model, for the servers' configurations.
std::filesystem::path folderWithModel(const std::string& name, const testing::StoreWorld& world) {
  const auto dir = testing::freshFolder(name);
  std::filesystem::create_directories(dir);
  saveModel(world.model, dir / "model.fabmap");
  return dir;
}

bool waitFor(const std::function<bool()>& done, std::chrono::seconds timeout) {
  const auto deadline = Clock::now() + timeout;
  while (Clock::now() < deadline) {
    if (done()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return false;
}

struct Got {
  std::uint64_t sequence;
  wire::ReplyMsg reply;
  Clock::time_point at;
};

TEST(FailoverTest, KilledPrimariesLoseAndDuplicateNothing) {
  constexpr dds_domainid_t kDomain = 41;
  const char* env = std::getenv("FABMAP_FAILOVER_KILLS");
  const int wantedKills = env ? std::atoi(env) : 20;
  const testing::StoreWorld world = testing::storeWorld(13);
  const auto dir = folderWithModel("failover", world);
  const std::vector<std::string> names{"server-a", "server-b"};
  std::map<std::string, std::unique_ptr<testing::ServerProcess>> servers;
  for (const auto& n : names)
    servers[n] = std::make_unique<testing::ServerProcess>(
        writeConfig(dir, n, kDomain, "auto", n == "server-a" ? 10 : 5), "error");
  servers["server-a"]->start();
  servers["server-b"]->start();
  ServerWatch watch(kDomain);
  ASSERT_TRUE(waitFor([&] { return watch.settledPrimary().has_value(); }, std::chrono::seconds(60)))
      << "no primary with a standby";

  std::atomic<bool> stopRobots{false};
  std::vector<std::vector<Got>> got(kRobots);
  std::vector<std::string> failures(kRobots);
  std::vector<std::uint64_t> resends(kRobots);
  std::vector<std::thread> robots;
  for (int r = 0; r < kRobots; ++r) {
    robots.emplace_back([&, r] {
      try {
        ClientOptions o;
        o.domain = kDomain;
        o.robot = "robot-" + std::to_string(r);
        o.timeout = std::chrono::milliseconds(500);
        o.attempts = 120;  // a minute of retries
        MapClient client(o);
        client.waitForServer(std::chrono::seconds(60));
        const auto period = std::chrono::duration_cast<Clock::duration>(
            std::chrono::duration<double>(1.0 / kRateHz));
        auto next = Clock::now();
        for (std::uint64_t k = 0; !stopRobots; ++k) {
          std::this_thread::sleep_until(next);
          next += period;
          wire::ReplyMsg reply = client.query(k, world.observation(r % 2, k + r / 2 * 7));
          got[r].push_back({k, std::move(reply), Clock::now()});
        }
        resends[r] = client.resends();
      } catch (const std::exception& e) {
        failures[r] = e.what();
      }
    });
  }

  // The killer: a settled pair, then an uptime uniform in [1, 3] s, SIGKILL of the primary,
  // a downtime in [0, 0.5] s, and the restart.
  std::mt19937_64 random(2027);
  std::uniform_real_distribution<double> uptime(1.0, 3.0), downtime(0.0, 0.5);
  std::vector<Clock::time_point> kills;
  std::string unsettled;
  while (static_cast<int>(kills.size()) < wantedKills) {
    std::optional<std::string> primary;
    if (!waitFor([&] { return (primary = watch.settledPrimary()).has_value(); },
                 std::chrono::seconds(60))) {
      unsettled = fmt::format("no settled primary and standby after kill {}", kills.size());
      break;
    }
    std::this_thread::sleep_for(std::chrono::duration<double>(uptime(random)));
    if (watch.settledPrimary() != primary) continue;
    servers.at(*primary)->stop(SIGKILL);
    kills.push_back(Clock::now());
    std::this_thread::sleep_for(std::chrono::duration<double>(downtime(random)));
    servers.at(*primary)->start();
  }
  // Both settled again, a little more traffic, then the robots stop.
  EXPECT_TRUE(
      waitFor([&] { return watch.settledPrimary().has_value(); }, std::chrono::seconds(60)));
  std::this_thread::sleep_for(std::chrono::seconds(1));
  stopRobots = true;
  for (auto& t : robots) t.join();
  ASSERT_EQ(unsettled, "");
  for (int r = 0; r < kRobots; ++r) ASSERT_EQ(failures[r], "") << "robot " << r;
  // The standby holds the whole log once its state says so.
  std::string primaryName;
  EXPECT_TRUE(waitFor(
      [&] {
        const auto seen = watch.poll();
        std::uint64_t p = 0, s = 1;
        for (const auto& [name, x] : seen) {
          if (!x.alive) continue;
          if (x.state.role == wire::kPrimary) {
            p = x.state.logIndex;
            primaryName = name;
          }
          if (x.state.role == wire::kStandby) s = x.state.logIndex;
        }
        return !primaryName.empty() && p == s;
      },
      std::chrono::seconds(60)));
  // The standby first: stopping the primary first would make the standby take over.
  const std::string standbyName = primaryName == names[0] ? names[1] : names[0];
  for (const auto& n : {standbyName, primaryName}) {
    const int status = servers.at(n)->stop(SIGTERM);
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << n << " status " << status;
  }

  auto primary = PlaceStore::open(dir / (primaryName + ".db"));
  auto standby = PlaceStore::open(dir / (standbyName + ".db"));
  const StoreDiff diff = diffStores(*primary, *standby);
  for (const auto& d : diff.differences) ADD_FAILURE() << "db diff: " << d;
  for (const auto* store : {primary.get(), standby.get()})
    for (const auto& p : store->check().problems) ADD_FAILURE() << store->path() << ": " << p;

  std::map<std::pair<std::string, std::uint64_t>, StoredObservation> stored;
  std::size_t duplicates = 0;
  primary->forEachObservation([&](const StoredObservation& o) {
    duplicates += !stored.emplace(std::pair{o.robot, o.sequence}, o).second;
  });
  std::size_t requests = 0, errors = 0, lost = 0, differ = 0, loops = 0, repeats = 0;
  std::vector<Clock::time_point> replies;
  for (int r = 0; r < kRobots; ++r) {
    const std::string name = "robot-" + std::to_string(r);
    for (const Got& g : got[r]) {
      ++requests;
      replies.push_back(g.at);
      errors += g.reply.status != wire::kOk;
      EXPECT_EQ(g.reply.status, wire::kOk) << name << " " << g.sequence << ": " << g.reply.message;
      repeats += g.reply.repeated;
      loops += g.reply.decision == wire::kLoopClosure;
      const auto it = stored.find({name, g.sequence});
      if (it == stored.end()) {
        ++lost;
        continue;
      }
      const StoredResult& s = it->second.result;
      const std::uint8_t decision =
          s.decision == Decision::LoopClosure ? wire::kLoopClosure : wire::kNewPlace;
      differ += g.reply.decision != decision || g.reply.place != s.place;
    }
  }
  const std::size_t unreplied = stored.size() - (requests - lost);
  // Kill to the first reply after it: replies in flight at the kill arrive within a
  // millisecond on loopback, so the first one 20 ms or more after is the new primary's.
  std::sort(replies.begin(), replies.end());
  std::vector<double> gaps;
  for (const auto& k : kills) {
    const auto it =
        std::lower_bound(replies.begin(), replies.end(), k + std::chrono::milliseconds(20));
    if (it != replies.end())
      gaps.push_back(std::chrono::duration<double, std::milli>(*it - k).count());
  }
  std::sort(gaps.begin(), gaps.end());
  std::printf(
      "failover: %d robots at %.0f Hz, %zu SIGKILLs of the primary; %zu requests answered (%llu "
      "resends, %zu repeated replies, %zu errors), %zu loop closures; stored %zu observations; "
      "lost %zu, duplicates %zu, stored without a reply %zu, replies differing from the database "
      "%zu; databases differ in %zu records; kill to the new primary's first reply: median %.0f "
      "ms, p99 %.0f ms, max %.0f ms (lease 1000 ms)\n",
      kRobots, kRateHz, kills.size(), requests,
      static_cast<unsigned long long>(resends[0] + resends[1] + resends[2] + resends[3]), repeats,
      errors, loops, stored.size(), lost, duplicates, unreplied, differ, diff.count,
      gaps.empty() ? 0.0 : cli::median(gaps), gaps.empty() ? 0.0 : cli::quantile(gaps, 0.99),
      gaps.empty() ? 0.0 : gaps.back());
  EXPECT_EQ(static_cast<int>(kills.size()), wantedKills);
  EXPECT_EQ(errors, 0u);
  EXPECT_EQ(lost, 0u);
  EXPECT_EQ(duplicates, 0u);
  EXPECT_EQ(unreplied, 0u);
  EXPECT_EQ(differ, 0u);
  EXPECT_TRUE(diff.equal());
  EXPECT_GT(loops, 0u);
  EXPECT_EQ(gaps.size(), kills.size());
  // Generous against a noisy machine: the target (p99 <= 2 s) is reported, not timed here.
  if (!gaps.empty()) {
    EXPECT_LT(gaps.back(), 10000.0);
  }
  std::filesystem::remove_all(dir);
}

TEST(FailoverTest, TwoPrimariesAtOnceLeaveOneMap) {
  constexpr dds_domainid_t kDomain = 44;  // (42 is the demo's, which may run beside it)
  const testing::StoreWorld world = testing::storeWorld(17);
  const auto dir = folderWithModel("split-brain", world);
  testing::ServerProcess high(writeConfig(dir, "high", kDomain, "primary", 20), "error");
  testing::ServerProcess low(writeConfig(dir, "low", kDomain, "primary", 10), "error");
  high.start();
  low.start();
  ServerWatch watch(kDomain);
  std::map<std::string, ServerWatch::Seen> seen;
  ASSERT_TRUE(waitFor(
      [&] {
        seen = watch.poll();
        return seen.size() == 2 && seen["high"].state.role == wire::kPrimary &&
               seen["low"].state.role == wire::kStandby;
      },
      std::chrono::seconds(60)))
      << "high: " << wire::roleName(seen["high"].state.role)
      << ", low: " << wire::roleName(seen["low"].state.role);
  EXPECT_EQ(seen["low"].state.following, "high");

  ClientOptions o;
  o.domain = kDomain;
  o.robot = "robot";
  MapClient client(o);
  client.waitForServer(std::chrono::seconds(60));
  for (std::uint64_t k = 0; k < 30; ++k)
    ASSERT_EQ(client.query(k, world.observation(0, k)).status, wire::kOk);
  // Never two primaries at once; the standby catches up with every entry.
  EXPECT_TRUE(waitFor(
      [&] {
        seen = watch.poll();
        return seen["low"].state.logIndex == 30 && seen["high"].state.logIndex == 30;
      },
      std::chrono::seconds(30)));
  EXPECT_EQ(seen["high"].state.role, wire::kPrimary);
  EXPECT_EQ(seen["low"].state.role, wire::kStandby);
  // The standby first: stopping the primary first would make it take over (term 2).
  EXPECT_EQ(low.stop(SIGTERM), 0);
  EXPECT_EQ(high.stop(SIGTERM), 0);
  auto a = PlaceStore::open(dir / "high.db");
  auto b = PlaceStore::open(dir / "low.db");
  const StoreDiff diff = diffStores(*a, *b);
  for (const auto& d : diff.differences) ADD_FAILURE() << "db diff: " << d;
  EXPECT_EQ(diff.a.observations, 30u);
  EXPECT_EQ(a->term(), 1u);
  EXPECT_EQ(b->term(), 1u);
  std::filesystem::remove_all(dir);
}

TEST(FailoverTest, AStalePrimaryThatComesBackYields) {
  // A primary frozen (SIGSTOP) for three leases is taken over; when it runs again (SIGCONT) it
  // sees the newer term, stops answering and catches up as a standby.
  constexpr dds_domainid_t kDomain = 43;
  const testing::StoreWorld world = testing::storeWorld(19);
  const auto dir = folderWithModel("stale-primary", world);
  testing::ServerProcess a(writeConfig(dir, "a", kDomain, "auto", 20), "warn");
  testing::ServerProcess b(writeConfig(dir, "b", kDomain, "auto", 10), "warn");
  a.start();
  ServerWatch watch(kDomain);
  std::map<std::string, ServerWatch::Seen> seen;
  ASSERT_TRUE(waitFor([&] { return (seen = watch.poll())["a"].state.role == wire::kPrimary; },
                      std::chrono::seconds(60)));
  b.start();
  ASSERT_TRUE(waitFor([&] { return watch.settledPrimary() == std::optional<std::string>("a"); },
                      std::chrono::seconds(60)));
  ClientOptions o;
  o.domain = kDomain;
  o.robot = "robot";
  o.timeout = std::chrono::milliseconds(500);
  MapClient client(o);
  client.waitForServer(std::chrono::seconds(60));
  std::uint64_t k = 0;
  for (; k < 20; ++k) ASSERT_EQ(client.query(k, world.observation(0, k)).status, wire::kOk);
  a.signal(SIGSTOP);
  for (; k < 40; ++k) ASSERT_EQ(client.query(k, world.observation(0, k)).status, wire::kOk);
  seen = watch.poll();
  EXPECT_EQ(seen["b"].state.role, wire::kPrimary);
  EXPECT_EQ(seen["b"].state.term, 2u);
  a.signal(SIGCONT);
  for (; k < 60; ++k) ASSERT_EQ(client.query(k, world.observation(0, k)).status, wire::kOk);
  EXPECT_TRUE(waitFor(
      [&] {
        seen = watch.poll();
        return seen["a"].state.role == wire::kStandby && seen["a"].state.logIndex == 60;
      },
      std::chrono::seconds(30)))
      << "a: " << wire::roleName(seen["a"].state.role) << ", log " << seen["a"].state.logIndex;
  EXPECT_EQ(seen["a"].state.following, "b");
  EXPECT_EQ(a.stop(SIGTERM), 0);
  EXPECT_EQ(b.stop(SIGTERM), 0);
  const StoreDiff diff =
      diffStores(*PlaceStore::open(dir / "a.db"), *PlaceStore::open(dir / "b.db"));
  for (const auto& d : diff.differences) ADD_FAILURE() << "db diff: " << d;
  EXPECT_EQ(diff.a.observations, 60u);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace fabmap
