// GET /api/v1/gyros/{serial}/history (api/gyro_history.h; the route in
// server/ARCHITECTURE.md "Where to add"; the statistics in core/METHOD.md §8).
#include "api/gyro_history.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "reports/aging_limits.h"
#include "reports/history_values.h"
#include "storage/store.h"
#include "wire/error_json.h"
#include "wire/json_util.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

constexpr int kMaxRunPages = 10;  // as GET /api/v1/gyros/{serial}

// Every coefficient of the history (reports/history_values.h), and the
// paths ListGyroFitValues extracts for them.
const HistoryExtractor& Extractor() {
  static const HistoryExtractor kExtractor = [] {
    std::vector<const HistoryCoefficient*> all;
    for (const HistoryCoefficient& c : HistoryCoefficients()) all.push_back(&c);
    return HistoryExtractor(std::move(all));
  }();
  return kExtractor;
}

// Value and SE of coefficient `ci` from a fit's extracted values; nullopt
// when either is missing.
std::optional<std::pair<double, double>> Extract(const json& values, std::size_t ci) {
  const auto vs = Extractor().Extract(values, ci);
  if (!vs || std::isnan(vs->se)) return std::nullopt;
  return std::pair{vs->value, vs->se};
}

json RepeatabilityJson(const core::Repeatability& r) {
  json j = {{"campaigns", r.campaigns},
            {"tau", Num(r.tau)},
            {"tau2", Num(r.tau2)},
            {"tau2_se", Num(r.tau2_se)},
            {"tau2_ci_low", Num(r.tau2_ci_low)},
            {"tau2_ci_high", Num(r.tau2_ci_high)},
            {"tau_ci_low", Num(std::sqrt(r.tau2_ci_low))},
            {"tau_ci_high", Num(std::sqrt(r.tau2_ci_high))},
            {"mean", Num(r.mean)},
            {"mean_se", Num(r.mean_se)},
            {"mean_ci_low", Num(r.mean_ci_low)},
            {"mean_ci_high", Num(r.mean_ci_high)},
            {"cochran_q", {{"q", Num(r.q)}, {"df", r.q_df}, {"p", Num(r.q_p)}, {"i2", Num(r.i2)}}},
            {"f_test", nullptr},
            {"test", r.f_test ? "anova_f" : "cochran_q"},
            {"p", Num(r.p)},
            {"alpha", r.alpha},
            {"significant", r.run_to_run_significant},
            {"reading", r.reading}};
  if (r.f_test) {
    const auto& f = *r.f_test;
    j["f_test"] = {{"f", Num(f.f)},
                   {"df_between", f.df_between},
                   {"df_within", f.df_within},
                   {"p", Num(f.p)},
                   {"groups", f.groups},
                   {"estimates", f.samples},
                   {"ms_between", Num(f.ms_between)},
                   {"ms_within", Num(f.ms_within)},
                   {"tau2", Num(f.tau2)}};
  }
  return j;
}

// The limits a coefficient's aging was judged against, and where each came
// from ("profile": the gyro model's acceptance profile, "query": the
// request's slope_limit / jump_limit, "none").
json LimitsJson(const core::AgingLimits& limits, const AgingLimitSources& sources) {
  return {{"slope_per_30d",
           limits.max_abs_slope_per_30d ? Num(*limits.max_abs_slope_per_30d) : json(nullptr)},
          {"jump", limits.max_abs_jump ? Num(*limits.max_abs_jump) : json(nullptr)},
          {"slope_source", sources.slope},
          {"jump_source", sources.jump}};
}

json AgingJson(const core::AgingTrend& a, const core::AgingLimits& limits,
               const AgingLimitSources& sources, const std::vector<std::int64_t>& run_ids_by_time) {
  json over = json::array();
  for (int i : a.jumps_over_limit) {
    over.push_back({{"from_run", run_ids_by_time[static_cast<std::size_t>(i - 1)]},
                    {"to_run", run_ids_by_time[static_cast<std::size_t>(i)]}});
  }
  const auto idx = static_cast<std::size_t>(a.max_jump_index);
  return {{"campaigns", a.campaigns},
          {"t_ref", Num(a.t_ref_s)},
          {"at_ref", Num(a.at_ref)},
          {"slope_per_30d", Num(a.slope)},
          {"slope_per_30d_se", Num(a.slope_se)},
          {"slope_ci_low", Num(a.slope_ci_low)},
          {"slope_ci_high", Num(a.slope_ci_high)},
          {"t", Num(a.t)},
          {"df", a.df},
          {"p", Num(a.p)},
          {"tau2_residual", Num(a.tau2)},
          {"max_abs_jump", Num(a.max_abs_jump)},
          {"max_jump",
           idx > 0 ? json{{"from_run", run_ids_by_time[idx - 1]}, {"to_run", run_ids_by_time[idx]}}
                   : json(nullptr)},
          {"limits", LimitsJson(limits, sources)},
          {"slope_exceeds", a.slope_exceeds},
          {"jump_exceeds", a.jump_exceeds},
          {"jumps_over_limit", std::move(over)}};
}

// One finished campaign: its final fit and the extracted values of it and of
// its in-run fits.
struct CampaignFits {
  std::int64_t run_id = 0;
  const FitRecord* final_fit = nullptr;
  json final_json;           // the array of Extractor().paths() values
  std::vector<json> in_run;  // the same for each rolling day-k fit
};

std::optional<double> ParseNumber(const std::string& s) {
  double v = 0;
  auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || p != s.data() + s.size() || !std::isfinite(v)) return std::nullopt;
  return v;
}

core::Error BadParam(const std::string& message) {
  return core::Error{core::ErrorCode::kBadParam, message};
}

}  // namespace

const std::vector<std::string>& GyroHistoryKeys() {
  static const std::vector<std::string> kKeys = [] {
    std::vector<std::string> k;
    for (const HistoryCoefficient& c : HistoryCoefficients()) k.emplace_back(c.key);
    return k;
  }();
  return kKeys;
}

core::Result<GyroHistoryOptions> ParseGyroHistoryQuery(
    const std::map<std::string, std::string>& query) {
  GyroHistoryOptions o;
  if (auto it = query.find("alpha"); it != query.end() && !it->second.empty()) {
    auto v = ParseNumber(it->second);
    if (!v || !(*v > 0 && *v < 1)) return BadParam("alpha: expected a number in (0, 1)");
    o.alpha = *v;
  }
  for (const char* name : {"slope_limit", "jump_limit"}) {
    auto it = query.find(name);
    if (it == query.end() || it->second.empty()) continue;
    const std::string& text = it->second;
    std::size_t pos = 0;
    while (pos <= text.size()) {
      std::size_t end = text.find(',', pos);
      if (end == std::string::npos) end = text.size();
      const std::string item = text.substr(pos, end - pos);
      const std::size_t colon = item.find(':');
      const std::string key = item.substr(0, colon);
      if (colon == std::string::npos || FindHistoryCoefficient(key) == nullptr) {
        return BadParam(std::string(name) + ": expected KEY:VALUE[,KEY:VALUE...] with KEY a " +
                        "coefficient of the history (a0_deg_per_h, ...), got '" + item + "'");
      }
      auto v = ParseNumber(item.substr(colon + 1));
      if (!v || *v < 0) {
        return BadParam(std::string(name) + ": " + key + ": expected a number >= 0");
      }
      core::AgingLimits& l = o.limits[key];
      (std::string_view(name) == "slope_limit" ? l.max_abs_slope_per_30d : l.max_abs_jump) = *v;
      pos = end + 1;
    }
  }
  return o;
}

core::Result<json> GyroHistoryJson(StoreReader& reader, std::string_view serial,
                                   const GyroHistoryOptions& options) {
  auto gyro = reader.GetGyro(serial);
  if (!gyro) return gyro.error();

  // The aging alarm limits of the gyro model's acceptance profile
  // (reports/aging_limits.h); the query's override them per limit.
  AgingLimitsByKey profile_limits;
  bool has_profile = false;
  if (!gyro->model.empty()) {
    if (auto p = reader.GetProfile(gyro->model); p) {
      has_profile = true;
      auto parsed = ProfileAgingLimits(p->limits_json);
      if (!parsed) return parsed.error();
      profile_limits = std::move(parsed).value();
    } else if (p.error().code != core::ErrorCode::kNotFound) {
      return p.error();
    }
  }

  // Finished runs (newest first from ListRuns), and the numbers of every
  // fit of them, extracted in SQLite (StoreReader::ListGyroFitValues).
  std::vector<std::int64_t> run_ids;
  RunFilter filter;
  filter.gyro_serial = std::string(serial);
  filter.status = RunStatus::kFinished;
  filter.limit = 1000;
  for (int page = 0; page < kMaxRunPages; ++page) {
    auto pg = reader.ListRuns(filter);
    if (!pg) return pg.error();
    for (const RunInfo& run : pg->runs) run_ids.push_back(run.id);
    if (!pg->next_cursor) break;
    filter.cursor = pg->next_cursor;
  }
  std::sort(run_ids.begin(), run_ids.end());
  auto fits = reader.ListGyroFitValues(serial, RunStatus::kFinished, Extractor().paths());
  if (!fits) return fits.error();

  std::vector<CampaignFits> campaigns;
  json skipped = json::array();
  std::size_t next = 0;  // fits are by run id, then fit id (oldest first)
  for (std::int64_t id : run_ids) {
    while (next < fits->size() && (*fits)[next].run_id < id) ++next;
    const std::size_t begin = next;
    while (next < fits->size() && (*fits)[next].run_id == id) ++next;
    CampaignFits c;
    c.run_id = id;
    const std::span<const FitRecord> run_fits(fits->data() + begin, next - begin);
    const std::optional<std::size_t> decisive = DecisiveFit(run_fits);
    if (!decisive) {
      skipped.push_back(id);
      continue;
    }
    c.final_fit = &run_fits[*decisive];
    c.final_json = ParseOr(c.final_fit->result_json, json());
    for (std::size_t i = begin; i < next; ++i) {
      const FitRecord& f = (*fits)[i];
      if (UsableFit(f) && f.window_key && f.window_key->starts_with("day-")) {
        c.in_run.push_back(ParseOr(f.result_json, json()));
      }
    }
    campaigns.push_back(std::move(c));
  }
  std::stable_sort(campaigns.begin(), campaigns.end(),
                   [](const CampaignFits& a, const CampaignFits& b) {
                     return a.final_fit->fit_from < b.final_fit->fit_from;
                   });

  json coefficients = json::object();
  json alarms = json::array();
  for (std::size_t ci = 0; ci < Extractor().size(); ++ci) {
    const HistoryCoefficient& coef = Extractor().coefficient(ci);
    std::vector<core::CampaignEstimate> est;
    std::vector<std::int64_t> ids;
    json points = json::array();
    for (const CampaignFits& c : campaigns) {
      const auto vs = Extract(c.final_json, ci);
      if (!vs || !(vs->second > 0)) continue;
      core::CampaignEstimate e;
      e.time_s = c.final_fit->fit_from;
      e.value = vs->first;
      e.se = vs->second;
      for (const json& d : c.in_run) {
        if (const auto dv = Extract(d, ci)) e.in_run.push_back(dv->first);
      }
      points.push_back({{"run_id", c.run_id},
                        {"fit_id", c.final_fit->id},
                        {"t", Num(e.time_s)},
                        {"value", Num(e.value)},
                        {"se", Num(e.se)},
                        {"in_run", e.in_run}});
      est.push_back(std::move(e));
      ids.push_back(c.run_id);
    }
    const auto q_it = options.limits.find(coef.key);
    const auto p_it = profile_limits.find(coef.key);
    AgingLimitSources sources;
    const core::AgingLimits limits =
        MergeAgingLimits(p_it == profile_limits.end() ? nullptr : &p_it->second,
                         q_it == options.limits.end() ? nullptr : &q_it->second, &sources);
    auto rep = core::EstimateRepeatability(est, options.alpha);
    auto aging = core::EstimateAging(est, limits, options.alpha);
    if (aging) {
      if (aging->slope_exceeds) {
        alarms.push_back({{"coefficient", coef.key},
                          {"kind", "slope"},
                          {"value", Num(aging->slope)},
                          {"limit", Num(*limits.max_abs_slope_per_30d)},
                          {"limit_source", sources.slope},
                          {"from_run", nullptr},
                          {"to_run", nullptr}});
      }
      // est and ids are in time order (campaigns sorted by fit_from), as
      // EstimateAging's indices.
      for (int i : aging->jumps_over_limit) {
        const auto u = static_cast<std::size_t>(i);
        alarms.push_back({{"coefficient", coef.key},
                          {"kind", "jump"},
                          {"value", Num(est[u].value - est[u - 1].value)},
                          {"limit", Num(*limits.max_abs_jump)},
                          {"limit_source", sources.jump},
                          {"from_run", ids[u - 1]},
                          {"to_run", ids[u]}});
      }
    }
    coefficients[coef.key] = {
        {"unit", coef.unit},
        {"points", std::move(points)},
        {"repeatability", rep ? RepeatabilityJson(*rep) : ErrorBody(rep.error())},
        {"aging", aging ? AgingJson(*aging, limits, sources, ids)
                        : json{{"error", ErrorObject(aging.error())},
                               {"limits", LimitsJson(limits, sources)}}}};
  }
  return json{{"serial", gyro->serial},
              {"model", gyro->model},
              {"campaigns", campaigns.size()},
              {"skipped_runs", std::move(skipped)},
              {"alpha", options.alpha},
              {"aging_period_days", core::kAgingPeriodS / 86400.0},
              {"profile", has_profile ? json(gyro->model) : json(nullptr)},
              {"alarms", std::move(alarms)},
              {"coefficients", std::move(coefficients)}};
}

}  // namespace servodrift::server
