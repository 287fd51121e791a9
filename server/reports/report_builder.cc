// Acceptance reports: the report JSON and its HTML page (see reports/report_builder.h).
#include "reports/report_builder.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <map>
#include <numeric>
#include <optional>
#include <set>
#include <string>
#include <tuple>
#include <utility>

#include "core/exact_fit.h"
#include "core/history.h"
#include "core/identification.h"
#include "reports/model_spc.h"
#include "reports/stored_fit.h"
#include "reports/time_zone.h"
#include "wire/json_util.h"

namespace servodrift::server {

using nlohmann::json;

namespace {

json NumArray(const std::vector<double>& v) {
  json a = json::array();
  for (double x : v) a.push_back(Num(x));
  return a;
}

// j at a dotted path ("residuals.inner.std_arcsec"); a null json when any
// step is missing or not an object.
const json& At(const json& j, std::string_view path) {
  static const json kNull;
  const json* cur = &j;
  while (!path.empty()) {
    const std::size_t dot = path.find('.');
    const std::string key(path.substr(0, dot));
    if (!cur->is_object()) return kNull;
    const auto it = cur->find(key);
    if (it == cur->end()) return kNull;
    cur = &*it;
    path = dot == std::string_view::npos ? std::string_view() : path.substr(dot + 1);
  }
  return *cur;
}

std::optional<double> NumAt(const json& j, std::string_view path) {
  const json& v = At(j, path);
  if (!v.is_number()) return std::nullopt;
  const double d = v.get<double>();
  return std::isfinite(d) ? std::optional<double>(d) : std::nullopt;
}

std::string StrAt(const json& j, std::string_view path, std::string fallback = "") {
  const json& v = At(j, path);
  return v.is_string() ? v.get<std::string>() : fallback;
}

// A column of numbers (null or non-numbers become NaN); nullopt when `v` is
// not an array.
std::optional<std::vector<double>> Column(const json& v) {
  if (!v.is_array()) return std::nullopt;
  std::vector<double> out;
  out.reserve(v.size());
  for (const json& x : v) out.push_back(x.is_number() ? x.get<double>() : std::nan(""));
  return out;
}

// A stored {t, ka, kb} series, re-decimated to ≤ cap points; null when absent
// or malformed (columns of different lengths).
json CopySeries(const json& s, const char* ka, const char* kb, int cap) {
  const auto t = Column(At(s, "t")), a = Column(At(s, ka)), b = Column(At(s, kb));
  if (!t || !a || !b || a->size() != t->size() || b->size() != t->size()) return nullptr;
  const Decimated3 d = MinMaxDecimate(*t, *a, *b, cap);
  return {{"t", NumArray(d.t)}, {ka, NumArray(d.a)}, {kb, NumArray(d.b)}};
}

// The quantities compared against a gyro's earlier campaigns, read from the
// typed stored fit (reports/stored_fit.h).
struct Quantity {
  const char* name;
  StoredFit::Estimate StoredFit::*field;
};
constexpr Quantity kQuantities[] = {
    {"residual_mean_inner_arcsec", &StoredFit::residual_mean_inner_arcsec},
    {"residual_std_inner_arcsec", &StoredFit::residual_std_inner_arcsec},
    {"residual_mean_outer_arcsec", &StoredFit::residual_mean_outer_arcsec},
    {"residual_std_outer_arcsec", &StoredFit::residual_std_outer_arcsec},
    {"a0_deg_per_h", &StoredFit::a0_deg_per_h},
    {"a1_per_h", &StoredFit::a1_per_h},
    {"a2_per_h", &StoredFit::a2_per_h},
    {"b0_deg_per_h", &StoredFit::b0_deg_per_h},
    {"b1_per_h", &StoredFit::b1_per_h},
    {"b2_per_h", &StoredFit::b2_per_h},
    {"alpha1_deg_per_h", &StoredFit::alpha1_deg_per_h},
    {"beta1_deg_per_h", &StoredFit::beta1_deg_per_h},
    {"omega_d_over_sidereal", &StoredFit::omega_d_over_sidereal},
};

std::string VerdictOf(const StoredFit& fit) {
  const std::string v = fit.verdict.value_or("");
  return v == "pass" || v == "marginal" || v == "fail" ? v : "unknown";
}

json WindowJson(const std::optional<StoredFit::Window>& stored, double from_fallback,
                double to_fallback) {
  const StoredFit::Window w = stored.value_or(StoredFit::Window{});
  return {{"from", Num(w.from.value_or(from_fallback))},
          {"to", Num(w.to.value_or(to_fallback))},
          {"samples", Num(w.samples)},
          {"coverage", Num(w.coverage)},
          {"nominal_interval_s", Num(w.nominal_interval_s)},
          {"gap_count", Num(w.gap_count)},
          {"longest_gap_s", Num(w.longest_gap_s)}};
}

json HistoryEntry(const FitRecord& f, const StoredFit& fit) {
  json o = {{"fit_id", f.id},     {"run_id", f.run_id},        {"eval_to", Num(f.eval_to)},
            {"method", f.method}, {"verdict", VerdictOf(fit)}, {"stale", f.stale}};
  for (const Quantity& q : kQuantities) o[q.name] = Num((fit.*q.field).value);
  if (fit.error) o["error"] = fit.error->message;
  return o;
}

// The "change" object (see report.h); null without history.
json Change(const StoredFit& fit, const std::vector<FitRecord>& history,
            const std::vector<StoredFit>& history_fits) {
  if (history.empty()) return nullptr;
  const FitRecord& prev = history.back();
  const StoredFit& prev_fit = history_fits.back();
  json vs_prev = json::object(), vs_mean = json::object();
  for (const Quantity& q : kQuantities) {
    const auto cur = (fit.*q.field).value;
    const auto p = (prev_fit.*q.field).value;
    std::optional<double> delta, z;
    if (cur && p) delta = *cur - *p;
    const auto se_c = (fit.*q.field).se, se_p = (prev_fit.*q.field).se;
    if (delta && se_c && se_p) {
      const double s = std::hypot(*se_c, *se_p);
      if (s > 0) z = *delta / s;
    }
    vs_prev[q.name] = {
        {"current", Num(cur)}, {"previous", Num(p)}, {"delta", Num(delta)}, {"z", Num(z)}};

    std::vector<double> vals;
    for (const StoredFit& h : history_fits) {
      if (auto v = (h.*q.field).value) vals.push_back(*v);
    }
    std::optional<double> mean, sd, dmean;
    if (!vals.empty()) {
      mean = std::accumulate(vals.begin(), vals.end(), 0.0) / static_cast<double>(vals.size());
      if (cur) dmean = *cur - *mean;
    }
    if (vals.size() >= 2) {
      double ss = 0;
      for (double v : vals) ss += (v - *mean) * (v - *mean);
      sd = std::sqrt(ss / static_cast<double>(vals.size() - 1));
    }
    vs_mean[q.name] = {
        {"mean", Num(mean)}, {"std", Num(sd)}, {"n", vals.size()}, {"delta", Num(dmean)}};
  }
  return {{"vs_previous",
           {{"fit_id", prev.id},
            {"run_id", prev.run_id},
            {"eval_to", Num(prev.eval_to)},
            {"method", prev.method},
            {"values", std::move(vs_prev)}}},
          {"vs_mean", {{"count", history.size()}, {"values", std::move(vs_mean)}}}};
}

// The gyro's history statistics over its earlier campaigns and this one
// (core/history.h, METHOD.md §8): per quantity with standard errors, the
// run-to-run repeatability (k ≥ 2) and the aging trend (k ≥ 3); each an
// error object when there are too few campaigns. Times are fit_from.
json HistoryStats(const ReportCampaign& c, const StoredFit& fit,
                  const std::vector<StoredFit>& history_fits) {
  json out = json::object();
  for (const Quantity& q : kQuantities) {
    std::vector<core::CampaignEstimate> est;
    const auto add = [&](const StoredFit& f, double t) {
      const StoredFit::Estimate& e = f.*q.field;
      if (e.value && e.se && std::isfinite(*e.value) && *e.se > 0 && std::isfinite(*e.se)) {
        core::CampaignEstimate ce;
        ce.time_s = t;
        ce.value = *e.value;
        ce.se = *e.se;
        est.push_back(std::move(ce));
      }
    };
    for (std::size_t i = 0; i < history_fits.size(); ++i) {
      add(history_fits[i], c.history[i].fit_from);
    }
    add(fit, c.fit.fit_from);
    if (est.empty()) continue;  // a quantity without SEs (residual mean/std)
    json j = {{"campaigns", est.size()}};
    if (auto r = core::EstimateRepeatability(est); r) {
      j["repeatability"] = {{"tau", Num(r->tau)},
                            {"tau_ci_low", Num(std::sqrt(r->tau2_ci_low))},
                            {"tau_ci_high", Num(std::sqrt(r->tau2_ci_high))},
                            {"mean", Num(r->mean)},
                            {"mean_se", Num(r->mean_se)},
                            {"p", Num(r->p)},
                            {"reading", r->reading}};
    } else {
      j["repeatability"] = {{"error", std::string(r.error().name())},
                            {"message", r.error().message}};
    }
    const auto lim_it = c.aging_limits.find(q.name);
    const core::AgingLimits limits =
        lim_it == c.aging_limits.end() ? core::AgingLimits{} : lim_it->second;
    if (auto a = core::EstimateAging(est, limits); a) {
      j["aging"] = {
          {"slope_per_30d", Num(a->slope)},
          {"slope_per_30d_se", Num(a->slope_se)},
          {"slope_ci_low", Num(a->slope_ci_low)},
          {"slope_ci_high", Num(a->slope_ci_high)},
          {"p", Num(a->p)},
          {"max_abs_jump", Num(a->max_abs_jump)},
          {"limits",
           {{"slope_per_30d",
             limits.max_abs_slope_per_30d ? Num(*limits.max_abs_slope_per_30d) : json(nullptr)},
            {"jump", limits.max_abs_jump ? Num(*limits.max_abs_jump) : json(nullptr)}}},
          {"slope_exceeds", a->slope_exceeds},
          {"jump_exceeds", a->jump_exceeds}};
    } else {
      j["aging"] = {{"error", std::string(a.error().name())}, {"message", a.error().message}};
    }
    out[q.name] = std::move(j);
  }
  return out;
}

json CampaignJson(const ReportCampaign& c, int figure_points) {
  // Parsed once; a missing or mistyped field the report shows is the
  // campaign's "error" and its cells are null ("—"), never silently blank.
  const StoredFit fit = ParseStoredFit(c.fit.result_json);
  const RunInfo& run = c.run;
  json o;
  if (fit.error) o["error"] = fit.error->message;
  o["serial"] = run.gyro_serial;
  o["gyro_model"] = run.gyro_model;
  o["table"] = {
      {"id", run.table_id}, {"name", run.table_name}, {"latitude_deg", Num(run.latitude_deg)}};
  o["run"] = {{"id", run.id},
              {"status", std::string(RunStatusName(run.status))},
              {"plan",
               {{"warmup_h", run.plan.warmup_auto ? json("auto") : Num(run.plan.warmup_h)},
                {"fit_h", Num(run.plan.fit_h)},
                {"eval_h", Num(run.plan.eval_h)}}},
              {"created_at", Num(run.created_at)},
              {"finished_at", Num(run.finished_at)},
              {"samples", run.samples},
              {"coverage", Num(run.coverage)}};
  // warmup_h "auto" (campaigns/warmup_auto.h): the latest fit-window start
  // and the one the settling time chose.
  if (run.plan.warmup_auto) {
    o["run"]["plan"]["warmup_max_h"] = Num(run.plan.warmup_max_h);
    o["run"]["plan"]["warmup_used_h"] = fit.warmup_used_h ? Num(*fit.warmup_used_h) : json(nullptr);
  }
  o["fit"] = {{"id", c.fit.id},
              {"method", c.fit.method},
              {"trigger", c.fit.trigger},
              {"created_at", Num(c.fit.created_at)},
              {"stale", c.fit.stale}};
  o["windows"] = {{"fit", WindowJson(fit.fit_window, c.fit.fit_from, c.fit.fit_to)},
                  {"eval", WindowJson(fit.eval_window, c.fit.eval_from, c.fit.eval_to)}};
  o["residuals"] = {{"inner", fit.residuals_inner}, {"outer", fit.residuals_outer}};
  o["model"] = fit.model;
  o["drift"] = fit.drift;
  o["diagnostics"] = fit.diagnostics;
  o["verdict"] = {
      {"result", VerdictOf(fit)},
      {"limits", fit.verdict_limits},
      {"checks", fit.verdict_checks},
      {"reasons", fit.verdict_reasons.is_array() ? fit.verdict_reasons : json::array()}};
  // What the record holds that the fit and verdict handled (core/METHOD.md
  // §6); a fit stored before warnings existed has none.
  o["warnings"] = fit.warnings.is_array() ? fit.warnings : json::array();
  o["method"] = fit.method.value_or(c.fit.method);
  o["options"] = fit.options;
  o["software"] = fit.software;
  o["samples_sha256"] = c.samples_sha256;
  if (c.signoff) {
    const SignoffRecord& so = *c.signoff;
    o["signoff"] = {
        {"id", so.id},           {"fit_id", so.fit_id}, {"decision", so.decision},
        {"reason", so.reason},   {"actor", so.actor},   {"role", so.role},
        {"verdict", so.verdict}, {"at", Num(so.at)},    {"this_fit", so.fit_id == c.fit.id}};
  } else {
    o["signoff"] = nullptr;
  }
  o["allan"] = fit.allan;

  std::vector<StoredFit> history_fits;
  json hist = json::array();
  for (const FitRecord& h : c.history) {
    history_fits.push_back(ParseStoredFit(h.result_json));
    hist.push_back(HistoryEntry(h, history_fits.back()));
  }
  o["history"] = std::move(hist);
  o["change"] = Change(fit, c.history, history_fits);
  o["history_stats"] = HistoryStats(c, fit, history_fits);

  const int cap = std::max(2, figure_points);
  o["figures"] = {
      {"raw_series", CopySeries(fit.raw_series, "theta_x", "theta_y", cap)},
      {"nominal_series", CopySeries(fit.nominal_series, "theta_x", "theta_y", cap)},
      {"residual_series", CopySeries(fit.residual_series, "inner_arcsec", "outer_arcsec", cap)}};
  return o;
}

}  // namespace

// ---------------------------------------------------------------------------

json FigureSeries(const core::Series& record, const core::CampaignResult& r, int max_points) {
  const std::size_t n = record.size();
  const std::size_t end = std::min(std::max(r.fit_window.end, r.eval_window.end), n);
  const std::size_t begin = std::min(std::min(r.fit_window.begin, r.eval_window.begin), end);
  const std::size_t count = end - begin;
  const std::span<const double> t(record.t_s.data() + begin, count);
  const std::span<const double> x(record.theta_x_deg.data() + begin, count);
  const std::span<const double> y(record.theta_y_deg.data() + begin, count);
  const Decimated3 raw = MinMaxDecimate(t, x, y, max_points);

  const double t0 = count > 0 ? t.front() : r.fit_window.from_s;
  const double t1 = count > 0 ? t.back() : r.eval_window.to_s;
  const int m = std::max(2, max_points);
  std::vector<double> nt, nx, ny;
  nt.reserve(static_cast<std::size_t>(m));
  for (int i = 0; i < m; ++i) {
    nt.push_back(t0 + (t1 - t0) * static_cast<double>(i) / static_cast<double>(m - 1));
  }
  // The curve the verdict judged: the exact trajectory when its prediction
  // decided (core/METHOD.md §5.4; it starts at the fit window), else the
  // paper-form curve.
  const bool exact = r.verdict_from_exact && r.exact && nt.front() >= r.exact->state.t0_unix_s;
  if (exact) {
    core::ExactTrajectory tr = core::IntegrateExact(r.exact->state, nt, r.exact->step_s);
    nx = std::move(tr.theta_x_deg);
    ny = std::move(tr.theta_y_deg);
  } else {
    for (const double ti : nt) {
      const core::AnglePair p = core::EvaluateModel(r.model, ti);
      nx.push_back(p.theta_x_deg);
      ny.push_back(p.theta_y_deg);
    }
  }
  return {{"raw_series",
           {{"t", NumArray(raw.t)}, {"theta_x", NumArray(raw.a)}, {"theta_y", NumArray(raw.b)}}},
          {"nominal_series",
           {{"t", NumArray(nt)},
            {"theta_x", NumArray(nx)},
            {"theta_y", NumArray(ny)},
            {"curve", exact ? "exact" : "paper_form"}}}};
}

json BuildReport(const ReportMeta& meta, std::span<const ReportCampaign> campaigns) {
  std::vector<std::size_t> order(campaigns.size());
  std::iota(order.begin(), order.end(), std::size_t{0});
  const auto key = [&](std::size_t i) {
    const ReportCampaign& c = campaigns[i];
    return std::make_tuple(std::string_view(c.run.gyro_serial), c.fit.eval_to, c.run.id, c.fit.id);
  };
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t l, std::size_t r) { return key(l) < key(r); });

  json list = json::array();
  std::map<std::string, int> counts = {{"pass", 0}, {"marginal", 0}, {"fail", 0}, {"unknown", 0}};
  std::set<std::string> serials;
  int with_warnings = 0;
  for (std::size_t i : order) {
    json c = CampaignJson(campaigns[i], meta.figure_points);
    ++counts[c["verdict"]["result"].get<std::string>()];
    with_warnings += c["warnings"].empty() ? 0 : 1;
    serials.insert(campaigns[i].run.gyro_serial);
    list.push_back(std::move(c));
  }
  json summary = {{"campaigns", campaigns.size()}, {"gyros", serials.size()}};
  for (const auto& [k, v] : counts) summary[k] = v;
  summary["with_warnings"] = with_warnings;
  json out = {{"format", "servodrift-report/1"},
              {"meta",
               {{"kind", meta.kind},
                {"software_version", meta.software_version},
                {"generated_at", Num(meta.generated_at)},
                {"since", Num(meta.since)},
                {"until", Num(meta.until)},
                {"figure_points", meta.figure_points},
                {"timezone", meta.timezone}}},
              {"summary", std::move(summary)},
              {"campaigns", std::move(list)}};
  if (meta.since_open) out["meta"]["since_from"] = "first_campaign";
  return out;
}

// ---------------------------------------------------------------------------
// SVG

namespace svg {

std::string Escape(std::string_view s) {
  std::string out;
  out.reserve(s.size());
  for (char ch : s) {
    switch (ch) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&#39;";
        break;
      default:
        // XML 1.0 forbids most C0 controls even as character references.
        if (static_cast<unsigned char>(ch) < 0x20 && ch != '\t' && ch != '\n') {
          out += '?';
        } else {
          out += ch;
        }
    }
  }
  return out;
}

namespace {

// 1, 2 or 5 × 10^k, about (hi − lo) / target.
double NiceStep(double lo, double hi, int target) {
  const double raw = (hi - lo) / std::max(1, target);
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  const double f = raw / p;
  return (f < 1.5 ? 1 : f < 3.5 ? 2 : f < 7.5 ? 5 : 10) * p;
}

std::string Fixed(double v, int decimals) {
  char buf[64];
  const auto res = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::fixed, decimals);
  return std::string(buf, res.ptr);
}

}  // namespace

std::vector<double> NiceTicks(double lo, double hi, int target) {
  if (!std::isfinite(lo) || !std::isfinite(hi)) return {};
  if (lo > hi) std::swap(lo, hi);
  if (lo == hi) return {lo};
  const double step = NiceStep(lo, hi, target);
  const double tol = 1e-9 * (hi - lo);
  std::vector<double> ticks;
  for (double k = std::ceil((lo - tol) / step); k * step <= hi + tol; k += 1) {
    const double v = k * step;
    ticks.push_back(std::abs(v) < tol ? 0.0 : v);
  }
  return ticks;
}

std::string TickLabel(double v, double step) {
  if (!(step > 0) || !std::isfinite(step)) step = 1;
  if (std::abs(v) >= 1e6 || step < 1e-4) {
    if (v == 0) return "0";
    char buf[64];
    const auto res = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::scientific, 2);
    return std::string(buf, res.ptr);
  }
  const int decimals = std::max(0, static_cast<int>(-std::floor(std::log10(step) + 1e-9)));
  return Fixed(v == 0 ? 0.0 : v, decimals);  // no "-0"
}

namespace {

constexpr double kLeft = 74, kRight = 16, kTop = 26, kBottom = 42;

// One axis: data range (log10 of it on a log axis) and its ticks.
struct Axis {
  bool log = false;
  double lo = 0, hi = 1;      // in plot units (log10 on a log axis)
  std::vector<double> ticks;  // in plot units
  double step = 1;            // linear tick step
};

bool Usable(double v, bool log) { return std::isfinite(v) && (!log || v > 0); }
double ToPlot(double v, bool log) { return log ? std::log10(v) : v; }

// Extent of the panel's data on one axis.
void Extent(const Panel& p, bool x_axis, double& lo, double& hi) {
  lo = std::numeric_limits<double>::infinity();
  hi = -lo;
  const auto add = [&](double v) {
    if (!Usable(v, x_axis ? p.log_x : p.log_y)) return;
    const double u = ToPlot(v, x_axis ? p.log_x : p.log_y);
    lo = std::min(lo, u);
    hi = std::max(hi, u);
  };
  for (const Line& l : p.lines) {
    for (std::size_t i = 0; i < l.x.size() && i < l.y.size(); ++i) {
      if (Usable(l.x[i], p.log_x) && Usable(l.y[i], p.log_y)) add(x_axis ? l.x[i] : l.y[i]);
    }
  }
  for (const Whisker& w : p.whiskers) {
    if (x_axis) {
      add(w.x);
    } else {
      add(w.lo);
      add(w.hi);
    }
  }
  for (const Rule& r : x_axis ? p.v_rules : p.h_rules) add(r.at);
}

// Range and ticks from an extent: decades on a log axis, round steps
// (range widened to whole steps unless `exact`) on a linear one.
Axis MakeAxis(double lo, double hi, bool log, bool exact) {
  Axis a;
  a.log = log;
  if (!(lo <= hi)) lo = 0, hi = 1;  // no data
  if (log) {
    a.lo = std::floor(lo);
    a.hi = std::ceil(hi);
    if (a.hi <= a.lo) a.hi = a.lo + 1;
    for (double k = a.lo; k <= a.hi; k += 1) a.ticks.push_back(k);
    return a;
  }
  if (hi == lo) {
    const double pad = lo == 0 ? 1 : std::abs(lo) * 0.1;
    lo -= pad;
    hi += pad;
  }
  a.step = NiceStep(lo, hi, 6);
  if (!exact) {
    lo = std::floor(lo / a.step) * a.step;
    hi = std::ceil(hi / a.step) * a.step;
  }
  a.lo = lo;
  a.hi = hi;
  a.ticks = NiceTicks(lo, hi, 6);
  if (a.ticks.size() >= 2) a.step = a.ticks[1] - a.ticks[0];
  return a;
}

// Frame coordinates of a panel's plot area.
struct Frame {
  double x0, y0, w, h;
};

class Writer {
 public:
  std::string out;
  void Num(double v) { out += Fixed(v, 1); }
  void Attr(const char* name, double v) {
    out += ' ';
    out += name;
    out += "=\"";
    Num(v);
    out += '"';
  }
  void Attr(const char* name, std::string_view v) {
    out += ' ';
    out += name;
    out += "=\"";
    out += Escape(v);
    out += '"';
  }
  void LineEl(double x1, double y1, double x2, double y2, std::string_view color, double width,
              bool dashed) {
    out += "<line";
    Attr("x1", x1);
    Attr("y1", y1);
    Attr("x2", x2);
    Attr("y2", y2);
    Attr("stroke", color);
    Attr("stroke-width", width);
    if (dashed) Attr("stroke-dasharray", std::string_view("4 3"));
    out += "/>";
  }
  void Text(double x, double y, std::string_view anchor, std::string_view text,
            std::string_view extra = "") {
    out += "<text";
    Attr("x", x);
    Attr("y", y);
    Attr("text-anchor", anchor);
    out += extra;
    out += '>';
    out += Escape(text);
    out += "</text>";
  }
};

void RenderPanel(Writer& w, const Panel& p, double top, int width, int panel_height) {
  Frame f{kLeft, top + kTop, width - kLeft - kRight, panel_height - kTop - kBottom};
  double xlo, xhi, ylo, yhi;
  Extent(p, true, xlo, xhi);
  Extent(p, false, ylo, yhi);
  Axis ax, ay;
  if (p.equal_aspect && !p.log_x && !p.log_y && xlo <= xhi && ylo <= yhi) {
    // Same units per pixel: widen the narrower range about its centre, 5 % margin.
    const double s = std::max((xhi - xlo) / f.w, (yhi - ylo) / f.h) * 1.05;
    const double cx = (xlo + xhi) / 2, cy = (ylo + yhi) / 2;
    const double scale = s > 0 ? s : 1.0 / f.w;
    ax = MakeAxis(cx - scale * f.w / 2, cx + scale * f.w / 2, false, true);
    ay = MakeAxis(cy - scale * f.h / 2, cy + scale * f.h / 2, false, true);
  } else {
    ax = MakeAxis(xlo, xhi, p.log_x, false);
    ay = MakeAxis(ylo, yhi, p.log_y, false);
  }
  const auto px = [&](double v) {
    return f.x0 + (ToPlot(v, p.log_x) - ax.lo) / (ax.hi - ax.lo) * f.w;
  };
  const auto py = [&](double v) {
    return f.y0 + f.h - (ToPlot(v, p.log_y) - ay.lo) / (ay.hi - ay.lo) * f.h;
  };
  const auto ux = [&](double u) { return f.x0 + (u - ax.lo) / (ax.hi - ax.lo) * f.w; };
  const auto uy = [&](double u) { return f.y0 + f.h - (u - ay.lo) / (ay.hi - ay.lo) * f.h; };

  // Grid and ticks.
  const auto label = [](const Axis& a, double u, Writer& wr, double x, double y,
                        std::string_view anchor) {
    if (a.log) {
      wr.out += "<text";
      wr.Attr("x", x);
      wr.Attr("y", y);
      wr.Attr("text-anchor", anchor);
      wr.out += ">10<tspan dy=\"-5\" font-size=\"8\">" + Fixed(u, 0) + "</tspan></text>";
    } else {
      wr.Text(x, y, anchor, TickLabel(u, a.step));
    }
  };
  for (double u : ax.ticks) {
    const double x = ux(u);
    w.LineEl(x, f.y0, x, f.y0 + f.h, "#ddd", 0.5, false);
    w.LineEl(x, f.y0 + f.h, x, f.y0 + f.h + 4, "#000", 1, false);
    label(ax, u, w, x, f.y0 + f.h + 16, "middle");
  }
  for (double u : ay.ticks) {
    const double y = uy(u);
    w.LineEl(f.x0, y, f.x0 + f.w, y, "#ddd", 0.5, false);
    w.LineEl(f.x0 - 4, y, f.x0, y, "#000", 1, false);
    label(ay, u, w, f.x0 - 6, y + 4, "end");
  }
  w.out += "<rect";
  w.Attr("x", f.x0);
  w.Attr("y", f.y0);
  w.Attr("width", f.w);
  w.Attr("height", f.h);
  w.out += " fill=\"none\" stroke=\"#000\" stroke-width=\"1\"/>";
  w.Text(f.x0 + f.w / 2, f.y0 + f.h + 34, "middle", p.x_label);
  const double ly = f.y0 + f.h / 2;
  w.Text(16, ly, "middle", p.y_label, " transform=\"rotate(-90 16 " + Fixed(ly, 1) + ")\"");

  // Rules, whiskers, lines; the rules' labels last, haloed, over the data.
  struct Label {
    double x, y;
    const char* anchor;
    std::string text;
  };
  std::vector<Label> labels;
  for (const Rule& r : p.h_rules) {
    if (!Usable(r.at, p.log_y)) continue;
    const double y = py(r.at);
    w.LineEl(f.x0, y, f.x0 + f.w, y, r.color, 1, r.dashed);
    if (!r.label.empty()) labels.push_back({f.x0 + f.w - 3, y - 3, "end", r.label});
  }
  for (const Rule& r : p.v_rules) {
    if (!Usable(r.at, p.log_x)) continue;
    const double x = px(r.at);
    w.LineEl(x, f.y0, x, f.y0 + f.h, r.color, 1, r.dashed);
    if (!r.label.empty()) labels.push_back({x, f.y0 + 11, "middle", r.label});
  }
  for (const Whisker& k : p.whiskers) {
    if (!Usable(k.x, p.log_x) || !Usable(k.lo, p.log_y) || !Usable(k.hi, p.log_y)) continue;
    const double x = px(k.x);
    w.LineEl(x, py(k.lo), x, py(k.hi), k.color, 1, false);
    w.LineEl(x - 3, py(k.lo), x + 3, py(k.lo), k.color, 1, false);
    w.LineEl(x - 3, py(k.hi), x + 3, py(k.hi), k.color, 1, false);
  }
  for (const Line& l : p.lines) {
    std::vector<std::pair<double, double>> seg;
    const auto flush = [&] {
      if (seg.size() >= 2) {
        w.out += "<polyline fill=\"none\"";
        w.Attr("stroke", l.color);
        w.Attr("stroke-width", l.width);
        if (l.dashed) w.out += " stroke-dasharray=\"5 3\"";
        w.out += " stroke-linejoin=\"round\" points=\"";
        for (std::size_t i = 0; i < seg.size(); ++i) {
          if (i > 0) w.out += ' ';
          w.Num(seg[i].first);
          w.out += ',';
          w.Num(seg[i].second);
        }
        w.out += "\"/>";
      }
      seg.clear();
    };
    for (std::size_t i = 0; i < l.x.size() && i < l.y.size(); ++i) {
      if (!Usable(l.x[i], p.log_x) || !Usable(l.y[i], p.log_y)) {
        flush();
        continue;
      }
      const double x = px(l.x[i]), y = py(l.y[i]);
      seg.emplace_back(x, y);
      if (l.markers) {
        w.out += "<circle";
        w.Attr("cx", x);
        w.Attr("cy", y);
        w.out += " r=\"2\"";
        w.Attr("fill", l.color);
        w.out += "/>";
      }
    }
    flush();
  }

  for (const Label& k : labels) {
    w.Text(k.x, k.y, k.anchor, k.text,
           " font-size=\"9\" stroke=\"#fff\" stroke-width=\"3\" paint-order=\"stroke\"");
  }

  // Legend, in the top margin.
  double lx = f.x0;
  for (const LegendEntry& e : p.legend) {
    const double y = top + kTop - 9;
    w.LineEl(lx, y, lx + 18, y, e.color, 2, e.dashed);
    w.Text(lx + 22, y + 4, "start", e.label);
    lx += 30 + 6.2 * static_cast<double>(e.label.size());
  }
}

}  // namespace

std::string Render(std::span<const Panel> panels, std::string_view title, int width,
                   int panel_height) {
  Writer w;
  const int height = panel_height * static_cast<int>(std::max<std::size_t>(1, panels.size()));
  w.out += "<svg xmlns=\"http://www.w3.org/2000/svg\"";
  w.out += " viewBox=\"0 0 " + std::to_string(width) + " " + std::to_string(height) + "\"";
  w.out += " width=\"100%\" role=\"img\" font-family=\"sans-serif\" font-size=\"10\"";
  w.Attr("aria-label", title);
  w.out += "><title>" + Escape(title) + "</title>";
  for (std::size_t i = 0; i < panels.size(); ++i) {
    RenderPanel(w, panels[i], static_cast<double>(i) * panel_height, width, panel_height);
  }
  w.out += "</svg>";
  return std::move(w.out);
}

}  // namespace svg

// ---------------------------------------------------------------------------
// HTML

namespace {

using svg::Escape;

constexpr double kSecondsPerHour = 3600.0;
// Points per polyline on the page: ~2 per pixel of a 720-px figure.
constexpr int kPlotPoints = 1400;
constexpr int kNominalPlotPoints = 480;

const char* kCss = R"css(
@page { size: A4; margin: 14mm 14mm 16mm 14mm; }
* { box-sizing: border-box; }
body { font-family: "DejaVu Sans", Helvetica, Arial, sans-serif; font-size: 9.5pt; color: #111;
  max-width: 182mm; margin: 0 auto; padding: 4mm 0; }
h1 { font-size: 16pt; margin: 0 0 2mm 0; }
h2 { font-size: 13pt; margin: 0 0 2mm 0; border-bottom: 1px solid #999; }
h3 { font-size: 10.5pt; margin: 4mm 0 1mm 0; }
p.meta { margin: 0 0 3mm 0; color: #333; }
table { border-collapse: collapse; margin: 1mm 0 2mm 0; font-size: 8.5pt; }
th, td { border: 1px solid #bbb; padding: 1px 5px; text-align: left; vertical-align: top; }
th { background: #eee; }
td.n { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
.v-pass { color: #0a6b20; font-weight: bold; }
.v-marginal { color: #9a6400; font-weight: bold; }
.v-fail { color: #b00020; font-weight: bold; }
.warn { color: #9a6400; font-weight: bold; }
.warnings { border: 2px solid #9a6400; background: #fff8e6; padding: 0 1em; margin: 1em 0; }
.reason { color: #9a6400; }
.v-unknown { color: #555; font-weight: bold; }
.warn { color: #b00020; }
.cols { display: flex; gap: 4mm; flex-wrap: wrap; }
figure { margin: 2mm 0 3mm 0; break-inside: avoid; page-break-inside: avoid; }
figure svg { display: block; width: 100%; height: auto; max-width: 182mm; }
figure.square svg { max-width: 112mm; margin: 0 auto; }
figcaption { font-size: 8.5pt; color: #333; }
code { font-size: 8pt; word-break: break-all; }
section.campaign { margin-top: 8mm; }
@media print {
  body { max-width: none; padding: 0; }
  section.campaign { break-before: page; page-break-before: always; margin-top: 0; }
  h3, table { break-inside: avoid; page-break-inside: avoid; }
}
)css";

std::string Sig(double v, int digits = 4) {
  char buf[64];
  const auto res = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::general, digits);
  return std::string(buf, res.ptr);
}

// A number cell's text: "—" for null.
std::string Fmt(const json& v, int digits = 4) {
  return v.is_number() ? Sig(v.get<double>(), digits) : "—";
}

std::string FmtFixed(const json& v, int decimals) {
  if (!v.is_number()) return "—";
  char buf[64];
  const auto res =
      std::to_chars(buf, buf + sizeof buf, v.get<double>(), std::chars_format::fixed, decimals);
  return std::string(buf, res.ptr);
}

// "value ± se" with the value to the SE's second significant digit; a shared
// power of ten for very small or large magnitudes.
std::string FmtEstimate(const json& vj, const json& sej) {
  if (!vj.is_number()) return "—";
  const double v = vj.get<double>();
  if (!sej.is_number() || !(sej.get<double>() > 0)) return Sig(v, 6);
  const double se = sej.get<double>();
  const double mag = std::max(std::abs(v), se);
  int e = 0;
  if (mag < 1e-3 || mag >= 1e6) e = static_cast<int>(std::floor(std::log10(mag)));
  const double scale = std::pow(10.0, e);
  const int dec = std::clamp(1 - static_cast<int>(std::floor(std::log10(se / scale))), 0, 12);
  std::string s = FmtFixed(v / scale, dec) + " ± " + FmtFixed(se / scale, dec);
  if (e != 0) s = "(" + s + ")×10^" + std::to_string(e);
  return s;
}

std::string Str(const json& v) {
  if (v.is_string()) return v.get<std::string>();
  if (v.is_null()) return "—";
  return v.dump(-1, ' ', false, json::error_handler_t::replace);
}

class Html {
 public:
  std::string out;
  LabTimeZone zone;  // the report's meta.timezone (UTC by default)
  // A time of the report in its zone (LabTimeZone::Format); "—" unless a number.
  std::string Time(const json& tj) const {
    return tj.is_number() ? zone.Format(tj.get<double>()) : std::string("—");
  }
  void Raw(std::string_view s) { out += s; }
  void Text(std::string_view s) { out += Escape(s); }
  void El(const char* tag, std::string_view text, std::string_view cls = "") {
    out += '<';
    out += tag;
    if (!cls.empty()) out += " class=\"" + Escape(cls) + "\"";
    out += '>';
    Text(text);
    out += "</";
    out += tag;
    out += '>';
  }
  void Row(std::initializer_list<std::string> cells, bool header = false,
           std::initializer_list<std::string> classes = {}) {
    out += "<tr>";
    auto cls = classes.begin();
    for (const std::string& c : cells) {
      std::string k = cls != classes.end() ? *cls++ : std::string();
      El(header ? "th" : "td", c, k);
    }
    out += "</tr>";
  }
};

std::string VerdictClass(const std::string& v) { return "v-" + v; }

// ---- figures ---------------------------------------------------------------

struct Xy {
  std::vector<double> t, a, b;
};

// A {t, ka, kb} series of the report, decimated to ≤ cap points; empty when absent.
Xy Load(const json& s, const char* ka, const char* kb, int cap) {
  const auto t = Column(At(s, "t")), a = Column(At(s, ka)), b = Column(At(s, kb));
  if (!t || !a || !b || a->size() != t->size() || b->size() != t->size()) return {};
  Decimated3 d = MinMaxDecimate(*t, *a, *b, cap);
  return {std::move(d.t), std::move(d.a), std::move(d.b)};
}

std::vector<double> Hours(const std::vector<double>& t, double t0) {
  std::vector<double> h;
  h.reserve(t.size());
  for (double v : t) h.push_back((v - t0) / kSecondsPerHour);
  return h;
}

constexpr const char* kBlue = "#1f5fa8";
constexpr const char* kOrange = "#d9730d";
constexpr const char* kRed = "#c62828";
constexpr const char* kGrey = "#555";

void Figure(Html& h, const std::string& svg_text, const std::string& caption, bool square) {
  h.Raw(square ? "<figure class=\"square\">" : "<figure>");
  h.Raw(svg_text);
  h.El("figcaption", caption);
  h.Raw("</figure>");
}

void NoFigure(Html& h, const std::string& what) {
  h.El("p", what + ": no data in the stored fit.", "warn");
}

void Figures(Html& h, const json& c, int index) {
  const json& fig = At(c, "figures");
  const Xy raw = Load(At(fig, "raw_series"), "theta_x", "theta_y", kPlotPoints);
  const Xy nom = Load(At(fig, "nominal_series"), "theta_x", "theta_y", kNominalPlotPoints);
  const Xy res = Load(At(fig, "residual_series"), "inner_arcsec", "outer_arcsec", kPlotPoints);
  const auto fit_from = NumAt(c, "windows.fit.from");
  const double t0 = fit_from ? *fit_from : (!raw.t.empty() ? raw.t.front() : 0.0);
  const auto eval_from = NumAt(c, "windows.eval.from");
  const std::string n = std::to_string(index);
  const std::string x_label = "time since the fit window start (h)";

  // (a) Fig. 2: raw angles of days 2–3 with the nominal curve.
  if (!raw.t.empty()) {
    svg::Panel px, py;
    const std::vector<double> rh = Hours(raw.t, t0), nh = Hours(nom.t, t0);
    px.lines.push_back({rh, raw.a, kBlue, 0.8});
    py.lines.push_back({rh, raw.b, kBlue, 0.8});
    if (!nom.t.empty()) {
      px.lines.push_back({nh, nom.a, kRed, 1.2, true});
      py.lines.push_back({nh, nom.b, kRed, 1.2, true});
    }
    for (svg::Panel* p : {&px, &py}) {
      p->x_label = x_label;
      p->legend = {{kBlue, "measured"}, {kRed, "nominal curve (fitted model)", true}};
      if (eval_from)
        p->v_rules.push_back(
            {(*eval_from - t0) / kSecondsPerHour, kGrey, true, "fit | evaluation"});
    }
    px.y_label = "θx inner (°)";
    py.y_label = "θy outer (°)";
    const svg::Panel panels[] = {px, py};
    Figure(h, svg::Render(panels, "Raw angles, days 2–3, with the nominal curve"),
           "Figure " + n + "a. Raw inner- and outer-axis angles over the fit and evaluation " +
               "windows (days 2–3) with the nominal curve of the fitted model (cf. the paper's " +
               "Fig. 2). Min/max decimated: spikes are kept.",
           false);
  } else {
    NoFigure(h, "Figure " + n + "a (raw angles)");
  }

  // (b) Fig. 3: day-3 residuals with ±std.
  if (!res.t.empty()) {
    svg::Panel pi, po;
    const std::vector<double> th = Hours(res.t, t0);
    pi.lines.push_back({th, res.a, kBlue, 0.8});
    po.lines.push_back({th, res.b, kOrange, 0.8});
    const std::pair<svg::Panel*, const char*> axes[] = {{&pi, "inner"}, {&po, "outer"}};
    for (const auto& [p, axis] : axes) {
      p->x_label = x_label;
      const auto mean = NumAt(c, std::string("residuals.") + axis + ".mean_arcsec");
      const auto sd = NumAt(c, std::string("residuals.") + axis + ".std_arcsec");
      if (mean && sd) {
        p->h_rules.push_back({*mean + *sd, kRed, true, "mean + std"});
        p->h_rules.push_back({*mean - *sd, kRed, true, "mean − std"});
        p->h_rules.push_back({*mean, kGrey, false, ""});
      }
      p->legend = {{p == &pi ? kBlue : kOrange, std::string("residual, ") + axis + " axis"},
                   {kRed, "mean ± std", true}};
    }
    pi.y_label = "inner residual (″)";
    po.y_label = "outer residual (″)";
    const svg::Panel panels[] = {pi, po};
    Figure(h, svg::Render(panels, "Day-3 residuals"),
           "Figure " + n + "b. Evaluation-window (day-3) residuals, measured − nominal, per " +
               "axis in arcseconds, with mean ± std (cf. the paper's Fig. 3).",
           false);
  } else {
    NoFigure(h, "Figure " + n + "b (residuals)");
  }

  // (c) Phase portrait.
  if (!raw.t.empty()) {
    svg::Panel p;
    p.equal_aspect = true;
    p.lines.push_back({raw.a, raw.b, kBlue, 0.6});
    if (!nom.t.empty()) p.lines.push_back({nom.a, nom.b, kRed, 1.2, true});
    p.x_label = "θx inner (°)";
    p.y_label = "θy outer (°)";
    p.legend = {{kBlue, "measured"}, {kRed, "nominal", true}};
    const svg::Panel panels[] = {p};
    Figure(h, svg::Render(panels, "Phase portrait θx–θy", 480, 440),
           "Figure " + n + "c. Phase portrait θy against θx over days 2–3 (equal scales): " +
               "the momentum vector's cone about the Earth's axis, a near-circle.",
           true);
  } else {
    NoFigure(h, "Figure " + n + "c (phase portrait)");
  }

  // (d) Allan deviation.
  svg::Panel pa;
  pa.log_x = pa.log_y = true;
  pa.x_label = "cluster time τ (s)";
  pa.y_label = "Allan deviation (°/h)";
  const std::pair<const char*, const char*> sets[] = {{"inner", kBlue}, {"outer", kOrange}};
  for (const auto& [axis, color] : sets) {
    const json& pts = At(c, std::string("allan.") + axis + ".points");
    if (!pts.is_array() || pts.empty()) continue;
    svg::Line l{{}, {}, color, 1.2, false, true};
    for (const json& q : pts) {
      const auto tau = NumAt(q, "tau_s"), ad = NumAt(q, "adev_deg_per_h");
      l.x.push_back(tau.value_or(std::nan("")));
      l.y.push_back(ad.value_or(std::nan("")));
      const auto lo = NumAt(q, "ci_low"), hi = NumAt(q, "ci_high");
      if (tau && lo && hi) pa.whiskers.push_back({*tau, *lo, *hi, color});
    }
    pa.lines.push_back(std::move(l));
    pa.legend.push_back({color, std::string(axis) + " axis"});
  }
  if (!pa.lines.empty()) {
    const svg::Panel panels[] = {pa};
    const json& conf = At(c, "allan.inner.confidence");
    const std::string pct =
        conf.is_number() ? Sig(100.0 * conf.get<double>(), 3) + " %" : "stated-confidence";
    Figure(h, svg::Render(panels, "Allan deviation", 720, 300),
           "Figure " + n + "d. Overlapping Allan deviation of each axis's random drift rate " +
               "(drift rate minus the fitted deterministic model, fit and evaluation windows), " +
               "with " + pct + " confidence whiskers (chi-square, Greenhall's equivalent " +
               "degrees of freedom for the noise type identified at each τ).",
           false);
  } else {
    NoFigure(h, "Figure " + n + "d (Allan deviation)");
  }
}

// ---- tables ----------------------------------------------------------------

std::string Coverage(const json& w) {
  const json& c = At(w, "coverage");
  return c.is_number() ? FmtFixed(json(c.get<double>() * 100), 1) + " %" : "—";
}

void Context(Html& h, const json& c) {
  h.Raw("<table><tbody>");
  h.Row({"Gyro", Str(At(c, "serial")) + (StrAt(c, "gyro_model").empty()
                                             ? std::string()
                                             : " (model " + StrAt(c, "gyro_model") + ")")});
  h.Row({"Table",
         Str(At(c, "table.name")) + ", latitude " + Fmt(At(c, "table.latitude_deg"), 6) + "°"});
  h.Row({"Run", "#" + Str(At(c, "run.id")) + ", " + Str(At(c, "run.status")) + ", plan " +
                    (At(c, "run.plan.warmup_h") == "auto"
                         ? "warm-up auto (at most " + Fmt(At(c, "run.plan.warmup_max_h")) +
                               " h, used " + Fmt(At(c, "run.plan.warmup_used_h")) + " h) / "
                         : Fmt(At(c, "run.plan.warmup_h")) + " h warm-up / ") +
                    Fmt(At(c, "run.plan.fit_h")) + " h fit / " + Fmt(At(c, "run.plan.eval_h")) +
                    " h evaluation"});
  h.Row({"Fit", "#" + Str(At(c, "fit.id")) + ", method " + Str(At(c, "method")) + ", trigger " +
                    Str(At(c, "fit.trigger")) + ", computed " + h.Time(At(c, "fit.created_at"))});
  if (At(c, "fit.stale").is_boolean() && At(c, "fit.stale").get<bool>()) {
    h.Raw(
        "<tr><td>Stale</td><td class=\"warn\">samples arrived inside the windows after this "
        "fit was saved: it no longer matches the stored data</td></tr>");
  }
  for (const char* name : {"fit", "eval"}) {
    const json& w = At(c, std::string("windows.") + name);
    h.Row({std::string(name) == "fit" ? "Fit window" : "Evaluation window",
           h.Time(At(w, "from")) + " → " + h.Time(At(w, "to")) + "; coverage " + Coverage(w) +
               ", " + Fmt(At(w, "samples"), 9) + " samples, " + Fmt(At(w, "gap_count"), 9) +
               " gaps (longest " + Fmt(At(w, "longest_gap_s")) + " s)"});
  }
  if (c.contains("error")) h.Row({"Error", Str(At(c, "error"))}, false, {"", "warn"});
  h.Raw("</tbody></table>");
}

void Table1(Html& h, const json& c) {
  h.El("h3", "Table 1 — day-3 residuals (measured − nominal)");
  h.Raw("<table><thead>");
  h.Row({"Axis", "Mean (″)", "Std (″)", "95 % CI of std (″)", "max |r| (″)", "n"}, true);
  h.Raw("</thead><tbody>");
  for (const char* axis : {"inner", "outer"}) {
    const json& r = At(c, std::string("residuals.") + axis);
    h.Row(
        {std::string(axis) == "inner" ? "Inner (θx)" : "Outer (θy)",
         FmtFixed(At(r, "mean_arcsec"), 3), FmtFixed(At(r, "std_arcsec"), 3),
         FmtFixed(At(r, "std_ci_low_arcsec"), 3) + " – " + FmtFixed(At(r, "std_ci_high_arcsec"), 3),
         FmtFixed(At(r, "max_abs_arcsec"), 2), Fmt(At(r, "n"), 9)},
        false, {"", "n", "n", "n", "n", "n"});
  }
  h.Raw("</tbody></table>");
}

// A visible box of the campaign's warnings (code and message each).
void Warnings(Html& h, const json& c) {
  const json& ws = At(c, "warnings");
  if (!ws.is_array() || ws.empty()) return;
  h.Raw("<div class=\"warnings\">");
  h.El("h3", "Warnings (" + std::to_string(ws.size()) + ")");
  h.Raw("<ul>");
  for (const json& w : ws) {
    // Where it applies (core::Warning from_s / to_s), in the report's zone.
    const json& from = At(w, "from");
    const json& to = At(w, "to");
    std::string when;
    if (from.is_number() && to.is_number()) {
      when = std::string(" (") + h.Time(from) + " → " + h.Time(to) + ")";
    } else if (from.is_number()) {
      when = std::string(" (at ") + h.Time(from) + ")";
    }
    h.El("li", StrAt(w, "code") + ": " + StrAt(w, "message") + when);
  }
  h.Raw("</ul></div>");
}

// The warning codes of a campaign, comma-separated; "—" when none.
std::string WarningCodes(const json& c) {
  const json& ws = At(c, "warnings");
  if (!ws.is_array() || ws.empty()) return "—";
  std::set<std::string> codes;
  std::string out;
  for (const json& w : ws) {
    const std::string code = StrAt(w, "code");
    if (!codes.insert(code).second) continue;
    out += (out.empty() ? "" : ", ") + code;
  }
  return out;
}

// The QA sign-off line of a campaign: who accepted or rejected its verdict,
// when and why, or that nobody has yet.
void Signoff(Html& h, const json& c) {
  const json& so = At(c, "signoff");
  if (!so.is_object()) {
    h.El("p", "QA sign-off: none yet", "signoff");
    return;
  }
  const std::string decision = StrAt(so, "decision", "?");
  const json& at = At(so, "at");
  std::string line = std::string("QA sign-off: ") +
                     std::string(decision == "accept" ? "accepted" : "rejected") + " by " +
                     StrAt(so, "actor", "?") + " (" + StrAt(so, "role", "?") + ")";
  if (at.is_number()) {
    line += std::string(" on ") + (h.zone.utc() ? UtcIso8601(at.get<double>()) : h.Time(at));
  }
  line += " — " + StrAt(so, "reason", "");
  if (At(so, "this_fit") == json(false)) {
    line += " (for fit " + Str(At(so, "fit_id")) + " of this run, not this one)";
  }
  h.El("p", line, decision == "accept" ? "signoff v-pass" : "signoff v-fail");
}

void Verdict(Html& h, const json& c) {
  const std::string v = StrAt(c, "verdict.result", "unknown");
  h.Raw("<h3>Verdict: ");
  h.El("span", v, VerdictClass(v));
  h.Raw("</h3><table><thead>");
  h.Row({"Check", "Value", "95 % interval", "Limit |value| ≤", "Result"}, true);
  h.Raw("</thead><tbody>");
  const json& checks = At(c, "verdict.checks");
  if (checks.is_array()) {
    for (const json& k : checks) {
      const std::string kv = StrAt(k, "verdict", "unknown");
      h.Row({StrAt(k, "name"), Fmt(At(k, "value"), 5),
             Fmt(At(k, "low"), 5) + " – " + Fmt(At(k, "high"), 5), Fmt(At(k, "limit"), 5), kv},
            false, {"", "n", "n", "n", VerdictClass(kv)});
    }
  }
  h.Raw("</tbody></table>");
  const json& reasons = At(c, "verdict.reasons");
  if (reasons.is_array()) {
    for (const json& why : reasons) h.El("p", "Because: " + Str(why), "reason");
  }
  Signoff(h, c);
  Warnings(h, c);
}

// The IEEE Std 952 noise terms fitted to each axis's Allan variance: value ±
// SE, or why a term is not identifiable.
void AllanTerms(Html& h, const json& c) {
  const json& ai = At(c, "allan.inner");
  const json& ao = At(c, "allan.outer");
  if (!ai.is_object() && !ao.is_object()) return;
  h.El("h3", "Random-drift noise terms (joint fit to the Allan variance, ± 1 SE)");
  h.Raw("<table><thead>");
  h.Row({"Term", "Unit", "Inner (θx)", "Outer (θy)"}, true);
  h.Raw("</thead><tbody>");
  const auto cell = [](const json& a, const std::string& key) -> std::string {
    if (!a.is_object()) return "—";
    if (At(a, key).is_number()) return FmtEstimate(At(a, key), At(a, key + "_se"));
    const json& why = At(a, key + "_reason");
    return why.is_string() ? "not identified: " + why.get<std::string>() : "—";
  };
  const std::pair<const char*, const char*> terms[][2] = {
      {{"quantisation_arcsec", "white angle / quantisation noise Q"}, {"″", ""}},
      {{"arw_deg_per_sqrt_h", "angle random walk N"}, {"°/√h", ""}},
      {{"bias_instability_deg_per_h", "bias instability B"}, {"°/h", ""}},
      {{"rrw_deg_per_h_per_sqrt_h", "rate random walk K"}, {"(°/h)/√h", ""}},
      {{"rate_ramp_deg_per_h2", "rate ramp R"}, {"°/h²", ""}}};
  for (const auto& t : terms) {
    h.Row({t[0].second, t[1].first, cell(ai, t[0].first), cell(ao, t[0].first)});
  }
  h.Raw("</tbody></table>");
}

void Model(Html& h, const json& c) {
  struct P {
    const char* label;
    const char* path;
    const char* unit;
  };
  static constexpr P kModel[] = {
      {"α0", "model.inner.alpha0_deg", "°"},
      {"α1", "model.inner.alpha1_deg_per_h", "°/h"},
      {"α2", "model.inner.alpha2_deg", "°"},
      {"φ1", "model.inner.phi_rad", "rad"},
      {"β0", "model.outer.beta0_deg", "°"},
      {"β1", "model.outer.beta1_deg_per_h", "°/h"},
      {"β2", "model.outer.beta2_deg", "°"},
      {"φ2", "model.outer.phi_rad", "rad"},
      {"ωd", "model.omega_d_rad_s", "rad/s"},
      {"ωd / ω sidereal", "model.omega_d_over_sidereal", "—"},
      {"σ = ζω", "model.sigma_per_s", "1/s"},
      {"ζ", "model.zeta", "—"},
  };
  static constexpr P kDrift[] = {
      {"a0", "drift.a0_deg_per_h", "°/h"}, {"a1", "drift.a1_per_h", "(°/h)/°"},
      {"a2", "drift.a2_per_h", "(°/h)/°"}, {"b0", "drift.b0_deg_per_h", "°/h"},
      {"b1", "drift.b1_per_h", "(°/h)/°"}, {"b2", "drift.b2_per_h", "(°/h)/°"},
  };
  const auto table = [&](const char* title, std::span<const P> rows) {
    h.Raw("<div>");
    h.El("h3", title);
    h.Raw("<table><thead>");
    h.Row({"Parameter", "Estimate ± SE", "Unit"}, true);
    h.Raw("</thead><tbody>");
    for (const P& p : rows) {
      h.Row({p.label, FmtEstimate(At(c, p.path), At(c, std::string(p.path) + "_se")), p.unit},
            false, {"", "n", ""});
    }
    h.Raw("</tbody></table></div>");
  };
  h.Raw("<div class=\"cols\">");
  table(("Fitted model (" + StrAt(c, "model.coordinates", "?") + " coordinates)").c_str(), kModel);
  table("Drift coefficients (exact kinematics)", kDrift);
  h.Raw("</div>");
}

void History(Html& h, const json& c) {
  h.El("h3", "Change against this gyro's earlier campaigns");
  const json& ch = At(c, "change");
  if (!ch.is_object()) {
    h.El("p", "No earlier campaign of this gyro.");
    return;
  }
  h.El("p", "Previous: fit #" + Str(At(ch, "vs_previous.fit_id")) + " of run #" +
                Str(At(ch, "vs_previous.run_id")) + " (" + Str(At(ch, "vs_previous.method")) +
                ", evaluation ended " + h.Time(At(ch, "vs_previous.eval_to")) + "); mean over " +
                Str(At(ch, "vs_mean.count")) +
                " earlier campaign(s). z = Δ / √(SE² + SE_prev²); spread = sample std of the " +
                "earlier campaigns (repeatability).");
  h.Raw("<table><thead>");
  h.Row({"Quantity", "Now", "Previous", "Δ vs previous", "z", "Mean earlier", "Δ vs mean",
         "Spread earlier"},
        true);
  h.Raw("</thead><tbody>");
  for (const Quantity& q : kQuantities) {
    const json& p = At(At(ch, "vs_previous.values"), q.name);
    const json& m = At(At(ch, "vs_mean.values"), q.name);
    // 7 digits for values: ωd/ωsidereal differs from 1 in the 5th.
    h.Row({q.name, Fmt(At(p, "current"), 7), Fmt(At(p, "previous"), 7), Fmt(At(p, "delta"), 3),
           FmtFixed(At(p, "z"), 1), Fmt(At(m, "mean"), 7), Fmt(At(m, "delta"), 3),
           Fmt(At(m, "std"), 3)},
          false, {"", "n", "n", "n", "n", "n", "n", "n"});
  }
  h.Raw("</tbody></table>");
  const json& hist = At(c, "history");
  if (hist.is_array() && !hist.empty()) {
    h.Raw("<table><thead>");
    h.Row({"Earlier fit", "Run", "Evaluation end", "Method", "Inner std (″)", "Outer std (″)",
           "a0 (°/h)", "b0 (°/h)", "Verdict"},
          true);
    h.Raw("</thead><tbody>");
    for (const json& e : hist) {
      const std::string v = StrAt(e, "verdict", "unknown");
      h.Row({"#" + Str(At(e, "fit_id")), "#" + Str(At(e, "run_id")), h.Time(At(e, "eval_to")),
             StrAt(e, "method"), FmtFixed(At(e, "residual_std_inner_arcsec"), 3),
             FmtFixed(At(e, "residual_std_outer_arcsec"), 3), Fmt(At(e, "a0_deg_per_h"), 5),
             Fmt(At(e, "b0_deg_per_h"), 5), v},
            false, {"", "", "", "", "n", "n", "n", "n", VerdictClass(v)});
    }
    h.Raw("</tbody></table>");
  }
}

// The aging alarm cell of a history_stats aging object: what exceeds its
// profile limit, "no" when limits are set and none is exceeded, "—" without
// limits (reports stored before aging limits have none either).
std::string AgingAlarm(const json& a) {
  const json& lim = At(a, "limits");
  const bool slope = At(a, "slope_exceeds").is_boolean() && At(a, "slope_exceeds").get<bool>();
  const bool jump = At(a, "jump_exceeds").is_boolean() && At(a, "jump_exceeds").get<bool>();
  std::string out;
  if (slope) out = "slope over " + Fmt(At(lim, "slope_per_30d"), 3) + " / 30 d";
  if (jump) {
    if (!out.empty()) out += "; ";
    out += "jump " + Fmt(At(a, "max_abs_jump"), 3) + " over " + Fmt(At(lim, "jump"), 3);
  }
  if (!out.empty()) return out;
  const bool any_limit =
      lim.is_object() && (At(lim, "slope_per_30d").is_number() || At(lim, "jump").is_number());
  return any_limit ? "no" : "—";
}

std::string AgingAlarmClass(const json& a) {
  const auto flag = [&](const char* k) { return At(a, k).is_boolean() && At(a, k).get<bool>(); };
  return flag("slope_exceeds") || flag("jump_exceeds") ? VerdictClass("fail") : "";
}

// The gyro's repeatability and aging over its campaigns (history_stats).
void HistoryStatsTable(Html& h, const json& c) {
  const json& hs = At(c, "history_stats");
  if (!hs.is_object() || hs.empty()) return;
  h.El("h3", "This gyro's history: run-to-run repeatability and aging");
  h.El("p",
       "Over the earlier campaigns and this one (core/METHOD.md §8): τ = the run-to-run "
       "standard deviation (Paule–Mandel, 95 % Q-profile interval), p of the homogeneity "
       "test; aging slope per 30 days (Hartung–Knapp SE); aging alarm: the slope or the "
       "largest jump between consecutive campaigns over the gyro model's profile limit "
       "(limits.aging).");
  h.Raw("<table><thead>");
  h.Row({"Quantity", "Campaigns", "Mean", "τ", "τ 95 % CI", "p", "Reading", "Slope / 30 d",
         "Slope SE", "Slope p", "Aging alarm"},
        true);
  h.Raw("</thead><tbody>");
  for (const auto& [name, q] : hs.items()) {
    const json& r = At(q, "repeatability");
    const json& a = At(q, "aging");
    const bool rok = !r.contains("error"), aok = !a.contains("error");
    h.Row(
        {name, Str(At(q, "campaigns")), rok ? Fmt(At(r, "mean"), 5) : "—",
         rok ? Fmt(At(r, "tau"), 3) : "—",
         rok ? Fmt(At(r, "tau_ci_low"), 3) + " – " + Fmt(At(r, "tau_ci_high"), 3) : "—",
         rok ? Fmt(At(r, "p"), 3) : "—", rok ? StrAt(r, "reading") : StrAt(r, "message"),
         aok ? Fmt(At(a, "slope_per_30d"), 3) : "—", aok ? Fmt(At(a, "slope_per_30d_se"), 3) : "—",
         aok ? Fmt(At(a, "p"), 3) : StrAt(a, "message"), aok ? AgingAlarm(a) : "—"},
        false, {"", "n", "n", "n", "", "n", "", "n", "n", "", aok ? AgingAlarmClass(a) : ""});
  }
  h.Raw("</tbody></table>");
}

// The fleet control charts of the report's gyro models (report "models",
// reports/model_spc.h): per model the I-MR chart SVGs and the out-of-control list.
void Models(Html& h, const json& report) {
  const json& models = At(report, "models");
  if (!models.is_array() || models.empty()) return;
  h.Raw("<section class=\"models\">");
  h.El("h2", "Fleet control charts per gyro model");
  h.El("p",
       "Every campaign of the model's gyros up to the end of the period, in campaign order: "
       "individuals and moving-range charts (centre x̄, limits ±3σ̂, σ̂ = MR̄/1.128), the "
       "Nelson rules, and Cpk against the acceptance limit (core/METHOD.md §9).");
  for (const json& m : models) {
    const std::string name = StrAt(m, "model");
    h.El("h3", "Model " + name + ": " + Str(At(m, "campaigns")) + " campaign(s) of " +
                   Str(At(m, "gyros")) + " gyro(s)" +
                   (At(m, "out_of_control").is_boolean() && At(m, "out_of_control").get<bool>()
                        ? " — out of control"
                        : ""));
    const json& metrics = At(m, "metrics");
    bool any = false;
    h.El("h4", "Out of control");
    h.Raw("<table><thead>");
    h.Row({"Metric", "Rule", "Pattern", "Serials", "Points (campaign number)"}, true);
    h.Raw("</thead><tbody>");
    if (metrics.is_object()) {
      for (const auto& [key, mj] : metrics.items()) {
        const json& pts = At(mj, "points");
        for (const json& v : At(mj, "violations")) {
          any = true;
          std::string serials, points;
          for (const json& sj : At(v, "serials"))
            serials += (serials.empty() ? "" : ", ") + Str(sj);
          for (const json& i : At(v, "indices")) {
            if (!i.is_number_integer() || i.get<std::int64_t>() < 0) continue;
            const auto k = static_cast<std::size_t>(i.get<std::int64_t>());
            points += (points.empty() ? "" : ", ") + std::to_string(k + 1);
            if (pts.is_array() && k < pts.size()) {
              points += " (" + Str(At(pts[k], "serial")) + " run #" + Str(At(pts[k], "run")) + ")";
            }
          }
          h.Row({key, "Nelson " + Str(At(v, "rule")), StrAt(v, "name"), serials, points});
        }
      }
    }
    if (!any) h.Row({"—", "—", "no rule fired", "—", "—"});
    h.Raw("</tbody></table>");
    h.Raw("<table><thead>");
    h.Row({"Metric", "n", "Centre", "σ̂ within", "LCL", "UCL", "Limit", "Cpk", "Cpk 95 % CI", "Ppk"},
          true);
    h.Raw("</thead><tbody>");
    if (metrics.is_object()) {
      for (const auto& [key, mj] : metrics.items()) {
        const json& ch = At(mj, "chart");
        const json& cap = At(mj, "capability");
        const bool has = cap.is_object();
        h.Row({key, Str(At(ch, "n")), Fmt(At(ch, "centre"), 5), Fmt(At(ch, "sigma_within"), 3),
               Fmt(At(ch, "lcl"), 5), Fmt(At(ch, "ucl"), 5), Fmt(At(mj, "limit.value"), 4),
               has ? Fmt(At(cap, "cpk"), 3) : StrAt(mj, "capability_reason", "—"),
               has ? Fmt(At(cap, "cpk_ci_low"), 3) + " – " + Fmt(At(cap, "cpk_ci_high"), 3) : "—",
               has ? Fmt(At(cap, "ppk"), 3) : "—"},
              false, {"", "n", "n", "n", "n", "n", "n", has ? "n" : "", "", "n"});
      }
    }
    h.Raw("</tbody></table>");
    if (metrics.is_object()) {
      for (const auto& [key, mj] : metrics.items()) {
        const std::string svg_text = ModelSpcSvg(mj, name + " — " + key);
        if (svg_text.empty()) continue;
        Figure(h, svg_text,
               "I-MR chart of " + key + " (" + StrAt(mj, "unit") + "), model " + name +
                   "; red points fire a Nelson rule.",
               false);
      }
    }
    h.El("p",
         "Inputs: SHA-256 " + StrAt(m, "analysis.inputs_sha256", "?") + ", analysis servodrift " +
             StrAt(m, "analysis.software_version", "?") + ".",
         "meta");
  }
  h.Raw("</section>");
}

void Reproducibility(Html& h, const json& c, const json& meta) {
  h.El("h3", "Reproducibility");
  h.Raw("<table><tbody>");
  h.Row({"Fit computed by",
         StrAt(c, "software.name", "?") + " " + StrAt(c, "software.version", "?")});
  h.Row({"Report built by", "servodrift " + StrAt(meta, "software_version", "?")});
  h.Row({"Method", Str(At(c, "method"))});
  h.Raw("<tr><td>Options</td><td><code>");
  h.Text(Str(At(c, "options")));
  h.Raw("</code></td></tr><tr><td>Samples SHA-256</td><td><code>");
  h.Text(StrAt(c, "samples_sha256", "—"));
  h.Raw("</code></td></tr></tbody></table>");
}

std::string DeltaStd(const json& c) {
  const json& p = At(c, "change.vs_previous.values");
  if (!p.is_object()) return "—";
  return Fmt(At(p, "residual_std_inner_arcsec.delta"), 3) + " / " +
         Fmt(At(p, "residual_std_outer_arcsec.delta"), 3);
}

}  // namespace

std::string RenderReportHtml(const json& report) {
  Html h;
  const json& meta = At(report, "meta");
  const json& campaigns = At(report, "campaigns");
  const std::string kind = StrAt(meta, "kind", "report");
  // The recorded zone; one this machine does not know prints UTC, said below.
  const std::string zone_name = StrAt(meta, "timezone", "UTC");
  auto zone = LabTimeZone::Find(zone_name);
  if (zone) h.zone = std::move(zone).value();
  h.Raw("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"/>");
  h.Raw("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"/><title>");
  h.Text("servodrift acceptance report (" + kind + "), " + h.Time(At(meta, "until")));
  h.Raw("</title><style>");
  h.Raw(kCss);
  h.Raw("</style></head><body><header>");
  h.El("h1", "Gyro drift acceptance report");
  const std::string from = At(meta, "since_from") == "first_campaign"
                               ? "the first campaign (" + h.Time(At(meta, "since")) + ")"
                               : h.Time(At(meta, "since"));
  h.El("p",
       "Kind: " + kind + ". Evaluations completed from " + from + " to " +
           h.Time(At(meta, "until")) + ". Generated " + h.Time(At(meta, "generated_at")) +
           " by servodrift " + StrAt(meta, "software_version", "?") + " (" +
           StrAt(report, "format", "?") + ").",
       "meta");
  if (!zone) {
    h.El("p",
         "Time zone '" + zone_name + "' is not in this machine's time zone database: times in UTC.",
         "meta warn");
  } else if (!h.zone.utc()) {
    h.El("p",
         "Times in " + h.zone.name() + ", each with the zone's abbreviation and UTC offset then.",
         "meta");
  }
  h.Raw("</header><section class=\"summary\">");
  h.El("h2", "Summary");
  const json& s = At(report, "summary");
  h.El("p", Str(At(s, "campaigns")) + " campaign(s) of " + Str(At(s, "gyros")) +
                " gyro(s): " + Str(At(s, "pass")) + " pass, " + Str(At(s, "marginal")) +
                " marginal, " + Str(At(s, "fail")) + " fail" +
                (NumAt(s, "unknown").value_or(0) > 0 ? ", " + Str(At(s, "unknown")) + " unknown"
                                                     : std::string()) +
                (NumAt(s, "with_warnings").value_or(0) > 0
                     ? "; " + Str(At(s, "with_warnings")) + " with warnings"
                     : std::string()) +
                ".");
  if (campaigns.is_array() && !campaigns.empty()) {
    h.Raw("<table><thead>");
    h.Row({"Gyro", "Model", "Table", "Run", "Fit", "Method", "Evaluation end", "Inner std (″)",
           "Outer std (″)", "Δ std vs previous (″)", "Verdict", "Warnings"},
          true);
    h.Raw("</thead><tbody>");
    for (const json& c : campaigns) {
      const std::string v = StrAt(c, "verdict.result", "unknown");
      h.Row({StrAt(c, "serial"), StrAt(c, "gyro_model"), Str(At(c, "table.name")),
             "#" + Str(At(c, "run.id")), "#" + Str(At(c, "fit.id")), Str(At(c, "method")),
             h.Time(At(c, "windows.eval.to")), FmtFixed(At(c, "residuals.inner.std_arcsec"), 3),
             FmtFixed(At(c, "residuals.outer.std_arcsec"), 3), DeltaStd(c), v, WarningCodes(c)},
            false,
            {"", "", "", "", "", "", "", "n", "n", "n", VerdictClass(v),
             WarningCodes(c) == "—" ? "" : "warn"});
    }
    h.Raw("</tbody></table>");
  } else {
    h.El("p", "No evaluation completed in this period.");
  }
  // Windows that ended without an evaluation (fit failed, too little data):
  // listed so that a missing gyro is never silently absent.
  const json& skipped = At(report, "not_evaluated");
  if (skipped.is_array() && !skipped.empty()) {
    h.El("h3", "Not evaluated (" + std::to_string(skipped.size()) + ")");
    h.Raw("<table><thead>");
    h.Row({"Gyro", "Run", "Fit", "Status", "Fit coverage", "Eval coverage", "Reason"}, true);
    h.Raw("</thead><tbody>");
    for (const json& n : skipped) {
      const json& error = At(n, "error");
      const std::string reason =
          error.is_object() ? StrAt(error, "message", Str(error)) : Str(error);
      h.Row({StrAt(n, "serial"), "#" + Str(At(n, "run_id")), "#" + Str(At(n, "fit_id")),
             StrAt(n, "status"), FmtFixed(At(n, "coverage.fit"), 3),
             FmtFixed(At(n, "coverage.eval"), 3), reason},
            false, {"", "", "", "", "n", "n", ""});
    }
    h.Raw("</tbody></table>");
  }
  // Operators' notes (report_from_store.h: a run report's notes, or those in
  // the period): context such as "table bumped at 14:02".
  const json& notes = At(report, "notes");
  if (notes.is_array() && !notes.empty()) {
    h.El("h3", "Notes (" + std::to_string(notes.size()) + ")");
    h.Raw("<table class=\"notes\"><thead>");
    h.Row({"Gyro", "Run", "From", "To", "Note", "Author"}, true);
    h.Raw("</thead><tbody>");
    for (const json& n : notes) {
      const json& to = At(n, "t_to");
      h.Row({StrAt(n, "serial"), "#" + Str(At(n, "run_id")), h.Time(At(n, "t_from")),
             to.is_number() ? h.Time(to) : std::string("—"), StrAt(n, "text"), StrAt(n, "author")});
    }
    h.Raw("</tbody></table>");
  }
  h.Raw("</section>");
  Models(h, report);

  if (campaigns.is_array()) {
    int index = 0;
    for (const json& c : campaigns) {
      ++index;
      h.Raw("<section class=\"campaign\" id=\"campaign-" + std::to_string(index) + "\">");
      h.El("h2", "Gyro " + StrAt(c, "serial") + " — run #" + Str(At(c, "run.id")));
      Context(h, c);
      Table1(h, c);
      Verdict(h, c);
      Model(h, c);
      History(h, c);
      HistoryStatsTable(h, c);
      Figures(h, c, index);
      AllanTerms(h, c);
      Reproducibility(h, c, meta);
      h.Raw("</section>");
    }
  }
  h.Raw("</body></html>\n");
  return std::move(h.out);
}

}  // namespace servodrift::server
