#include "fabmap/exponentials.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>

namespace fabmap {
namespace {

constexpr double kLow = -708.0, kHigh = 709.0;  // e^x is a normal double in between
constexpr double kZero = -746.0;                // and rounds to 0 below this

// Several values at a time, in GCC's vector extensions: four in an AVX2 register, two in an
// SSE2 one. Left to the auto-vectoriser (the loop of session 12), the loop stayed scalar at -O2
// (GCC 12's cheap cost model does not vectorise a loop of unknown trip count): 7 ns a value, as
// glibc's exp.
template <std::size_t kWidth>
struct Lanes;
template <>
struct Lanes<4> {
  using Doubles = double __attribute__((vector_size(32)));
  using Bits = std::int64_t __attribute__((vector_size(32)));
};
template <>
struct Lanes<2> {
  using Doubles = double __attribute__((vector_size(16)));
  using Bits = std::int64_t __attribute__((vector_size(16)));
};

// e^x for x in [kLow, kHigh]: x = k ln2 + r, k an integer, |r| <= ln2 / 2 (ln2 in two parts,
// the first with trailing zero bits, so that k * kLn2Hi is exact), e^r by its Taylor series to
// r^13 (truncation below 1e-17 relative), 2^k from the bits of k. Every lane does the IEEE
// operations of the scalar form, in its order. In place: a 32-byte vector passed by value has
// another ABI with AVX than without (-Wpsabi), and so has std::bit_cast's result.
template <typename Doubles, typename Bits>
[[gnu::always_inline]] inline void expInRange(Doubles& x) {
  constexpr double kLog2e = 1.4426950408889634;
  constexpr double kShift = 0x1.8p52;  // adding it rounds to an integer, kept in the low bits
  constexpr double kLn2Hi = 6.93147180369123816490e-01, kLn2Lo = 1.90821492927058770002e-10;
  const Doubles t = x * kLog2e + kShift;
  const Doubles k = t - kShift;
  const Doubles r = (x - k * kLn2Hi) - k * kLn2Lo;
  Doubles p = r * (1.0 / 6227020800.0) + 1.0 / 479001600.0;  // 1/13!, 1/12!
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
  const Bits scale = (__builtin_bit_cast(Bits, t) + 1023) << 52;
  x = (1.0 + p) * __builtin_bit_cast(Doubles, scale);
}

// A value std::exp must give: outside the polynomial's range and not below kZero (a NaN too).
inline bool outsideRange(double x) {
  return !(x >= kLow && x <= kHigh) && !(x < kZero);
}

// kWidth values: the polynomial on the values clamped to its range, 0 below kZero (e^x rounds
// to 0 there: a large map's far places). Returns true when one is outsideRange.
template <std::size_t kWidth>
[[gnu::always_inline]] inline bool lanes(double* v) {
  using Doubles = typename Lanes<kWidth>::Doubles;
  using Bits = typename Lanes<kWidth>::Bits;
  Doubles x;
  std::memcpy(&x, v, sizeof x);
  const Doubles low = x < kLow ? Doubles{} + kLow : x;
  Doubles e = low > kHigh ? Doubles{} + kHigh : low;
  expInRange<Doubles, Bits>(e);
  const Doubles out = x < kZero ? Doubles{} : e;
  std::memcpy(v, &out, sizeof out);
  const Bits outside = ~((x >= kLow) & (x <= kHigh)) & ~(x < kZero);
  std::int64_t any = 0;
  for (std::size_t l = 0; l < kWidth; ++l) any |= outside[l];
  return any != 0;
}

template <std::size_t kWidth>
[[gnu::always_inline]] inline void block(double* values, std::size_t n) {
  std::size_t i = 0;
  for (; i + kWidth <= n; i += kWidth) {
    double in[kWidth];
    std::copy(values + i, values + i + kWidth, in);
    if (lanes<kWidth>(values + i)) [[unlikely]] {
      for (std::size_t l = 0; l < kWidth; ++l)
        if (outsideRange(in[l])) values[i + l] = std::exp(in[l]);
    }
  }
  if (i == n) return;
  // The last values, padded with zeros.
  double tail[kWidth] = {};
  std::copy(values + i, values + n, tail);
  lanes<kWidth>(tail);
  for (std::size_t l = 0; i + l < n; ++l)
    values[i + l] = outsideRange(values[i + l]) ? std::exp(values[i + l]) : tail[l];
}

[[gnu::target("avx2")]] void blockAvx2(double* values, std::size_t n) {
  block<4>(values, n);
}
void blockBaseline(double* values, std::size_t n) {
  block<2>(values, n);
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
