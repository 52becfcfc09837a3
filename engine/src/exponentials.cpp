#include "fabmap/exponentials.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>

namespace fabmap {
namespace {

constexpr double kLow = -708.0, kHigh = 709.0;  // e^x is a normal double in between
constexpr double kZero = -746.0;                // and rounds to 0 below this

// e^x for x in [kLow, kHigh]: x = k ln2 + r, k an integer, |r| <= ln2 / 2 (ln2 in two parts,
// the first with trailing zero bits, so that k * kLn2Hi is exact), e^r by its Taylor series to
// r^13 (truncation below 1e-17 relative), 2^k from the bits of k.
[[gnu::always_inline]] inline double expInRange(double x) {
  constexpr double kLog2e = 1.4426950408889634;
  constexpr double kShift = 0x1.8p52;  // adding it rounds to an integer, kept in the low bits
  constexpr double kLn2Hi = 6.93147180369123816490e-01, kLn2Lo = 1.90821492927058770002e-10;
  const double t = x * kLog2e + kShift;
  const double k = t - kShift;
  const double r = (x - k * kLn2Hi) - k * kLn2Lo;
  double p = 1.0 / 6227020800.0;  // 1/13!
  p = p * r + 1.0 / 479001600.0;
  p = p * r + 1.0 / 39916800.0;
  p = p * r + 1.0 / 3628800.0;
  p = p * r + 1.0 / 362880.0;
  p = p * r + 1.0 / 40320.0;
  p = p * r + 1.0 / 5040.0;
  p = p * r + 1.0 / 720.0;
  p = p * r + 1.0 / 120.0;
  p = p * r + 1.0 / 24.0;
  p = p * r + 1.0 / 6.0;
  p = p * r + 0.5;
  p = p * r * r + r;  // e^r - 1
  // The low bits of t hold k (two's complement): k + 1023 shifted into the exponent field.
  const std::uint64_t scale = (std::bit_cast<std::uint64_t>(t) + 1023u) << 52;
  return (1.0 + p) * std::bit_cast<double>(scale);
}

// One block: every value through the polynomial (a loop the compiler vectorises), then the
// few outside its range again through std::exp.
[[gnu::always_inline]] inline void block(double* values, std::size_t n) {
  constexpr std::size_t kBlock = 256;
  for (std::size_t b = 0; b < n; b += kBlock) {
    const std::size_t m = std::min(kBlock, n - b);
    double* const v = values + b;
    double in[kBlock];
    std::copy(v, v + m, in);
    for (std::size_t i = 0; i < m; ++i) {
      const double x = in[i];
      const double e = expInRange(x < kLow ? kLow : (x > kHigh ? kHigh : x));
      v[i] = x < kZero ? 0.0 : e;  // below kZero e^x rounds to 0 (a large map's far places)
    }
    int outside = 0;
    for (std::size_t i = 0; i < m; ++i)
      outside |= static_cast<int>(!(in[i] >= kLow && in[i] <= kHigh) && !(in[i] < kZero));
    if (!outside) continue;
    for (std::size_t i = 0; i < m; ++i)
      if (!(in[i] >= kLow && in[i] <= kHigh) && !(in[i] < kZero)) v[i] = std::exp(in[i]);
  }
}

[[gnu::target("avx2")]] void blockAvx2(double* values, std::size_t n) {
  block(values, n);
}
void blockBaseline(double* values, std::size_t n) {
  block(values, n);
}

}  // namespace

void exponentials(std::span<double> values) {
  static const bool avx2 = __builtin_cpu_supports("avx2");
  if (avx2) {
    blockAvx2(values.data(), values.size());
  } else {
    blockBaseline(values.data(), values.size());
  }
}

void exponentialsWithoutAvx2(std::span<double> values) {
  blockBaseline(values.data(), values.size());
}

}  // namespace fabmap
