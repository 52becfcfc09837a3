// Reading a database in a child process (see checkInChildProcess in place_store.hpp).

#include <fmt/format.h>
#include <poll.h>
#include <signal.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <sstream>

#include "fabmap/place_store.hpp"

namespace fabmap {

namespace {

constexpr std::chrono::seconds kCheckTimeout{900};

void writeAll(int fd, const std::string& text) {
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n <= 0) return;
    done += static_cast<std::size_t>(n);
  }
}

// The child: one report line per problem, then the counts; exit status 1 when not ok.
[[noreturn]] void childMain(int fd, const std::filesystem::path& folder, bool full) {
  int status = 0;
  std::string out;
  try {
    StoreOptions options;
    options.readOnly = true;
    const auto store = PlaceStore::open(folder, options);
    CheckReport report;
    if (full) {
      report = store->check();
    } else {
      store->forEachRecord([&](const StoredPlace&) { ++report.counts.places; },
                           [&](const StoredObservation&) { ++report.counts.observations; },
                           [&](const StoredRobot&) { ++report.counts.robots; });
    }
    for (const auto& p : report.problems) out += "problem " + p + "\n";
    out += fmt::format("counts {} {} {}\n", report.counts.places, report.counts.observations,
                       report.counts.robots);
    status = report.ok() ? 0 : 1;
  } catch (const std::exception& e) {
    out += fmt::format("problem {}\n", e.what());
    status = 1;
  }
  writeAll(fd, out);
  ::_exit(status);
}

}  // namespace

CheckReport checkInChildProcess(const std::filesystem::path& folder, bool full) {
  int fds[2];
  if (::pipe(fds) != 0) throw Error(fmt::format("pipe: {}", strerror(errno)));
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) throw Error(fmt::format("fork: {}", strerror(errno)));
  if (pid == 0) {
    // The check dies with the process that asked for it: a server killed while it opens its
    // map must not leave a reader of the database (and of its output pipes) behind.
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (::getppid() != parent) ::_exit(1);  // it died before the line above
    ::close(fds[0]);
    childMain(fds[1], folder, full);
  }
  ::close(fds[1]);
  std::string text;
  char buffer[4096];
  // A damaged B-tree could also make LMDB walk in circles: give up after kCheckTimeout.
  const auto deadline = std::chrono::steady_clock::now() + kCheckTimeout;
  bool timedOut = false;
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) {
      timedOut = true;
      break;
    }
    pollfd p{fds[0], POLLIN, 0};
    const int ready = ::poll(&p, 1, static_cast<int>(std::min<long long>(left.count(), 1000)));
    if (ready < 0 && errno != EINTR) break;
    if (ready <= 0) continue;
    const ssize_t n = ::read(fds[0], buffer, sizeof buffer);
    if (n <= 0) break;
    text.append(buffer, static_cast<std::size_t>(n));
  }
  ::close(fds[0]);
  if (timedOut) ::kill(pid, SIGKILL);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (timedOut) {
    CheckReport report;
    report.problems.push_back(fmt::format(
        "reading place database '{}' did not finish within {} s: its pages may be damaged "
        "(a cycle); restore it from a backup or an export",
        folder.string(), kCheckTimeout.count()));
    return report;
  }
  CheckReport report;
  std::istringstream lines(text);
  for (std::string line; std::getline(lines, line);) {
    if (line.rfind("problem ", 0) == 0) report.problems.push_back(line.substr(8));
    if (line.rfind("counts ", 0) == 0) {
      std::istringstream c(line.substr(7));
      c >> report.counts.places >> report.counts.observations >> report.counts.robots;
    }
  }
  if (WIFSIGNALED(status)) {
    report.problems.push_back(fmt::format(
        "reading place database '{}' crashed LMDB ({}): its pages are damaged; restore it "
        "from a backup (fabmap db backup) or an export (fabmap db export)",
        folder.string(), strsignal(WTERMSIG(status))));
  } else if (!WIFEXITED(status) || (WEXITSTATUS(status) != 0 && report.problems.empty())) {
    report.problems.push_back(
        fmt::format("checking place database '{}' failed (status {})", folder.string(), status));
  }
  return report;
}

void verifyReadable(const std::filesystem::path& folder) {
  const CheckReport report = checkInChildProcess(folder, false);
  if (!report.ok()) throw StoreError(report.problems.front());
}

}  // namespace fabmap
