#include "fabmap/evaluation.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "fabmap/types.hpp"

namespace fabmap {

PrEvaluation evaluatePrecisionRecall(const std::vector<QueryOutcome>& outcomes,
                                     const PrRanking& ranking) {
  PrEvaluation e;
  e.queries = outcomes.size();
  std::vector<const QueryOutcome*> detections;
  for (const auto& o : outcomes) {
    e.queriesWithTrueMatch += o.hasTrueMatch;
    if (o.hasCandidate) detections.push_back(&o);
  }
  auto strong = [&](const QueryOutcome* q) {
    return q->verified && ranking.strongInliers > 0 &&
           q->inliers >= std::max(ranking.strongInliers, q->chanceInliers);
  };
  auto score = [&](const QueryOutcome* q) {
    return ranking.geometry ? q->score + q->geometry : q->score;
  };
  std::stable_sort(detections.begin(), detections.end(),
                   [&](const QueryOutcome* a, const QueryOutcome* b) {
                     if (a->verified != b->verified) return a->verified;
                     if (strong(a) != strong(b)) return strong(a);
                     return score(a) > score(b);
                   });
  std::size_t tp = 0, fp = 0;
  double precisionSum = 0.0;
  for (std::size_t i = 0; i < detections.size();) {
    const double t = score(detections[i]);
    const bool verified = detections[i]->verified, isStrong = strong(detections[i]);
    const std::size_t tpBefore = tp;
    for (; i < detections.size() && score(detections[i]) == t &&
           detections[i]->verified == verified && strong(detections[i]) == isStrong;
         ++i)
      (detections[i]->correct ? tp : fp) += 1;
    const double precision = static_cast<double>(tp) / static_cast<double>(tp + fp);
    const double recall =
        e.queriesWithTrueMatch ? static_cast<double>(tp) / e.queriesWithTrueMatch : 0.0;
    e.curve.push_back({t, precision, recall, verified, isStrong});
    precisionSum += precision * static_cast<double>(tp - tpBefore);
    if (fp == 0) {
      e.recallAt100Precision = recall;
      e.thresholdAt100Precision = t;
      e.verifiedAt100Precision = verified;
      e.strongAt100Precision = isStrong;
    }
    if (precision >= 0.99) e.recallAt99Precision = std::max(e.recallAt99Precision, recall);
  }
  if (e.queriesWithTrueMatch > 0)
    e.averagePrecision = precisionSum / static_cast<double>(e.queriesWithTrueMatch);
  return e;
}

void plotPrecisionRecall(const std::filesystem::path& png, const std::string& title,
                         const std::vector<PrSeries>& series) {
  const int width = 800, height = 620, left = 80, right = 30, top = 60, bottom = 70;
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  const int plotW = width - left - right, plotH = height - top - bottom;
  auto toPixel = [&](double recall, double precision) {
    return cv::Point(left + static_cast<int>(recall * plotW + 0.5),
                     top + static_cast<int>((1.0 - precision) * plotH + 0.5));
  };
  const auto font = cv::FONT_HERSHEY_SIMPLEX;
  for (int k = 0; k <= 10; ++k) {
    const double v = k / 10.0;
    cv::line(img, toPixel(v, 0), toPixel(v, 1), cv::Scalar(225, 225, 225), 1);
    cv::line(img, toPixel(0, v), toPixel(1, v), cv::Scalar(225, 225, 225), 1);
    const std::string label = fmt::format("{:.1f}", v);
    cv::putText(img, label, toPixel(v, 0) + cv::Point(-12, 22), font, 0.45, cv::Scalar(0, 0, 0), 1,
                cv::LINE_AA);
    cv::putText(img, label, toPixel(0, v) + cv::Point(-38, 5), font, 0.45, cv::Scalar(0, 0, 0), 1,
                cv::LINE_AA);
  }
  cv::rectangle(img, toPixel(0, 1), toPixel(1, 0), cv::Scalar(0, 0, 0), 1);
  cv::putText(img, "recall", cv::Point(left + plotW / 2 - 25, height - 20), font, 0.6,
              cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  cv::Mat ylabel(30, 120, CV_8UC3, cv::Scalar(255, 255, 255));
  cv::putText(ylabel, "precision", cv::Point(5, 22), font, 0.6, cv::Scalar(0, 0, 0), 1,
              cv::LINE_AA);
  cv::rotate(ylabel, ylabel, cv::ROTATE_90_COUNTERCLOCKWISE);
  ylabel.copyTo(img(cv::Rect(8, top + plotH / 2 - 60, ylabel.cols, ylabel.rows)));
  cv::putText(img, title, cv::Point(left, 35), font, 0.65, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);

  const cv::Scalar colours[] = {
      {200, 80, 0}, {0, 120, 230}, {40, 160, 40}, {160, 0, 160}, {0, 0, 200}};
  for (std::size_t s = 0; s < series.size(); ++s) {
    const cv::Scalar colour = colours[s % std::size(colours)];
    std::vector<cv::Point> points;
    points.push_back(
        toPixel(0.0, series[s].curve.empty() ? 1.0 : series[s].curve.front().precision));
    for (const auto& p : series[s].curve) points.push_back(toPixel(p.recall, p.precision));
    cv::polylines(img, points, false, colour, 2, cv::LINE_AA);
    for (std::size_t i = 1; i < points.size(); ++i)
      cv::circle(img, points[i], 3, colour, cv::FILLED, cv::LINE_AA);
    const cv::Point legend(left + 15,
                           top + plotH - 20 - 24 * static_cast<int>(series.size() - 1 - s));
    cv::line(img, legend, legend + cv::Point(30, 0), colour, 3, cv::LINE_AA);
    cv::putText(img, series[s].label, legend + cv::Point(40, 5), font, 0.5, cv::Scalar(0, 0, 0), 1,
                cv::LINE_AA);
  }
  if (!cv::imwrite(png.string(), img)) {
    throw Error(fmt::format("cannot write plot '{}'", png.string()));
  }
}

}  // namespace fabmap
