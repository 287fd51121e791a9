// Robustness of the test procedure to what real records hold
// (core/METHOD.md §6): isolated encoder glitches, level shifts of an axis
// angle, a warm-up transient reaching into the fit window, and structure
// left at the cone frequency. Detectors only; RunCampaign (core/campaign.h)
// decides what each finding does to the fit and the verdict.
#pragma once

#include <cstddef>
#include <vector>

#include "core/noise_model.h"
#include "core/series.h"

namespace servodrift::core {

enum class Axis { kInner, kOuter };
const char* AxisName(Axis a);  // "inner" / "outer"

struct RobustOptions {
  // Family-wise false-alarm probability of the glitch and level-shift
  // detectors over one record (Bonferroni over the tests made).
  double false_alarm = 0.01;
  // Share of samples flagged as glitches above which the verdict is at least
  // marginal, and above which it fails (core/METHOD.md §6.1).
  double max_outlier_share = 0.001;
  double fail_outlier_share = 0.01;
  // Level-shift detector: bin width and block length (core/METHOD.md §6.2).
  double shift_bin_s = 60;
  int shift_block_bins = 10;
  double shift_threshold_sigma = 6;
  // Blocks either side of a modelled shift whose mean difference refines
  // its size after each refit, s.
  double shift_refine_s = 3600;
  // Warm-up transient: χ² threshold of the exponential term (1 dof, best of
  // a grid of time constants), and the excursion (arcsec) below which the
  // transient counts as settled (core/METHOD.md §6.3).
  double transient_chi2 = 30;
  double settled_arcsec = 1.0;
  // Model adequacy: χ² threshold of the harmonics 1–3 of ωd (6 dof) in the
  // evaluation residuals (core/METHOD.md §6.4).
  double harmonic_chi2 = 45;
  // …and its rms above this (arcsec): structure too small to matter to a
  // residual of a few arcseconds is not reported.
  double harmonic_min_arcsec = 0.3;
};

// One isolated glitch: a sample that departs from both neighbours by more
// than the threshold, in the same direction.
struct Glitch {
  std::size_t index = 0;  // into the series given to DetectGlitches
  double t_s = 0;         // Unix s
  Axis axis = Axis::kInner;
  double size_arcsec = 0;  // its departure from the neighbours' line
};

struct GlitchScan {
  std::vector<Glitch> glitches;   // by index, then axis
  double threshold_sigma = 0;     // k of the rule
  double scale_inner_arcsec = 0;  // robust scale of the detrended difference
  double scale_outer_arcsec = 0;
  std::size_t tested = 0;  // samples tested per axis
};

// Scans samples [begin, end) of a validated series (core/METHOD.md §6.1).
// nominal_interval_s: the record's median interval; samples next to a gap
// (> kGapFactor × nominal) are not tested.
GlitchScan DetectGlitches(const Series& s, std::size_t begin, std::size_t end,
                          double nominal_interval_s, const RobustOptions& opt);

struct LevelShift {
  double t_s = 0;  // Unix s: the first sample after the step
  Axis axis = Axis::kInner;
  double size_arcsec = 0;  // level after − level before
  double z = 0;            // block-difference statistic / its robust scale
};

// Level shifts of one residual series r (arcsec) at times t (Unix s,
// increasing) (core/METHOD.md §6.2).
std::vector<LevelShift> DetectLevelShifts(const std::vector<double>& t_s,
                                          const std::vector<double>& r_arcsec, Axis axis,
                                          const RobustOptions& opt);

// The local jump of r at t_step: mean over [t_step, t_step + block_s) − mean
// over [t_step − block_s, t_step) (arcsec); 0 when either is empty.
double MeasureJump(const std::vector<double>& t_s, const std::vector<double>& r_arcsec,
                   double t_step, double block_s);

struct Transient {
  bool detected = false;        // χ² > transient_chi2 and |excursion at t0| > settled_arcsec
  double chi2 = 0;              // of the exponential term at the best τ
  double tau_h = 0;             // its time constant
  double amplitude_arcsec = 0;  // the excursion at the window start
  double settled_unix_s = 0;    // when |excursion| < settled_arcsec
};

// A decaying exponential c·e^{−(t−t0)/τ} (t ≥ t0) in the residuals r
// (arcsec) of the fitted curve over the fit and evaluation windows, against
// the linearised curve model 1, u, sin ωd t, cos ωd t, u sin ωd t,
// u cos ωd t and harmonics 2–3 (u = t − t0 in h), best τ of a log grid: a
// profile likelihood ratio on bin means (core/METHOD.md §6.3) under white
// noise (noise.white), a floor walk measured from the second differences of
// the bin means before walk_until_unix_s (the end of the fit window), and λ
// times the identified walk and Gauss–Markov terms of `noise` (plus those of
// `other` when `rotated`, i.e. cone coordinates, where they are rotated by
// the oscillator), λ profiled out.
Transient DetectTransient(const std::vector<double>& t_s, const std::vector<double>& r_arcsec,
                          double t0_unix_s, double walk_until_unix_s, double omega_d_rad_s,
                          const AxisNoise& noise, const RobustOptions& opt, bool rotated = false,
                          const AxisNoise* other = nullptr);

// Structure at sin/cos k ωd t, k = 1…3, in residuals r (arcsec), against
// c0 + c1 t, by the profiled test of DetectTransient (the floor walk from
// all bins) (core/METHOD.md §6.4).
struct Harmonics {
  double chi2 = 0;        // 6 dof
  double rms_arcsec = 0;  // rms of the fitted harmonic part
};
Harmonics HarmonicStructure(const std::vector<double>& t_s, const std::vector<double>& r_arcsec,
                            double omega_d_rad_s, const AxisNoise& noise, bool rotated = false,
                            const AxisNoise* other = nullptr);

// Upper quantile z with P(|Z| > z) = p of the standard normal.
double TwoSidedNormalQuantile(double p);

}  // namespace servodrift::core
