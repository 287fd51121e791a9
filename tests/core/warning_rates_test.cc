// False-fire and detection rates of the warm-up and model-adequacy warnings
// (core/METHOD.md §6.3–6.4) on exact-kinematics records with Gauss–Markov
// rate drift, a correct model and no warm-up transient; and the detection
// rate of a real transient on the same records. The CI tests run kCiSeeds
// seeds per case; the full table (40 seeds) is DISABLED_ and runs with
//   --gtest_also_run_disabled_tests --gtest_filter='WarningRates.*FullTable*'
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <string>

#include "core/campaign.h"
#include "core/robust.h"
#include "core/simulator.h"
#include "core/units.h"

namespace servodrift::core {
namespace {

constexpr double kNoiseInnerArcsec = 2.01;
constexpr double kNoiseOuterArcsec = 7.45;
constexpr int kCiSeeds = 20;
constexpr int kFullSeeds = 40;
constexpr int kDetectionSeeds = 20;  // per case of the detection table
// Largest false-fire share of either warning accepted per GM case in CI
// (2 records of 20; measured ≤ 5 % over 40 seeds, 30–95 % before the
// profiled tests, core/METHOD.md §6.3).
constexpr double kMaxFalseFire = 0.1;
// Smallest detection share of a real transient accepted in CI.
constexpr double kMinDetection = 0.9;

struct GmCase {
  const char* name;
  double sigma_arcsec_per_h, tau_s;
};
constexpr GmCase kGmCases[] = {
    {"GM 1\"/h, 2 h", 1.0, 7200},
    {"GM 3\"/h, 1 h", 3.0, 3600},
    {"GM 0.5\"/h, 6 h", 0.5, 21600},
};

// An angle-level transient D (1 − e^{−t/τ}) from the record start.
struct TransientCase {
  const char* name;
  double d_arcsec, tau_h;
  Axis axis;
};

// A 3-day exact-kinematics record (the CLI's default gyro) with the given
// Gauss–Markov rate drift (σ = 0: none).
Series Record(const GmCase& gm, std::uint64_t seed) {
  SamplingOptions s;
  s.days = 3;
  s.seed = seed;
  s.noise_x_arcsec = kNoiseInnerArcsec;
  s.noise_y_arcsec = kNoiseOuterArcsec;
  ServoOptions o;
  o.drift.a0_deg_per_h = 0.01;
  o.drift.b0_deg_per_h = -0.005;
  o.drift.a2_per_h = 2e-5;
  o.drift.b1_per_h = -2e-5;
  o.gm_sigma_deg_per_h = gm.sigma_arcsec_per_h / kArcsecPerDeg;
  if (gm.tau_s > 0) o.gm_tau_s = gm.tau_s;
  return SimulateServo(s, o).value();
}

void Inject(Series* s, const TransientCase& tc) {
  std::vector<double>& x = tc.axis == Axis::kInner ? s->theta_x_deg : s->theta_y_deg;
  const double t0 = s->t_s.front();
  for (std::size_t i = 0; i < x.size(); ++i) {
    x[i] += tc.d_arcsec * (1 - std::exp(-(s->t_s[i] - t0) / (tc.tau_h * kSecondsPerHour))) /
            kArcsecPerDeg;
  }
}

bool Has(const CampaignResult& r, const char* code) {
  for (const Warning& w : r.warnings) {
    if (w.code == code) return true;
  }
  return false;
}

struct Rates {
  int runs = 0, warmup = 0, inadequate = 0;
  double max_chi2_transient = 0, max_chi2_harmonic = 0;
  double min_chi2_transient = 1e300;  // of the larger of the two axes
};

// RunCampaign on `seeds` records of gm (seeds 3000 + k), optionally with a
// transient injected.
Rates Measure(const GmCase& gm, int seeds, const TransientCase* tc) {
  Rates out;
  for (int k = 1; k <= seeds; ++k) {
    Series s = Record(gm, 3000 + static_cast<std::uint64_t>(k));
    if (tc != nullptr) Inject(&s, *tc);
    Result<CampaignResult> r = RunCampaign(s, CampaignOptions{});
    EXPECT_TRUE(r.ok());
    if (!r.ok()) continue;
    ++out.runs;
    out.warmup += Has(*r, "warmup_unsettled") ? 1 : 0;
    out.inadequate += Has(*r, "model_inadequate") ? 1 : 0;
    const Robustness& rb = r->robust;
    for (const Transient* t : {&rb.transient_inner, &rb.transient_outer}) {
      out.max_chi2_transient = std::max(out.max_chi2_transient, t->chi2);
    }
    out.min_chi2_transient = std::min(out.min_chi2_transient,
                                      std::max(rb.transient_inner.chi2, rb.transient_outer.chi2));
    for (const Harmonics* h : {&rb.harmonics_inner, &rb.harmonics_outer}) {
      out.max_chi2_harmonic = std::max(out.max_chi2_harmonic, h->chi2);
    }
  }
  return out;
}

double Share(int n, int of) { return of > 0 ? static_cast<double>(n) / of : 0.0; }

void FalseFire(const GmCase& gm, int seeds) {
  const Rates r = Measure(gm, seeds, nullptr);
  std::printf(
      "%-16s %d seeds: warmup_unsettled %5.1f %%, model_inadequate %5.1f %% "
      "(largest chi2: transient %.1f, harmonics %.1f)\n",
      gm.name, r.runs, 100 * Share(r.warmup, r.runs), 100 * Share(r.inadequate, r.runs),
      r.max_chi2_transient, r.max_chi2_harmonic);
  EXPECT_LE(Share(r.warmup, r.runs), kMaxFalseFire) << gm.name;
  EXPECT_LE(Share(r.inadequate, r.runs), kMaxFalseFire) << gm.name;
}

constexpr GmCase kNoGm = {"no GM", 0, 0};
constexpr TransientCase kTransients[] = {
    {"inner 300\" tau 8 h", 300, 8, Axis::kInner},
    {"outer 300\" tau 8 h", 300, 8, Axis::kOuter},
    {"outer 1000\" tau 6 h", 1000, 6, Axis::kOuter},
    {"inner 30\" tau 4 h", 30, 4, Axis::kInner},
    {"outer 30\" tau 4 h", 30, 4, Axis::kOuter},
    {"inner 1000\" tau 10 h", 1000, 10, Axis::kInner},
    {"outer 1000\" tau 10 h", 1000, 10, Axis::kOuter},
};

double Detection(const GmCase& gm, const TransientCase& tc, int seeds) {
  const Rates r = Measure(gm, seeds, &tc);
  const double f = Share(r.warmup, r.runs);
  std::printf("%-16s + %-22s %d seeds: warmup_unsettled %5.1f %% (chi2 %.0f to %.0f)\n", gm.name,
              tc.name, r.runs, 100 * f, r.min_chi2_transient, r.max_chi2_transient);
  return f;
}

// One test per case so that each stays short.
TEST(WarningRates, GaussMarkov1ArcsecPerHour2h) { FalseFire(kGmCases[0], kCiSeeds); }
TEST(WarningRates, GaussMarkov3ArcsecPerHour1h) { FalseFire(kGmCases[1], kCiSeeds); }
TEST(WarningRates, GaussMarkov05ArcsecPerHour6h) { FalseFire(kGmCases[2], kCiSeeds); }

// Real transients are still found: on records without Gauss–Markov drift
// (measured 100 % over 20 seeds for these two; the outer 300″, τ 8 h one,
// 15″ at the fit start, 75 %, as before the change) and, for a large one,
// with GM 0.5″/h, τ 6 h drift (100 % of 20).
TEST(WarningRates, TransientDetected) {
  constexpr int kSeeds = 5;
  EXPECT_GE(Detection(kNoGm, kTransients[0], kSeeds), kMinDetection);
  EXPECT_GE(Detection(kNoGm, kTransients[6], kSeeds), kMinDetection);
  EXPECT_GE(Detection(kGmCases[2], kTransients[6], kSeeds), kMinDetection);
}

TEST(WarningRates, DISABLED_FullTableFalseFire) {
  for (const GmCase& gm : kGmCases) FalseFire(gm, kFullSeeds);
  FalseFire(kNoGm, kFullSeeds);
}

TEST(WarningRates, DISABLED_FullTableDetection) {
  for (const TransientCase& tc : kTransients) {
    Detection(kNoGm, tc, kDetectionSeeds);
    for (const GmCase& gm : kGmCases) Detection(gm, tc, kDetectionSeeds);
  }
}

}  // namespace
}  // namespace servodrift::core
