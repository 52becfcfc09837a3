#pragma once
// e^x over arrays of log-space values: the normalisation of a posterior over a large map takes
// one per place, and glibc's exp, called once per value, was most of the update's work after
// the likelihoods (a million places: ~7 ms of exps per update, docs/BENCHMARKS.md).

#include <span>

namespace fabmap {

// Replaces each x of `values` by e^x. Within [-708, 709] (normal results) by a range reduction
// to |r| <= ln2 / 2 and a degree-13 Taylor polynomial, evaluated over several values at once
// (with AVX2 where the processor has it; no fused multiply-add, so the results are the same to
// the bit on every x86-64): within 1 ulp of the exact value, as std::exp is, and ~4x faster.
// Other values (subnormal or infinite results, NaN) go to std::exp.
void exponentials(std::span<double> values);
// The same without AVX2, whatever the processor: for the tests that the two agree to the bit.
void exponentialsWithoutAvx2(std::span<double> values);

}  // namespace fabmap
