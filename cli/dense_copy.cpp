// fabmap make-dense-copy: a sequence recorded more densely than it was, from its own images.
// Each image becomes K frames zooming in by up to 22% (centred crops resized back to the
// image's size), as a robot driving forward sees a scene over several frames; the ground truth
// marks the frames of one image, and the frames of images it marks, as the same place. A
// held-out walk at video rate differs from a sequence of places in just this: neighbouring
// frames look alike and share the posterior of a revisit (docs/RESULTS.md, "The gate is the
// posterior of a revisit").
//
// With --changed-from N the frames of images N on (0-based; the second traversal) are also
// seen as a second visit under other conditions would see them: the view shifted sideways
// (--shift, a share of the width: the crop slides to one side, as a few metres of lateral
// offset move a scene across the image), darker or brighter (--gamma), out of focus (--blur)
// and noisier (--noise). Such a copy ranks worse for FAB-MAP than the original and tests the
// check where appearance has changed between the traversals.

#include <fmt/format.h>
#include <fmt/os.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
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

struct ChangedConditions {
  int from = -1;       // first image changed, -1 = none
  double shift = 0.0;  // share of the width, -0.5..0.5 (negative: to the left)
  double zoom = 0.0;   // share of the width and height cropped around the centre, 0..0.5
  double gamma = 1.0;  // > 1 darker, < 1 brighter
  double blur = 0.0;   // Gaussian sigma in pixels
  // Gaussian noise sigma, grey levels, drawn for each colour channel on its own: the grey
  // image the pipeline reads (0.299 R + 0.587 G + 0.114 B) has about 0.67 of it.
  double noise = 0.0;
  std::uint64_t seed = 1;
};

void validate(const ChangedConditions& c) {
  if (c.from < -1) throw Error(fmt::format("--changed-from {} is below -1", c.from));
  if (!(c.shift >= -0.5 && c.shift <= 0.5))
    throw Error(fmt::format("--shift {} is outside -0.5..0.5", c.shift));
  if (!(c.zoom >= 0.0 && c.zoom <= 0.5))
    throw Error(fmt::format("--zoom {} is outside 0..0.5", c.zoom));
  if (!(c.gamma >= 0.2 && c.gamma <= 5.0))
    throw Error(fmt::format("--gamma {} is outside 0.2..5", c.gamma));
  if (!(c.blur >= 0.0 && c.blur <= 20.0))
    throw Error(fmt::format("--blur {} is outside 0..20", c.blur));
  if (!(c.noise >= 0.0 && c.noise <= 100.0))
    throw Error(fmt::format("--noise {} is outside 0..100", c.noise));
}

// A crop of `keep` of the image's width and height, its left edge at `left` (-1 = centred),
// vertically centred, resized back to the image's size into a new buffer (resizing into the
// image itself would overwrite what it reads).
cv::Mat cropResized(const cv::Mat& image, double keep, int left = -1) {
  const int w = std::max(1, static_cast<int>(image.cols * keep));
  const int h = std::max(1, static_cast<int>(image.rows * keep));
  const cv::Rect crop(left < 0 ? (image.cols - w) / 2 : std::min(left, image.cols - w),
                      (image.rows - h) / 2, w, h);
  cv::Mat out;
  cv::resize(image(crop), out, image.size(), 0, 0, cv::INTER_CUBIC);
  return out;
}

// The frame as the changed visit sees it: the crop slid sideways, then the photometric changes.
cv::Mat changed(const cv::Mat& frame, const ChangedConditions& c, cv::RNG& rng) {
  cv::Mat out = frame;
  if (c.shift != 0.0)
    out = cropResized(frame, 1.0 - std::abs(c.shift), c.shift > 0 ? frame.cols : 0);
  if (c.zoom > 0.0) out = cropResized(out, 1.0 - c.zoom);
  if (c.gamma != 1.0) {
    cv::Mat lut(1, 256, CV_8U);
    for (int v = 0; v < 256; ++v)
      lut.at<std::uint8_t>(v) =
          cv::saturate_cast<std::uint8_t>(255.0 * std::pow(v / 255.0, c.gamma));
    cv::Mat mapped;
    cv::LUT(out, lut, mapped);
    out = mapped;
  }
  if (c.blur > 0.0) {
    cv::Mat blurred;
    cv::GaussianBlur(out, blurred, cv::Size(), c.blur);
    out = blurred;
  }
  if (c.noise > 0.0) {
    cv::Mat noise(out.size(), CV_32FC(out.channels()));
    rng.fill(noise, cv::RNG::NORMAL, 0.0, c.noise);
    cv::Mat f, noisy;
    out.convertTo(f, CV_32F);
    f += noise;
    f.convertTo(noisy, out.type());  // a new buffer: `out` may still be the caller's frame
    out = noisy;
  }
  return out;
}

void makeDenseCopy(const std::string& imagesDir, const std::string& gtFile, int frames,
                   const std::string& outDir, const ChangedConditions& conditions) {
  if (frames < 1 || frames > 16) throw Error(fmt::format("--frames {} is outside 1..16", frames));
  validate(conditions);
  cv::RNG rng(conditions.seed);
  const auto files = listImages(imagesDir, {}, {fs::path(gtFile)});
  const GroundTruth truth = loadGroundTruth(gtFile, files.size());
  const bool changes = conditions.shift != 0.0 || conditions.zoom != 0.0 ||
                       conditions.gamma != 1.0 || conditions.blur != 0.0 || conditions.noise != 0.0;
  if (conditions.from < 0 && changes)
    throw Error(
        "--shift, --zoom, --gamma, --blur and --noise change the frames from "
        "--changed-from on: give it (0-based, the first image of the second traversal)");
  if (conditions.from >= 0 && static_cast<std::size_t>(conditions.from) >= files.size())
    throw Error(fmt::format("--changed-from {} is not below the {} images of '{}'", conditions.from,
                            files.size(), imagesDir));
  if (conditions.from >= 0 && !changes)
    spdlog::warn(
        "--changed-from {} without --shift, --zoom, --gamma, --blur or --noise: the "
        "frames are copied unchanged",
        conditions.from);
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
        cv::Mat frame = cropResized(image, scale);
        if (conditions.from >= 0 && i >= static_cast<std::size_t>(conditions.from))
          frame = changed(frame, conditions, rng);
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
  auto conditions = std::make_shared<ChangedConditions>();
  c->add_option("--changed-from", conditions->from,
                "0-based image from which frames are seen under changed conditions (the second "
                "traversal); -1 = none")
      ->capture_default_str();
  c->add_option("--shift", conditions->shift,
                "changed frames: the view slid sideways by this share of the width (-0.5..0.5)")
      ->capture_default_str();
  c->add_option("--zoom", conditions->zoom,
                "changed frames: this share of the width and height cropped around the centre, "
                "resized back (0..0.5)")
      ->capture_default_str();
  c->add_option("--gamma", conditions->gamma, "changed frames: gamma (> 1 darker)")
      ->capture_default_str();
  c->add_option("--blur", conditions->blur, "changed frames: Gaussian blur sigma, pixels")
      ->capture_default_str();
  c->add_option("--noise", conditions->noise,
                "changed frames: Gaussian noise sigma per colour channel, grey levels (about "
                "0.67 of it in the grey image)")
      ->capture_default_str();
  c->add_option("--seed", conditions->seed, "seed of the noise")->capture_default_str();
  c->callback([=] { makeDenseCopy(*images, *gt, *frames, *out, *conditions); });
}

}  // namespace fabmap::cli
