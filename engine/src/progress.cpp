#include "fabmap/progress.hpp"

#include <fmt/format.h>
#include <unistd.h>
#include <cstdio>

namespace fabmap {

ProgressBar::ProgressBar(std::string label, std::uint64_t total)
    : label_(std::move(label)),
      total_(total == 0 ? 1 : total),
      enabled_(isatty(STDERR_FILENO) != 0),
      start_(std::chrono::steady_clock::now()) {}

ProgressBar::~ProgressBar() {
  finish();
}

void ProgressBar::update(std::uint64_t done) {
  if (!enabled_ || finished_) return;
  const int percent = static_cast<int>(100 * std::min(done, total_) / total_);
  if (percent == lastPercent_) return;
  lastPercent_ = percent;
  const int width = 30, filled = percent * width / 100;
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  fmt::print(stderr, "\r{:<24} [{:=<{}}{:<{}}] {:3d}% {:6.1f}s", label_, "", filled, "",
             width - filled, percent, seconds);
  std::fflush(stderr);
}

void ProgressBar::finish() {
  if (!enabled_ || finished_) return;
  update(total_);
  fmt::print(stderr, "\n");
  finished_ = true;
}

}  // namespace fabmap
