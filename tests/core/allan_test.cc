// Tests of core/allan.h (core/METHOD.md §7): overlapping Allan deviation,
// gap handling, Greenhall EDF, lag-1 noise identification and 95 %
// intervals against allantools (fixtures in tests/core/fixtures, see its
// README for how they were made), and round trips of the noise-term fit.
#include "core/allan.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <fstream>
#include <limits>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "../../core/src/chi_square.h"
#include "core/units.h"

namespace servodrift::core {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// Issue 2 §4: ADEV of white rate noise equals N/√τ within 5 %.
constexpr double kWhiteRelTol = 0.05;
// A point is checked against theory when its 95 % interval (± ~1.96σ) is
// narrow enough that a 5 % miss would be a > 3σ event.
constexpr double kCheckedCiFraction = kWhiteRelTol * 1.96 / 3.0;
// Rate random walk: K within ~10 %, log-log slope 1/2 within 0.1.
constexpr double kRrwRelTol = 0.10;
constexpr double kSlopeAbsTol = 0.10;
// Gapped vs gap-free estimates of the same record.
constexpr double kGapRelTol = 0.03;
// Brute-force reference vs the cumulative-sum implementation.
constexpr double kReferenceRelTol = 1e-9;
// Agreement with allantools: oadev (same sums, different order), Greenhall
// EDF (same algorithm), chi-square interval (our quantile vs scipy's).
constexpr double kOadevRelTol = 1e-12;
constexpr double kEdfRelTol = 1e-10;
constexpr double kIntervalRelTol = 1e-9;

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
    ASSERT_TRUE(r->arw_deg_per_sqrt_h.value) << r->arw_deg_per_sqrt_h.reason;
    EXPECT_NEAR(*r->arw_deg_per_sqrt_h.value / kArw, 1.0, kWhiteRelTol) << "seed " << seed;
    EXPECT_FALSE(r->rrw_deg_per_h_per_sqrt_h.value) << "white noise has no random walk";
    EXPECT_FALSE(r->rrw_deg_per_h_per_sqrt_h.reason.empty());
  }
}

TEST(OverlappingAllan, ConfidenceIntervalCoversWhiteNoiseTheory) {
  // The 95 % interval should contain N/√τ at about 95 % of the points.
  constexpr double kArw = 0.02;
  constexpr std::size_t kN = 1u << 14;
  constexpr double kMinFraction = 0.90;
  constexpr double kMaxFraction = 0.99;
  int inside = 0, total = 0;
  for (std::uint64_t seed = 100; seed < 140; ++seed) {
    const Result<AllanResult> r = OverlappingAllan(WhiteRate(kN, kArw, 1.0, 0.0, seed), 1.0);
    ASSERT_TRUE(r.ok());
    EXPECT_EQ(r->confidence, 0.95);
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
    ASSERT_TRUE(r->rrw_deg_per_h_per_sqrt_h.value) << r->rrw_deg_per_h_per_sqrt_h.reason;
    EXPECT_NEAR(*r->rrw_deg_per_h_per_sqrt_h.value / kRrw, 1.0, kRrwRelTol) << seed;
    // Its minimum is at the shortest τ: no flicker floor inside the range.
    EXPECT_FALSE(r->bias_instability_tau_s);
    EXPECT_FALSE(r->bias_instability_deg_per_h.value);
    EXPECT_NE(r->bias_instability_deg_per_h.reason.find("no minimum"), std::string::npos);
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
  ASSERT_TRUE(g->arw_deg_per_sqrt_h.value && a->arw_deg_per_sqrt_h.value);
  EXPECT_NEAR(*g->arw_deg_per_sqrt_h.value / kArw, 1.0, kWhiteRelTol);
  EXPECT_NEAR(*g->arw_deg_per_sqrt_h.value / *a->arw_deg_per_sqrt_h.value, 1.0, kGapRelTol);
}

TEST(OverlappingAllan, WhitePlusRandomWalkHasAFloorButNoBiasInstability) {
  // σ² = N²/τ + K²τ/3 has its minimum near τ = √3 N/K (≈ 62 s here): the
  // curve has a minimum inside the range, but no flicker term, so B is null
  // while N and K are read jointly.
  constexpr double kArw = 0.01, kRrw = 1.0;
  constexpr std::size_t kN = 1u << 16;
  constexpr double kZ = 3.0;
  std::vector<double> y = WhiteRate(kN, kArw, 1.0, 0.0, 8);
  const std::vector<double> rw = RandomWalkRate(kN, kRrw, 1.0, 9);
  for (std::size_t i = 0; i < kN; ++i) y[i] += rw[i];
  const Result<AllanResult> r = OverlappingAllan(y, 1.0);
  ASSERT_TRUE(r.ok());
  ASSERT_TRUE(r->bias_instability_tau_s);
  const double tau_floor_s = std::sqrt(3.0) * kArw / kRrw * kSecondsPerHour;
  EXPECT_GT(*r->bias_instability_tau_s, tau_floor_s / 4);
  EXPECT_LT(*r->bias_instability_tau_s, tau_floor_s * 4);
  EXPECT_FALSE(r->bias_instability_deg_per_h.value) << *r->bias_instability_deg_per_h.value;
  ASSERT_TRUE(r->arw_deg_per_sqrt_h.value && r->rrw_deg_per_h_per_sqrt_h.value);
  EXPECT_NEAR(*r->arw_deg_per_sqrt_h.value, kArw, kZ * *r->arw_deg_per_sqrt_h.se);
  EXPECT_NEAR(*r->rrw_deg_per_h_per_sqrt_h.value, kRrw, kZ * *r->rrw_deg_per_h_per_sqrt_h.se);
}

TEST(OverlappingAllan, Errors) {
  EXPECT_EQ(OverlappingAllan(std::vector<double>(7, 1.0), 1.0).error().name(), "too_short");
  EXPECT_EQ(OverlappingAllan(std::vector<double>(64, 1.0), 0.0).error().name(), "bad_interval");
  EXPECT_EQ(OverlappingAllan(std::vector<double>(64, 1.0), -1.0).error().name(), "bad_interval");
  EXPECT_EQ(OverlappingAllan(std::vector<double>(64, kNaN), 1.0).error().name(), "too_short");
}

TEST(OverlappingAllan, ConstantRateGivesZeroCurveAndNoNaN) {
  const Result<AllanResult> r = OverlappingAllan(std::vector<double>(256, 3.0), 0.5);
  ASSERT_TRUE(r.ok());
  for (const AllanPoint& p : r->points) {
    EXPECT_EQ(p.adev_deg_per_h, 0.0);
    EXPECT_FALSE(std::isnan(p.ci_low_deg_per_h));
  }
  for (const NoiseTerm* t :
       {&r->quantisation_arcsec, &r->arw_deg_per_sqrt_h, &r->bias_instability_deg_per_h,
        &r->rrw_deg_per_h_per_sqrt_h, &r->rate_ramp_deg_per_h2}) {
    EXPECT_FALSE(t->value);
    EXPECT_FALSE(t->reason.empty());
  }
}

// ---- allantools fixtures -----------------------------------------------------

// A CSV with a header row, as strings by column name.
using CsvRows = std::vector<std::map<std::string, std::string>>;
CsvRows ReadCsv(const std::string& name) {
  std::ifstream in(std::string(SERVODRIFT_SOURCE_DIR) + "/tests/core/fixtures/" + name);
  CsvRows rows;
  std::string line;
  std::vector<std::string> header;
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) cells.push_back(cell);
    if (line.back() == ',') cells.emplace_back();
    if (header.empty()) {
      header = cells;
      continue;
    }
    std::map<std::string, std::string> row;
    for (std::size_t i = 0; i < header.size() && i < cells.size(); ++i) row[header[i]] = cells[i];
    rows.push_back(std::move(row));
  }
  return rows;
}

// The fixture series by name (τ0 = 0.1 s).
constexpr double kFixtureTau0 = 0.1;
std::map<std::string, std::vector<double>> FixtureSeries() {
  std::map<std::string, std::vector<double>> out;
  for (const auto& row : ReadCsv("allan_series.csv")) {
    for (const auto& [k, v] : row) out[k].push_back(std::stod(v));
  }
  return out;
}

TEST(AllantoolsFixture, OadevNoiseIdEdfAndIntervalAgree) {
  const auto series = FixtureSeries();
  ASSERT_EQ(series.size(), 5u);
  const CsvRows expected = ReadCsv("allan_expected.csv");
  ASSERT_EQ(expected.size(), 50u);
  std::map<std::string, AllanResult> ours;
  for (const auto& [name, y] : series) {
    ASSERT_EQ(y.size(), 2048u);
    Result<AllanResult> r = OverlappingAllan(y, kFixtureTau0);
    ASSERT_TRUE(r.ok()) << r.error().message;
    ours.emplace(name, std::move(r).value());
  }
  int with_id = 0;
  for (const auto& row : expected) {
    const AllanResult& r = ours.at(row.at("series"));
    const auto m = static_cast<std::size_t>(std::stoul(row.at("m")));
    const auto it = std::find_if(r.points.begin(), r.points.end(), [&](const AllanPoint& p) {
      return std::llround(p.tau_s / kFixtureTau0) == static_cast<long long>(m);
    });
    ASSERT_NE(it, r.points.end()) << row.at("series") << " m=" << m;
    const std::string where = row.at("series") + " m=" + std::to_string(m);
    EXPECT_NEAR(it->tau_s / std::stod(row.at("tau_s")), 1.0, 1e-15) << where;
    EXPECT_NEAR(it->adev_deg_per_h / std::stod(row.at("oadev")), 1.0, kOadevRelTol) << where;
    if (row.at("alpha_lag1").empty()) {
      EXPECT_EQ(it->noise_id, NoiseIdSource::kFittedModel) << where;
      continue;
    }
    ++with_id;
    const int alpha = std::stoi(row.at("alpha_lag1"));
    EXPECT_EQ(Lag1NoiseId(series.at(row.at("series")), m), alpha) << where;
    EXPECT_EQ(it->noise_id, NoiseIdSource::kLag1Acf) << where;
    EXPECT_EQ(it->alpha, std::clamp(alpha, -2, 2)) << where;
    EXPECT_NEAR(it->edf / std::stod(row.at("edf")), 1.0, kEdfRelTol) << where;
    EXPECT_NEAR(it->ci_low_deg_per_h / std::stod(row.at("ci95_low")), 1.0, kIntervalRelTol)
        << where;
    EXPECT_NEAR(it->ci_high_deg_per_h / std::stod(row.at("ci95_high")), 1.0, kIntervalRelTol)
        << where;
  }
  EXPECT_EQ(with_id, 35);
}

TEST(AllantoolsFixture, GreenhallEdfOnEveryBranch) {
  const CsvRows grid = ReadCsv("greenhall_edf.csv");
  ASSERT_GT(grid.size(), 250u);
  double worst = 0;
  for (const auto& row : grid) {
    const int alpha = std::stoi(row.at("alpha"));
    const auto m = static_cast<std::size_t>(std::stoul(row.at("m")));
    const double n = std::stod(row.at("n_phase"));
    const double expected = std::stod(row.at("edf"));
    const double got = GreenhallEdf(alpha, m, n);
    worst = std::max(worst, std::abs(got / expected - 1.0));
    EXPECT_NEAR(got / expected, 1.0, kEdfRelTol) << "alpha " << alpha << " m " << m << " N " << n;
  }
  std::printf("Greenhall EDF vs allantools edf_greenhall: %zu cases, worst relative error %.1e\n",
              grid.size(), worst);
}

TEST(AllantoolsFixture, ChiSquareIntervalAtEachConfidence) {
  // The interval formula of OverlappingAllan, [σ̂ √(ν/χ²_{1−a}), σ̂ √(ν/χ²_a)]
  // with a = (1 − confidence)/2, against allantools' confidence_interval.
  const CsvRows grid = ReadCsv("chi2_interval.csv");
  ASSERT_EQ(grid.size(), 32u);
  for (const auto& row : grid) {
    const double dev = std::stod(row.at("dev")), nu = std::stod(row.at("edf"));
    const double c = std::stod(row.at("confidence"));
    const double tail = 0.5 * (1.0 - c);
    const double lo = dev * std::sqrt(nu / internal::ChiSquareQuantile(1.0 - tail, nu));
    const double hi = dev * std::sqrt(nu / internal::ChiSquareQuantile(tail, nu));
    EXPECT_NEAR(lo / std::stod(row.at("low")), 1.0, kIntervalRelTol) << nu << " " << c;
    EXPECT_NEAR(hi / std::stod(row.at("high")), 1.0, kIntervalRelTol) << nu << " " << c;
  }
}

// ---- noise-term round trips ---------------------------------------------------

// Known noise terms (IEEE Std 952 units) simulated as a rate series (°/h).
struct NoiseSpec {
  double q_arcsec = 0, n_deg_per_sqrt_h = 0, b_deg_per_h = 0, k_deg_per_h_per_sqrt_h = 0,
         r_deg_per_h2 = 0;
};

std::vector<double> SimulateNoise(const NoiseSpec& s, std::size_t n, double tau0_s,
                                  std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  const double tau0_h = tau0_s / kSecondsPerHour;
  std::vector<double> y(n, 0.0);
  if (s.q_arcsec > 0) {  // white angle noise Q: y = Δθ/τ0
    const double q = s.q_arcsec / kArcsecPerDeg;
    double prev = q * g(rng);
    for (double& v : y) {
      const double next = q * g(rng);
      v += (next - prev) / tau0_h;
      prev = next;
    }
  }
  if (s.n_deg_per_sqrt_h > 0) {
    for (double& v : y) v += s.n_deg_per_sqrt_h / std::sqrt(tau0_h) * g(rng);
  }
  if (s.k_deg_per_h_per_sqrt_h > 0) {
    const std::vector<double> rw = RandomWalkRate(n, s.k_deg_per_h_per_sqrt_h, tau0_s, seed + 1);
    for (std::size_t i = 0; i < n; ++i) y[i] += rw[i];
  }
  if (s.b_deg_per_h > 0) {
    // Flicker rate noise as a sum of first-order Gauss–Markov processes with
    // correlation times 3 per decade from τ0 to 10× the record, each of
    // variance B² Δ/π (Δ = ln 10 / 3): the one-sided PSD of the sum is then
    // ≈ (B²/π)/f, whose Allan variance is (2 ln 2/π) B².
    const double delta = std::log(10.0) / 3.0;
    const double sd = s.b_deg_per_h * std::sqrt(delta / std::numbers::pi);
    for (double tc = tau0_s; tc < 10.0 * static_cast<double>(n) * tau0_s; tc *= std::exp(delta)) {
      const double phi = std::exp(-tau0_s / tc), innov = std::sqrt(1 - phi * phi) * sd;
      double x = sd * g(rng);
      for (double& v : y) {
        v += x;
        x = phi * x + innov * g(rng);
      }
    }
  }
  for (std::size_t i = 0; i < n; ++i) {
    y[i] += s.r_deg_per_h2 * (static_cast<double>(i) + 0.5) * tau0_h;
  }
  return y;
}

// Per term: seeds on which it was reported, and on which the truth was
// within 2 reported SE.
struct TermTally {
  int reported = 0, within_2se = 0;
};

TEST(NoiseTermFit, RecoversKnownTermsWithinTheirUncertainty) {
  struct Case {
    const char* name;
    NoiseSpec spec;
    std::size_t n;
    double tau0_s;
    // Share of seeds on which each present term must be reported.
    double min_reported = 0.8;
  };
  // "Q + N" is the issue's case: 2″ white angle noise with 3″/√h ARW at 1 Hz
  // (crossover at 1.3 h), where reading a −1/2 slope failed.
  const Case cases[] = {
      {"Q + N", {2.0, 3.0 / kArcsecPerDeg, 0, 0, 0}, 1u << 16, 1.0},
      {"N + K", {0, 0.01, 0, 0.5, 0}, 1u << 16, 1.0},
      {"Q + N + K", {1.0, 0.01, 0, 0.5, 0}, 1u << 16, 1.0},
      // Flicker floor from 0.14 h (N) to 1.3 h (K) in a 73 h record. B is
      // read only at an interior minimum, and K shares the few points past
      // the floor with B and a possible ramp: both reported on fewer seeds
      // (measured: B 40/40, K 25/40).
      {"N + B + K", {0, 0.005, 0.02, 0.02, 0}, 1u << 18, 1.0, 0.5},
      {"N + R", {0, 0.01, 0, 0, 1.0}, 1u << 16, 1.0},
  };
  constexpr int kSeeds = 40;
  // A present term must be reported on min_reported of the seeds and cover
  // its truth at 2 SE on ≥ 80 % of them (nominal 95 %); an absent term may
  // appear on at most 10 % of the seeds.
  constexpr double kMinCoverage2Se = 0.8;
  constexpr double kMaxFalseTerms = 0.1;
  const char* names[] = {"Q", "N", "B", "K", "R"};
  for (const Case& c : cases) {
    const double truth[] = {c.spec.q_arcsec, c.spec.n_deg_per_sqrt_h, c.spec.b_deg_per_h,
                            c.spec.k_deg_per_h_per_sqrt_h, c.spec.r_deg_per_h2};
    TermTally tally[5];
    for (int seed = 0; seed < kSeeds; ++seed) {
      const Result<AllanResult> r =
          OverlappingAllan(SimulateNoise(c.spec, c.n, c.tau0_s, 5000 + seed), c.tau0_s);
      ASSERT_TRUE(r.ok());
      const NoiseTerm* t[] = {&r->quantisation_arcsec, &r->arw_deg_per_sqrt_h,
                              &r->bias_instability_deg_per_h, &r->rrw_deg_per_h_per_sqrt_h,
                              &r->rate_ramp_deg_per_h2};
      for (int j = 0; j < 5; ++j) {
        if (!t[j]->value) {
          EXPECT_FALSE(t[j]->reason.empty());
          continue;
        }
        ASSERT_TRUE(t[j]->se);
        ++tally[j].reported;
        tally[j].within_2se += std::abs(*t[j]->value - truth[j]) <= 2.0 * *t[j]->se ? 1 : 0;
      }
    }
    std::printf("%-10s", c.name);
    for (int j = 0; j < 5; ++j) {
      if (truth[j] > 0) {
        std::printf("  %s reported %2d/%d, 2-SE coverage %2d/%2d", names[j], tally[j].reported,
                    kSeeds, tally[j].within_2se, tally[j].reported);
        EXPECT_GE(tally[j].reported, c.min_reported * kSeeds) << c.name << " " << names[j];
        EXPECT_GE(tally[j].within_2se, kMinCoverage2Se * tally[j].reported)
            << c.name << " " << names[j];
      } else {
        std::printf("  %s false %d", names[j], tally[j].reported);
        EXPECT_LE(tally[j].reported, kMaxFalseTerms * kSeeds) << c.name << " " << names[j];
      }
    }
    std::printf("\n");
  }
}

TEST(NoiseTermFit, AbsentAndUnreadableTermsAreNullWithAReason) {
  // White rate noise alone: N only; the curve still falls at the longest τ,
  // so no bias instability.
  const Result<AllanResult> w = OverlappingAllan(WhiteRate(1u << 16, 0.01, 1.0, 0.0, 77), 1.0);
  ASSERT_TRUE(w.ok());
  EXPECT_TRUE(w->arw_deg_per_sqrt_h.value);
  EXPECT_TRUE(w->arw_deg_per_sqrt_h.reason.empty());
  EXPECT_FALSE(w->bias_instability_tau_s);
  EXPECT_NE(w->bias_instability_deg_per_h.reason.find("still falling"), std::string::npos);
  for (const NoiseTerm* t :
       {&w->quantisation_arcsec, &w->rrw_deg_per_h_per_sqrt_h, &w->rate_ramp_deg_per_h2}) {
    EXPECT_FALSE(t->value);
    EXPECT_FALSE(t->reason.empty());
  }
  // ARW 0.3″/√h under 2″ of white angle noise over 18 h: their crossover is
  // at 133 h, so the ARW is outside this record's sensitivity: null, not 0.
  NoiseSpec s;
  s.q_arcsec = 2.0;
  s.n_deg_per_sqrt_h = 0.3 / kArcsecPerDeg;
  const Result<AllanResult> q = OverlappingAllan(SimulateNoise(s, 1u << 16, 1.0, 78), 1.0);
  ASSERT_TRUE(q.ok());
  ASSERT_TRUE(q->quantisation_arcsec.value);
  EXPECT_NEAR(*q->quantisation_arcsec.value, 2.0, 3 * *q->quantisation_arcsec.se);
  EXPECT_FALSE(q->arw_deg_per_sqrt_h.value);
  EXPECT_FALSE(q->arw_deg_per_sqrt_h.reason.empty());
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

TEST(BinUniform, OutOfOrderTimesGiveTheSortedBins) {
  // The one-pass path needs ascending times; a sample behind an already
  // closed bin falls back to the general pass, with the same bins.
  constexpr double kT0 = 1767225600.0;
  const std::vector<double> t = {kT0, kT0 + 1.2, kT0 + 0.4, kT0 + 1.0, kT0 + 3.5};
  const std::vector<double> rate = {1, 7, 3, 5, 9};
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
