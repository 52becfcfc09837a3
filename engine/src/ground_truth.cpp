#include <fmt/format.h>
#include <matio.h>
#include <algorithm>
#include <cctype>
#include <fstream>
#include <memory>
#include <opencv2/imgcodecs.hpp>
#include <sstream>

#include "fabmap/evaluation.hpp"
#include "fabmap/types.hpp"

namespace fabmap {

bool GroundTruth::hasEarlierMatch(std::size_t k) const {
  for (std::size_t j = 0; j < k; ++j)
    if (same(k, j)) return true;
  return false;
}

GroundTruth GroundTruth::every(std::size_t stride, std::size_t offset) const {
  if (stride == 0) throw Error("a stride of 0 images keeps nothing: give 1 or more");
  if (stride == 1 && offset == 0) return *this;
  if (offset >= stride || offset >= n_)
    throw Error(fmt::format("stride offset {} is not below the stride {} and the {} images", offset,
                            stride, n_));
  GroundTruth kept((n_ - offset + stride - 1) / stride);
  for (std::size_t i = 0; i < kept.size(); ++i)
    for (std::size_t j = 0; j < i; ++j)
      if (same(offset + i * stride, offset + j * stride)) kept.mark(i, j);
  return kept;
}

std::size_t GroundTruth::positivePairs() const {
  std::size_t count = 0;
  for (std::size_t i = 0; i < n_; ++i)
    for (std::size_t j = 0; j < i; ++j) count += same(i, j);
  return count;
}

namespace {

void checkSize(std::size_t found, std::size_t expected, const std::string& where) {
  if (expected > 0 && found != expected) {
    throw Error(
        fmt::format("{} covers {} images, but the sequence has {}", where, found, expected));
  }
}

GroundTruth fromImage(const std::filesystem::path& path, std::size_t images) {
  const std::string where = fmt::format("ground truth '{}'", path.string());
  cv::Mat m = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
  if (m.empty()) throw Error(fmt::format("cannot read {} as an image", where));
  if (m.rows != m.cols)
    throw Error(fmt::format("{} is {} x {}, not square", where, m.rows, m.cols));
  checkSize(static_cast<std::size_t>(m.rows), images, where);
  GroundTruth gt(m.rows);
  for (int i = 0; i < m.rows; ++i)
    for (int j = 0; j < m.cols; ++j)
      if (i != j && m.at<std::uint8_t>(i, j) == 255) gt.mark(i, j);
  return gt;
}

GroundTruth fromMat(const std::filesystem::path& path, std::size_t images) {
  const std::string where = fmt::format("ground truth '{}'", path.string());
  std::unique_ptr<mat_t, decltype(&Mat_Close)> file(Mat_Open(path.string().c_str(), MAT_ACC_RDONLY),
                                                    &Mat_Close);
  if (!file) throw Error(fmt::format("cannot open {} as a MATLAB file", where));
  std::unique_ptr<matvar_t, decltype(&Mat_VarFree)> var(Mat_VarRead(file.get(), "truth"),
                                                        &Mat_VarFree);
  if (!var) throw Error(fmt::format("{} has no variable 'truth'", where));
  if (var->rank != 2 || var->dims[0] != var->dims[1]) {
    throw Error(fmt::format("{}: 'truth' is not a square matrix", where));
  }
  if (var->isComplex || var->data == nullptr) {
    throw Error(fmt::format("{}: 'truth' is not a real numeric matrix", where));
  }
  const std::size_t n = var->dims[0];
  checkSize(n, images, where);
  GroundTruth gt(n);
  auto value = [&](std::size_t idx) -> double {
    switch (var->data_type) {
      case MAT_T_DOUBLE:
        return static_cast<const double*>(var->data)[idx];
      case MAT_T_SINGLE:
        return static_cast<const float*>(var->data)[idx];
      case MAT_T_UINT8:
        return static_cast<const std::uint8_t*>(var->data)[idx];
      case MAT_T_INT8:
        return static_cast<const std::int8_t*>(var->data)[idx];
      case MAT_T_UINT16:
        return static_cast<const std::uint16_t*>(var->data)[idx];
      case MAT_T_INT16:
        return static_cast<const std::int16_t*>(var->data)[idx];
      case MAT_T_UINT32:
        return static_cast<const std::uint32_t*>(var->data)[idx];
      case MAT_T_INT32:
        return static_cast<const std::int32_t*>(var->data)[idx];
      default:
        throw Error(fmt::format("{}: unsupported element type of 'truth'", where));
    }
  };
  if (var->class_type == MAT_C_SPARSE)
    throw Error(fmt::format("{}: sparse 'truth' is not supported", where));
  // MATLAB stores column-major: element (i, j) at j * n + i.
  for (std::size_t j = 0; j < n; ++j)
    for (std::size_t i = 0; i < n; ++i)
      if (i != j && value(j * n + i) != 0.0) gt.mark(i, j);
  return gt;
}

GroundTruth fromCsv(const std::filesystem::path& path, std::size_t images) {
  const std::string where = fmt::format("ground truth '{}'", path.string());
  std::ifstream in(path);
  if (!in) throw Error(fmt::format("cannot open {}", where));
  std::vector<std::pair<std::size_t, std::size_t>> pairs;
  std::string line;
  std::size_t lineNo = 0, largest = 0;
  while (std::getline(in, line)) {
    ++lineNo;
    if (auto hash = line.find('#'); hash != std::string::npos) line.resize(hash);
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::replace(line.begin(), line.end(), ',', ' ');
    std::istringstream fields(line);
    long long i = -1, j = -1;
    std::string rest;
    if (!(fields >> i >> j) || (fields >> rest) || i < 0 || j < 0) {
      const bool header =
          lineNo == 1 &&
          std::none_of(line.begin(), line.end(), [](unsigned char c) { return std::isdigit(c); });
      if (header) continue;
      throw Error(fmt::format("ground truth {}:{}: expected 'i,j' with two 0-based image indices",
                              path.string(), lineNo));
    }
    pairs.emplace_back(i, j);
    largest = std::max<std::size_t>(largest, std::max(i, j));
  }
  const std::size_t n = images > 0 ? images : largest + 1;
  GroundTruth gt(n);
  for (auto [i, j] : pairs) {
    if (i >= n || j >= n) {
      throw Error(
          fmt::format("{}: pair ({}, {}) is beyond the {} images of the sequence", where, i, j, n));
    }
    if (i != j) gt.mark(i, j);
  }
  return gt;
}

}  // namespace

GroundTruth loadGroundTruth(const std::filesystem::path& path, std::size_t images) {
  if (!std::filesystem::exists(path)) {
    throw Error(fmt::format("ground truth file '{}' does not exist", path.string()));
  }
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (ext == ".bmp" || ext == ".png" || ext == ".pgm") return fromImage(path, images);
  if (ext == ".mat") return fromMat(path, images);
  if (ext == ".csv" || ext == ".txt") return fromCsv(path, images);
  throw Error(
      fmt::format("ground truth '{}': unknown format '{}' (expected .bmp/.png image, "
                  ".mat or .csv)",
                  path.string(), ext));
}

}  // namespace fabmap
