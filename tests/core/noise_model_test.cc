// Tests of core/src/noise_model.{h,cc} and of the standard errors computed
// under the identified noise model (core/METHOD.md §4): identification round
// trips, and 2-SE coverage of every estimate with an `_se` over many seeds
// for each noise model, printed per parameter.
//
// The CI tests run kCiSeeds seeds per noise model; the full table (≥ 40
// seeds) is DISABLED_ and runs with --gtest_also_run_disabled_tests.
//
// Seeds: servo seeds are base + 1…, model-form seeds base + 2000 + 1…, the
// residual-std seeds base + 4000 + 1…, with base = 5000 unless the
// environment variable SERVODRIFT_COVERAGE_SEED_BASE sets it (e.g. 90000
// for the second seed set of core/METHOD.md §4.3). The full table's seed
// count is 40 unless SERVODRIFT_COVERAGE_SEEDS sets it (≥ 40). Each row
// prints the coverage, the rms z, the mean z and the ratio of the errors'
// rms to the mean SE.
#include "../../core/src/noise_model.h"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "core/evaluation.h"
#include "core/identification.h"
#include "core/kinematics.h"
#include "core/simulator.h"
#include "core/units.h"

namespace servodrift::core {
namespace {

// Target of core/METHOD.md §4: 2-SE coverage ≥ 90 % for each drift
// coefficient and ωd, never below 85 % for any parameter.
constexpr double kCoverageFactor = 2.0;
constexpr double kMinCoverageKey = 0.90;
constexpr double kMinCoverageAny = 0.85;
constexpr int kMinFullSeeds = 40;
// In CI a smaller run: the same assertions at a wider binomial margin
// (with 20 seeds one miss is 5 %): key ≥ 85 %, any ≥ 80 %.
constexpr int kCiSeeds = 20;
constexpr double kCiMinCoverageKey = 0.85;
constexpr double kCiMinCoverageAny = 0.80;

// An integer from the environment (the seed selection above), or `def`
// when unset or not a number.
long EnvInteger(const char* name, long def) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == 0) return def;
  char* end = nullptr;
  const long x = std::strtol(v, &end, 10);
  return end != nullptr && *end == 0 ? x : def;
}
long SeedBase() { return EnvInteger("SERVODRIFT_COVERAGE_SEED_BASE", 5000); }
int FullSeeds() {
  return static_cast<int>(
      std::max<long>(kMinFullSeeds, EnvInteger("SERVODRIFT_COVERAGE_SEEDS", 40)));
}

// The paper's encoder noise (unequal per axis).
constexpr double kWhiteInnerArcsec = 2.01;
constexpr double kWhiteOuterArcsec = 7.45;
constexpr double kArcsecToDeg = 1.0 / kArcsecPerDeg;

struct NoiseCase {
  const char* name;
  double white_x_arcsec, white_y_arcsec;
  double arw_arcsec_per_sqrt_h;
  double gm_sigma_arcsec_per_h, gm_tau_s;
};

const NoiseCase kCases[] = {
    {"white 2.01/7.45\"", kWhiteInnerArcsec, kWhiteOuterArcsec, 0, 0, 0},
    {"ARW 0.3\"/sqrt(h)", kWhiteInnerArcsec, kWhiteOuterArcsec, 0.3, 0, 0},
    {"ARW 3\"/sqrt(h)", kWhiteInnerArcsec, kWhiteOuterArcsec, 3.0, 0, 0},
    {"GM 1\"/h, 2 h", kWhiteInnerArcsec, kWhiteOuterArcsec, 0, 1.0, 7200},
    {"GM 3\"/h, 1 h", kWhiteInnerArcsec, kWhiteOuterArcsec, 0, 3.0, 3600},
    {"GM 0.5\"/h, 6 h", kWhiteInnerArcsec, kWhiteOuterArcsec, 0, 0.5, 21600},
};

// Per-parameter hit counts.
struct Table {
  std::vector<std::string> names;
  std::vector<bool> key;  // held to kMinCoverageKey
  std::vector<int> hits;
  std::vector<double> z2;  // Σ z², for the printed rms z
  std::vector<double> z1;  // Σ z, for the printed mean z
  std::vector<double> e2;  // Σ (est − truth)²
  std::vector<double> se;  // Σ SE
  int trials = 0;
  void Add(std::size_t k, double est, double s, double truth) {
    const double z = (est - truth) / s;
    if (std::abs(z) <= kCoverageFactor) ++hits[k];
    z2[k] += z * z;
    z1[k] += z;
    e2[k] += (est - truth) * (est - truth);
    se[k] += s;
  }
};

Table MakeTable(std::vector<std::string> names, std::vector<bool> key) {
  Table t;
  t.hits.assign(names.size(), 0);
  t.z2.assign(names.size(), 0);
  t.z1.assign(names.size(), 0);
  t.e2.assign(names.size(), 0);
  t.se.assign(names.size(), 0);
  t.names = std::move(names);
  t.key = std::move(key);
  return t;
}

void Report(const char* what, const NoiseCase& c, const Table& t, double min_key, double min_any) {
  std::printf("%s, %s, %d seeds from %ld: 2-SE coverage (rms z, mean z, rms error / mean SE)\n",
              what, c.name, t.trials, SeedBase());
  for (std::size_t k = 0; k < t.names.size(); ++k) {
    const double f = double(t.hits[k]) / t.trials;
    std::printf("  %-8s %5.1f %%  (%.2f, %+.2f, %.2f)\n", t.names[k].c_str(), 100 * f,
                std::sqrt(t.z2[k] / t.trials), t.z1[k] / t.trials,
                std::sqrt(t.e2[k] / t.trials) / (t.se[k] / t.trials));
    EXPECT_GE(f, t.key[k] ? min_key : min_any) << c.name << " " << t.names[k];
  }
}

void PrintNoise(const char* what, const NoiseModel& n) {
  for (const AxisNoise* a : {&n.inner, &n.outer}) {
    std::printf("  %s noise (seed 1): white %.3f\" ARW %.3f\"/sqrt(h) GM %.3f\"/h tau %.0f s\n",
                what, a->white_arcsec, a->arw_arcsec_per_sqrt_h, a->gm_sigma_arcsec_per_h,
                a->gm_tau_s);
  }
}

SamplingOptions Sampling(const NoiseCase& c, std::uint64_t seed) {
  SamplingOptions s;
  s.days = 1;  // the fit window alone; t0 = its start
  s.rate_hz = 1;
  s.seed = seed;
  s.noise_x_arcsec = c.white_x_arcsec;
  s.noise_y_arcsec = c.white_y_arcsec;
  return s;
}

// The servo simulator's options for one noise case.
ServoOptions ServoOf(const NoiseCase& c) {
  ServoOptions servo;
  servo.theta_y0_deg = 2.0;
  servo.drift = {0.01, 2e-4, 3e-4, -0.008, -2.5e-4, 1e-4};
  servo.arw_deg_per_sqrt_h = c.arw_arcsec_per_sqrt_h * kArcsecToDeg;
  servo.gm_sigma_deg_per_h = c.gm_sigma_arcsec_per_h * kArcsecToDeg;
  if (c.gm_tau_s > 0) servo.gm_tau_s = c.gm_tau_s;
  return servo;
}

// Exact kinematics (the project's servo simulator): drift coefficients, ωd
// and σ against the oscillator the coefficients make.
void ServoCoverage(const NoiseCase& c, int seeds, double min_key, double min_any) {
  Table drift = MakeTable({"a0", "a1", "a2", "b0", "b1", "b2"}, {1, 1, 1, 1, 1, 1});
  Table curve = MakeTable({"omega_d", "sigma"}, {1, 0});
  const ServoOptions servo = ServoOf(c);
  const Oscillator osc = OscillatorOf(servo.drift);
  const DriftCoefficients& t = servo.drift;
  double arw_x = 0, arw_y = 0;  // Σ identified N² of the curve fit, per axis
  for (int seed = 1; seed <= seeds; ++seed) {
    const Series rec =
        SimulateServo(Sampling(c, static_cast<std::uint64_t>(SeedBase() + seed)), servo).value();
    Result<DriftFit> d = FitDriftCoefficients(rec);
    Result<ModelFit> f = FitModel(rec, rec.t_s.front());
    ASSERT_TRUE(d.ok() && f.ok());
    ++drift.trials;
    drift.Add(0, d->a0_deg_per_h.value, d->a0_deg_per_h.se, t.a0_deg_per_h);
    drift.Add(1, d->a1_per_h.value, d->a1_per_h.se, t.a1_per_h);
    drift.Add(2, d->a2_per_h.value, d->a2_per_h.se, t.a2_per_h);
    drift.Add(3, d->b0_deg_per_h.value, d->b0_deg_per_h.se, t.b0_deg_per_h);
    drift.Add(4, d->b1_per_h.value, d->b1_per_h.se, t.b1_per_h);
    drift.Add(5, d->b2_per_h.value, d->b2_per_h.se, t.b2_per_h);
    ++curve.trials;
    curve.Add(0, f->omega_d_rad_s.value, f->omega_d_rad_s.se, osc.omega_d_rad_s);
    curve.Add(1, f->sigma_per_s.value, f->sigma_per_s.se, osc.sigma_per_s);
    if (seed == 1) PrintNoise("drift fit", d->noise), PrintNoise("curve fit", f->noise);
    arw_x += f->noise.inner.arw_arcsec_per_sqrt_h * f->noise.inner.arw_arcsec_per_sqrt_h;
    arw_y += f->noise.outer.arw_arcsec_per_sqrt_h * f->noise.outer.arw_arcsec_per_sqrt_h;
  }
  std::printf("  curve fit: identified ARW, rms over seeds: %.3f / %.3f\"/sqrt(h) (truth %.3f)\n",
              std::sqrt(arw_x / seeds), std::sqrt(arw_y / seeds), c.arw_arcsec_per_sqrt_h);
  Report("servo: drift coefficients", c, drift, min_key, min_any);
  Report("servo: curve", c, curve, min_key, min_any);
}

// The paper's model form with its additive random walk (no Gauss–Markov
// option there): every curve parameter against its known truth.
void ModelFormCoverage(const NoiseCase& c, int seeds, double min_key, double min_any) {
  Table t = MakeTable(
      {"alpha0", "alpha1", "alpha2", "phi1", "beta0", "beta1", "beta2", "phi2", "omega_d", "sigma"},
      {0, 0, 0, 0, 0, 0, 0, 0, 1, 0});
  for (int seed = 1; seed <= seeds; ++seed) {
    const SamplingOptions s = Sampling(c, static_cast<std::uint64_t>(SeedBase() + 2000 + seed));
    ModelFormOptions m;
    m.t0_unix_s = s.start_unix_s;
    m.omega_d_rad_s = kEarthRateRadPerS * (1 + 2e-4);
    m.sigma_per_s = 1e-8;
    m.arw_deg_per_sqrt_h = c.arw_arcsec_per_sqrt_h * kArcsecToDeg;
    const Series rec = SimulateModelForm(s, m).value();
    Result<ModelFit> f = FitModel(rec, m.t0_unix_s);
    ASSERT_TRUE(f.ok());
    ++t.trials;
    t.Add(0, f->inner.offset_deg.value, f->inner.offset_deg.se, m.alpha0_deg);
    t.Add(1, f->inner.trend_deg_per_h.value, f->inner.trend_deg_per_h.se, m.alpha1_deg_per_h);
    t.Add(2, f->inner.amplitude_deg.value, f->inner.amplitude_deg.se, m.alpha2_deg);
    t.Add(3, f->inner.phase_rad.value, f->inner.phase_rad.se, m.phi1_rad);
    t.Add(4, f->outer.offset_deg.value, f->outer.offset_deg.se, m.beta0_deg);
    t.Add(5, f->outer.trend_deg_per_h.value, f->outer.trend_deg_per_h.se, m.beta1_deg_per_h);
    t.Add(6, f->outer.amplitude_deg.value, f->outer.amplitude_deg.se, m.beta2_deg);
    t.Add(7, f->outer.phase_rad.value, f->outer.phase_rad.se, m.phi2_rad);
    t.Add(8, f->omega_d_rad_s.value, f->omega_d_rad_s.se, m.omega_d_rad_s);
    t.Add(9, f->sigma_per_s.value, f->sigma_per_s.se, m.sigma_per_s);
  }
  Report("model form: curve", c, t, min_key, min_any);
}

// √E[s²] of white noise + random walk + Gauss–Markov integral sampled over
// [0, L]: E[s²] = r + mean_t Var z(t) − mean_{t,t'} Cov(z(t), z(t')), the
// means on a grid of kGrid points (Cov of the integrated Gauss–Markov rate
// in closed form, core/METHOD.md §4.1).
double TrueResidualStd(const NoiseCase& c, double span_s) {
  constexpr int kGrid = 1000;
  const double q = c.arw_arcsec_per_sqrt_h * c.arw_arcsec_per_sqrt_h / kSecondsPerHour;
  const double s2 = std::pow(c.gm_sigma_arcsec_per_h / kSecondsPerHour, 2), tau = c.gm_tau_s;
  const auto cov = [&](double a, double b) {
    const double lo = std::min(a, b), hi = std::max(a, b);
    double v = q * lo;
    if (s2 > 0) {
      v += s2 * tau *
           (2 * lo - tau * (1 - std::exp(-lo / tau)) -
            tau * (std::exp(-(hi - lo) / tau) - std::exp(-hi / tau)));
    }
    return v;
  };
  double diag = 0, all = 0;
  for (int i = 0; i < kGrid; ++i) {
    const double ti = (i + 0.5) * span_s / kGrid;
    diag += cov(ti, ti);
    for (int j = 0; j < kGrid; ++j) all += cov(ti, (j + 0.5) * span_s / kGrid);
  }
  return std::sqrt(c.white_x_arcsec * c.white_x_arcsec + diag / kGrid -
                   all / (double(kGrid) * kGrid));
}

// The day-3 residual-std interval: residuals of white noise + the random
// walk / Gauss–Markov integral over one day; the 95 % interval should hold
// the process's √E[s²].
constexpr double kResidualDt = 1.0;
constexpr int kResidualSamples = 86400;

// One day at 1 Hz of residuals: the case's inner white noise plus the
// random walk and the Gauss–Markov integral, both started at 0.
std::vector<double> DayOfResiduals(const NoiseCase& c, std::uint64_t seed) {
  constexpr double kDt = kResidualDt;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<double> r(kResidualSamples);
  double walk = 0, gm = c.gm_sigma_arcsec_per_h / kSecondsPerHour * z(rng);
  const double rho = c.gm_tau_s > 0 ? std::exp(-kDt / c.gm_tau_s) : 0;
  for (double& v : r) {
    walk += c.arw_arcsec_per_sqrt_h * std::sqrt(kDt / kSecondsPerHour) * z(rng) + gm * kDt;
    gm = rho * gm + c.gm_sigma_arcsec_per_h / kSecondsPerHour * std::sqrt(1 - rho * rho) * z(rng);
    v = walk + c.white_x_arcsec * z(rng);
  }
  return r;
}

void ResidualStdCoverage(const NoiseCase& c, int seeds, double min_any) {
  std::vector<double> t(kResidualSamples);
  for (int i = 0; i < kResidualSamples; ++i) t[i] = kResidualDt * i;
  std::vector<ResidualStats> stats;
  for (int seed = 1; seed <= seeds; ++seed) {
    stats.push_back(ComputeResidualStats(
        t, DayOfResiduals(c, static_cast<std::uint64_t>(SeedBase() + 4000 + seed))));
  }
  const double truth = TrueResidualStd(c, kResidualSamples * kResidualDt);
  int hits = 0;
  double width = 0;
  for (const ResidualStats& s : stats) {
    if (s.std_ci_low_arcsec <= truth && truth <= s.std_ci_high_arcsec) ++hits;
    width += (s.std_ci_high_arcsec - s.std_ci_low_arcsec) / s.std_arcsec / seeds;
  }
  const double f = double(hits) / seeds;
  std::printf(
      "residual std, %s, %d seeds: 95 %% interval coverage %.1f %% (sqrt E[s2] %.3f\", "
      "mean relative width %.3f, n_eff of the last %.1f)\n",
      c.name, seeds, 100 * f, truth, width, stats.back().n_effective);
  EXPECT_GE(f, min_any) << c.name;
}

// The upper end of the drift amplitude (core/METHOD.md §5.2): none without
// a drift term; with one, a finite factor above 1 whose degrees of freedom
// are fewer than the identified model's.
// A day of residuals binned as the evaluation bins them.
internal::BinnedAxis BinnedDay(const NoiseCase& c, std::uint64_t seed) {
  const std::vector<double> r = DayOfResiduals(c, seed);
  internal::BinnedAxis bins(0, 0, kResidualSamples * kResidualDt,
                            internal::NoiseBins(r.size(), 256));
  for (std::size_t i = 0; i < r.size(); ++i) bins.Add(kResidualDt * double(i), r[i]);
  return bins;
}

TEST(NoiseIdentification, UpperDriftScale) {
  const NoiseCase white_case{"white", kWhiteInnerArcsec, kWhiteOuterArcsec, 0, 0, 0};
  const NoiseCase gm_case{"GM", kWhiteInnerArcsec, kWhiteOuterArcsec, 0, 0.5, 21600};
  const internal::NoiseParams white = internal::IdentifyNoise(BinnedDay(white_case, 11), 9);
  EXPECT_EQ(white.rw_q + white.gm_var, 0);
  EXPECT_EQ(white.drift_scale_upper, 1);
  for (std::uint64_t seed : {12, 13, 14}) {
    const internal::BinnedAxis bins = BinnedDay(gm_case, seed);
    const internal::NoiseParams np = internal::IdentifyNoise(bins, 9);
    ASSERT_GT(np.gm_var + np.rw_q, 0) << seed;
    EXPECT_GT(np.drift_scale_upper, 1) << seed;
    EXPECT_LT(np.drift_scale_upper, 1e3) << seed;
    EXPECT_LT(internal::SampleVarianceOf(bins, internal::AtUpperDrift(np)).dof,
              internal::SampleVarianceOf(bins, np).dof)
        << seed;
  }
}

// The Loewner upper bound of core/METHOD.md §4.2 (the walk's geometry in
// angle coordinates), on covariances whose parameters span 12 decades (as
// ωd in rad/s next to offsets in degrees): the bound minus each input is
// positive semidefinite (to rounding, on the correlation scale), so no
// variance of any combination drops below either input's; when b ⪰ a the
// bound is b itself; when neither dominates it exceeds both.
TEST(CovarianceUpperBound, DominatesBothAndIsBWhenBDominates) {
  constexpr int kN = 10;
  std::mt19937_64 rng(11);
  std::normal_distribution<double> z(0.0, 1.0);
  const auto random_psd = [&](int rank) {
    Eigen::MatrixXd g(kN, rank);
    for (int i = 0; i < kN; ++i) {
      for (int j = 0; j < rank; ++j) g(i, j) = z(rng);
    }
    return Eigen::MatrixXd(g * g.transpose());
  };
  Eigen::VectorXd scale(kN);
  for (int i = 0; i < kN; ++i) scale(i) = std::pow(10.0, -9 + 12.0 * i / (kN - 1));
  const auto correlation_scale = [&](const Eigen::MatrixXd& m) {
    return Eigen::MatrixXd(scale.cwiseInverse().asDiagonal() * m *
                           scale.cwiseInverse().asDiagonal());
  };
  const auto min_eigen = [](const Eigen::MatrixXd& m) {
    return Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(0.5 * (m + m.transpose()),
                                                          Eigen::EigenvaluesOnly)
        .eigenvalues()
        .minCoeff();
  };
  for (int trial = 0; trial < 20; ++trial) {
    const Eigen::MatrixXd a = scale.asDiagonal() * random_psd(kN + 2) * scale.asDiagonal();
    const Eigen::MatrixXd b = scale.asDiagonal() * random_psd(kN + 2) * scale.asDiagonal();
    const Eigen::MatrixXd c = internal::CovarianceUpperBound(a, b);
    const double tol = 1e-9 * correlation_scale(a + b).norm();
    EXPECT_GE(min_eigen(correlation_scale(c - a)), -tol) << trial;
    EXPECT_GE(min_eigen(correlation_scale(c - b)), -tol) << trial;
    // Neither of two random full-rank matrices dominates: the bound is
    // strictly above both somewhere.
    EXPECT_GT(correlation_scale(c - a).norm(), 1e-3 * correlation_scale(a).norm()) << trial;
    EXPECT_GT(correlation_scale(c - b).norm(), 1e-3 * correlation_scale(b).norm()) << trial;
    // b = a + a rank-3 PSD part: the bound is b.
    const Eigen::MatrixXd bigger = a + scale.asDiagonal() * random_psd(3) * scale.asDiagonal();
    EXPECT_LE(correlation_scale(internal::CovarianceUpperBound(a, bigger) - bigger).norm(),
              1e-9 * correlation_scale(bigger).norm())
        << trial;
  }
}

TEST(NoiseCoverage, ServoDriftCoefficientsAndFrequency) {
  for (const NoiseCase& c : kCases) {
    if (c.gm_sigma_arcsec_per_h > 0) continue;  // GaussMarkovDrift below
    ServoCoverage(c, kCiSeeds, kCiMinCoverageKey, kCiMinCoverageAny);
  }
}

TEST(NoiseCoverage, ModelFormCurveParameters) {
  for (const NoiseCase& c : kCases) {
    if (c.gm_sigma_arcsec_per_h > 0) continue;  // the model form has no GM option
    ModelFormCoverage(c, kCiSeeds, kCiMinCoverageKey, kCiMinCoverageAny);
  }
}

TEST(NoiseCoverage, ResidualStdInterval) {
  for (const NoiseCase& c : kCases) {
    if (c.gm_sigma_arcsec_per_h > 0) continue;  // GaussMarkovDrift below
    ResidualStdCoverage(c, kCiSeeds, kCiMinCoverageAny);
  }
}

// Exact-kinematics records that the curve fit takes in angle coordinates:
// under a strong walk the walk, not the cone's harmonic misfit, decides the
// coordinates (about 40 % of seeds at 3″/√h), yet the walk is still rotated
// by the oscillator. With the additive walk their ωd was covered on
// 78–85 % (rms z 1.4–1.7); the covariance is now an upper bound of both
// geometries (core/METHOD.md §4.2). Servo seeds base + 6000 + 1… until
// kCiSeeds such records.
TEST(NoiseCoverage, ServoFrequencyFittedInAngles) {
  const NoiseCase c{"ARW 3\"/sqrt(h), angles", kWhiteInnerArcsec, kWhiteOuterArcsec, 3.0, 0, 0};
  const ServoOptions servo = ServoOf(c);
  const Oscillator osc = OscillatorOf(servo.drift);
  Table curve = MakeTable({"omega_d", "sigma"}, {1, 0});
  constexpr int kMaxTried = 150;
  int tried = 0;
  while (curve.trials < kCiSeeds && tried < kMaxTried) {
    ++tried;
    const Series rec =
        SimulateServo(Sampling(c, static_cast<std::uint64_t>(SeedBase() + 6000 + tried)), servo)
            .value();
    Result<ModelFit> f = FitModel(rec, rec.t_s.front());
    ASSERT_TRUE(f.ok());
    if (f->coordinates != Coordinates::kAngles) continue;
    ++curve.trials;
    curve.Add(0, f->omega_d_rad_s.value, f->omega_d_rad_s.se, osc.omega_d_rad_s);
    curve.Add(1, f->sigma_per_s.value, f->sigma_per_s.se, osc.sigma_per_s);
  }
  ASSERT_EQ(curve.trials, kCiSeeds)
      << "only " << curve.trials << " of " << tried << " records were fitted in angle coordinates";
  std::printf("(%d records tried)\n", tried);
  Report("servo fitted in angles: curve", c, curve, kCiMinCoverageKey, kCiMinCoverageAny);
  // 20 seeds rarely move the coverage past the CI margin (the additive
  // walk covered ωd on 19 of these 20), the rms z does: exact SEs exceed
  // 1.2 with probability 9 % (χ²₂₀ > 28.8); the additive walk gave 1.30 /
  // 1.23 here, the bound of both geometries 0.56 / 0.58.
  constexpr double kMaxRmsZ = 1.2;
  for (std::size_t k = 0; k < curve.names.size(); ++k) {
    EXPECT_LE(std::sqrt(curve.z2[k] / curve.trials), kMaxRmsZ) << curve.names[k];
  }
}

// Gauss–Markov drift on its own, at three magnitudes and correlation
// times: every servo estimate and the residual-std interval are asserted.
TEST(NoiseCoverage, GaussMarkovDrift) {
  for (const NoiseCase& c : kCases) {
    if (c.gm_sigma_arcsec_per_h == 0) continue;
    ServoCoverage(c, kCiSeeds, kCiMinCoverageKey, kCiMinCoverageAny);
    ResidualStdCoverage(c, kCiSeeds, kCiMinCoverageAny);
  }
}

// The servo estimates alone under angle random walk at three magnitudes
// (1″/√h is not in kCases), for the many-seed runs of core/METHOD.md §4.3:
//   SERVODRIFT_COVERAGE_SEEDS=200 ... --gtest_also_run_disabled_tests
//   --gtest_filter='*ServoArwTable*'
TEST(NoiseCoverage, DISABLED_ServoArwTable) {
  for (const double arw : {0.3, 1.0, 3.0}) {
    char name[32];
    std::snprintf(name, sizeof name, "ARW %.1f\"/sqrt(h)", arw);
    const NoiseCase c{name, kWhiteInnerArcsec, kWhiteOuterArcsec, arw, 0, 0};
    ServoCoverage(c, FullSeeds(), kMinCoverageKey, kMinCoverageAny);
  }
}

TEST(NoiseCoverage, DISABLED_FullTable) {
  for (const NoiseCase& c : kCases) {
    ServoCoverage(c, FullSeeds(), kMinCoverageKey, kMinCoverageAny);
    if (c.gm_sigma_arcsec_per_h == 0) {
      ModelFormCoverage(c, FullSeeds(), kMinCoverageKey, kMinCoverageAny);
    }
    ResidualStdCoverage(c, FullSeeds(), kMinCoverageAny);
  }
}

}  // namespace
}  // namespace servodrift::core
