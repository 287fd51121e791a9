// Tests of core/allan.h: overlapping Allan deviation, gap handling, noise
// terms with units, uniform binning.
#include "core/allan.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <random>
#include <vector>

#include "core/units.h"

namespace servodrift::core {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// Issue 2 §4: ADEV of white rate noise equals N/√τ within 5 %.
constexpr double kWhiteRelTol = 0.05;
// A point is checked against theory when its 1σ interval is at most a third
// of the tolerance (so a 5 % miss would be a > 3σ event).
constexpr double kCheckedCiFraction = kWhiteRelTol / 3.0;
// Rate random walk: K within ~10 %, log-log slope 1/2 within 0.1.
constexpr double kRrwRelTol = 0.10;
constexpr double kSlopeAbsTol = 0.10;
// Gapped vs gap-free estimates of the same record.
constexpr double kGapRelTol = 0.03;
// Brute-force reference vs the cumulative-sum implementation.
constexpr double kReferenceRelTol = 1e-9;

// White rate noise with angle random walk N (°/√h) sampled at τ0: each
// sample is the mean rate over τ0, std N/√τ0 with τ0 in hours (°/h).
std::vector<double> WhiteRate(std::size_t n, double arw_deg_per_sqrt_h, double tau0_s,
                              double bias_deg_per_h, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0,
                                         arw_deg_per_sqrt_h / std::sqrt(tau0_s / kSecondsPerHour));
  std::vector<double> y(n);
  for (double& v : y) v = bias_deg_per_h + noise(rng);
  return y;
}

// Continuous rate random walk K ((°/h)/√h): the rate diffuses with
// variance K²·t_h; each sample is its mean over τ0, approximated with
// kSubsteps sub-steps (the discrete walk alone would bias σ(τ0) by √1.5).
std::vector<double> RandomWalkRate(std::size_t n, double rrw, double tau0_s, std::uint64_t seed) {
  constexpr int kSubsteps = 16;
  const double dt_h = tau0_s / kSecondsPerHour / kSubsteps;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> step(0.0, rrw * std::sqrt(dt_h));
  std::vector<double> y(n);
  double rate = 0;
  for (double& v : y) {
    double acc = 0;
    for (int s = 0; s < kSubsteps; ++s) {
      rate += step(rng);
      acc += rate;
    }
    v = acc / kSubsteps;
  }
  return y;
}

// The definition, by brute force: σ²(mτ0) = ½⟨(ȳ_{k+m} − ȳ_k)²⟩ over the
// overlapping m-sample means ȳ_k = (1/m) Σ_{i<m} y_{k+i} whose 2m samples
// are all present.
double ReferenceAdev(const std::vector<double>& y, std::size_t m) {
  double acc = 0;
  std::size_t count = 0;
  for (std::size_t k = 0; k + 2 * m <= y.size(); ++k) {
    double a = 0, b = 0;
    bool ok = true;
    for (std::size_t i = 0; i < m; ++i) {
      a += y[k + i];
      b += y[k + m + i];
      ok = ok && std::isfinite(y[k + i]) && std::isfinite(y[k + m + i]);
    }
    if (!ok) continue;
    const double d = (b - a) / static_cast<double>(m);
    acc += d * d;
    ++count;
  }
  return std::sqrt(acc / (2.0 * static_cast<double>(count)));
}

// Least-squares slope of ln σ on ln τ over the points with τ in [lo, hi].
double LogLogSlope(const AllanResult& r, double lo_s, double hi_s) {
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  int n = 0;
  for (const AllanPoint& p : r.points) {
    if (p.tau_s < lo_s || p.tau_s > hi_s) continue;
    const double x = std::log(p.tau_s), y = std::log(p.adev_deg_per_h);
    sx += x;
    sy += y;
    sxx += x * x;
    sxy += x * y;
    ++n;
  }
  return (n * sxy - sx * sy) / (n * sxx - sx * sx);
}

TEST(OverlappingAllan, MatchesBruteForceDefinitionWithGaps) {
  std::vector<double> y = WhiteRate(200, 0.1, 1.0, 3.0, 11);
  y[17] = kNaN;
  y[90] = y[91] = y[92] = kNaN;
  const Result<AllanResult> r = OverlappingAllan(y, 1.0);
  ASSERT_TRUE(r.ok()) << r.error().message;
  ASSERT_FALSE(r->points.empty());
  std::size_t m = 1;
  for (const AllanPoint& p : r->points) {
    EXPECT_DOUBLE_EQ(p.tau_s, static_cast<double>(m));
    EXPECT_NEAR(p.adev_deg_per_h / ReferenceAdev(y, m), 1.0, kReferenceRelTol) << "m = " << m;
    EXPECT_LE(p.ci_low_deg_per_h, p.adev_deg_per_h);
    EXPECT_GE(p.ci_high_deg_per_h, p.adev_deg_per_h);
    EXPECT_GE(p.clusters, 8u);
    m *= 2;
  }
  EXPECT_LE(r->points.back().tau_s, 200.0 / 4.0);
}

TEST(OverlappingAllan, WhiteRateNoiseFollowsArwLine) {
  constexpr double kArw = 0.05;  // °/√h
  constexpr double kTau0 = 1.0;  // s
  constexpr std::size_t kN = 1u << 17;
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    const Result<AllanResult> r = OverlappingAllan(WhiteRate(kN, kArw, kTau0, 0.0, seed), kTau0);
    ASSERT_TRUE(r.ok()) << r.error().message;
    // Octave grid up to N/4, gap-free cluster counts N − 2m + 1.
    ASSERT_EQ(r->points.size(), 16u);
    int checked = 0;
    for (const AllanPoint& p : r->points) {
      const auto m = static_cast<std::size_t>(p.tau_s / kTau0);
      EXPECT_EQ(p.clusters, kN - 2 * m + 1);
      const double ci_half = 0.5 * (p.ci_high_deg_per_h - p.ci_low_deg_per_h) / p.adev_deg_per_h;
      if (ci_half > kCheckedCiFraction) continue;
      // σ(τ) = N/√τ with τ in hours.
      const double theory = kArw / std::sqrt(p.tau_s / kSecondsPerHour);
      EXPECT_NEAR(p.adev_deg_per_h / theory, 1.0, kWhiteRelTol) << "tau = " << p.tau_s;
      ++checked;
    }
    EXPECT_GE(checked, 6) << "too few well-determined points";
    EXPECT_NEAR(r->arw_deg_per_sqrt_h / kArw, 1.0, kWhiteRelTol) << "seed " << seed;
    EXPECT_EQ(r->rrw_deg_per_h_per_sqrt_h, 0.0) << "white noise has no +1/2 region";
  }
}

TEST(OverlappingAllan, ConfidenceIntervalCoversWhiteNoiseTheory) {
  // The ~68 % interval should contain N/√τ at roughly 68 % of the points.
  constexpr double kArw = 0.02;
  constexpr std::size_t kN = 1u << 14;
  constexpr double kMinFraction = 0.5;
  constexpr double kMaxFraction = 0.85;
  int inside = 0, total = 0;
  for (std::uint64_t seed = 100; seed < 140; ++seed) {
    const Result<AllanResult> r = OverlappingAllan(WhiteRate(kN, kArw, 1.0, 0.0, seed), 1.0);
    ASSERT_TRUE(r.ok());
    for (const AllanPoint& p : r->points) {
      const double theory = kArw / std::sqrt(p.tau_s / kSecondsPerHour);
      inside += (p.ci_low_deg_per_h <= theory && theory <= p.ci_high_deg_per_h) ? 1 : 0;
      ++total;
    }
  }
  const double fraction = static_cast<double>(inside) / total;
  EXPECT_GE(fraction, kMinFraction);
  EXPECT_LE(fraction, kMaxFraction);
}

TEST(OverlappingAllan, RateRandomWalkGivesHalfSlopeAndK) {
  constexpr double kRrw = 0.02;  // (°/h)/√h
  constexpr double kTau0 = 1.0;
  constexpr std::size_t kN = 1u << 15;
  for (std::uint64_t seed : {5u, 6u, 7u}) {
    const Result<AllanResult> r = OverlappingAllan(RandomWalkRate(kN, kRrw, kTau0, seed), kTau0);
    ASSERT_TRUE(r.ok()) << r.error().message;
    EXPECT_NEAR(LogLogSlope(*r, 4 * kTau0, kN / 64 * kTau0), 0.5, kSlopeAbsTol) << seed;
    // σ(τ) = K √(τ/3), τ in hours.
    EXPECT_NEAR(r->rrw_deg_per_h_per_sqrt_h / kRrw, 1.0, kRrwRelTol) << seed;
    // Its minimum is at the shortest τ.
    EXPECT_EQ(r->bias_instability_tau_s, kTau0);
  }
}

TEST(OverlappingAllan, GapsDoNotBiasTheEstimate) {
  // A 5 °/h bias plus white noise: treating the gaps as zeros would inflate
  // the deviation by orders of magnitude; skipping gapped clusters must
  // reproduce the gap-free curve.
  constexpr double kArw = 0.05;
  constexpr double kBias = 5.0;
  constexpr std::size_t kN = 1u << 16;
  constexpr std::size_t kBursts = 20, kBurstLen = 200;  // 6 % missing
  const std::vector<double> full = WhiteRate(kN, kArw, 1.0, kBias, 42);
  std::vector<double> gapped = full;
  std::mt19937_64 rng(43);
  std::uniform_int_distribution<std::size_t> where(0, kN - kBurstLen);
  for (std::size_t b = 0; b < kBursts; ++b) {
    const std::size_t at = where(rng);
    std::fill(gapped.begin() + static_cast<std::ptrdiff_t>(at),
              gapped.begin() + static_cast<std::ptrdiff_t>(at + kBurstLen), kNaN);
  }
  const Result<AllanResult> a = OverlappingAllan(full, 1.0);
  const Result<AllanResult> g = OverlappingAllan(gapped, 1.0);
  ASSERT_TRUE(a.ok());
  ASSERT_TRUE(g.ok());
  // Long τ need long gap-free spans, so the gapped curve may end earlier;
  // every τ it has is on the gap-free grid, with fewer clusters.
  ASSERT_LE(g->points.size(), a->points.size());
  ASSERT_GE(g->points.size(), 10u);
  int checked = 0;
  for (std::size_t i = 0; i < g->points.size(); ++i) {
    const AllanPoint& pa = a->points[i];
    const AllanPoint& pg = g->points[i];
    EXPECT_EQ(pa.tau_s, pg.tau_s);
    EXPECT_LT(pg.clusters, pa.clusters);
    const double ci_half = 0.5 * (pg.ci_high_deg_per_h - pg.ci_low_deg_per_h) / pg.adev_deg_per_h;
    if (ci_half > kCheckedCiFraction) continue;
    EXPECT_NEAR(pg.adev_deg_per_h / pa.adev_deg_per_h, 1.0, kGapRelTol) << "tau " << pa.tau_s;
    ++checked;
  }
  EXPECT_GE(checked, 6);
  EXPECT_NEAR(g->arw_deg_per_sqrt_h / kArw, 1.0, kWhiteRelTol);
  EXPECT_NEAR(g->arw_deg_per_sqrt_h / a->arw_deg_per_sqrt_h, 1.0, kGapRelTol);
}

TEST(OverlappingAllan, WhitePlusRandomWalkHasAFloor) {
  // σ² = N²/τ + K²τ/3 has its minimum near τ = √3 N/K (≈ 62 s here);
  // B = σ_min/0.664 at that τ.
  constexpr double kArw = 0.01, kRrw = 1.0;
  constexpr std::size_t kN = 1u << 16;
  std::vector<double> y = WhiteRate(kN, kArw, 1.0, 0.0, 8);
  const std::vector<double> rw = RandomWalkRate(kN, kRrw, 1.0, 9);
  for (std::size_t i = 0; i < kN; ++i) y[i] += rw[i];
  const Result<AllanResult> r = OverlappingAllan(y, 1.0);
  ASSERT_TRUE(r.ok());
  const auto min_it = std::min_element(
      r->points.begin(), r->points.end(),
      [](const auto& a, const auto& b) { return a.adev_deg_per_h < b.adev_deg_per_h; });
  EXPECT_DOUBLE_EQ(r->bias_instability_deg_per_h, min_it->adev_deg_per_h / 0.664);
  EXPECT_EQ(r->bias_instability_tau_s, min_it->tau_s);
  const double tau_floor_s = std::sqrt(3.0) * kArw / kRrw * kSecondsPerHour;
  EXPECT_GT(r->bias_instability_tau_s, tau_floor_s / 4);
  EXPECT_LT(r->bias_instability_tau_s, tau_floor_s * 4);
  // Both slopes are read. K comes from τ ≥ a few minutes, where an 18 h
  // record has few independent clusters: over 50 seeds its error was 7.5 %
  // rms, 18 % worst (ARW: 1.4 % worst), hence the looser bound.
  constexpr double kMixedRrwRelTol = 0.3;
  EXPECT_NEAR(r->arw_deg_per_sqrt_h / kArw, 1.0, kWhiteRelTol);
  EXPECT_NEAR(r->rrw_deg_per_h_per_sqrt_h / kRrw, 1.0, kMixedRrwRelTol);
}

TEST(OverlappingAllan, Errors) {
  EXPECT_EQ(OverlappingAllan(std::vector<double>(7, 1.0), 1.0).error().code, "too_short");
  EXPECT_EQ(OverlappingAllan(std::vector<double>(64, 1.0), 0.0).error().code, "bad_interval");
  EXPECT_EQ(OverlappingAllan(std::vector<double>(64, 1.0), -1.0).error().code, "bad_interval");
  EXPECT_EQ(OverlappingAllan(std::vector<double>(64, kNaN), 1.0).error().code, "too_short");
}

TEST(OverlappingAllan, ConstantRateGivesZeroCurveAndNoNaN) {
  const Result<AllanResult> r = OverlappingAllan(std::vector<double>(256, 3.0), 0.5);
  ASSERT_TRUE(r.ok());
  for (const AllanPoint& p : r->points) {
    EXPECT_EQ(p.adev_deg_per_h, 0.0);
    EXPECT_FALSE(std::isnan(p.ci_low_deg_per_h));
  }
  EXPECT_EQ(r->arw_deg_per_sqrt_h, 0.0);
  EXPECT_EQ(r->rrw_deg_per_h_per_sqrt_h, 0.0);
  EXPECT_EQ(r->bias_instability_deg_per_h, 0.0);
}

TEST(BinUniform, AveragesIntoBinsAndMarksEmptyOnes) {
  constexpr double kT0 = 1767225600.0;
  const std::vector<double> t = {kT0, kT0 + 0.4, kT0 + 1.0, kT0 + 1.2, kT0 + 3.5};
  const std::vector<double> rate = {1, 3, 5, 7, 9};
  const std::vector<double> b = BinUniform(t, rate, 1.0);
  ASSERT_EQ(b.size(), 4u);
  EXPECT_DOUBLE_EQ(b[0], 2.0);
  EXPECT_DOUBLE_EQ(b[1], 6.0);
  EXPECT_TRUE(std::isnan(b[2]));
  EXPECT_DOUBLE_EQ(b[3], 9.0);
}

TEST(BinUniform, SamplesOnBinBoundariesAtTenHertz) {
  // Unix-second timestamps at exactly 0.1 s steps carry ~1e-7 s of rounding;
  // each sample must still land in its own bin.
  constexpr double kT0 = 1767225600.0;
  std::vector<double> t, rate;
  for (int i = 0; i < 10000; ++i) {
    t.push_back(kT0 + 0.1 * i);
    rate.push_back(i);
  }
  const std::vector<double> b = BinUniform(t, rate, 0.1);
  ASSERT_EQ(b.size(), t.size());
  for (std::size_t i = 0; i < b.size(); ++i) ASSERT_DOUBLE_EQ(b[i], rate[i]) << i;
}

TEST(BinUniform, DegenerateInputs) {
  EXPECT_TRUE(BinUniform({}, {}, 1.0).empty());
  EXPECT_TRUE(BinUniform({0.0, 1.0}, {1.0, 2.0}, 0.0).empty());
  EXPECT_TRUE(BinUniform({0.0, 1.0}, {1.0, 2.0}, -1.0).empty());
  const std::vector<double> b = BinUniform({0.0, 1.5}, {kNaN, 2.0}, 1.0);
  ASSERT_EQ(b.size(), 2u);
  EXPECT_TRUE(std::isnan(b[0]));
  EXPECT_DOUBLE_EQ(b[1], 2.0);
}

}  // namespace
}  // namespace servodrift::core
