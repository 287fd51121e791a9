// Where a gyro's history reads its coefficients (reports/history_values.h).
#include "reports/history_values.h"

#include <cmath>
#include <string>
#include <utility>

namespace servodrift::server {
namespace {

using nlohmann::json;

// z_{0.975}: the residual std's stored 95 % interval is ± this many SEs.
constexpr double kZ975 = 1.959963984540054;
constexpr const char* kWarmupOptionPath = "$.options.warmup_h";
constexpr const char* kWarmupMaxPath = "$.options.warmup_max_h";

std::optional<double> NumberAt(const json& values, std::size_t i) {
  if (!values.is_array() || i >= values.size() || !values[i].is_number()) return std::nullopt;
  const double v = values[i].get<double>();
  return std::isfinite(v) ? std::optional<double>(v) : std::nullopt;
}

}  // namespace

const std::vector<HistoryCoefficient>& HistoryCoefficients() {
  static const std::vector<HistoryCoefficient> kAll = {
      {"a0_deg_per_h", "deg/h", "$.drift.a0_deg_per_h", "$.drift.a0_deg_per_h_se"},
      {"a1_per_h", "1/h", "$.drift.a1_per_h", "$.drift.a1_per_h_se"},
      {"a2_per_h", "1/h", "$.drift.a2_per_h", "$.drift.a2_per_h_se"},
      {"b0_deg_per_h", "deg/h", "$.drift.b0_deg_per_h", "$.drift.b0_deg_per_h_se"},
      {"b1_per_h", "1/h", "$.drift.b1_per_h", "$.drift.b1_per_h_se"},
      {"b2_per_h", "1/h", "$.drift.b2_per_h", "$.drift.b2_per_h_se"},
      {"omega_d_rad_s", "rad/s", "$.model.omega_d_rad_s", "$.model.omega_d_rad_s_se"},
      {"residual_std_inner_arcsec", "arcsec", "$.residuals.inner.std_arcsec", nullptr,
       "$.residuals.inner.std_ci_low_arcsec", "$.residuals.inner.std_ci_high_arcsec"},
      {"residual_std_outer_arcsec", "arcsec", "$.residuals.outer.std_arcsec", nullptr,
       "$.residuals.outer.std_ci_low_arcsec", "$.residuals.outer.std_ci_high_arcsec"},
      {"warmup_h", "h", "$.robustness.warmup_used_h", nullptr, nullptr, nullptr, true},
  };
  return kAll;
}

bool UsableFit(const FitRecord& f) { return f.status == "ok" && f.current && !f.stale; }

std::optional<std::size_t> DecisiveFit(std::span<const FitRecord> fits) {
  std::optional<std::size_t> campaign, manual;
  for (std::size_t i = 0; i < fits.size(); ++i) {  // the last match is the newest
    const FitRecord& f = fits[i];
    if (!UsableFit(f)) continue;
    if (f.window_key == kCampaignWindowKey) campaign = i;
    if (!f.window_key) manual = i;
  }
  return campaign ? campaign : manual;
}

const HistoryCoefficient* FindHistoryCoefficient(std::string_view key) {
  for (const HistoryCoefficient& c : HistoryCoefficients()) {
    if (key == c.key) return &c;
  }
  return nullptr;
}

HistoryExtractor::HistoryExtractor(std::vector<const HistoryCoefficient*> coefficients)
    : coefficients_(std::move(coefficients)) {
  for (const HistoryCoefficient* c : coefficients_) {
    first_.push_back(paths_.size());
    paths_.emplace_back(c->value);
    if (c->warmup_auto) {
      paths_.emplace_back(kWarmupOptionPath);
      paths_.emplace_back(kWarmupMaxPath);
    } else if (c->se != nullptr) {
      paths_.emplace_back(c->se);
    } else if (c->ci_low != nullptr) {
      paths_.emplace_back(c->ci_low);
      paths_.emplace_back(c->ci_high);
    }
  }
}

std::optional<ValueSe> HistoryExtractor::Extract(const json& values, std::size_t i) const {
  const HistoryCoefficient& c = *coefficients_[i];
  const std::size_t at = first_[i];
  const auto v = NumberAt(values, at);
  if (!v) return std::nullopt;
  if (c.warmup_auto) {
    // Only where the plan detected settling: warmup_h "auto", and a chosen
    // start below warmup_max_h (at the maximum nothing settled: censored).
    const bool is_auto = values.is_array() && at + 1 < values.size() &&
                         values[at + 1].is_string() && values[at + 1].get<std::string>() == "auto";
    const auto max = NumberAt(values, at + 2);
    if (!is_auto || (max && *v >= *max)) return std::nullopt;
    return ValueSe{*v, kHistoryWarmupSeH};
  }
  std::optional<double> se;
  if (c.se != nullptr) {
    se = NumberAt(values, at + 1);
  } else if (c.ci_low != nullptr) {
    const auto lo = NumberAt(values, at + 1);
    const auto hi = NumberAt(values, at + 2);
    if (lo && hi && *hi >= *lo) se = (*hi - *lo) / (2 * kZ975);
  }
  return ValueSe{*v, se.value_or(std::nan(""))};
}

json HistoryExtractor::ValuesOf(const json& fit) const {
  json out = json::array();
  for (const std::string& path : paths_) {
    // "$.a.b" → the JSON pointer "/a/b" (the table's paths are plain keys).
    std::string pointer = path.substr(1);
    for (char& ch : pointer) {
      if (ch == '.') ch = '/';
    }
    const json::json_pointer p(pointer);
    out.push_back(fit.contains(p) ? fit.at(p) : json(nullptr));
  }
  return out;
}

}  // namespace servodrift::server
