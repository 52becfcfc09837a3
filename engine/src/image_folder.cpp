#include "fabmap/image_folder.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <algorithm>
#include <cctype>
#include <opencv2/imgcodecs.hpp>

#include "fabmap/types.hpp"

namespace fabmap {

bool naturalLess(const std::string& a, const std::string& b) {
  std::size_t i = 0, j = 0;
  auto digit = [](char c) { return std::isdigit(static_cast<unsigned char>(c)) != 0; };
  while (i < a.size() && j < b.size()) {
    if (digit(a[i]) && digit(b[j])) {
      std::size_t ei = i, ej = j;
      while (ei < a.size() && digit(a[ei])) ++ei;
      while (ej < b.size() && digit(b[ej])) ++ej;
      // Compare the numbers without converting (no overflow): skip leading zeros, then
      // a longer run is larger, then lexicographic.
      std::size_t si = i, sj = j;
      while (si + 1 < ei && a[si] == '0') ++si;
      while (sj + 1 < ej && b[sj] == '0') ++sj;
      if (ei - si != ej - sj) return ei - si < ej - sj;
      const int c = a.compare(si, ei - si, b, sj, ej - sj);
      if (c != 0) return c < 0;
      if (ei - i != ej - j) return ei - i < ej - j;
      i = ei;
      j = ej;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

bool isGroundTruthPicture(const std::filesystem::path& file) {
  std::string stem = file.stem().string();
  std::transform(stem.begin(), stem.end(), stem.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  const auto endsWith = [&](std::string_view tail) {
    return stem.size() >= tail.size() &&
           stem.compare(stem.size() - tail.size(), tail.size(), tail) == 0;
  };
  return endsWith("_gt") || endsWith("groundtruth") || endsWith("ground_truth") ||
         endsWith("ground-truth");
}

std::vector<std::filesystem::path> listImages(const std::string& dir,
                                              const std::vector<std::string>& extensions,
                                              const std::vector<std::filesystem::path>& exclude) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw Error(fmt::format("'{}' is not a folder", dir));
  static const std::vector<std::string> defaults = {"jpg", "jpeg", "png",  "bmp", "pgm",
                                                    "ppm", "tif",  "tiff", "webp"};
  const auto& wanted = extensions.empty() ? defaults : extensions;
  std::vector<fs::path> skip;
  for (const auto& p : exclude) skip.push_back(fs::weakly_canonical(p, ec));
  std::vector<fs::path> images;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (!entry.is_regular_file()) continue;
    std::string ext = entry.path().extension().string();
    if (!ext.empty()) ext.erase(0, 1);
    std::transform(ext.begin(), ext.end(), ext.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    if (std::find(wanted.begin(), wanted.end(), ext) == wanted.end()) continue;
    if (std::find(skip.begin(), skip.end(), fs::weakly_canonical(entry.path(), ec)) != skip.end())
      continue;
    if (isGroundTruthPicture(entry.path())) {
      spdlog::debug("'{}' is a ground-truth picture, not an image of the sequence",
                    entry.path().string());
      continue;
    }
    images.push_back(entry.path());
  }
  if (images.empty()) {
    std::string list;
    for (const auto& e : wanted) list += (list.empty() ? "" : ", ") + e;
    throw Error(fmt::format("folder '{}' has no images (looked for {} files)", dir, list));
  }
  std::sort(images.begin(), images.end(), [](const fs::path& x, const fs::path& y) {
    return naturalLess(x.filename().string(), y.filename().string());
  });
  return images;
}

cv::Mat loadGreyImage(const std::filesystem::path& path) {
  cv::Mat image;
  try {
    image = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
  } catch (const cv::Exception& e) {
    throw Error(fmt::format("cannot read image '{}': {}", path.string(), e.what()));
  }
  if (image.empty()) {
    throw Error(
        fmt::format("cannot read image '{}': not a decodable image, or empty", path.string()));
  }
  return image;
}

}  // namespace fabmap
