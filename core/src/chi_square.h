// Chi-square distribution helpers shared by evaluation.cc (CI of a residual
// standard deviation) and allan.cc (CI of an Allan deviation). Private to
// core: not part of the public headers. core links only Eigen, so these are
// implemented here instead of taken from Boost.Math.
//
// Accuracy (checked in tests/core/chi_square_test.cc):
//  - RegularizedGammaP: series / Lentz continued fraction (Numerical Recipes,
//    3rd ed., §6.2), relative error ~1e-13 for a up to ~1e6; the log-gamma
//    is a Lanczos approximation (g = 7, 9 terms), relative error < 1e-14.
//  - ChiSquareQuantile: safeguarded Newton iteration on P(ν/2, x/2) = p,
//    started from Wilson–Hilferty, to a relative tolerance of 1e-12 in x;
//    agrees with printed tables to all their digits (e.g. χ²_{0.975,10} =
//    20.483, χ²_{0.025,10} = 3.247, χ²_{0.975,100} = 129.561).
//  - WilsonHilfertyQuantile: the closed form alone (Wilson & Hilferty 1931).
//    Measured worst relative error over p ∈ [0.025, 0.975] (lower tail
//    worst): 48 % at ν = 2, 4 % at ν = 5, 0.75 % at ν = 10, 7.7e-5 at
//    ν = 100, 1.7e-6 at ν = 1000 — too coarse for the small n_eff of
//    correlated residuals, hence the exact path; WH is only the start value.
#pragma once

namespace servodrift::core::internal {

// ln Γ(a) for a > 0 (Lanczos approximation).
double LogGamma(double a);

// Regularised lower incomplete gamma P(a, x) = γ(a, x)/Γ(a), a > 0, x ≥ 0.
// NaN for invalid arguments.
double RegularizedGammaP(double a, double x);

// Standard normal quantile Φ⁻¹(p), 0 < p < 1 (Acklam's rational
// approximation refined by one Halley step; relative error ~1e-15).
double NormalQuantile(double p);

// Chi-square quantile: the x with P(χ²_ν ≤ x) = p, for ν > 0 (not
// necessarily an integer — equivalent degrees of freedom are fractional).
// p ≤ 0 gives 0, p ≥ 1 gives +∞, ν ≤ 0 or NaN inputs give NaN.
double ChiSquareQuantile(double p, double nu);

// Wilson–Hilferty approximation of the same quantile:
//   x ≈ ν (1 − 2/(9ν) + z_p √(2/(9ν)))³, z_p = Φ⁻¹(p).
double WilsonHilfertyQuantile(double p, double nu);

}  // namespace servodrift::core::internal
