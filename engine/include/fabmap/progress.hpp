#pragma once
// A progress bar for the long steps (feature extraction, k-means, tree learning), drawn on
// stderr only when it is a terminal, so logs and CI output stay clean.

#include <chrono>
#include <cstdint>
#include <string>

namespace fabmap {

class ProgressBar {
 public:
  ProgressBar(std::string label, std::uint64_t total);
  ~ProgressBar();
  ProgressBar(const ProgressBar&) = delete;
  ProgressBar& operator=(const ProgressBar&) = delete;

  void update(std::uint64_t done);
  void finish();

 private:
  std::string label_;
  std::uint64_t total_;
  bool enabled_;
  bool finished_ = false;
  int lastPercent_ = -1;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace fabmap
