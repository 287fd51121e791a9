// GET /api/v1/compare (api/compare.h): runs or gyros overlaid — angles, day-3
// residuals and Allan curves on hours since each run's start — with a
// coefficient table of deltas against the first member (core/estimate_delta.h,
// core/METHOD.md §11).
#include "api/compare.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <initializer_list>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "api_impl.h"
#include "core/estimate_delta.h"
#include "reports/decimate.h"
#include "reports/history_values.h"
#include "storage/store.h"
#include "wire/json_util.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

constexpr double kSecondsPerHour = 3600.0;
constexpr int kMaxRunPages = 10;  // as GET /api/v1/gyros/{serial}
// Longest selector text quoted back in an error message.
constexpr std::size_t kQuoteBytes = 64;

// The coefficients compared: the gyro history's (reports/history_values.h)
// but the warm-up time.
const HistoryExtractor& Coefficients() {
  static const HistoryExtractor kExtractor = [] {
    std::vector<const HistoryCoefficient*> v;
    for (const HistoryCoefficient& c : HistoryCoefficients()) {
      if (!c.warmup_auto) v.push_back(&c);
    }
    return HistoryExtractor(std::move(v));
  }();
  return kExtractor;
}

core::Error BadParam(const std::string& message) {
  return core::Error{core::ErrorCode::kBadParam, message};
}

core::Error NotFound(const std::string& message) {
  return core::Error{core::ErrorCode::kNotFound, message};
}

// The caller's text as JSON would quote it, cut short (no control bytes
// reach the message).
std::string Quote(std::string_view s) {
  return json(std::string(s.substr(0, kQuoteBytes)))
      .dump(-1, ' ', true, json::error_handler_t::replace);
}

// Comma-separated items of a query value; empty items kept (and refused by
// the caller). Stops after `max` + 1 items: the caller refuses more than max.
std::vector<std::string_view> SplitItems(std::string_view text, std::size_t max) {
  std::vector<std::string_view> out;
  std::size_t pos = 0;
  while (out.size() <= max) {
    const std::size_t end = text.find(',', pos);
    out.push_back(text.substr(pos, end == std::string_view::npos ? text.size() - pos : end - pos));
    if (end == std::string_view::npos) break;
    pos = end + 1;
  }
  return out;
}

// The decisive fit of a run among its fits (oldest first): its current, not
// stale, "ok" campaign result, else its newest such manual fit; else why
// there is none.
struct Decisive {
  std::optional<std::size_t> index;  // into the run's fits
  const char* source = nullptr;      // "campaign" or "manual"
  std::string reason;                // when there is none
};

Decisive Decide(const std::vector<FitRecord>& fits) {
  Decisive d;
  d.index = DecisiveFit(fits);
  if (d.index) {
    d.source = fits[*d.index].window_key ? "campaign" : "manual";
    return d;
  }
  const FitRecord* campaign_result = nullptr;  // current, whatever its status
  for (const FitRecord& f : fits) {
    if (f.window_key == kCampaignWindowKey && f.current) campaign_result = &f;
  }
  if (campaign_result != nullptr && campaign_result->stale) {
    d.reason = "its campaign result is stale (samples arrived inside its window; a re-run is due)";
  } else if (campaign_result != nullptr) {
    d.reason = "its campaign result is " + campaign_result->status + " and it has no manual fit";
  } else {
    d.reason = "no fit yet";
  }
  return d;
}

// The value and SE of each coefficient of a fit JSON, by Coefficients()
// index, read where the gyro history reads them; but the residual stds are
// those the verdict judged (verdict.residuals_from: the exact prediction's
// or the paper-form curve's), their SE the half-width of the stored 95 %
// interval / z_0.975.
struct Values {
  std::vector<std::optional<double>> value, se;
};

Values Extract(const json& fit) {
  const bool exact = At(fit, {"verdict", "residuals_from"}) == "exact" &&
                     At(fit, {"exact", "residuals"}).is_object();
  const json judged = {
      {"drift", At(fit, {"drift"})},
      {"model", At(fit, {"model"})},
      {"residuals", exact ? At(fit, {"exact", "residuals"}) : At(fit, {"residuals"})}};
  const HistoryExtractor& ex = Coefficients();
  const json values = ex.ValuesOf(judged);
  Values v;
  for (std::size_t i = 0; i < ex.size(); ++i) {
    const std::optional<ValueSe> x = ex.Extract(values, i);
    v.value.push_back(x ? std::optional<double>(x->value) : std::nullopt);
    v.se.push_back(x && std::isfinite(x->se) ? std::optional<double>(x->se) : std::nullopt);
  }
  return v;
}

// Times as hours since the run's start t0 (Unix s).
json HoursSince(const std::vector<double>& t, double t0) {
  json out = json::array();
  for (double v : t) out.push_back(Num((v - t0) / kSecondsPerHour));
  return out;
}

json Numbers(const std::vector<double>& v) {
  json out = json::array();
  for (double x : v) out.push_back(Num(x));
  return out;
}

// The run's angles over its whole span, min/max decimated by the store.
core::Result<json> Angles(StoreReader& reader, const RunInfo& run, int max_points) {
  if (!run.first_t) {
    return json{{"t_h", json::array()},
                {"theta_x", json::array()},
                {"theta_y", json::array()},
                {"source_count", 0},
                {"decimated", false}};
  }
  auto d = reader.Decimated(run.id, TimeRange{}, max_points);
  if (!d) return d.error();
  return json{{"t_h", HoursSince(d->points.t_s, *run.first_t)},
              {"theta_x", Numbers(d->points.theta_x_deg)},
              {"theta_y", Numbers(d->points.theta_y_deg)},
              {"source_count", d->source_count},
              {"decimated", d->decimated}};
}

// The fit's stored day-3 residuals (the series the verdict judged),
// re-decimated; null when it has none.
core::Result<json> Residuals(StoreReader& reader, const FitRecord& fit, double t0, int max_points) {
  auto text = reader.GetFitSeries(fit.id);
  if (!text) return text.error();
  const std::optional<ResidualArrays> r = ParseResidualSeries(*text);
  if (!r) return json(nullptr);
  const std::vector<double>& t = r->t;
  Decimated3 d = MinMaxDecimate(t, r->inner, r->outer, max_points);
  return json{{"t_h", HoursSince(d.t, t0)},
              {"inner_arcsec", Numbers(d.a)},
              {"outer_arcsec", Numbers(d.b)},
              {"source_count", t.size()},
              {"decimated", d.t.size() < t.size()}};
}

// One axis's Allan curve of a fit JSON: τ, adev and its interval at
// `confidence`; null when the fit has none.
json AllanCurve(const json& a) {
  if (!a.is_object() || !a["points"].is_array()) return nullptr;
  json points = json::array();
  for (const json& p : a["points"]) {
    points.push_back({{"tau_s", At(p, {"tau_s"})},
                      {"adev_deg_per_h", At(p, {"adev_deg_per_h"})},
                      {"ci_low", At(p, {"ci_low"})},
                      {"ci_high", At(p, {"ci_high"})}});
  }
  return {{"confidence", At(a, {"confidence"})}, {"points", std::move(points)}};
}

json FitJson(const FitRecord& f, const char* source, const json& result) {
  return {{"id", f.id},
          {"source", source},
          {"method", f.method},
          {"trigger", f.trigger},
          {"window_key", f.window_key ? json(*f.window_key) : json(nullptr)},
          {"fit", {{"from", Num(f.fit_from)}, {"to", Num(f.fit_to)}}},
          {"eval", {{"from", Num(f.eval_from)}, {"to", Num(f.eval_to)}}},
          {"created_at", Num(f.created_at)},
          {"verdict", At(result, {"verdict", "result"})},
          {"residuals_from", At(result, {"verdict", "residuals_from"})}};
}

// A member as resolved: its run, fits and decisive fit.
struct Member {
  const char* selected_by = "run";
  std::string selector;  // the id or serial as asked for
  RunInfo run;
  std::vector<FitRecord> fits;
  Decisive decisive;
};

core::Result<Member> ResolveRun(StoreReader& reader, std::int64_t id) {
  auto run = reader.GetRun(id);
  if (!run) {
    if (run.error().code == core::ErrorCode::kNotFound)
      return NotFound(std::string("runs: no run ") + std::to_string(id));
    return run.error();
  }
  if (run->deleted_at)
    return NotFound(std::string("runs: run ") + std::to_string(id) + " is deleted");
  auto fits = reader.ListFits(id);
  if (!fits) return fits.error();
  Member m;
  m.selector = std::to_string(id);
  m.run = std::move(run).value();
  m.fits = std::move(fits).value();
  m.decisive = Decide(m.fits);
  return m;
}

// The gyro's newest run (by id) with a decisive fit.
core::Result<Member> ResolveGyro(StoreReader& reader, const std::string& serial) {
  auto gyro = reader.GetGyro(serial);
  if (!gyro) {
    if (gyro.error().code == core::ErrorCode::kNotFound)
      return NotFound(std::string("gyros: unknown gyro serial ") + Quote(serial));
    return gyro.error();
  }
  RunFilter filter;
  filter.gyro_serial = serial;
  filter.include_archived = true;
  filter.limit = 1000;
  std::size_t looked_at = 0;
  for (int page = 0; page < kMaxRunPages; ++page) {
    auto listed = reader.ListRuns(filter);  // newest first
    if (!listed) return listed.error();
    RunPage pg = std::move(listed).value();
    for (RunInfo& run : pg.runs) {
      // The filter ignores case: another gyro's serial may differ only in it.
      if (run.gyro_id != gyro->id || run.deleted_at) continue;
      ++looked_at;
      auto fits = reader.ListFits(run.id);
      if (!fits) return fits.error();
      Member m;
      m.fits = std::move(fits).value();
      m.decisive = Decide(m.fits);
      if (!m.decisive.index) continue;
      m.selected_by = "gyro";
      m.selector = gyro->serial;
      m.run = std::move(run);
      return m;
    }
    if (!pg.next_cursor) break;
    filter.cursor = pg.next_cursor;
  }
  return NotFound(std::string("gyros: gyro ") + Quote(serial) + " has no run with a fit (" +
                  std::to_string(looked_at) + " run" + (looked_at == 1 ? "" : "s") + " looked at)");
}

}  // namespace

const std::vector<std::string>& CompareCoefficientKeys() {
  static const std::vector<std::string> kKeys = [] {
    std::vector<std::string> k;
    for (std::size_t i = 0; i < Coefficients().size(); ++i) {
      k.emplace_back(Coefficients().coefficient(i).key);
    }
    return k;
  }();
  return kKeys;
}

core::Result<CompareRequest> ParseCompareQuery(const std::map<std::string, std::string>& query,
                                               int max_points) {
  CompareRequest r;
  r.max_points = std::clamp(max_points, 2, kCompareMaxPoints);
  const auto runs = query.find("runs");
  const auto gyros = query.find("gyros");
  const bool has_runs = runs != query.end() && !runs->second.empty();
  const bool has_gyros = gyros != query.end() && !gyros->second.empty();
  if (!has_runs && !has_gyros) {
    return BadParam(
        "runs or gyros: give the members to compare, runs=ID,ID… and/or "
        "gyros=SERIAL,SERIAL… (" +
        std::to_string(kCompareMinMembers) + " to " + std::to_string(kCompareMaxMembers) +
        " in all)");
  }
  if (has_runs) {
    for (std::string_view item : SplitItems(runs->second, kCompareMaxMembers)) {
      std::int64_t id = 0;
      auto [p, ec] = std::from_chars(item.data(), item.data() + item.size(), id);
      if (item.empty() || ec != std::errc() || p != item.data() + item.size() || id < 1) {
        return BadParam("runs: expected run ids (positive integers) separated by commas, got " +
                        Quote(item));
      }
      for (const CompareSelector& s : r.members) {
        if (s.run_id == id)
          return BadParam(std::string("runs: run ") + std::to_string(id) + " given twice");
      }
      r.members.push_back(CompareSelector{id, {}});
    }
  }
  if (has_gyros) {
    for (std::string_view item : SplitItems(gyros->second, kCompareMaxMembers)) {
      if (item.empty()) return BadParam("gyros: an empty serial (two commas, or a trailing one)");
      for (const CompareSelector& s : r.members) {
        if (s.gyro == item) return BadParam(std::string("gyros: ") + Quote(item) + " given twice");
      }
      r.members.push_back(CompareSelector{0, std::string(item)});
    }
  }
  if (r.members.size() < kCompareMinMembers || r.members.size() > kCompareMaxMembers) {
    return BadParam(std::string("runs and gyros: ") + std::to_string(kCompareMinMembers) + " to " +
                    std::to_string(kCompareMaxMembers) + " members in all, got " +
                    (r.members.size() > kCompareMaxMembers
                         ? std::string("more than ") + std::to_string(kCompareMaxMembers)
                         : std::to_string(r.members.size())));
  }
  return r;
}

core::Result<json> CompareJson(StoreReader& reader, const CompareRequest& request) {
  std::vector<Member> members;
  for (const CompareSelector& s : request.members) {
    auto m = s.gyro.empty() ? ResolveRun(reader, s.run_id) : ResolveGyro(reader, s.gyro);
    if (!m) return m.error();
    for (const Member& other : members) {
      if (other.run.id == m->run.id) {
        return BadParam(std::string("runs and gyros: run ") + std::to_string(m->run.id) +
                        " is named twice (" + other.selected_by + " " + other.selector + " and " +
                        m->selected_by + " " + m->selector + ")");
      }
    }
    members.push_back(std::move(m).value());
  }

  json out_members = json::array();
  std::vector<Values> values;
  for (const Member& m : members) {
    const FitRecord* fit = m.decisive.index ? &m.fits[*m.decisive.index] : nullptr;
    const json result = fit != nullptr ? ParseOr(fit->result_json, json::object()) : json();
    values.push_back(fit != nullptr ? Extract(result) : Values{});
    const Values& v = values.back();
    json coefficients = json::object();
    for (std::size_t i = 0; i < Coefficients().size(); ++i) {
      coefficients[Coefficients().coefficient(i).key] = {
          {"value", i < v.value.size() ? Num(v.value[i]) : json(nullptr)},
          {"se", i < v.se.size() ? Num(v.se[i]) : json(nullptr)}};
    }
    auto angles = Angles(reader, m.run, request.max_points);
    if (!angles) return angles.error();
    json residuals = nullptr;
    if (fit != nullptr && m.run.first_t) {
      auto r = Residuals(reader, *fit, *m.run.first_t, request.max_points);
      if (!r) return r.error();
      residuals = std::move(r).value();
    }
    json allan = nullptr;
    if (fit != nullptr) {
      allan = {{"inner", AllanCurve(At(result, {"allan", "inner"}))},
               {"outer", AllanCurve(At(result, {"allan", "outer"}))}};
    }
    out_members.push_back(
        {{"run_id", m.run.id},
         {"selected_by", m.selected_by},
         {"gyro", {{"serial", m.run.gyro_serial}, {"model", m.run.gyro_model}}},
         {"table", m.run.table_name},
         {"status", std::string(RunStatusName(m.run.status))},
         {"verdict", fit != nullptr ? At(result, {"verdict", "result"}) : json(nullptr)},
         {"t0", Num(m.run.first_t)},
         {"last_t", Num(m.run.last_t)},
         {"samples", m.run.samples},
         {"fit", fit != nullptr ? FitJson(*fit, m.decisive.source, result) : json(nullptr)},
         {"fit_reason", fit != nullptr ? json(nullptr) : json(m.decisive.reason)},
         {"coefficients", std::move(coefficients)},
         {"angles", std::move(angles).value()},
         {"residuals", std::move(residuals)},
         {"allan", std::move(allan)}});
  }

  // The table: per coefficient, each member's value and SE and, past the
  // reference, its delta against it.
  json table = json::array();
  for (std::size_t i = 0; i < Coefficients().size(); ++i) {
    const HistoryCoefficient& c = Coefficients().coefficient(i);
    const auto value_of = [&](std::size_t k) {
      return i < values[k].value.size() ? values[k].value[i] : std::nullopt;
    };
    const auto se_of = [&](std::size_t k) {
      return i < values[k].se.size() ? values[k].se[i] : std::nullopt;
    };
    json row = json::array();
    for (std::size_t k = 0; k < members.size(); ++k) {
      json cell = {{"run_id", members[k].run.id},
                   {"value", Num(value_of(k))},
                   {"se", Num(se_of(k))},
                   {"delta", nullptr},
                   {"delta_se", nullptr},
                   {"z", nullptr},
                   {"p", nullptr}};
      if (k > 0 && value_of(0) && value_of(k)) {
        const core::EstimateDelta d =
            core::CompareEstimates(*value_of(0), se_of(0), *value_of(k), se_of(k));
        cell["delta"] = Num(d.delta);
        cell["delta_se"] = Num(d.se);
        cell["z"] = Num(d.z);
        cell["p"] = Num(d.p);
      }
      row.push_back(std::move(cell));
    }
    table.push_back({{"key", c.key}, {"unit", c.unit}, {"members", std::move(row)}});
  }
  return json{{"reference_run_id", members.front().run.id},
              {"max_points", request.max_points},
              {"members", std::move(out_members)},
              {"table", std::move(table)}};
}

// The route (registered in api.cc).
void Api::Impl::GetCompare(Request& req, const PathParams&, Reply reply) {
  auto n = MaxPoints(req);
  if (!n) return reply(Response::FromError(n.error()));
  auto request = ParseCompareQuery(req.query, *n);
  if (!request) return reply(Response::FromError(request.error()));
  auto out = readers.With([&](StoreReader& r) { return CompareJson(r, request.value()); });
  if (!out) return reply(Response::FromError(out.error()));
  reply(Response::Json(200, *out));
}

}  // namespace servodrift::server
