// The fit JSON contract and the human Table-1 report (see reports/fit_format.h).
#include "reports/fit_format.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <functional>

#include "core/units.h"
#include "reports/time_zone.h"
#include "wire/error_json.h"
#include "wire/json_util.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

// ---------------------------------------------------------------- JSON ---

// key and key_se.
void Put(json& o, const std::string& key, const core::Estimate& e) {
  o[key] = Num(e.value);
  o[key + "_se"] = Num(e.se);
}

}  // namespace

json WindowToJson(const core::WindowInfo& w) {
  json gaps = json::array();
  // A pathological record can hold thousands of gaps; the count and the
  // longest are always exact, the list stops at kMaxGaps entries.
  constexpr std::size_t kMaxGaps = 100;
  for (std::size_t i = 0; i < w.gaps.size() && i < kMaxGaps; ++i) {
    gaps.push_back({{"from", Num(w.gaps[i].from_s)},
                    {"to", Num(w.gaps[i].to_s)},
                    {"duration_s", Num(w.gaps[i].to_s - w.gaps[i].from_s)}});
  }
  return {{"from", Num(w.from_s)},
          {"to", Num(w.to_s)},
          {"samples", w.samples},
          {"coverage", Num(w.coverage)},
          {"nominal_interval_s", Num(w.nominal_interval_s)},
          {"gap_count", w.gaps.size()},
          {"gaps", std::move(gaps)},
          {"gaps_truncated", w.gaps.size() > kMaxGaps},
          {"longest_gap_s", Num(w.longest_gap_s)}};
}

namespace {

// The noise model identified from a set of residuals (core/noise_model.h).
json AxisNoiseToJson(const core::AxisNoise& n) {
  return {{"white_arcsec", Num(n.white_arcsec)},
          {"arw_arcsec_per_sqrt_h", Num(n.arw_arcsec_per_sqrt_h)},
          {"gm_sigma_arcsec_per_h", Num(n.gm_sigma_arcsec_per_h)},
          {"gm_tau_s", Num(n.gm_tau_s)}};
}

json NoiseToJson(const core::NoiseModel& n) {
  return {{"inner", AxisNoiseToJson(n.inner)}, {"outer", AxisNoiseToJson(n.outer)}};
}

json AxisToJson(const core::AxisModel& a, const char* prefix) {
  const std::string p = prefix;
  json o;
  Put(o, p + "0_deg", a.offset_deg);
  Put(o, p + "1_deg_per_h", a.trend_deg_per_h);
  Put(o, p + "2_deg", a.amplitude_deg);
  Put(o, "phi_rad", a.phase_rad);
  // Per-axis growth rate: the shared σ for `refined`, this axis's own ζω for
  // `paper`.
  Put(o, "sigma_per_s", a.sigma_per_s);
  return o;
}

json ModelToJson(const core::ModelFit& m) {
  json o;
  o["t0_unix_s"] = Num(m.t0_unix_s);
  // What θx, θy of the model stand for: raw angles or the exact cone
  // coordinates sin θx, tan θy (core/identification.h, Coordinates).
  o["coordinates"] = core::CoordinatesName(m.coordinates);
  Put(o, "omega_d_rad_s", m.omega_d_rad_s);
  Put(o, "zeta", m.zeta);
  Put(o, "sigma_per_s", m.sigma_per_s);
  Put(o, "omega_rad_s", m.omega_rad_s);
  Put(o, "omega_d_over_sidereal",
      core::Estimate{m.omega_d_rad_s.value / core::kEarthRateRadPerS,
                     m.omega_d_rad_s.se / core::kEarthRateRadPerS});
  o["inner"] = AxisToJson(m.inner, "alpha");
  o["outer"] = AxisToJson(m.outer, "beta");
  o["noise"] = NoiseToJson(m.noise);
  return o;
}

json DriftToJson(const core::DriftFit& d) {
  json o;
  Put(o, "a0_deg_per_h", d.a0_deg_per_h);
  Put(o, "a1_per_h", d.a1_per_h);
  Put(o, "a2_per_h", d.a2_per_h);
  Put(o, "b0_deg_per_h", d.b0_deg_per_h);
  Put(o, "b1_per_h", d.b1_per_h);
  Put(o, "b2_per_h", d.b2_per_h);
  o["samples"] = d.samples;
  o["rms_x_deg"] = Num(d.rms_x_deg);
  o["rms_y_deg"] = Num(d.rms_y_deg);
  o["noise"] = NoiseToJson(d.noise);
  return o;
}

json StatsToJson(const core::ResidualStats& s) {
  return {{"mean_arcsec", Num(s.mean_arcsec)},
          {"std_arcsec", Num(s.std_arcsec)},
          {"max_abs_arcsec", Num(s.max_abs_arcsec)},
          {"n", s.n},
          {"n_effective", Num(s.n_effective)},
          {"std_ci_low_arcsec", Num(s.std_ci_low_arcsec)},
          {"std_ci_high_arcsec", Num(s.std_ci_high_arcsec)},
          {"noise", AxisNoiseToJson(s.noise)}};
}

// A fitted noise term: key (number or null), key_se, key_reason (null when
// the term is reported, else why it is not).
void PutTerm(json& o, const std::string& key, const core::NoiseTerm& t) {
  o[key] = t.value ? Num(*t.value) : json(nullptr);
  o[key + "_se"] = t.se ? Num(*t.se) : json(nullptr);
  o[key + "_reason"] = t.value ? json(nullptr) : json(t.reason);
}

json AllanToJson(const core::AllanResult& a) {
  json points = json::array();
  for (const core::AllanPoint& p : a.points) {
    points.push_back({{"tau_s", Num(p.tau_s)},
                      {"adev_deg_per_h", Num(p.adev_deg_per_h)},
                      {"ci_low", Num(p.ci_low_deg_per_h)},
                      {"ci_high", Num(p.ci_high_deg_per_h)},
                      {"clusters", p.clusters},
                      {"edf", Num(p.edf)},
                      {"alpha", p.alpha},
                      {"noise_id", core::NoiseIdSourceName(p.noise_id)}});
  }
  // ci_low/ci_high are at `confidence`; the terms are the IEEE Std 952 fit.
  json o = {{"confidence", Num(a.confidence)}, {"points", std::move(points)}};
  PutTerm(o, "quantisation_arcsec", a.quantisation_arcsec);
  PutTerm(o, "arw_deg_per_sqrt_h", a.arw_deg_per_sqrt_h);
  PutTerm(o, "bias_instability_deg_per_h", a.bias_instability_deg_per_h);
  o["bias_instability_tau_s"] =
      a.bias_instability_tau_s ? Num(*a.bias_instability_tau_s) : json(nullptr);
  PutTerm(o, "rrw_deg_per_h_per_sqrt_h", a.rrw_deg_per_h_per_sqrt_h);
  PutTerm(o, "rate_ramp_deg_per_h2", a.rate_ramp_deg_per_h2);
  o["noise_fit"] = {{"points", a.fit.points},
                    {"terms", a.fit.terms},
                    {"chi2", Num(a.fit.chi2)},
                    {"iterations", a.fit.iterations}};
  return o;
}

// The exact-kinematics prediction (core/METHOD.md §5.4): the fitted initial
// angles and drift model (values only: their standard errors under the
// record's noise model are those of the `drift` block, §3–§4), the
// per-sample residual statistics of the fit window and of the evaluation
// window against the integrated trajectory, and the solver's state. null
// when disabled; {"error": …} when the fit failed.
json ExactToJson(const core::CampaignResult& r) {
  if (r.exact_error) return ErrorBody(*r.exact_error);
  if (!r.exact) return nullptr;
  const core::ExactFit& e = *r.exact;
  const core::DriftCoefficients& d = e.state.drift;
  return {
      {"t0_unix_s", Num(e.state.t0_unix_s)},
      {"theta_x0_deg", Num(e.state.theta_x0_deg)},
      {"theta_y0_deg", Num(e.state.theta_y0_deg)},
      {"a0_deg_per_h", Num(d.a0_deg_per_h)},
      {"a1_per_h", Num(d.a1_per_h)},
      {"a2_per_h", Num(d.a2_per_h)},
      {"b0_deg_per_h", Num(d.b0_deg_per_h)},
      {"b1_per_h", Num(d.b1_per_h)},
      {"b2_per_h", Num(d.b2_per_h)},
      {"iterations", e.iterations},
      {"converged", e.converged},
      {"bins", e.bins},
      {"bin_s", Num(e.bin_s)},
      {"step_s", Num(e.step_s)},
      {"bin_rms_arcsec", Num(e.bin_rms_arcsec)},
      {"fit_residuals", {{"inner", StatsToJson(e.fit_inner)}, {"outer", StatsToJson(e.fit_outer)}}},
      {"residuals",
       {{"inner", StatsToJson(r.exact_evaluation.inner)},
        {"outer", StatsToJson(r.exact_evaluation.outer)}}}};
}

json DiagnosticsToJson(const core::FitDiagnostics& d) {
  return {{"samples", d.samples},
          {"condition_number", Num(d.condition_number)},
          {"iterations", d.iterations},
          {"converged", d.converged},
          {"initialisation", d.initialisation},
          {"fft_omega_d_rad_s", Num(d.fft_omega_d_rad_s)},
          {"rms_inner_arcsec", Num(d.rms_inner_arcsec)},
          {"rms_outer_arcsec", Num(d.rms_outer_arcsec)},
          {"hac_bandwidth_s", Num(d.hac_bandwidth_s)}};
}

json LimitsToJson(const core::Limits& l) {
  json o = {{"residual_std_inner_arcsec", Num(l.residual_std_inner_arcsec)},
            {"residual_std_outer_arcsec", Num(l.residual_std_outer_arcsec)}};
  if (l.trend_inner_abs_deg_per_h)
    o["trend_inner_abs_deg_per_h"] = Num(*l.trend_inner_abs_deg_per_h);
  if (l.trend_outer_abs_deg_per_h)
    o["trend_outer_abs_deg_per_h"] = Num(*l.trend_outer_abs_deg_per_h);
  if (l.a0_abs_deg_per_h) o["a0_abs_deg_per_h"] = Num(*l.a0_abs_deg_per_h);
  if (l.b0_abs_deg_per_h) o["b0_abs_deg_per_h"] = Num(*l.b0_abs_deg_per_h);
  return o;
}

json RobustnessToJson(const core::Robustness& rb) {
  // The list of glitches stops at kMaxListed; the counts are exact.
  constexpr std::size_t kMaxListed = 100;
  json glitches = json::array();
  for (std::size_t i = 0; i < rb.glitches.glitches.size() && i < kMaxListed; ++i) {
    const core::Glitch& g = rb.glitches.glitches[i];
    glitches.push_back(
        {{"t", Num(g.t_s)}, {"axis", core::AxisName(g.axis)}, {"size_arcsec", Num(g.size_arcsec)}});
  }
  json shifts = json::array();
  const auto add_shifts = [&](const std::vector<core::LevelShift>& v, const char* window,
                              bool modelled) {
    for (const core::LevelShift& ls : v) {
      shifts.push_back({{"window", window},
                        {"axis", core::AxisName(ls.axis)},
                        {"t", Num(ls.t_s)},
                        {"size_arcsec", Num(ls.size_arcsec)},
                        {"z", Num(ls.z)},
                        {"modelled", modelled}});
    }
  };
  add_shifts(rb.shifts_fit, "fit", true);
  add_shifts(rb.shifts_eval, "eval", false);
  const auto transient = [](const core::Transient& t) {
    return json{{"detected", t.detected},
                {"chi2", Num(t.chi2)},
                {"tau_h", Num(t.tau_h)},
                {"amplitude_arcsec", Num(t.amplitude_arcsec)},
                {"settled_at", Num(t.settled_unix_s)}};
  };
  const auto harmonics = [](const core::Harmonics& h) {
    return json{{"chi2", Num(h.chi2)}, {"rms_arcsec", Num(h.rms_arcsec)}};
  };
  return {{"glitches",
           {{"count", rb.glitches.glitches.size()},
            {"fit", rb.glitches_fit},
            {"eval", rb.glitches_eval},
            {"tested", rb.glitches.tested},
            {"threshold_sigma", Num(rb.glitches.threshold_sigma)},
            {"scale_inner_arcsec", Num(rb.glitches.scale_inner_arcsec)},
            {"scale_outer_arcsec", Num(rb.glitches.scale_outer_arcsec)},
            {"list", std::move(glitches)}}},
          {"level_shifts", std::move(shifts)},
          {"transient",
           {{"inner", transient(rb.transient_inner)}, {"outer", transient(rb.transient_outer)}}},
          {"harmonics",
           {{"inner", harmonics(rb.harmonics_inner)}, {"outer", harmonics(rb.harmonics_outer)}}},
          {"raw_residuals",
           {{"inner", StatsToJson(rb.raw_inner)}, {"outer", StatsToJson(rb.raw_outer)}}},
          {"warmup_used_h", Num(rb.warmup_used_h)}};
}

json VerdictToJson(const core::Acceptance& a, const core::Limits& l) {
  json checks = json::array();
  for (const core::Check& c : a.checks) {
    checks.push_back({{"name", c.name},
                      {"value", Num(c.value)},
                      {"low", Num(c.low)},
                      {"high", Num(c.high)},
                      {"limit", Num(c.limit)},
                      {"verdict", core::VerdictName(c.verdict)}});
  }
  return {{"result", core::VerdictName(a.verdict)},
          {"limits", LimitsToJson(l)},
          {"checks", std::move(checks)},
          {"reasons", a.reasons}};
}

// --------------------------------------------------------------- table ---

std::string Printf(const char* fmt, ...) __attribute__((format(printf, 1, 2)));
std::string Printf(const char* fmt, ...) {
  char buf[512];
  va_list ap;
  va_start(ap, fmt);
  const int n = std::vsnprintf(buf, sizeof buf, fmt, ap);
  va_end(ap);
  if (n < 0) return {};
  return std::string(buf, static_cast<std::size_t>(std::min<int>(n, sizeof buf - 1)));
}

// "2026-01-02 00:00:00 UTC" (whole seconds; reports/time_zone.h).
std::string IsoUtc(double unix_s) {
  return std::isfinite(unix_s) ? LabTimeZone().Format(unix_s) : "n/a";
}

// Display width of UTF-8 text (code points; all used here are one column).
std::size_t Width(const std::string& s) {
  std::size_t w = 0;
  for (unsigned char c : s) w += (c & 0xC0) != 0x80;
  return w;
}

// A text table: first column left-aligned, the others right-aligned.
// A row with a single cell is a section heading.
class TextTable {
 public:
  void Row(std::vector<std::string> cells) { rows_.push_back(std::move(cells)); }
  void Heading(std::string text) {
    heading_ = text;
    rows_.push_back({std::move(text)});
  }
  // Where Rows puts a row whose value is the same in every column (shown
  // once, under this table's current heading); null: nowhere, kept here.
  void ShareInto(TextTable* shared) { shared_ = shared; }
  TextTable* shared() const { return shared_; }
  // A row under `heading` (repeated once in this table when it changes).
  void RowUnder(const std::string& heading, std::vector<std::string> cells) {
    if (heading != heading_) Heading(heading);
    Row(std::move(cells));
  }
  const std::string& heading() const { return heading_; }
  bool empty() const { return rows_.empty(); }

  std::string Render() const {
    std::vector<std::size_t> width;
    for (const auto& r : rows_) {
      if (r.size() < 2) continue;
      if (width.size() < r.size()) width.resize(r.size(), 0);
      for (std::size_t i = 0; i < r.size(); ++i) width[i] = std::max(width[i], Width(r[i]));
    }
    std::string out;
    for (std::size_t k = 0; k < rows_.size(); ++k) {
      const auto& r = rows_[k];
      if (r.size() == 1 && (k + 1 == rows_.size() || rows_[k + 1].size() < 2)) continue;  // empty
      if (r.size() < 2) {
        out += r.empty() ? "" : r[0];
        out += '\n';
        continue;
      }
      std::string line = "  ";
      for (std::size_t i = 0; i < r.size(); ++i) {
        const std::string pad(width[i] - Width(r[i]), ' ');
        if (i == 0) {
          line += r[i] + pad;
        } else {
          line += "   " + pad + r[i];
        }
      }
      while (!line.empty() && line.back() == ' ') line.pop_back();
      out += line + '\n';
    }
    return out;
  }

 private:
  std::vector<std::vector<std::string>> rows_;
  TextTable* shared_ = nullptr;
  std::string heading_;
};

std::string Fixed(double v, int decimals) {
  if (!std::isfinite(v)) return "n/a";
  return Printf("%.*f", decimals, v);
}

// "value ± se" with the value in printf format `vf` and se to 2 significant
// digits.
std::string Pm(const core::Estimate& e, const char* vf) {
  if (!std::isfinite(e.value)) return "n/a";
  std::string s = Printf(vf, e.value);
  s += " ± ";
  s += std::isfinite(e.se) ? Printf("%.2g", e.se) : "n/a";
  return s;
}

// "value ± se" in fixed notation with at least min_decimals decimals, and
// enough to show the SE's second significant digit.
std::string PmFixed(const core::Estimate& e, int min_decimals) {
  int decimals = min_decimals;
  if (std::isfinite(e.se) && e.se > 0) {
    decimals = std::clamp(1 - static_cast<int>(std::floor(std::log10(e.se))), min_decimals, 12);
  }
  if (!std::isfinite(e.value)) return "n/a";
  return Printf("%.*f", decimals, e.value) + " ± " +
         (std::isfinite(e.se) ? Printf("%.2g", e.se) : std::string("n/a"));
}

using Getter = std::function<std::string(const core::CampaignResult&)>;

void Rows(TextTable& t, const std::vector<TableColumn>& cols, const std::string& name,
          const std::string& unit, const Getter& get) {
  std::vector<std::string> row = {name, unit};
  for (const TableColumn& c : cols) row.push_back(c.result != nullptr ? get(*c.result) : "—");
  // Several methods giving the same text (the drift-rate Allan deviation and
  // the exact-kinematics fit do not depend on the method): shown once.
  const bool same =
      cols.size() > 1 &&
      std::all_of(cols.begin(), cols.end(), [](const auto& c) { return c.result != nullptr; }) &&
      std::all_of(row.begin() + 3, row.end(), [&](const std::string& v) { return v == row[2]; });
  if (same && t.shared() != nullptr) {
    t.shared()->RowUnder(t.heading(), {name, unit, row[2]});
    return;
  }
  t.Row(std::move(row));
}

std::string WindowLine(const char* name, const core::WindowInfo& w) {
  return Printf("  %-5s %s .. %s  %zu samples, coverage %.1f %%, %zu gaps (longest %.0f s)", name,
                IsoUtc(w.from_s).c_str(), IsoUtc(w.to_s).c_str(), w.samples, 100.0 * w.coverage,
                w.gaps.size(), w.longest_gap_s);
}

std::string Report(const std::vector<TableColumn>& cols, const core::CampaignOptions& opt) {
  std::string out;
  const core::CampaignResult* first = nullptr;
  std::string labels;
  for (const TableColumn& c : cols) {
    if (first == nullptr && c.result != nullptr) first = c.result;
    if (!labels.empty()) labels += " vs ";
    labels += c.label;
  }
  out += "servodrift " SERVODRIFT_VERSION " — servo drift test report (method: " + labels + ")\n";
  out += Printf("Plan: warm-up %.4g h, fit %.4g h, evaluation %.4g h, from the first sample\n",
                opt.plan.warmup_h, opt.plan.fit_h, opt.plan.eval_h);
  if (opt.plan.warmup_auto) {
    out += Printf("  warm-up \"auto\" (at most %.4g h)", opt.plan.warmup_max_h);
    for (const TableColumn& c : cols) {
      if (c.result != nullptr)
        out += Printf("; %s used %.4g h", c.label.c_str(), c.result->robust.warmup_used_h);
    }
    out += "\n";
  }
  for (const TableColumn& c : cols) {
    if (c.error) {
      out += "  " + c.label + ": error " + std::string(c.error->name()) + ": " + c.error->message +
             "\n";
    }
  }
  if (first == nullptr) return out;
  out += WindowLine("fit", first->fit_window) + "\n";
  out += WindowLine("eval", first->eval_window) + "\n\n";

  const bool single = cols.size() == 1;
  TextTable t;

  // Table 1: evaluation-window residuals per axis.
  t.Heading("Table 1. Residuals over the evaluation window (measured − nominal curve)");
  {
    std::vector<std::string> head = {"", ""};
    for (const TableColumn& c : cols) {
      const std::string tag = single ? "" : c.label + " ";
      head.push_back(tag + "mean (″)");
      head.push_back(tag + "std (″)");
      if (single) {
        head.push_back("std 95 % CI (″)");
        head.push_back("max |r| (″)");
        head.push_back("n");
      }
    }
    t.Row(head);
    for (int axis = 0; axis < 2; ++axis) {
      std::vector<std::string> row = {axis == 0 ? "inner axis" : "outer axis", ""};
      for (const TableColumn& c : cols) {
        if (c.result == nullptr) {
          row.insert(row.end(), single ? 5 : 2, "—");
          continue;
        }
        const core::ResidualStats& s =
            axis == 0 ? c.result->evaluation.inner : c.result->evaluation.outer;
        row.push_back(Fixed(s.mean_arcsec, 3));
        row.push_back(Fixed(s.std_arcsec, 3));
        if (single) {
          row.push_back(Fixed(s.std_ci_low_arcsec, 3) + " .. " + Fixed(s.std_ci_high_arcsec, 3));
          row.push_back(Fixed(s.max_abs_arcsec, 3));
          row.push_back(std::to_string(s.n));
        }
      }
      t.Row(row);
    }
    // The statistics with the excluded glitches (and modelled shifts) left
    // in, when they differ (core/METHOD.md §6.1).
    if (single && first->robust.raw_inner.n != first->evaluation.inner.n) {
      for (int axis = 0; axis < 2; ++axis) {
        const core::ResidualStats& s =
            axis == 0 ? first->robust.raw_inner : first->robust.raw_outer;
        t.Row({axis == 0 ? "inner, raw" : "outer, raw", "", Fixed(s.mean_arcsec, 3),
               Fixed(s.std_arcsec, 3), "(glitches included)", Fixed(s.max_abs_arcsec, 3),
               std::to_string(s.n)});
      }
    }
  }
  out += t.Render();
  out += "\n";

  // Parameters: one "value ± SE" cell per column; with several methods, the
  // rows equal in all of them go to `shared`, printed once after the table.
  TextTable p;
  TextTable shared;
  if (!single) p.ShareInto(&shared);
  {
    std::vector<std::string> head = {"parameter", "unit"};
    for (const TableColumn& c : cols) head.push_back(c.label);
    p.Row(head);
  }
  p.Heading("Model (t from the fit-window start; θx: sin(ωd t + φ1), θy: cos(ωd t + φ2))");
  using R = const core::CampaignResult&;
  Rows(p, cols, "α0", "°", [](R r) { return PmFixed(r.model.inner.offset_deg, 4); });
  Rows(p, cols, "α1", "°/h", [](R r) { return PmFixed(r.model.inner.trend_deg_per_h, 4); });
  Rows(p, cols, "α2", "°", [](R r) { return PmFixed(r.model.inner.amplitude_deg, 4); });
  Rows(p, cols, "φ1", "rad", [](R r) { return PmFixed(r.model.inner.phase_rad, 4); });
  Rows(p, cols, "β0", "°", [](R r) { return PmFixed(r.model.outer.offset_deg, 4); });
  Rows(p, cols, "β1", "°/h", [](R r) { return PmFixed(r.model.outer.trend_deg_per_h, 4); });
  Rows(p, cols, "β2", "°", [](R r) { return PmFixed(r.model.outer.amplitude_deg, 4); });
  Rows(p, cols, "φ2", "rad", [](R r) { return PmFixed(r.model.outer.phase_rad, 4); });
  Rows(p, cols, "ωd", "rad/s", [](R r) { return Pm(r.model.omega_d_rad_s, "%.9e"); });
  Rows(p, cols, "ωd/ωe", "", [](R r) {
    return Pm({r.model.omega_d_rad_s.value / core::kEarthRateRadPerS,
               r.model.omega_d_rad_s.se / core::kEarthRateRadPerS},
              "%.8f");
  });
  Rows(p, cols, "ωd/ωe − 1", "ppm", [](R r) {
    return Pm({(r.model.omega_d_rad_s.value / core::kEarthRateRadPerS - 1.0) * 1e6,
               r.model.omega_d_rad_s.se / core::kEarthRateRadPerS * 1e6},
              "%+.2f");
  });
  Rows(p, cols, "σ = ζω", "1/s", [](R r) { return Pm(r.model.sigma_per_s, "%.4e"); });
  Rows(p, cols, "ζ", "", [](R r) { return Pm(r.model.zeta, "%.4e"); });
  Rows(p, cols, "ω", "rad/s", [](R r) { return Pm(r.model.omega_rad_s, "%.9e"); });
  p.Heading(
      "Drift coefficients (exact kinematics; ωdx = a0 + a1 θx + a2 θy, ωdy = b0 + b1 θx + b2 θy)");
  Rows(p, cols, "a0", "°/h", [](R r) { return Pm(r.drift.a0_deg_per_h, "%.4e"); });
  Rows(p, cols, "a1", "1/h", [](R r) { return Pm(r.drift.a1_per_h, "%.4e"); });
  Rows(p, cols, "a2", "1/h", [](R r) { return Pm(r.drift.a2_per_h, "%.4e"); });
  Rows(p, cols, "b0", "°/h", [](R r) { return Pm(r.drift.b0_deg_per_h, "%.4e"); });
  Rows(p, cols, "b1", "1/h", [](R r) { return Pm(r.drift.b1_per_h, "%.4e"); });
  Rows(p, cols, "b2", "1/h", [](R r) { return Pm(r.drift.b2_per_h, "%.4e"); });
  p.Heading(
      "Exact-kinematics prediction (output-error fit of a0…b2, θx0, θy0; core/METHOD.md §5.4)");
  using ExactGetter = std::function<std::string(const core::CampaignResult&)>;
  const auto exact_rows = [&](const std::string& name, const std::string& unit,
                              const ExactGetter& f) {
    Rows(p, cols, name, unit, [&](R r) {
      if (r.exact_error) return "error " + std::string(r.exact_error->name());
      if (!r.exact) return std::string("—");
      return f(r);
    });
  };
  exact_rows("eval residual mean inner / outer", "″", [](R r) {
    return Fixed(r.exact_evaluation.inner.mean_arcsec, 3) + " / " +
           Fixed(r.exact_evaluation.outer.mean_arcsec, 3);
  });
  exact_rows("eval residual std inner / outer", "″", [](R r) {
    return Fixed(r.exact_evaluation.inner.std_arcsec, 3) + " / " +
           Fixed(r.exact_evaluation.outer.std_arcsec, 3);
  });
  exact_rows("fit residual std inner / outer", "″", [](R r) {
    return Fixed(r.exact->fit_inner.std_arcsec, 3) + " / " +
           Fixed(r.exact->fit_outer.std_arcsec, 3);
  });
  exact_rows("θx0 / θy0 at fit start", "°", [](R r) {
    return Fixed(r.exact->state.theta_x0_deg, 6) + " / " + Fixed(r.exact->state.theta_y0_deg, 6);
  });
  exact_rows("a0 / b0", "°/h", [](R r) {
    return Printf("%.4e / %.4e", r.exact->state.drift.a0_deg_per_h,
                  r.exact->state.drift.b0_deg_per_h);
  });
  exact_rows("a1 / a2", "1/h", [](R r) {
    return Printf("%.4e / %.4e", r.exact->state.drift.a1_per_h, r.exact->state.drift.a2_per_h);
  });
  exact_rows("b1 / b2", "1/h", [](R r) {
    return Printf("%.4e / %.4e", r.exact->state.drift.b1_per_h, r.exact->state.drift.b2_per_h);
  });
  exact_rows("iterations (converged)", "", [](R r) {
    return std::to_string(r.exact->iterations) + (r.exact->converged ? " (yes)" : " (no)");
  });
  Rows(p, cols, "verdict residuals from", "", [](R r) {
    return std::string(r.verdict_from_exact ? "exact prediction" : "paper-form curve");
  });
  p.Heading("Random drift (Allan deviation of the drift rate minus the drift model)");
  // value ± SE, or "n/a" for a term that is not identifiable (the JSON and
  // the HTML report give the reason).
  using TermOf = std::function<const core::NoiseTerm&(const core::AllanResult&)>;
  const auto allan_rows = [&](const std::string& name, const std::string& unit, const TermOf& f,
                              const char* vf) {
    Rows(p, cols, name, unit, [&](R r) {
      auto one = [&](const std::optional<core::AllanResult>& a) {
        if (!a || !f(*a).value) return std::string("n/a");
        return Printf(vf, *f(*a).value) + " ± " + Printf("%.1e", f(*a).se.value_or(0.0));
      };
      return one(r.allan_inner) + " / " + one(r.allan_outer);
    });
  };
  allan_rows(
      "white angle noise Q, inner / outer", "″",
      [](const core::AllanResult& a) -> const core::NoiseTerm& { return a.quantisation_arcsec; },
      "%.3g");
  allan_rows(
      "angle random walk, inner / outer", "°/√h",
      [](const core::AllanResult& a) -> const core::NoiseTerm& { return a.arw_deg_per_sqrt_h; },
      "%.3e");
  allan_rows(
      "bias instability, inner / outer", "°/h",
      [](const core::AllanResult& a) -> const core::NoiseTerm& {
        return a.bias_instability_deg_per_h;
      },
      "%.3e");
  allan_rows(
      "rate random walk, inner / outer", "°/h/√h",
      [](const core::AllanResult& a) -> const core::NoiseTerm& {
        return a.rrw_deg_per_h_per_sqrt_h;
      },
      "%.3e");
  allan_rows(
      "rate ramp, inner / outer", "°/h²",
      [](const core::AllanResult& a) -> const core::NoiseTerm& { return a.rate_ramp_deg_per_h2; },
      "%.3e");
  p.Heading("Diagnostics");
  Rows(p, cols, "fit rms inner / outer", "″", [](R r) {
    return Fixed(r.model.diagnostics.rms_inner_arcsec, 3) + " / " +
           Fixed(r.model.diagnostics.rms_outer_arcsec, 3);
  });
  Rows(p, cols, "iterations (converged)", "", [](R r) {
    return std::to_string(r.model.diagnostics.iterations) +
           (r.model.diagnostics.converged ? " (yes)" : " (no)");
  });
  Rows(p, cols, "condition number", "",
       [](R r) { return Printf("%.3g", r.model.diagnostics.condition_number); });
  Rows(p, cols, "initialisation", "", [](R r) { return r.model.diagnostics.initialisation; });
  Rows(p, cols, "model coordinates", "",
       [](R r) { return std::string(core::CoordinatesName(r.model.coordinates)); });
  Rows(p, cols, "FFT ωd", "rad/s",
       [](R r) { return Printf("%.6e", r.model.diagnostics.fft_omega_d_rad_s); });
  out += p.Render();
  out += "\n";
  if (!shared.empty()) {
    out += "Equal for every method (" + labels + "), shown once:\n";
    out += shared.Render();
    out += "\n";
  }

  // Verdict: each check with its interval and limit.
  TextTable v;
  v.Heading("Verdict");
  v.Row({"check", "method", "value", "interval", "limit", "verdict"});
  for (const TableColumn& c : cols) {
    if (c.result == nullptr) continue;
    for (const core::Check& k : c.result->acceptance.checks) {
      v.Row({k.name, c.label, Printf("%.4g", k.value), Printf("%.4g .. %.4g", k.low, k.high),
             Printf("%.4g", k.limit), core::VerdictName(k.verdict)});
    }
  }
  out += v.Render();
  for (const TableColumn& c : cols) {
    if (c.result == nullptr) continue;
    std::string verdict = core::VerdictName(c.result->acceptance.verdict);
    for (char& ch : verdict) ch = static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
    out += "  => " + c.label + ": " + verdict + "\n";
    for (const std::string& why : c.result->acceptance.reasons)
      out += "     because: " + why + "\n";
  }
  // Warnings: what the record holds that the fit and verdict handled.
  for (const TableColumn& c : cols) {
    if (c.result == nullptr || c.result->warnings.empty()) continue;
    out += "\nWarnings" + (single ? std::string() : " (" + c.label + ")") + ":\n";
    for (const core::Warning& w : c.result->warnings) {
      out += "  ! " + w.code + ": " + w.message + "\n";
    }
  }
  return out;
}

}  // namespace

json WarningsToJson(const std::vector<core::Warning>& ws) {
  json out = json::array();
  for (const core::Warning& w : ws) {
    json o = {{"code", w.code}, {"message", w.message}};
    if (w.from_s) o["from"] = Num(*w.from_s);
    if (w.to_s) o["to"] = Num(*w.to_s);
    if (w.value) o["value"] = Num(*w.value);
    out.push_back(std::move(o));
  }
  return out;
}

nlohmann::json CampaignToJson(const core::CampaignResult& r, const core::CampaignOptions& opt) {
  json j;
  j["method"] = core::MethodName(r.model.method);
  j["windows"] = {{"fit", WindowToJson(r.fit_window)}, {"eval", WindowToJson(r.eval_window)}};
  j["model"] = ModelToJson(r.model);
  j["drift"] = DriftToJson(r.drift);
  j["residuals"] = {{"inner", StatsToJson(r.evaluation.inner)},
                    {"outer", StatsToJson(r.evaluation.outer)}};
  // Per axis: the random drift's Allan deviation; null when core could not
  // compute it (record too short).
  const auto allan = [](const std::optional<core::AllanResult>& a) {
    return a ? AllanToJson(*a) : json(nullptr);
  };
  // inner/outer: exact-kinematics drift rate minus the drift model over
  // days 2–3; residual_*: the rate implied by the day-3 residuals that
  // the verdict judged (verdict.residuals_from).
  j["allan"] = {{"inner", allan(r.allan_inner)},
                {"outer", allan(r.allan_outer)},
                {"residual_inner", allan(r.allan_residual_inner)},
                {"residual_outer", allan(r.allan_residual_outer)}};
  j["exact"] = ExactToJson(r);
  j["diagnostics"] = DiagnosticsToJson(r.model.diagnostics);
  j["verdict"] = VerdictToJson(r.acceptance, opt.limits);
  // Whose day-3 residuals the residual-std checks judged (core/METHOD.md
  // §5.3): "exact" (the exact-kinematics prediction) or "model" (the
  // paper-form curve, as `residuals`).
  j["verdict"]["residuals_from"] = r.verdict_from_exact ? "exact" : "model";
  j["warnings"] = WarningsToJson(r.warnings);
  j["robustness"] = RobustnessToJson(r.robust);
  j["options"] = {{"warmup_h", opt.plan.warmup_auto ? json("auto") : json(Num(opt.plan.warmup_h))},
                  {"warmup_max_h", Num(opt.plan.warmup_max_h)},
                  {"fit_h", Num(opt.plan.fit_h)},
                  {"eval_h", Num(opt.plan.eval_h)},
                  {"method", core::MethodName(opt.fit.method)},
                  {"max_iterations", opt.fit.max_iterations}};
  j["software"] = {{"name", "servodrift"}, {"version", SERVODRIFT_VERSION}};
  return j;
}

std::string CampaignToTable(const core::CampaignResult& r, const core::CampaignOptions& opt) {
  return Report({TableColumn{core::MethodName(r.model.method), &r, std::nullopt}}, opt);
}

std::string ComparisonTable(const std::vector<TableColumn>& columns,
                            const core::CampaignOptions& opt) {
  return Report(columns, opt);
}

}  // namespace servodrift::server
