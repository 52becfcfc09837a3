// fabmap make-dense-copy: a sequence recorded more densely than it was, from its own images.
// Each image becomes K frames zooming in by up to 22% (centred crops resized back to the
// image's size), as a robot driving forward sees a scene over several frames; the ground truth
// marks the frames of one image, and the frames of images it marks, as the same place. A
// held-out walk at video rate differs from a sequence of places in just this: neighbouring
// frames look alike and share the posterior of a revisit (docs/RESULTS.md, "The gate is the
// posterior of a revisit").

#include <fmt/format.h>
#include <fmt/os.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <filesystem>
#include <memory>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "commands.hpp"
#include "fabmap/evaluation.hpp"
#include "fabmap/image_folder.hpp"
#include "fabmap/types.hpp"

namespace fabmap::cli {

namespace {

namespace fs = std::filesystem;

// The deepest zoom of the last frame of an image: 22% in, about what a few metres of forward
// motion does to a corridor's far end.
constexpr double kZoom = 0.22;

void makeDenseCopy(const std::string& imagesDir, const std::string& gtFile, int frames,
                   const std::string& outDir) {
  if (frames < 1 || frames > 16) throw Error(fmt::format("--frames {} is outside 1..16", frames));
  const auto files = listImages(imagesDir, {}, {fs::path(gtFile)});
  const GroundTruth truth = loadGroundTruth(gtFile, files.size());
  const fs::path out(outDir);
  // Frames left by an earlier, longer copy would be read as part of this one.
  if (fs::exists(out) && (!fs::is_directory(out) || !fs::is_empty(out)))
    throw Error(fmt::format("--out '{}' exists and is not an empty folder", outDir));
  fs::create_directories(out);
  const std::size_t k = static_cast<std::size_t>(frames);
  for (std::size_t i = 0; i < files.size(); ++i) {
    try {
      const cv::Mat image = cv::imread(files[i].string(), cv::IMREAD_COLOR);
      if (image.empty()) throw Error(fmt::format("cannot read image '{}'", files[i].string()));
      for (std::size_t f = 0; f < k; ++f) {
        const double scale = 1.0 - kZoom * static_cast<double>(f) / std::max<double>(1.0, k - 1.0);
        const int w = std::max(1, static_cast<int>(image.cols * scale));
        const int h = std::max(1, static_cast<int>(image.rows * scale));
        const cv::Rect crop((image.cols - w) / 2, (image.rows - h) / 2, w, h);
        cv::Mat frame;
        cv::resize(image(crop), frame, image.size(), 0, 0, cv::INTER_CUBIC);
        const fs::path name = out / fmt::format("{:05}.jpg", i * k + f);
        if (!cv::imwrite(name.string(), frame, {cv::IMWRITE_JPEG_QUALITY, 95}))
          throw Error(fmt::format("cannot write '{}'", name.string()));
      }
    } catch (const cv::Exception& e) {
      throw Error(fmt::format("image '{}': {}", files[i].string(), e.what()));
    }
  }
  // 0-based frame pairs, later frame first (what loadGroundTruth reads from a .csv).
  auto gt = fmt::output_file((out / "gt.csv").string());
  std::size_t pairs = 0;
  for (std::size_t a = 0; a < files.size() * k; ++a)
    for (std::size_t b = 0; b < a; ++b)
      if (a / k == b / k || truth.same(a / k, b / k)) {
        gt.print("{},{}\n", a, b);
        ++pairs;
      }
  gt.close();  // a failed write is an error here, not in a destructor
  spdlog::info("{} images x {} frames -> '{}' ({} same-place pairs in gt.csv)", files.size(),
               frames, outDir, pairs);
}

}  // namespace

void addDenseCopyCommand(CLI::App& app) {
  auto* c = app.add_subcommand(
      "make-dense-copy",
      "a denser recording of an image sequence: K zoomed frames per image, with their ground "
      "truth (gt.csv)");
  auto images = std::make_shared<std::string>();
  auto gt = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>();
  auto frames = std::make_shared<int>(3);
  c->add_option("--images", *images, "folder of the sequence's images")->required();
  c->add_option("--gt", *gt, "its ground truth (as eval reads it)")->required();
  c->add_option("--frames", *frames, "frames per image, 1..16")->capture_default_str();
  c->add_option("--out", *out, "folder to write the frames and gt.csv")->required();
  c->callback([=] { makeDenseCopy(*images, *gt, *frames, *out); });
}

}  // namespace fabmap::cli
