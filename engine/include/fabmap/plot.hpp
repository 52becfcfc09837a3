#pragma once
// Line charts as PNG files (OpenCV drawing), for benchmark and diagnostic figures.

#include <filesystem>
#include <string>
#include <vector>

namespace fabmap {

struct LineSeries {
  std::string label;
  std::vector<double> x, y;
  bool dashed = false;
};

struct ChartOptions {
  std::string title, xLabel, yLabel;
  bool logX = false, logY = false;
};

// Throws Error when the file cannot be written or a log axis meets a value <= 0.
void plotLines(const std::filesystem::path& png, const ChartOptions& options,
               const std::vector<LineSeries>& series);

}  // namespace fabmap
