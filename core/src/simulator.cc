// Seedable simulators of a servo drift test (core/simulator.h).
//
// Random streams: every random quantity has its own std::mt19937_64, seeded
// from SamplingOptions::seed and a fixed stream id through SplitMix64, so that
// e.g. changing the gap options leaves the jitter and noise of the kept
// samples unchanged. Per nominal sample k (kept or not) the stages draw, in
// order: jitter (jitter stream), gap state (gap stream), encoder noise x, y
// (measurement stream), model-form random walk x, y (walk stream). Per RK step
// the servo simulator draws white rate noise x, y (ARW stream) and
// Gauss–Markov noise x, y (GM stream).
#include "core/simulator.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <random>
#include <string>

namespace servodrift::core {
namespace {

enum StreamId : std::uint64_t {
  kJitterStream = 1,
  kGapStream = 2,
  kMeasurementStream = 3,
  kArwStream = 4,
  kGaussMarkovStream = 5,
  kWalkStream = 6,
};

// SplitMix64 finaliser: decorrelates the stream seeds.
std::uint64_t SplitMix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

std::mt19937_64 Stream(std::uint64_t seed, StreamId id) {
  return std::mt19937_64(SplitMix64(SplitMix64(seed) ^ SplitMix64(id)));
}

Error BadOption(const std::string& message) { return Error{ErrorCode::kBadOption, message}; }

bool Finite(double v) { return std::isfinite(v); }

// Upper bound on RK steps, so that a tiny step cannot stall the caller.
constexpr double kMaxSteps = 1e8;

Result<bool> ValidateSampling(const SamplingOptions& o) {
  if (!Finite(o.start_unix_s)) return BadOption("start time must be finite");
  if (!(o.rate_hz >= 0.1 && o.rate_hz <= 100.0)) return BadOption("rate_hz must be in 0.1..100");
  if (!(o.days > 0.0 && o.days <= 30.0)) return BadOption("days must be in (0, 30]");
  // Jitter below half an interval keeps the timestamps strictly increasing.
  if (!(o.jitter_s >= 0.0 && o.jitter_s < 0.5 / o.rate_hz)) {
    return BadOption("jitter_s must be in [0, half the sample interval)");
  }
  if (!(o.gap_fraction >= 0.0 && o.gap_fraction <= 0.9)) {
    return BadOption("gap_fraction must be in [0, 0.9]");
  }
  if (!(o.gap_mean_s > 0.0) || !Finite(o.gap_mean_s)) return BadOption("gap_mean_s must be > 0");
  if (!(o.noise_x_arcsec >= 0.0) || !(o.noise_y_arcsec >= 0.0) || !Finite(o.noise_x_arcsec) ||
      !Finite(o.noise_y_arcsec)) {
    return BadOption("encoder noise must be finite and >= 0");
  }
  if (!(o.quantum_arcsec >= 0.0) || !Finite(o.quantum_arcsec)) {
    return BadOption("quantum_arcsec must be finite and >= 0");
  }
  return true;
}

// The sampling and measurement stage shared by both generators. For each
// nominal sample k = 0 … n−1 (nominal time k/rate from the start, in [0, days)):
//   t_k = k/rate + U(−jitter, +jitter)
//   kept by a two-state Markov chain (kept ↔ missing) whose missing bursts
//   last on average gap_mean_s (geometric, ≈ exponential) and whose
//   stationary missing fraction is gap_fraction; the record starts kept;
//   encoder noise N(0, σx²), N(0, σy²) in degrees.
// `visit(k, t_rel_s, kept, noise_x_deg, noise_y_deg)` sees every nominal
// sample, kept or not, so that callers can keep their own streams aligned.
class SamplingStage {
 public:
  explicit SamplingStage(const SamplingOptions& o)
      : o_(o),
        n_(static_cast<std::size_t>(std::floor(o.days * kSecondsPerDay * o.rate_hz + 1e-9))),
        jitter_rng_(Stream(o.seed, kJitterStream)),
        gap_rng_(Stream(o.seed, kGapStream)),
        noise_rng_(Stream(o.seed, kMeasurementStream)) {
    if (o.gap_fraction > 0.0) {
      // Missing → kept with q = 1/L (L = mean burst in samples, ≥ 1); kept →
      // missing with p so that p/(p + q) = gap_fraction.
      const double burst_samples = std::max(1.0, o.gap_mean_s * o.rate_hz);
      q_end_ = 1.0 / burst_samples;
      p_start_ = std::min(1.0, o.gap_fraction * q_end_ / (1.0 - o.gap_fraction));
    }
  }

  std::size_t nominal_samples() const { return n_; }

  template <typename Visit>
  void Run(Visit&& visit) {
    std::uniform_real_distribution<double> jitter(-o_.jitter_s, o_.jitter_s);
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    std::normal_distribution<double> normal_x(0.0, o_.noise_x_arcsec / kArcsecPerDeg);
    std::normal_distribution<double> normal_y(0.0, o_.noise_y_arcsec / kArcsecPerDeg);
    bool missing = false;
    for (std::size_t k = 0; k < n_; ++k) {
      double t = static_cast<double>(k) / o_.rate_hz;
      if (o_.jitter_s > 0.0) t += jitter(jitter_rng_);
      if (p_start_ > 0.0 && k > 0) {
        const double u = unit(gap_rng_);
        missing = missing ? (u >= q_end_) : (u < p_start_);
      }
      const double nx = o_.noise_x_arcsec > 0.0 ? normal_x(noise_rng_) : 0.0;
      const double ny = o_.noise_y_arcsec > 0.0 ? normal_y(noise_rng_) : 0.0;
      visit(k, t, !missing, nx, ny);
    }
  }

 private:
  const SamplingOptions& o_;
  std::size_t n_;
  std::mt19937_64 jitter_rng_, gap_rng_, noise_rng_;
  double p_start_ = 0.0, q_end_ = 1.0;
};

// Encoder quantisation: round to the nearest multiple of quantum (arcsec).
void Quantise(Series& s, double quantum_arcsec) {
  if (!(quantum_arcsec > 0.0)) return;
  const double q = quantum_arcsec / kArcsecPerDeg;
  for (double& v : s.theta_x_deg) v = std::round(v / q) * q;
  for (double& v : s.theta_y_deg) v = std::round(v / q) * q;
}

// Drift-model coefficients at time t (s from the record start) with the a0/b0
// ramps ((°/h) per day).
DriftCoefficients CoefficientsAt(const ServoOptions& o, double t_s) {
  DriftCoefficients c = o.drift;
  const double days = t_s / kSecondsPerDay;
  c.a0_deg_per_h += o.a0_ramp_deg_per_h_per_day * days;
  c.b0_deg_per_h += o.b0_ramp_deg_per_h_per_day * days;
  return c;
}

struct State {
  double x = 0, y = 0;  // θx, θy in rad
};

// Exact kinematics with the model drift plus a random rate (rad/s) held
// constant over the step.
State Rates(const ServoOptions& o, double t_s, const State& s, double noise_x, double noise_y) {
  const AngleRates d = ModelDriftRates(CoefficientsAt(o, t_s), s.x, s.y);
  const AngleRates r = ExactAngleRates(s.x, s.y, d.theta_x + noise_x, d.theta_y + noise_y);
  return {r.theta_x, r.theta_y};
}

}  // namespace

Result<Series> SimulateServo(const SamplingOptions& sampling, const ServoOptions& servo) {
  if (auto v = ValidateSampling(sampling); !v) return v.error();
  const DriftCoefficients& d = servo.drift;
  if (!Finite(d.a0_deg_per_h) || !Finite(d.a1_per_h) || !Finite(d.a2_per_h) ||
      !Finite(d.b0_deg_per_h) || !Finite(d.b1_per_h) || !Finite(d.b2_per_h) ||
      !Finite(servo.a0_ramp_deg_per_h_per_day) || !Finite(servo.b0_ramp_deg_per_h_per_day)) {
    return BadOption("drift coefficients must be finite");
  }
  if (!Finite(servo.theta_x0_deg) || !Finite(servo.theta_y0_deg) ||
      std::abs(servo.theta_x0_deg) >= 90.0) {
    return BadOption("initial angles must be finite, |theta_x0| < 90 deg");
  }
  if (!(servo.step_s > 0.0) || !Finite(servo.step_s)) return BadOption("step_s must be > 0");
  if (sampling.days * kSecondsPerDay / servo.step_s > kMaxSteps) {
    return BadOption("step_s too small for the record length");
  }
  if (!(servo.arw_deg_per_sqrt_h >= 0.0) || !Finite(servo.arw_deg_per_sqrt_h)) {
    return BadOption("arw_deg_per_sqrt_h must be finite and >= 0");
  }
  if (!(servo.gm_sigma_deg_per_h >= 0.0) || !Finite(servo.gm_sigma_deg_per_h)) {
    return BadOption("gm_sigma_deg_per_h must be finite and >= 0");
  }
  if (!(servo.gm_tau_s > 0.0) || !Finite(servo.gm_tau_s)) return BadOption("gm_tau_s must be > 0");

  // 1. Sampling: kept times (relative to the start) and their encoder noise,
  //    stored in the output angles to which the truth is added below.
  SamplingStage stage(sampling);
  Series out;
  out.reserve(stage.nominal_samples());
  stage.Run([&out](std::size_t, double t, bool kept, double nx, double ny) {
    if (kept) out.push_back(t, nx, ny);
  });
  if (out.empty()) return out;

  // 2. RK4 on the exact kinematics, t_k = k·h from the record start, with the
  //    random rate held constant over each step:
  //    - white rate noise: the angle increment over h has 1σ N·√(h/3600) deg
  //      (N in °/√h), i.e. a rate of N·√(h/3600)/h deg/s;
  //    - Gauss–Markov, exact AR(1) discretisation at the step points:
  //      b_{k+1} = ρ b_k + σ√(1 − ρ²) w,  ρ = e^{−h/τ},  b_0 ~ N(0, σ²).
  //    Dense output: cubic Hermite on [t_k, t_{k+1}] from θ and dθ/dt at both
  //    ends (the end rate evaluated with the step's own noise).
  const double h = servo.step_s;
  const double arw_rate_sd =
      servo.arw_deg_per_sqrt_h * std::sqrt(h / kSecondsPerHour) / h * kRadPerDeg;  // rad/s
  const double gm_sd = servo.gm_sigma_deg_per_h * kRadPerDeg / kSecondsPerHour;    // rad/s
  const double rho = std::exp(-h / servo.gm_tau_s);
  const double gm_innovation_sd = gm_sd * std::sqrt(1.0 - rho * rho);
  std::mt19937_64 arw_rng = Stream(sampling.seed, kArwStream);
  std::mt19937_64 gm_rng = Stream(sampling.seed, kGaussMarkovStream);
  std::normal_distribution<double> std_normal(0.0, 1.0);
  double gm_x = 0.0, gm_y = 0.0;
  if (gm_sd > 0.0) {
    gm_x = gm_sd * std_normal(gm_rng);
    gm_y = gm_sd * std_normal(gm_rng);
  }

  State y{servo.theta_x0_deg * kRadPerDeg, servo.theta_y0_deg * kRadPerDeg};
  const std::size_t n = out.size();
  const double t_last = out.t_s.back();
  std::size_t i = 0;
  for (std::size_t k = 0; i < n; ++k) {
    const double t0 = static_cast<double>(k) * h;
    const double t1 = static_cast<double>(k + 1) * h;
    double nx = 0.0, ny = 0.0;
    if (arw_rate_sd > 0.0) {
      nx += arw_rate_sd * std_normal(arw_rng);
      ny += arw_rate_sd * std_normal(arw_rng);
    }
    if (gm_sd > 0.0) {
      nx += gm_x;
      ny += gm_y;
      gm_x = rho * gm_x + gm_innovation_sd * std_normal(gm_rng);
      gm_y = rho * gm_y + gm_innovation_sd * std_normal(gm_rng);
    }
    const State f0 = Rates(servo, t0, y, nx, ny);
    const State k2 =
        Rates(servo, t0 + 0.5 * h, {y.x + 0.5 * h * f0.x, y.y + 0.5 * h * f0.y}, nx, ny);
    const State k3 =
        Rates(servo, t0 + 0.5 * h, {y.x + 0.5 * h * k2.x, y.y + 0.5 * h * k2.y}, nx, ny);
    const State k4 = Rates(servo, t1, {y.x + h * k3.x, y.y + h * k3.y}, nx, ny);
    const State y1{y.x + h / 6.0 * (f0.x + 2.0 * k2.x + 2.0 * k3.x + k4.x),
                   y.y + h / 6.0 * (f0.y + 2.0 * k2.y + 2.0 * k3.y + k4.y)};
    const State f1 = Rates(servo, t1, y1, nx, ny);
    // Samples before t1 (the first step also takes a jittered sample just
    // before 0; the last takes everything left).
    const bool last_step = t1 >= t_last;
    for (; i < n && (out.t_s[i] <= t1 || last_step); ++i) {
      // θ(t0 + s·h) = h00 θ0 + h10 h θ0' + h01 θ1 + h11 h θ1'.
      const double s = (out.t_s[i] - t0) / h;
      const double s2 = s * s, s3 = s2 * s;
      const double h00 = 2.0 * s3 - 3.0 * s2 + 1.0, h10 = s3 - 2.0 * s2 + s;
      const double h01 = -2.0 * s3 + 3.0 * s2, h11 = s3 - s2;
      const double x = h00 * y.x + h10 * h * f0.x + h01 * y1.x + h11 * h * f1.x;
      const double yy = h00 * y.y + h10 * h * f0.y + h01 * y1.y + h11 * h * f1.y;
      out.theta_x_deg[i] += x * kDegPerRad;
      out.theta_y_deg[i] += yy * kDegPerRad;
      out.t_s[i] += sampling.start_unix_s;
    }
    y = y1;
  }

  // 3. Measurement: noise was added above; quantise.
  Quantise(out, sampling.quantum_arcsec);
  return out;
}

Result<Series> SimulateModelForm(const SamplingOptions& sampling, const ModelFormOptions& model) {
  if (auto v = ValidateSampling(sampling); !v) return v.error();
  const ModelFormOptions& m = model;
  for (double v :
       {m.t0_unix_s, m.alpha0_deg, m.alpha1_deg_per_h, m.alpha2_deg, m.phi1_rad, m.beta0_deg,
        m.beta1_deg_per_h, m.beta2_deg, m.phi2_rad, m.omega_d_rad_s, m.sigma_per_s}) {
    if (!Finite(v)) return BadOption("model-form parameters must be finite");
  }
  if (!(m.arw_deg_per_sqrt_h >= 0.0) || !Finite(m.arw_deg_per_sqrt_h)) {
    return BadOption("arw_deg_per_sqrt_h must be finite and >= 0");
  }

  // θx = α0 + α1 t/3600 + α2 e^{σt} sin(ωd t + φ1)
  // θy = β0 + β1 t/3600 + β2 e^{σt} cos(ωd t + φ2),  t = t_unix − t0 (s),
  // plus an independent random walk per axis: increment over Δt has 1σ
  // N·√(Δt/3600) deg, starting from 0 at the record start.
  SamplingStage stage(sampling);
  Series out;
  out.reserve(stage.nominal_samples());
  std::mt19937_64 walk_rng = Stream(sampling.seed, kWalkStream);
  std::normal_distribution<double> std_normal(0.0, 1.0);
  const double walk_sd_per_sqrt_s = m.arw_deg_per_sqrt_h / std::sqrt(kSecondsPerHour);
  double walk_x = 0.0, walk_y = 0.0, t_prev = 0.0;
  const double offset = sampling.start_unix_s - m.t0_unix_s;
  stage.Run([&](std::size_t, double t_rel, bool kept, double nx, double ny) {
    if (walk_sd_per_sqrt_s > 0.0) {
      const double sd = walk_sd_per_sqrt_s * std::sqrt(std::max(0.0, t_rel - t_prev));
      walk_x += sd * std_normal(walk_rng);
      walk_y += sd * std_normal(walk_rng);
      t_prev = t_rel;
    }
    if (!kept) return;
    const double t = offset + t_rel;
    const double growth = std::exp(m.sigma_per_s * t);
    const double phase = m.omega_d_rad_s * t;
    const double x = m.alpha0_deg + m.alpha1_deg_per_h * t / kSecondsPerHour +
                     m.alpha2_deg * growth * std::sin(phase + m.phi1_rad);
    const double y = m.beta0_deg + m.beta1_deg_per_h * t / kSecondsPerHour +
                     m.beta2_deg * growth * std::cos(phase + m.phi2_rad);
    out.push_back(sampling.start_unix_s + t_rel, x + walk_x + nx, y + walk_y + ny);
  });
  Quantise(out, sampling.quantum_arcsec);
  return out;
}

}  // namespace servodrift::core
