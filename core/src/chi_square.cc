// Chi-square distribution helpers; see chi_square.h for accuracy.
#include "chi_square.h"

#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <numbers>

namespace servodrift::core::internal {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kEps = 1e-15;           // series / continued-fraction stop
constexpr double kTiny = 1e-300;         // Lentz's guard against division by 0
constexpr int kMaxGammaTerms = 1000000;  // ≫ the ~10·√a terms needed
constexpr double kQuantileRelTol = 1e-12;
constexpr int kMaxQuantileIterations = 500;

// ln P(a, x)'s common prefactor ln(x^a e^{−x} / Γ(a)).
double LogPrefactor(double a, double x) { return a * std::log(x) - x - LogGamma(a); }

// Series γ(a, x)/Γ(a) = e^{−x} x^a / Γ(a+1) · Σ_n x^n / ((a+1)…(a+n)),
// used for x < a + 1 (Numerical Recipes §6.2, gser).
double GammaPSeries(double a, double x) {
  double ap = a;
  double term = 1.0 / a;
  double sum = term;
  for (int n = 0; n < kMaxGammaTerms; ++n) {
    ap += 1.0;
    term *= x / ap;
    sum += term;
    if (std::abs(term) < std::abs(sum) * kEps) break;
  }
  return sum * std::exp(LogPrefactor(a, x));
}

// Continued fraction for Q(a, x) = 1 − P(a, x), modified Lentz, used for
// x ≥ a + 1 (Numerical Recipes §6.2, gcf).
double GammaQContinuedFraction(double a, double x) {
  double b = x + 1.0 - a;
  double c = 1.0 / kTiny;
  double d = 1.0 / b;
  double h = d;
  for (int i = 1; i < kMaxGammaTerms; ++i) {
    const double an = -i * (i - a);
    b += 2.0;
    d = an * d + b;
    if (std::abs(d) < kTiny) d = kTiny;
    c = b + an / c;
    if (std::abs(c) < kTiny) c = kTiny;
    d = 1.0 / d;
    const double del = d * c;
    h *= del;
    if (std::abs(del - 1.0) < kEps) break;
  }
  return std::exp(LogPrefactor(a, x)) * h;
}

// Chi-square density f_ν(x) = (x/2)^{ν/2−1} e^{−x/2} / (2 Γ(ν/2)).
double ChiSquarePdf(double x, double nu) {
  const double a = 0.5 * nu;
  const double h = 0.5 * x;
  return 0.5 * std::exp((a - 1.0) * std::log(h) - h - LogGamma(a));
}

}  // namespace

double LogGamma(double a) {
  // Lanczos approximation, g = 7, n = 9 (Godfrey's coefficients), with the
  // reflection formula Γ(a)Γ(1−a) = π / sin(πa) below 1/2.
  static constexpr std::array<double, 9> kLanczos = {
      0.99999999999980993,  676.5203681218851,     -1259.1392167224028,
      771.32342877765313,   -176.61502916214059,   12.507343278686905,
      -0.13857109526572012, 9.9843695780195716e-6, 1.5056327351493116e-7};
  constexpr double kG = 7.0;
  if (!(a > 0.0)) return kNaN;
  if (a < 0.5) {
    return std::log(std::numbers::pi / std::sin(std::numbers::pi * a)) - LogGamma(1.0 - a);
  }
  const double z = a - 1.0;
  double s = kLanczos[0];
  for (std::size_t i = 1; i < kLanczos.size(); ++i) s += kLanczos[i] / (z + static_cast<double>(i));
  const double t = z + kG + 0.5;
  return 0.5 * std::log(2.0 * std::numbers::pi) + (z + 0.5) * std::log(t) - t + std::log(s);
}

double RegularizedGammaP(double a, double x) {
  if (!(a > 0.0) || !(x >= 0.0)) return kNaN;
  if (x == 0.0) return 0.0;
  if (std::isinf(x)) return 1.0;
  if (x < a + 1.0) return GammaPSeries(a, x);
  return 1.0 - GammaQContinuedFraction(a, x);
}

double NormalQuantile(double p) {
  if (!(p > 0.0 && p < 1.0)) {
    if (p == 0.0) return -kInf;
    if (p == 1.0) return kInf;
    return kNaN;
  }
  // P. J. Acklam's rational approximation (relative error < 1.15e-9).
  static constexpr std::array<double, 6> a = {-3.969683028665376e+01, 2.209460984245205e+02,
                                              -2.759285104469687e+02, 1.383577518672690e+02,
                                              -3.066479806614716e+01, 2.506628277459239e+00};
  static constexpr std::array<double, 5> b = {-5.447609879822406e+01, 1.615858368580409e+02,
                                              -1.556989798598866e+02, 6.680131188771972e+01,
                                              -1.328068155288572e+01};
  static constexpr std::array<double, 6> c = {-7.784894002430293e-03, -3.223964580411365e-01,
                                              -2.400758277161838e+00, -2.549732539343734e+00,
                                              4.374664141464968e+00,  2.938163982698783e+00};
  static constexpr std::array<double, 4> d = {7.784695709041462e-03, 3.224671290700398e-01,
                                              2.445134137142996e+00, 3.754408661907416e+00};
  constexpr double kLow = 0.02425;
  double x = 0;
  if (p < kLow) {
    const double q = std::sqrt(-2.0 * std::log(p));
    x = (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
        ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0);
  } else if (p <= 1.0 - kLow) {
    const double q = p - 0.5;
    const double r = q * q;
    x = (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q /
        (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0);
  } else {
    const double q = std::sqrt(-2.0 * std::log(1.0 - p));
    x = -(((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
        ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0);
  }
  // One Halley step on Φ(x) − p, Φ(x) = erfc(−x/√2)/2.
  const double e = 0.5 * std::erfc(-x / std::numbers::sqrt2) - p;
  const double u = e * std::sqrt(2.0 * std::numbers::pi) * std::exp(0.5 * x * x);
  return x - u / (1.0 + 0.5 * x * u);
}

double WilsonHilfertyQuantile(double p, double nu) {
  if (!(nu > 0.0) || std::isnan(p)) return kNaN;
  if (p <= 0.0) return 0.0;
  if (p >= 1.0) return kInf;
  const double h = 2.0 / (9.0 * nu);
  const double base = 1.0 - h + NormalQuantile(p) * std::sqrt(h);
  return base > 0.0 ? nu * base * base * base : 0.0;
}

double ChiSquareQuantile(double p, double nu) {
  if (!(nu > 0.0) || std::isnan(p)) return kNaN;
  if (p <= 0.0) return 0.0;
  if (p >= 1.0) return kInf;
  const double a = 0.5 * nu;
  // Safeguarded Newton on F(x) = P(ν/2, x/2) − p: F is increasing, so each
  // evaluation tightens a bracket [lo, hi]; a Newton step leaving the
  // bracket is replaced by bisection (or doubling while hi is unbounded).
  double x = WilsonHilfertyQuantile(p, nu);
  if (!(x > 0.0) || !std::isfinite(x)) x = nu;
  double lo = 0.0;
  double hi = kInf;
  for (int iter = 0; iter < kMaxQuantileIterations; ++iter) {
    const double f = RegularizedGammaP(a, 0.5 * x) - p;
    if (f == 0.0) return x;
    if (f < 0.0) {
      lo = x;
    } else {
      hi = x;
    }
    const double pdf = ChiSquarePdf(x, nu);
    double next = (pdf > 0.0 && std::isfinite(pdf)) ? x - f / pdf : kNaN;
    if (!(next > lo && next < hi)) next = std::isinf(hi) ? 2.0 * x : 0.5 * (lo + hi);
    if (std::abs(next - x) <= kQuantileRelTol * next) return next;
    x = next;
  }
  return x;
}

}  // namespace servodrift::core::internal
