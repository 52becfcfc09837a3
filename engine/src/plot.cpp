#include "fabmap/plot.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "fabmap/types.hpp"

namespace fabmap {

void plotLines(const std::filesystem::path& png, const ChartOptions& o,
               const std::vector<LineSeries>& series) {
  const int width = 900, height = 620, left = 90, right = 30, top = 60, bottom = 70;
  const int plotW = width - left - right, plotH = height - top - bottom;
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  auto tx = [&](double v) { return o.logX ? std::log10(v) : v; };
  auto ty = [&](double v) { return o.logY ? std::log10(v) : v; };
  for (const auto& s : series) {
    for (std::size_t i = 0; i < s.x.size(); ++i) {
      if ((o.logX && s.x[i] <= 0) || (o.logY && s.y[i] <= 0)) {
        throw Error(fmt::format("plot '{}': value <= 0 on a log axis", png.string()));
      }
      x0 = std::min(x0, tx(s.x[i]));
      x1 = std::max(x1, tx(s.x[i]));
      y0 = std::min(y0, ty(s.y[i]));
      y1 = std::max(y1, ty(s.y[i]));
    }
  }
  if (!(x1 >= x0)) x0 = 0, x1 = 1;
  if (!(y1 >= y0)) y0 = 0, y1 = 1;
  if (o.logX) x0 = std::floor(x0), x1 = std::max(std::ceil(x1), x0 + 1);
  if (o.logY) y0 = std::floor(y0), y1 = std::max(std::ceil(y1), y0 + 1);
  if (x1 == x0) x1 = x0 + 1;
  if (y1 == y0) y1 = y0 + 1;
  if (!o.logY) {
    const double pad = 0.05 * (y1 - y0);
    y0 -= pad;
    y1 += pad;
  }
  auto px = [&](double v) {
    return left + static_cast<int>((tx(v) - x0) / (x1 - x0) * plotW + 0.5);
  };
  auto py = [&](double v) {
    return top + static_cast<int>((1.0 - (ty(v) - y0) / (y1 - y0)) * plotH + 0.5);
  };

  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  const auto font = cv::FONT_HERSHEY_SIMPLEX;
  const cv::Scalar black(0, 0, 0), grid(225, 225, 225);
  auto tickLabel = [](double value, bool log) {
    return log ? fmt::format("{:g}", std::pow(10.0, value)) : fmt::format("{:.3g}", value);
  };
  // Linear axes get 8 divisions; log axes one per decade (the range is whole decades).
  const int ticksX = o.logX ? std::max(1, static_cast<int>(std::lround(x1 - x0))) : 8;
  const int ticksY = o.logY ? std::max(1, static_cast<int>(std::lround(y1 - y0))) : 8;
  for (int k = 0; k <= ticksX; ++k) {
    const double xv = x0 + (x1 - x0) * k / ticksX;
    const int gx = left + plotW * k / ticksX;
    cv::line(img, {gx, top}, {gx, top + plotH}, grid, 1);
    cv::putText(img, tickLabel(xv, o.logX), {gx - 18, top + plotH + 22}, font, 0.45, black, 1,
                cv::LINE_AA);
  }
  for (int k = 0; k <= ticksY; ++k) {
    const double yv = y0 + (y1 - y0) * k / ticksY;
    const int gy = top + plotH - plotH * k / ticksY;
    cv::line(img, {left, gy}, {left + plotW, gy}, grid, 1);
    cv::putText(img, tickLabel(yv, o.logY), {8, gy + 5}, font, 0.45, black, 1, cv::LINE_AA);
  }
  cv::rectangle(img, {left, top}, {left + plotW, top + plotH}, black, 1);
  cv::putText(img, o.title, {left, 35}, font, 0.65, black, 1, cv::LINE_AA);
  cv::putText(img, o.xLabel, {left + plotW / 2 - 60, height - 20}, font, 0.55, black, 1,
              cv::LINE_AA);
  cv::Mat ylabel(26, 320, CV_8UC3, cv::Scalar(255, 255, 255));
  cv::putText(ylabel, o.yLabel, {4, 19}, font, 0.55, black, 1, cv::LINE_AA);
  cv::rotate(ylabel, ylabel, cv::ROTATE_90_COUNTERCLOCKWISE);
  if (top + plotH / 2 - 160 >= 0)
    ylabel.copyTo(img(cv::Rect(60, top + plotH / 2 - 160, ylabel.cols, ylabel.rows)));

  const cv::Scalar colours[] = {{200, 80, 0},  {0, 120, 230}, {40, 160, 40},
                                {160, 0, 160}, {0, 0, 200},   {120, 120, 0}};
  for (std::size_t s = 0; s < series.size(); ++s) {
    const auto& line = series[s];
    const cv::Scalar c = line.dashed ? cv::Scalar(30, 30, 30) : colours[s % std::size(colours)];
    for (std::size_t i = 0; i + 1 < line.x.size(); ++i) {
      const cv::Point a(px(line.x[i]), py(line.y[i])), b(px(line.x[i + 1]), py(line.y[i + 1]));
      if (line.dashed) {
        const double len = cv::norm(b - a);
        for (double t = 0; t < len; t += 12) {
          const double t2 = std::min(len, t + 6);
          cv::line(img, a + (b - a) * (t / len), a + (b - a) * (t2 / len), c, 2, cv::LINE_AA);
        }
      } else {
        cv::line(img, a, b, c, 2, cv::LINE_AA);
      }
    }
    if (line.x.size() <= 40)
      for (std::size_t i = 0; i < line.x.size(); ++i)
        cv::circle(img, {px(line.x[i]), py(line.y[i])}, 4, c, cv::FILLED, cv::LINE_AA);
    const cv::Point legend(o.legendRight ? left + plotW - 520 : left + 15,
                           top + 20 + 24 * static_cast<int>(s));
    cv::line(img, legend, legend + cv::Point(30, 0), c, 3, cv::LINE_AA);
    cv::putText(img, line.label, legend + cv::Point(40, 5), font, 0.5, black, 1, cv::LINE_AA);
  }
  if (!cv::imwrite(png.string(), img))
    throw Error(fmt::format("cannot write plot '{}'", png.string()));
}

}  // namespace fabmap
