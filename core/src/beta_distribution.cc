// Student-t and F distribution helpers; see beta_distribution.h.
#include "beta_distribution.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "chi_square.h"

namespace servodrift::core::internal {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kEps = 1e-15;    // continued-fraction stop
constexpr double kTiny = 1e-300;  // Lentz's guard against division by 0
constexpr int kMaxBetaTerms = 100000;
constexpr double kQuantileAbsTol = 1e-12;
constexpr int kMaxBisections = 400;

// Continued fraction of I_x(a, b) · B(a, b) / (x^a (1−x)^b / a), modified
// Lentz (Numerical Recipes §6.4, betacf); converges fast for
// x < (a + 1)/(a + b + 2).
double BetaContinuedFraction(double a, double b, double x) {
  const double qab = a + b;
  const double qap = a + 1.0;
  const double qam = a - 1.0;
  double c = 1.0;
  double d = 1.0 - qab * x / qap;
  if (std::abs(d) < kTiny) d = kTiny;
  d = 1.0 / d;
  double h = d;
  for (int m = 1; m < kMaxBetaTerms; ++m) {
    const double m2 = 2.0 * m;
    double aa = m * (b - m) * x / ((qam + m2) * (a + m2));
    d = 1.0 + aa * d;
    if (std::abs(d) < kTiny) d = kTiny;
    c = 1.0 + aa / c;
    if (std::abs(c) < kTiny) c = kTiny;
    d = 1.0 / d;
    h *= d * c;
    aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
    d = 1.0 + aa * d;
    if (std::abs(d) < kTiny) d = kTiny;
    c = 1.0 + aa / c;
    if (std::abs(c) < kTiny) c = kTiny;
    d = 1.0 / d;
    const double del = d * c;
    h *= del;
    if (std::abs(del - 1.0) < kEps) break;
  }
  return h;
}

}  // namespace

double RegularizedBeta(double a, double b, double x) {
  if (!(a > 0.0) || !(b > 0.0) || !(x >= 0.0) || !(x <= 1.0)) return kNaN;
  if (x == 0.0) return 0.0;
  if (x == 1.0) return 1.0;
  const double log_front =
      LogGamma(a + b) - LogGamma(a) - LogGamma(b) + a * std::log(x) + b * std::log1p(-x);
  const double front = std::exp(log_front);
  if (x < (a + 1.0) / (a + b + 2.0)) return front * BetaContinuedFraction(a, b, x) / a;
  return 1.0 - front * BetaContinuedFraction(b, a, 1.0 - x) / b;
}

double StudentTTwoSidedP(double t, double nu) {
  if (!(nu > 0.0) || std::isnan(t)) return kNaN;
  if (std::isinf(t)) return 0.0;
  const double t2 = t * t;
  // Near t = 0, x = ν/(ν + t²) rounds to 1: use the central form
  // P(|T| < |t|) = I_{t²/(ν+t²)}(½, ν/2) there.
  if (t2 < nu) return 1.0 - RegularizedBeta(0.5, 0.5 * nu, t2 / (nu + t2));
  return RegularizedBeta(0.5 * nu, 0.5, nu / (nu + t2));
}

double StudentTCdf(double t, double nu) {
  if (!(nu > 0.0) || std::isnan(t)) return kNaN;
  const double t2 = t * t;
  if (t2 < nu) {
    const double central = 0.5 * RegularizedBeta(0.5, 0.5 * nu, t2 / (nu + t2));
    return t >= 0.0 ? 0.5 + central : 0.5 - central;
  }
  const double tail = 0.5 * StudentTTwoSidedP(t, nu);
  return t >= 0.0 ? 1.0 - tail : tail;
}

double StudentTQuantile(double p, double nu) {
  if (!(p > 0.0 && p < 1.0) || !(nu > 0.0)) return kNaN;
  // Bracket: the normal quantile widened until the CDF straddles p (the t
  // tails are heavier, so the bracket grows at most a few times).
  const double z = NormalQuantile(p);
  double lo = std::min(z, 0.0) - 1.0;
  double hi = std::max(z, 0.0) + 1.0;
  while (StudentTCdf(lo, nu) > p) lo *= 2.0;
  while (StudentTCdf(hi, nu) < p) hi *= 2.0;
  for (int i = 0; i < kMaxBisections && hi - lo > kQuantileAbsTol; ++i) {
    const double mid = 0.5 * (lo + hi);
    if (StudentTCdf(mid, nu) < p) {
      lo = mid;
    } else {
      hi = mid;
    }
  }
  return 0.5 * (lo + hi);
}

double FUpperP(double f, double d1, double d2) {
  if (!(d1 > 0.0) || !(d2 > 0.0) || std::isnan(f)) return kNaN;
  if (f <= 0.0) return 1.0;
  if (std::isinf(f)) return 0.0;
  return RegularizedBeta(0.5 * d2, 0.5 * d1, d2 / (d2 + d1 * f));
}

}  // namespace servodrift::core::internal
