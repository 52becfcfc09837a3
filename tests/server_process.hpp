#pragma once
// The real `fabmap serve` (FABMAP_CLI, defined by tests/CMakeLists.txt) as a child process:
// started from a configuration file, stopped with a signal, never left running.

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <stdexcept>
#include <string>

namespace fabmap::testing {

class ServerProcess {
 public:
  explicit ServerProcess(std::filesystem::path config, std::string logLevel = "warn")
      : config_(std::move(config)), logLevel_(std::move(logLevel)) {}
  ServerProcess(const ServerProcess&) = delete;
  ServerProcess& operator=(const ServerProcess&) = delete;
  ~ServerProcess() {
    if (pid_ > 0) stop(SIGKILL);
  }

  void start() {
    // No allocation after fork: the test process has threads (DDS, robots).
    const std::string config = config_.string();
    pid_ = ::fork();
    if (pid_ < 0) throw std::runtime_error("fork failed");
    if (pid_ == 0) {
      ::execl(FABMAP_CLI, FABMAP_CLI, "--log-level", logLevel_.c_str(), "serve", "--config",
              config.c_str(), nullptr);
      ::_exit(127);
    }
  }
  // Sends `signal` without waiting (SIGSTOP, SIGCONT).
  void signal(int signal) {
    if (pid_ > 0) ::kill(pid_, signal);
  }
  // Sends `signal` and waits for the process: its wait status, or -1 when none was running.
  int stop(int signal) {
    if (pid_ <= 0) return -1;
    ::kill(pid_, signal);
    int status = 0;
    ::waitpid(pid_, &status, 0);
    pid_ = 0;
    return status;
  }

 private:
  std::filesystem::path config_;
  std::string logLevel_;
  pid_t pid_ = 0;
};

}  // namespace fabmap::testing
