// Crash safety of the place database, with real processes: a writer (store_writer) adds
// observations as fast as it can and is killed with SIGKILL at random moments; after every
// kill, each change it reported committed must be in the database, the database must pass
// `fabmap db check`, and at the end a replay of the whole history must give the stored
// answers. Then copies of the database with flipped bytes or cut short must give a clear
// error from `fabmap db check`, never a crash.

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <random>
#include <sstream>
#include <thread>

#include "fabmap/persistent_map.hpp"
#include "store_support.hpp"

namespace fabmap {
namespace {

struct Reported {
  std::string robot;
  std::uint64_t sequence;
  std::string decision;
  PlaceId place;
};

struct CommandResult {
  int status;  // raw wait status
  std::string output;
};

// Runs a command (argv, no shell) and collects its stdout and stderr.
CommandResult run(const std::vector<std::string>& argv) {
  int fds[2];
  if (::pipe(fds) != 0) throw std::runtime_error("pipe");
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::dup2(fds[1], 1);
    ::dup2(fds[1], 2);
    ::close(fds[0]);
    ::close(fds[1]);
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    ::execv(args[0], args.data());
    ::_exit(127);
  }
  ::close(fds[1]);
  CommandResult r{};
  char buffer[4096];
  for (ssize_t n; (n = ::read(fds[0], buffer, sizeof buffer)) > 0;) r.output.append(buffer, n);
  ::close(fds[0]);
  ::waitpid(pid, &r.status, 0);
  return r;
}

bool exitedWith(int status, int code) {
  return WIFEXITED(status) && WEXITSTATUS(status) == code;
}

// Starts the writer, kills it after `delay` (counted from its first reported commit when
// `afterFirstCommit`, so that slow start-ups, as under the sanitizers, still leave time to
// write), and returns what it reported committed (including lines still in the pipe when it
// died).
std::vector<Reported> writeUntilKilled(const std::filesystem::path& db, const char* durability,
                                       std::chrono::milliseconds delay, bool afterFirstCommit,
                                       int& status) {
  int fds[2];
  if (::pipe(fds) != 0) throw std::runtime_error("pipe");
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::dup2(fds[1], 1);
    ::close(fds[0]);
    ::close(fds[1]);
    ::execl(FABMAP_STORE_WRITER, FABMAP_STORE_WRITER, db.c_str(), durability, nullptr);
    ::_exit(127);
  }
  ::close(fds[1]);
  std::string output;
  std::atomic<bool> started{false};
  std::thread reader([&] {
    char buffer[4096];
    for (ssize_t n; (n = ::read(fds[0], buffer, sizeof buffer)) > 0;) {
      output.append(buffer, n);
      started = true;
    }
  });
  if (afterFirstCommit) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    while (!started && std::chrono::steady_clock::now() < until)
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  std::this_thread::sleep_for(delay);
  ::kill(pid, SIGKILL);
  ::waitpid(pid, &status, 0);
  reader.join();  // the pipe reaches EOF once the child is gone
  ::close(fds[0]);
  std::vector<Reported> reported;
  std::istringstream lines(output);
  for (std::string line; std::getline(lines, line);) {
    std::istringstream fields(line);
    Reported r;
    if (fields >> r.robot >> r.sequence >> r.decision >> r.place) reported.push_back(r);
  }
  return reported;
}

TEST(StoreCrash, SigkillAtRandomMomentsLosesNothingThatWasReportedCommitted) {
  const auto world = testing::storeWorld();
  const auto db = testing::freshFolder("crash");
  std::mt19937_64 rng(20261212);
  std::uniform_int_distribution<int> delayMs(20, 400);
  std::size_t total = 0, roundsWithCommits = 0;
  const int rounds = 40;  // 30 synced, then 10 batched
  for (int round = 0; round < rounds; ++round) {
    const char* durability = round < 30 ? "synced" : "batched";
    int status = 0;
    // One round in four kills at a moment counted from the start (creating or opening the
    // database, which must be atomic too); the others from the first commit.
    const auto reported = writeUntilKilled(db, durability, std::chrono::milliseconds(delayMs(rng)),
                                           round % 4 != 0, status);
    ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL)
        << "round " << round << ": the writer ended on its own (status " << status << ")";
    total += reported.size();
    roundsWithCommits += !reported.empty();
    if (!PlaceStore::exists(db)) {
      // Killed while the first writer was still creating the database: nothing may be there.
      ASSERT_TRUE(reported.empty());
      continue;
    }

    // Every reported change is there, as reported.
    auto store = PlaceStore::open(db, {}, modelId(world.model));
    for (const Reported& r : reported) {
      const auto o = store->findObservation(r.robot, r.sequence);
      ASSERT_TRUE(o.has_value()) << "round " << round << ": " << r.robot << " " << r.sequence
                                 << " was reported committed and is missing";
      EXPECT_EQ(o->words, world.observation(r.robot == "alpha" ? 0 : 1, r.sequence));
      EXPECT_EQ(toString(o->result.decision), r.decision);
      EXPECT_EQ(o->result.place, r.place);
    }
    store.reset();
    const CommandResult check = run({FABMAP_CLI, "db", "check", db.string()});
    ASSERT_TRUE(exitedWith(check.status, 0)) << "round " << round << ":\n" << check.output;
  }
  std::printf("%zu changes reported committed over %d SIGKILL rounds (%zu with commits)\n", total,
              rounds, roundsWithCommits);
  EXPECT_GE(roundsWithCommits, 20u);
  EXPECT_GE(total, 200u);

  // The map equals one built without faults from the same observations.
  const CommandResult replay = run({FABMAP_CLI, "db", "check", db.string(), "--replay"});
  EXPECT_TRUE(exitedWith(replay.status, 0)) << replay.output;
  EXPECT_NE(replay.output.find("give the stored decisions"), std::string::npos) << replay.output;

  // Damaged copies: a clear error (exit status 1) or, where the damage hit unused bytes, a
  // pass; never a crash.
  const auto data = db / "data.mdb";
  const auto size = std::filesystem::file_size(data);
  std::ifstream in(data, std::ios::binary);
  const std::string original((std::istreambuf_iterator<char>(in)), {});
  std::size_t refused = 0, contained = 0;
  for (int trial = 0; trial < 40; ++trial) {
    const auto copy = testing::freshFolder("damaged-copy");
    std::filesystem::create_directories(copy);
    std::string bytes = original;
    const bool cut = trial % 4 == 3;
    if (cut) {
      bytes.resize(std::uniform_int_distribution<std::size_t>(0, size - 1)(rng));
    } else {
      const int flips = 1 << (trial % 5);  // 1 to 16 bit flips
      for (int f = 0; f < flips; ++f) {
        const auto at = std::uniform_int_distribution<std::size_t>(0, size - 1)(rng);
        bytes[at] = static_cast<char>(bytes[at] ^ (1 << (rng() % 8)));
      }
    }
    std::ofstream(copy / "data.mdb", std::ios::binary).write(bytes.data(), bytes.size());
    const CommandResult check = run({FABMAP_CLI, "db", "check", copy.string()});
    ASSERT_TRUE(exitedWith(check.status, 0) || exitedWith(check.status, 1))
        << "trial " << trial << (cut ? " (cut)" : " (flipped)") << ": status " << check.status
        << "\n"
        << check.output;
    if (cut) {
      EXPECT_TRUE(exitedWith(check.status, 1)) << check.output;
      EXPECT_NE(check.output.find("truncated"), std::string::npos) << check.output;
    }
    if (exitedWith(check.status, 1)) {
      ++refused;
      contained += check.output.find("crashed LMDB") != std::string::npos;
      EXPECT_NE(check.output.find("error"), std::string::npos) << check.output;
    }
    std::filesystem::remove_all(copy);
  }
  std::printf(
      "%zu of 40 damaged copies refused with an error (%zu of them faulted LMDB in the checking "
      "child), the rest passed, none crashed\n",
      refused, contained);
  std::filesystem::remove_all(db);
}

}  // namespace
}  // namespace fabmap
