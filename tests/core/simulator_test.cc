// Simulators (core/simulator.h): physics of the exact-kinematics generator,
// the sampling and measurement stage, and the model-form generator.
#include "core/simulator.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <numeric>
#include <vector>

#include "core/kinematics.h"
#include "core/units.h"

namespace servodrift::core {
namespace {

// Periodicity of the zero-drift cone after one sidereal day (brief: 1e-6°).
constexpr double kAngleTolDeg = 1e-6;
// Dense-output accuracy at a 2° cone (brief: < 1e-4″), checked by halving h.
constexpr double kStepHalvingTolArcsec = 1e-4;
// Model-form generator against its formula (Unix-time rounding ~1e-7 s).
constexpr double kFormulaTolDeg = 1e-9;
constexpr double kTimeTolS = 1e-6;
// Frequency and growth of the simulated oscillation against OscillatorOf at
// a 0.1° cone (kinematic non-linearity ~θ² ≈ 3e-6; measured 5e-8 and 2e-7).
constexpr double kOmegaRelTol = 1e-6;
constexpr double kSigmaRelTol = 1e-4;
// Statistical tolerances, each ≈ 4σ of its estimator (see the tests).
constexpr double kGapFractionTol = 0.025;
constexpr double kBurstLengthRelTol = 0.2;
constexpr double kArwVarianceRelTol = 0.2;
constexpr double kGmVarianceRelTol = 0.15;
constexpr double kGmCorrelationTol = 0.1;
constexpr double kNoiseStdRelTol = 0.03;

SamplingOptions Sampling(double days, double rate_hz, std::uint64_t seed = 1) {
  SamplingOptions o;
  o.days = days;
  o.rate_hz = rate_hz;
  o.seed = seed;
  return o;
}

Series Servo(const SamplingOptions& s, const ServoOptions& o) {
  auto r = SimulateServo(s, o);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().message);
  return r.ok() ? std::move(r).value() : Series{};
}

Series ModelForm(const SamplingOptions& s, const ModelFormOptions& o) {
  auto r = SimulateModelForm(s, o);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().message);
  return r.ok() ? std::move(r).value() : Series{};
}

double Variance(const std::vector<double>& v) {
  const double mean = std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
  double ss = 0;
  for (double x : v) ss += (x - mean) * (x - mean);
  return ss / static_cast<double>(v.size() - 1);
}

// Integrated drift D(t) = ∫ωd dt (rad) recovered from the angles by the
// inverse kinematics, trapezoid rule per sample interval:
//   ΔDx = Δθx − ωe ∫sin θy dt,  ΔDy = cos θx·Δθy + ωe ∫sin θx cos θy dt.
void IntegratedDrift(const Series& s, std::vector<double>& dx, std::vector<double>& dy) {
  dx.assign(s.size(), 0.0);
  dy.assign(s.size(), 0.0);
  for (std::size_t i = 1; i < s.size(); ++i) {
    const double dt = s.t_s[i] - s.t_s[i - 1];
    const double x0 = s.theta_x_deg[i - 1] * kRadPerDeg, x1 = s.theta_x_deg[i] * kRadPerDeg;
    const double y0 = s.theta_y_deg[i - 1] * kRadPerDeg, y1 = s.theta_y_deg[i] * kRadPerDeg;
    dx[i] = dx[i - 1] + (x1 - x0) - kEarthRateRadPerS * 0.5 * dt * (std::sin(y0) + std::sin(y1));
    dy[i] =
        dy[i - 1] + std::cos(0.5 * (x0 + x1)) * (y1 - y0) +
        kEarthRateRadPerS * 0.5 * dt * (std::sin(x0) * std::cos(y0) + std::sin(x1) * std::cos(y1));
  }
}

// Non-overlapping increments of v over `lag` samples.
std::vector<double> Increments(const std::vector<double>& v, std::size_t lag) {
  std::vector<double> out;
  for (std::size_t i = lag; i < v.size(); i += lag) out.push_back(v[i] - v[i - lag]);
  return out;
}

TEST(SimulateServo, RejectsBadOptions) {
  auto bad = [](const SamplingOptions& s, const ServoOptions& o = ServoOptions{}) {
    auto r = SimulateServo(s, o);
    return !r.ok() && r.error().name() == "bad_option";
  };
  SamplingOptions s = Sampling(1, 1);
  EXPECT_TRUE(bad([&] {
    auto t = s;
    t.rate_hz = 0.05;
    return t;
  }()));
  EXPECT_TRUE(bad([&] {
    auto t = s;
    t.rate_hz = 150;
    return t;
  }()));
  EXPECT_TRUE(bad([&] {
    auto t = s;
    t.days = 0;
    return t;
  }()));
  EXPECT_TRUE(bad([&] {
    auto t = s;
    t.days = 31;
    return t;
  }()));
  EXPECT_TRUE(bad([&] {
    auto t = s;
    t.gap_fraction = 0.95;
    return t;
  }()));
  EXPECT_TRUE(bad([&] {
    auto t = s;
    t.gap_fraction = -0.1;
    return t;
  }()));
  EXPECT_TRUE(bad([&] {
    auto t = s;
    t.gap_mean_s = 0;
    return t;
  }()));
  EXPECT_TRUE(bad([&] {
    auto t = s;
    t.jitter_s = -1;
    return t;
  }()));
  EXPECT_TRUE(bad([&] {
    auto t = s;
    t.jitter_s = 0.5;
    return t;
  }()));  // half of 1 s
  EXPECT_TRUE(bad([&] {
    auto t = s;
    t.noise_x_arcsec = -1;
    return t;
  }()));
  EXPECT_TRUE(bad([&] {
    auto t = s;
    t.noise_y_arcsec = -1;
    return t;
  }()));
  EXPECT_TRUE(bad([&] {
    auto t = s;
    t.quantum_arcsec = -1;
    return t;
  }()));
  EXPECT_TRUE(bad([&] {
    auto t = s;
    t.rate_hz = std::nan("");
    return t;
  }()));
  ServoOptions o;
  o.step_s = 0;
  EXPECT_TRUE(bad(s, o));
  o = ServoOptions{};
  o.step_s = -10;
  EXPECT_TRUE(bad(s, o));
  o = ServoOptions{};
  o.arw_deg_per_sqrt_h = -1;
  EXPECT_TRUE(bad(s, o));
  o = ServoOptions{};
  o.gm_sigma_deg_per_h = -1;
  EXPECT_TRUE(bad(s, o));
  o = ServoOptions{};
  o.gm_tau_s = 0;
  EXPECT_TRUE(bad(s, o));
  o = ServoOptions{};
  o.theta_x0_deg = 90;
  EXPECT_TRUE(bad(s, o));
  EXPECT_TRUE(SimulateServo(s, ServoOptions{}).ok());
}

TEST(SimulateModelForm, RejectsBadOptions) {
  SamplingOptions s = Sampling(1, 1);
  s.rate_hz = 101;
  auto r = SimulateModelForm(s, ModelFormOptions{});
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().name(), "bad_option");
  ModelFormOptions m;
  m.arw_deg_per_sqrt_h = -1;
  r = SimulateModelForm(Sampling(1, 1), m);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().name(), "bad_option");
}

TEST(SimulateServo, SampleCountAndTimes) {
  SamplingOptions s = Sampling(1, 2);
  const Series out = Servo(s, ServoOptions{});
  ASSERT_EQ(out.size(), 172800u);  // [start, start + 1 day) at 2 Hz
  EXPECT_EQ(out.t_s.front(), s.start_unix_s);
  EXPECT_NEAR(out.t_s.back() - s.start_unix_s, 86399.5, kTimeTolS);
  // The initial condition is the first sample.
  EXPECT_EQ(out.theta_x_deg.front(), 0.0);
  EXPECT_NEAR(out.theta_y_deg.front(), 2.0, 1e-15);
}

TEST(SimulateServo, ZeroDriftTracesASiderealCone) {
  // Sample k = 10000 falls exactly one sidereal day after the start.
  SamplingOptions s = Sampling(1.01, 10000.0 / kSiderealDayS);
  ServoOptions o;  // no drift; θx0 = 0, θy0 = 2°
  const Series out = Servo(s, o);
  ASSERT_GT(out.size(), 10000u);
  EXPECT_NEAR(out.t_s[10000] - s.start_unix_s, kSiderealDayS, kTimeTolS);
  EXPECT_NEAR(out.theta_x_deg[10000], out.theta_x_deg[0], kAngleTolDeg);
  EXPECT_NEAR(out.theta_y_deg[10000], out.theta_y_deg[0], kAngleTolDeg);
  // H fixed in inertial space: the cone half-angle, cos⁻¹(cos θx cos θy), is
  // constant; and a quarter day later θx ≈ +2° (θx = 2° sin ωe t, small angles).
  double max_dev = 0;
  for (std::size_t i = 0; i < out.size(); ++i) {
    const double c =
        std::cos(out.theta_x_deg[i] * kRadPerDeg) * std::cos(out.theta_y_deg[i] * kRadPerDeg);
    max_dev = std::max(max_dev, std::abs(std::acos(std::min(1.0, c)) * kDegPerRad - 2.0));
  }
  EXPECT_LT(max_dev, kAngleTolDeg);
  EXPECT_NEAR(out.theta_x_deg[2500], 2.0, 1e-3);
  EXPECT_NEAR(out.theta_y_deg[2500], 0.0, 1e-3);
}

TEST(SimulateServo, DenseOutputConvergesWhenTheStepIsHalved) {
  SamplingOptions s = Sampling(1, 1);
  s.jitter_s = 0.3;
  ServoOptions o;
  o.drift.a0_deg_per_h = 0.01;
  o.drift.a1_per_h = 0.002;
  o.drift.a2_per_h = 0.004;
  o.drift.b0_deg_per_h = -0.02;
  o.drift.b1_per_h = -0.003;
  o.drift.b2_per_h = 0.001;
  o.a0_ramp_deg_per_h_per_day = 0.005;
  o.theta_x0_deg = 0.5;
  const Series coarse = Servo(s, o);
  o.step_s /= 2.0;
  const Series fine = Servo(s, o);
  ASSERT_EQ(coarse.size(), fine.size());
  double max_diff_arcsec = 0;
  for (std::size_t i = 0; i < coarse.size(); ++i) {
    ASSERT_EQ(coarse.t_s[i], fine.t_s[i]);
    max_diff_arcsec =
        std::max({max_diff_arcsec, std::abs(coarse.theta_x_deg[i] - fine.theta_x_deg[i]),
                  std::abs(coarse.theta_y_deg[i] - fine.theta_y_deg[i])});
  }
  max_diff_arcsec *= kArcsecPerDeg;
  EXPECT_LT(max_diff_arcsec, kStepHalvingTolArcsec);
}

TEST(SimulateServo, FrequencyAndGrowthMatchOscillatorOf) {
  // Small cone (0.1°) so the kinematic non-linearity is negligible; no
  // constant drift, so θx(t) = A e^{σt} sin(ωd t + φ).
  SamplingOptions s = Sampling(4, 0.5);
  ServoOptions o;
  o.theta_y0_deg = 0.1;
  o.drift.a1_per_h = 0.0015;
  o.drift.a2_per_h = 0.02;
  o.drift.b1_per_h = -0.01;
  o.drift.b2_per_h = 0.0025;
  const Oscillator expected = OscillatorOf(o.drift);
  ASSERT_GT(std::abs(expected.omega_d_rad_s / kEarthRateRadPerS - 1.0), 0.03);
  const Series out = Servo(s, o);

  // Zero crossings of θx (linear interpolation) are π/ωd apart.
  std::vector<double> crossings;
  for (std::size_t i = 1; i < out.size(); ++i) {
    const double a = out.theta_x_deg[i - 1], b = out.theta_x_deg[i];
    if ((a < 0) != (b < 0)) {
      crossings.push_back(out.t_s[i - 1] + (out.t_s[i] - out.t_s[i - 1]) * a / (a - b));
    }
  }
  ASSERT_GE(crossings.size(), 6u);
  const double half_period =
      (crossings.back() - crossings.front()) / static_cast<double>(crossings.size() - 1);
  const double omega_d = std::numbers::pi / half_period;
  EXPECT_NEAR(omega_d / expected.omega_d_rad_s, 1.0, kOmegaRelTol);

  // |θx| maxima between crossings grow by e^{σπ/ωd} per half period.
  std::vector<double> peaks;
  std::size_t c = 0;
  double peak = 0;
  for (std::size_t i = 0; i < out.size(); ++i) {
    const double t = out.t_s[i];
    if (t < crossings.front()) continue;
    if (c + 1 < crossings.size() && t > crossings[c + 1]) {
      peaks.push_back(peak);
      peak = 0;
      ++c;
    }
    if (c + 1 >= crossings.size()) break;
    peak = std::max(peak, std::abs(out.theta_x_deg[i]));
  }
  ASSERT_GE(peaks.size(), 5u);
  const double sigma = std::log(peaks.back() / peaks.front()) /
                       (static_cast<double>(peaks.size() - 1) * half_period);
  EXPECT_NEAR(sigma / expected.sigma_per_s, 1.0, kSigmaRelTol);
}

TEST(SimulateServo, SameSeedSameRecordOtherSeedOtherNoise) {
  SamplingOptions s = Sampling(0.5, 1, 42);
  s.jitter_s = 0.1;
  s.gap_fraction = 0.1;
  s.gap_mean_s = 300;
  s.noise_x_arcsec = 2;
  s.noise_y_arcsec = 7.45;
  ServoOptions o;
  o.arw_deg_per_sqrt_h = 1e-3;
  o.gm_sigma_deg_per_h = 1e-3;
  const Series a = Servo(s, o), b = Servo(s, o);
  EXPECT_EQ(a.t_s, b.t_s);
  EXPECT_EQ(a.theta_x_deg, b.theta_x_deg);
  EXPECT_EQ(a.theta_y_deg, b.theta_y_deg);
  s.seed = 43;
  const Series c = Servo(s, o);
  EXPECT_NE(a.t_s, c.t_s);
  EXPECT_NE(a.theta_x_deg, c.theta_x_deg);
}

TEST(Sampling, JitteredTimesStayStrictlyIncreasingAndBounded) {
  SamplingOptions s = Sampling(0.25, 10);
  s.jitter_s = 0.049;  // just under half the 0.1 s interval
  const Series out = ModelForm(s, ModelFormOptions{});
  ASSERT_EQ(out.size(), 216000u);
  double max_offset = 0;
  for (std::size_t i = 0; i < out.size(); ++i) {
    if (i > 0) {
      ASSERT_GT(out.t_s[i], out.t_s[i - 1]);
    }
    max_offset =
        std::max(max_offset, std::abs(out.t_s[i] - s.start_unix_s - 0.1 * static_cast<double>(i)));
  }
  EXPECT_LE(max_offset, s.jitter_s + kTimeTolS);
  EXPECT_GT(max_offset, 0.9 * s.jitter_s);
}

TEST(Sampling, GapFractionAndBurstLength) {
  // 3 days at 1 Hz with 60 s bursts: ~430 bursts, so the missing fraction has
  // 1σ ≈ 0.007 and the mean burst length 1σ ≈ 5 %.
  SamplingOptions s = Sampling(3, 1, 7);
  s.gap_fraction = 0.1;
  s.gap_mean_s = 60;
  const Series out = ModelForm(s, ModelFormOptions{});
  const double nominal = 3 * kSecondsPerDay;
  EXPECT_NEAR(1.0 - static_cast<double>(out.size()) / nominal, s.gap_fraction, kGapFractionTol);
  std::vector<double> bursts;
  for (std::size_t i = 1; i < out.size(); ++i) {
    const double dt = out.t_s[i] - out.t_s[i - 1];
    if (dt > 1.5) bursts.push_back(dt - 1.0);  // missing samples × 1 s
  }
  ASSERT_GT(bursts.size(), 100u);
  const double mean =
      std::accumulate(bursts.begin(), bursts.end(), 0.0) / static_cast<double>(bursts.size());
  EXPECT_NEAR(mean / s.gap_mean_s, 1.0, kBurstLengthRelTol);
}

TEST(Sampling, GapsDoNotChangeTheNoiseOfKeptSamples) {
  SamplingOptions s = Sampling(0.5, 1, 11);
  s.jitter_s = 0.2;
  s.noise_x_arcsec = 3;
  s.noise_y_arcsec = 5;
  const Series full = ModelForm(s, ModelFormOptions{});
  s.gap_fraction = 0.3;
  s.gap_mean_s = 120;
  const Series gappy = ModelForm(s, ModelFormOptions{});
  ASSERT_LT(gappy.size(), full.size());
  std::size_t j = 0;
  for (std::size_t i = 0; i < gappy.size(); ++i) {
    while (j < full.size() && full.t_s[j] < gappy.t_s[i]) ++j;
    ASSERT_LT(j, full.size());
    ASSERT_EQ(full.t_s[j], gappy.t_s[i]);
    ASSERT_EQ(full.theta_x_deg[j], gappy.theta_x_deg[i]);
    ASSERT_EQ(full.theta_y_deg[j], gappy.theta_y_deg[i]);
  }
}

TEST(SimulateServo, AngleRandomWalkVarianceGrowsAsNSquaredTau) {
  // Zero drift and zero cone, white rate noise N: the integrated drift has
  // increments of variance N²τ. 10 days at 0.1 Hz: 480 (τ = 1800 s) to 14400
  // (τ = 60 s) increments per axis, so the variance has 1σ ≤ 5 %.
  SamplingOptions s = Sampling(10, 0.1, 5);
  ServoOptions o;
  o.theta_y0_deg = 0;
  o.arw_deg_per_sqrt_h = 0.01;
  const Series out = Servo(s, o);
  std::vector<double> dx, dy;
  IntegratedDrift(out, dx, dy);
  const double n_rad_per_sqrt_s = o.arw_deg_per_sqrt_h * kRadPerDeg / std::sqrt(kSecondsPerHour);
  for (std::size_t lag : {6u, 180u}) {  // τ = 60 s, 1800 s
    const double tau = 10.0 * static_cast<double>(lag);
    std::vector<double> inc = Increments(dx, lag);
    const std::vector<double> iy = Increments(dy, lag);
    inc.insert(inc.end(), iy.begin(), iy.end());
    const double expected = n_rad_per_sqrt_s * n_rad_per_sqrt_s * tau;
    EXPECT_NEAR(Variance(inc) / expected, 1.0, kArwVarianceRelTol) << "tau " << tau;
  }
}

TEST(SimulateServo, GaussMarkovStationaryVarianceAndCorrelation) {
  // Rate b(t) recovered from the integrated drift over each 10 s step; its
  // variance is σ² and its correlation at lag τc is e^{−1}. 10 days with
  // τc = 600 s: the variance estimate has 1σ ≈ 4 %.
  SamplingOptions s = Sampling(10, 0.1, 9);
  ServoOptions o;
  o.theta_y0_deg = 0;
  o.gm_sigma_deg_per_h = 0.05;
  o.gm_tau_s = 600;
  const Series out = Servo(s, o);
  std::vector<double> dx, dy;
  IntegratedDrift(out, dx, dy);
  const double sigma = o.gm_sigma_deg_per_h * kRadPerDeg / kSecondsPerHour;  // rad/s
  for (const auto* d : {&dx, &dy}) {
    std::vector<double> rate = Increments(*d, 1);
    for (double& r : rate) r /= 10.0;
    EXPECT_NEAR(Variance(rate) / (sigma * sigma), 1.0, kGmVarianceRelTol);
    const std::size_t lag = 60;  // τc / 10 s
    const double mean =
        std::accumulate(rate.begin(), rate.end(), 0.0) / static_cast<double>(rate.size());
    double num = 0, den = 0;
    for (std::size_t i = 0; i < rate.size(); ++i) {
      den += (rate[i] - mean) * (rate[i] - mean);
      if (i >= lag) num += (rate[i] - mean) * (rate[i - lag] - mean);
    }
    EXPECT_NEAR(num / den, std::exp(-1.0), kGmCorrelationTol);
  }
}

TEST(SimulateModelForm, ReproducesTheFormulaWithZeroNoise) {
  SamplingOptions s = Sampling(2, 1);
  s.jitter_s = 0.3;
  ModelFormOptions m;
  m.t0_unix_s = s.start_unix_s + 3600.0;  // t < 0 for the first hour
  m.sigma_per_s = 2e-7;
  m.omega_d_rad_s = 1.0001 * kEarthRateRadPerS;
  m.phi2_rad = -1.2;
  const Series out = ModelForm(s, m);
  ASSERT_EQ(out.size(), 172800u);
  double max_err = 0;
  for (std::size_t i = 0; i < out.size(); ++i) {
    const double t = out.t_s[i] - m.t0_unix_s;
    const double g = std::exp(m.sigma_per_s * t);
    const double x = m.alpha0_deg + m.alpha1_deg_per_h * t / 3600.0 +
                     m.alpha2_deg * g * std::sin(m.omega_d_rad_s * t + m.phi1_rad);
    const double y = m.beta0_deg + m.beta1_deg_per_h * t / 3600.0 +
                     m.beta2_deg * g * std::cos(m.omega_d_rad_s * t + m.phi2_rad);
    max_err =
        std::max({max_err, std::abs(out.theta_x_deg[i] - x), std::abs(out.theta_y_deg[i] - y)});
  }
  EXPECT_LT(max_err, kFormulaTolDeg);
}

TEST(SimulateModelForm, EncoderNoiseAndQuantisation) {
  // Flat model: the output is the encoder noise. 86400 samples: the std has
  // 1σ ≈ 0.25 %.
  SamplingOptions s = Sampling(1, 1, 3);
  s.noise_x_arcsec = 2.0;
  s.noise_y_arcsec = 7.45;
  ModelFormOptions m;
  m.alpha0_deg = m.alpha1_deg_per_h = m.alpha2_deg = 0;
  m.beta0_deg = m.beta1_deg_per_h = m.beta2_deg = 0;
  const Series out = ModelForm(s, m);
  EXPECT_NEAR(std::sqrt(Variance(out.theta_x_deg)) * kArcsecPerDeg / s.noise_x_arcsec, 1.0,
              kNoiseStdRelTol);
  EXPECT_NEAR(std::sqrt(Variance(out.theta_y_deg)) * kArcsecPerDeg / s.noise_y_arcsec, 1.0,
              kNoiseStdRelTol);

  s.quantum_arcsec = 0.5;
  const Series q = ModelForm(s, m);
  for (std::size_t i = 0; i < q.size(); ++i) {
    const double steps = q.theta_x_deg[i] * kArcsecPerDeg / s.quantum_arcsec;
    ASSERT_NEAR(steps, std::round(steps), 1e-6);
    // Rounding moves each value by at most half a quantum.
    ASSERT_LE(std::abs(q.theta_x_deg[i] - out.theta_x_deg[i]) * kArcsecPerDeg,
              0.5 * s.quantum_arcsec + 1e-9);
  }
}

TEST(SimulateModelForm, RandomWalkVarianceGrowsAsNSquaredTau) {
  // Flat model plus a random walk N: increments over τ have variance N²τ.
  // 3 days at 1 Hz, τ = 60 s: 8640 increments, 1σ ≈ 1.5 %.
  SamplingOptions s = Sampling(3, 1, 13);
  ModelFormOptions m;
  m.alpha0_deg = m.alpha1_deg_per_h = m.alpha2_deg = 0;
  m.beta0_deg = m.beta1_deg_per_h = m.beta2_deg = 0;
  m.arw_deg_per_sqrt_h = 0.002;
  const Series out = ModelForm(s, m);
  std::vector<double> inc = Increments(out.theta_x_deg, 60);
  const std::vector<double> iy = Increments(out.theta_y_deg, 60);
  inc.insert(inc.end(), iy.begin(), iy.end());
  const double expected = m.arw_deg_per_sqrt_h * m.arw_deg_per_sqrt_h * 60.0 / 3600.0;
  EXPECT_NEAR(Variance(inc) / expected, 1.0, kArwVarianceRelTol / 2.0);
}

}  // namespace
}  // namespace servodrift::core
