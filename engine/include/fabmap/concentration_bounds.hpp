#pragma once
// Tail bounds for the remaining sum of a likelihood race (ALGORITHM.md section 6, ICRA 2008
// Eq. 9-12) and their inverses: the lead Delta beyond which a trailing hypothesis can catch
// up with probability at most epsilon.

namespace fabmap {

// g(u) = sqrt(1 + u^2) - 1 - u asinh(u): 0 at u = 0, decreasing and concave for u >= 0.
double bennettG(double u);

// The u >= 0 with g(u) = target, for target <= 0; Newton from the right of the root
// (where it converges monotonically for a concave decreasing g), to 1e-12 relative.
double inverseBennettG(double target);

// Bennett's inequality for a sum S of independent, symmetric, zero-mean X_q with |X_q| <= M
// and sum of variances v: P(S >= delta) <= exp((v / M^2) g(delta M / v)).
// M = 0 or v = 0 means nothing is left to change: the bound is 0 for delta > 0.
double bennettTailBound(double delta, double maxAbs, double variance);

// The smallest delta >= 0 whose Bennett bound is <= epsilon (0 when M = 0 or v = 0).
double bennettThreshold(double epsilon, double maxAbs, double variance);

// Bennett's inequality in its classical one-sided form, for a sum S of independent zero-mean X_q
// with X_q <= b (bounded above only; not symmetric) and sum of variances v:
// P(S >= delta) <= exp(-(v / b^2) h(delta b / v)), h(u) = (1 + u) ln(1 + u) - u. For the race
// against a leader whose final score is known exactly: one hypothesis' remaining sum about its
// mean, not the difference of two hypotheses' (BailoutSearch).
double bennettH(double u);
double oneSidedBennettTailBound(double delta, double maxUp, double variance);
// The smallest delta >= 0 whose one-sided bound is <= epsilon (0 when b = 0 or v = 0).
double oneSidedBennettThreshold(double epsilon, double maxUp, double variance);

// Hoeffding for X_q in [-r_q, r_q]: P(S >= delta) <= exp(-delta^2 / (2 sum r_q^2)).
double hoeffdingTailBound(double delta, double sumSquaredRanges);
double hoeffdingThreshold(double epsilon, double sumSquaredRanges);

}  // namespace fabmap
