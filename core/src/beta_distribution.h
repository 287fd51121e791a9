// Student-t and F distribution helpers for the history statistics
// (history.cc, core/METHOD.md §8). Private to core: not part of the public
// headers. core links only Eigen, so these are implemented here instead of
// taken from Boost.Math.
//
// Accuracy (checked in tests/core/beta_distribution_test.cc against printed
// tables and closed forms):
//  - RegularizedBeta: the continued fraction of I_x(a, b) by the modified
//    Lentz method (Numerical Recipes, 3rd ed., §6.4, betacf), with the
//    symmetry I_x(a, b) = 1 − I_{1−x}(b, a) where it converges faster;
//    relative error ~1e-13 for a, b up to ~1e4.
//  - StudentTQuantile: bisection on the CDF to 1e-12 in t.
#pragma once

namespace servodrift::core::internal {

// Regularised incomplete beta I_x(a, b), a, b > 0, 0 ≤ x ≤ 1. NaN for
// invalid arguments.
double RegularizedBeta(double a, double b, double x);

// P(T ≤ t) for Student's t with ν > 0 degrees of freedom (ν need not be an
// integer): 1 − ½ I_{ν/(ν+t²)}(ν/2, ½) for t ≥ 0, by symmetry below (for
// t² < ν through ½ + ½ I_{t²/(ν+t²)}(½, ν/2), which keeps its precision at 0).
double StudentTCdf(double t, double nu);

// Two-sided p-value P(|T| ≥ |t|) = I_{ν/(ν+t²)}(ν/2, ½).
double StudentTTwoSidedP(double t, double nu);

// The t with P(T ≤ t) = p, 0 < p < 1, ν > 0; NaN otherwise.
double StudentTQuantile(double p, double nu);

// Upper tail P(F ≥ f) of Fisher's F with (d1, d2) degrees of freedom:
// I_{d2/(d2+d1 f)}(d2/2, d1/2); 1 for f ≤ 0.
double FUpperP(double f, double d1, double d2);

}  // namespace servodrift::core::internal
