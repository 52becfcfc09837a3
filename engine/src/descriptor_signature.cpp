#include "fabmap/descriptor_signature.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>

#include "fabmap/types.hpp"

namespace fabmap {
namespace {

// Standard normal deviates by Box-Muller from mt19937_64, whose output the standard fixes
// (std::normal_distribution's algorithm is the library's own).
class Gaussian {
 public:
  explicit Gaussian(std::uint64_t seed) : rng_(seed) {}
  double operator()() {
    const double u1 = (static_cast<double>(rng_() >> 11) + 0.5) * 0x1p-53;
    const double u2 = static_cast<double>(rng_() >> 11) * 0x1p-53;
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2);
  }

 private:
  std::mt19937_64 rng_;
};

float dot(const float* a, const float* b, int n) {
  float s = 0.0f;
  for (int j = 0; j < n; ++j) s += a[j] * b[j];
  return s;
}

}  // namespace

SignatureProjection::SignatureProjection(const cv::Mat& centers) : dimension_(centers.cols) {
  if (centers.type() != CV_32F || centers.rows < 1 || centers.cols < kBits)
    throw Error(fmt::format(
        "descriptor signatures need CV_32F word centres of at least {} dimensions, not {} x {}",
        kBits, centers.rows, centers.cols));
  const int d = dimension_;
  // Orthonormal directions: Gram-Schmidt (twice, for precision) on Gaussian vectors.
  std::vector<double> basis(static_cast<std::size_t>(kBits) * d);
  Gaussian gaussian(0x5167'6e61'7475'7265ull);
  for (double& v : basis) v = gaussian();
  for (int b = 0; b < kBits; ++b) {
    double* row = &basis[static_cast<std::size_t>(b) * d];
    for (int pass = 0; pass < 2; ++pass) {
      for (int a = 0; a < b; ++a) {
        const double* prev = &basis[static_cast<std::size_t>(a) * d];
        double p = 0.0;
        for (int j = 0; j < d; ++j) p += row[j] * prev[j];
        for (int j = 0; j < d; ++j) row[j] -= p * prev[j];
      }
    }
    double norm = 0.0;
    for (int j = 0; j < d; ++j) norm += row[j] * row[j];
    norm = std::sqrt(norm);
    for (int j = 0; j < d; ++j) row[j] /= norm;
  }
  directions_.assign(basis.begin(), basis.end());
  offsets_.resize(kBits);
  std::vector<float> projections(static_cast<std::size_t>(centers.rows));
  for (int b = 0; b < kBits; ++b) {
    const float* direction = &directions_[static_cast<std::size_t>(b) * d];
    for (int r = 0; r < centers.rows; ++r)
      projections[r] = dot(direction, centers.ptr<float>(r), d);
    auto middle = projections.begin() + static_cast<std::ptrdiff_t>(projections.size() / 2);
    std::nth_element(projections.begin(), middle, projections.end());
    offsets_[b] = *middle;
  }
}

Signature SignatureProjection::of(const float* descriptor) const {
  Signature s{};
  for (int b = 0; b < kBits; ++b) {
    const float p =
        dot(&directions_[static_cast<std::size_t>(b) * dimension_], descriptor, dimension_);
    if (p > offsets_[b]) s[b / 64] |= std::uint64_t{1} << (b % 64);
  }
  return s;
}

std::vector<Signature> SignatureProjection::of(const cv::Mat& descriptors) const {
  if (descriptors.empty()) return {};
  if (descriptors.type() != CV_32F || descriptors.cols != dimension_)
    throw Error(fmt::format("descriptor signatures: descriptors of width {}, expected {}",
                            descriptors.cols, dimension_));
  std::vector<Signature> out(static_cast<std::size_t>(descriptors.rows));
  for (int r = 0; r < descriptors.rows; ++r) out[r] = of(descriptors.ptr<float>(r));
  return out;
}

}  // namespace fabmap
