#pragma once
// Line charts as PNG files (OpenCV drawing), for benchmark and diagnostic figures.

#include <filesystem>
#include <string>
#include <vector>

namespace fabmap {

struct LineSeries {
  std::string label;
  std::vector<double> x, y;
  bool dashed = false;  // dashed lines are drawn in black
};

struct ChartOptions {
  std::string title, xLabel, yLabel;
  bool logX = false, logY = false;
  bool legendRight = false;  // legend in the upper right corner instead of the upper left
};

// Throws Error when the file cannot be written or a log axis meets a value <= 0.
void plotLines(const std::filesystem::path& png, const ChartOptions& options,
               const std::vector<LineSeries>& series);

}  // namespace fabmap
