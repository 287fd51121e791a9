// HTTP API, fits: the manual fit, fits of a run, one fit, its residuals and figure series
// (api/api.h).
#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/post.hpp>
#include <charconv>
#include <chrono>
#include <cmath>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "api_impl.h"
#include "campaigns/stored_window_fit.h"
#include "campaigns/window_fit.h"
#include "core/campaign.h"
#include "reports/decimate.h"
#include "reports/fit_format.h"
#include "wire/json_util.h"

namespace servodrift::server {
namespace {

constexpr double kSecondsPerHour = 3600.0;
constexpr double kWindowTolS = 1e-6;  // eval.from must meet fit.to within 1 µs

}  // namespace

void Api::Impl::PostFit(Request& req, const PathParams& p, Reply reply) {
  auto id = Id(p, "id");
  if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
  json b = json::object();
  if (req.body.find_first_not_of(" \t\r\n") != std::string::npos) {
    auto body = ParseJsonObject(req.body);
    if (!body) return reply(Response::FromError(body.error()));
    b = std::move(body).value();
  }
  if (auto e = RefuseUnknownFields(b, {"method", "fit", "eval"})) {
    return reply(Response::FromError(*e));
  }
  for (const char* w : {"fit", "eval"}) {
    if (!b.contains(w)) continue;
    if (auto e = RefuseUnknownFields(b[w], {"from", "to"}, std::string(w) + ".")) {
      return reply(Response::FromError(*e));
    }
  }
  core::Method method = core::Method::kRefined;
  if (b.contains("method")) {
    if (!b["method"].is_string())
      return reply(BadRequest(core::ErrorCode::kBadMethod, "method: a string"));
    auto m = core::ParseMethod(b["method"].get<std::string>());
    if (!m) return reply(Response::FromError(m.error()));
    method = *m;
  }
  struct Window {
    std::optional<double> from, to;
  };
  const auto window = [&](const char* key, Window& w) -> std::optional<std::string> {
    if (!b.contains(key)) return std::nullopt;
    const json& o = b[key];
    if (!o.is_object()) return std::string(key) + ": expected {\"from\": t, \"to\": t}";
    for (auto [k, dst] :
         {std::pair<const char*, std::optional<double>*>{"from", &w.from}, {"to", &w.to}}) {
      if (!o.contains(k)) continue;
      if (!o[k].is_number()) return std::string(key) + "." + k + ": expected Unix seconds";
      *dst = o[k].get<double>();
    }
    return std::nullopt;
  };
  Window fit, eval;
  if (auto e = window("fit", fit)) return reply(BadRequest(core::ErrorCode::kBadWindow, *e));
  if (auto e = window("eval", eval)) return reply(BadRequest(core::ErrorCode::kBadWindow, *e));
  if (pending_fits.fetch_add(1) >= options.max_pending_fits || stopping.load()) {
    pending_fits.fetch_sub(1);
    Response r = Response::Error(core::ErrorCode::kBusy, "too many fits in progress; retry later");
    r.headers.emplace_back("Retry-After", "5");
    return reply(std::move(r));
  }
  const std::int64_t run_id = *id;
  const Identity who = Who(req);
  boost::asio::post(pool, [this, who, run_id, method, fit, eval, reply]() {
    struct Done {
      std::atomic<std::size_t>& n;
      ~Done() { n.fetch_sub(1); }
    } done{pending_fits};
    try {
      RunFit(who, run_id, method, fit.from, fit.to, eval.from, eval.to, reply);
    } catch (const std::exception& e) {
      spdlog::error("api: fit of run {} failed: {}", run_id, e.what());
      reply(Response::Error(core::ErrorCode::kInternal, "internal error"));
    }
  });
}

// On a pool thread.
void Api::Impl::RunFit(const Identity& who, std::int64_t run_id, core::Method method,
                       std::optional<double> fit_from, std::optional<double> fit_to,
                       std::optional<double> eval_from, std::optional<double> eval_to,
                       const Reply& reply) {
  // The window fit of a stored run, as the scheduler does it
  // (campaigns/stored_window_fit.h); the request's bounds, completed from
  // the run's plan, give the window. The limits: the run's own, else its
  // gyro model's profile, else the defaults; stored limits that do not
  // parse fail the fit (corrupt_limits), as a scheduled fit of the window.
  const auto window_of = [&](const RunInfo& run) -> core::Result<WindowSpec> {
    if (!run.first_t)
      return core::Error{core::ErrorCode::kEmptyWindow, "the run has no samples yet"};
    const TestPlan& plan = run.plan;
    const double from = fit_from.value_or(*run.first_t + plan.warmup_h * kSecondsPerHour);
    const double to = fit_to.value_or(from + plan.fit_h * kSecondsPerHour);
    if (eval_from && std::abs(*eval_from - to) > kWindowTolS) {
      return core::Error{core::ErrorCode::kBadWindow,
                         "eval.from must equal fit.to (the evaluation window follows the "
                         "fit window)"};
    }
    const double until = eval_to.value_or(to + plan.eval_h * kSecondsPerHour);
    if (!(to > from) || !(until > to)) {
      return core::Error{core::ErrorCode::kBadWindow,
                         "windows must satisfy fit.from < fit.to < eval.to"};
    }
    return WindowSpec{from, to, until};
  };
  auto loaded =
      readers.With([&](StoreReader& r) { return LoadStoredWindow(r, run_id, window_of); });
  if (!loaded) return reply(Response::FromError(loaded.error()));
  const WindowSpec& w = loaded->window;
  if (loaded->series.empty() || !(loaded->series.t_s.front() < w.fit_to)) {
    return reply(Response::Error(core::ErrorCode::kEmptyWindow, "no samples in the fit window"));
  }
  StoredWindowFitOptions fit_options;
  fit_options.method = method;
  fit_options.residual_points = options.stored_residual_points;
  const auto fit_started = std::chrono::steady_clock::now();
  StoredWindowFit fit = FitStoredWindow(*loaded, fit_options);
  metrics->fit_duration.Observe(
      std::chrono::duration<double>(std::chrono::steady_clock::now() - fit_started).count());
  if (fit.status != "ok") {
    metrics->fits_failed.Inc();
    return reply(Response::FromError(*fit.error));
  }
  FitOutcome& outcome = *fit.outcome;
  const double from = w.fit_from, to = w.fit_to, until = w.eval_to;
  json j = std::move(outcome.result);
  const json& stored = outcome.stored;
  FitSpec spec;
  spec.run_id = run_id;
  spec.method = core::MethodName(method);
  spec.trigger = "manual";
  spec.fit_from = from;
  spec.fit_to = to;
  spec.eval_from = to;
  spec.eval_to = until;
  spec.result_json = stored.dump(-1, ' ', false, json::error_handler_t::replace);
  spec.series_json = outcome.series.dump(-1, ' ', false, json::error_handler_t::replace);
  Metrics* m = metrics;
  const json audit_after = {{"run_id", run_id},
                            {"method", spec.method},
                            {"fit", {{"from", Num(from)}, {"to", Num(to)}}},
                            {"eval", {{"from", Num(to)}, {"to", Num(until)}}},
                            {"verdict", At(j, {"verdict", "result"})}};
  SubmitAudited<std::int64_t>(
      reply, who, "fit.create", std::string("run:") + std::to_string(run_id),
      [spec = std::move(spec), audit_after](Store& s,
                                            AuditChange& change) -> core::Result<std::int64_t> {
        auto fid = s.SaveFit(spec);
        if (!fid) return fid.error();
        change.after = audit_after;
        change.after["fit_id"] = *fid;
        return fid;
      },
      [j = std::move(j), run_id, m](core::Result<std::int64_t> fid, const Reply& r) mutable {
        if (!fid) return r(Response::FromError(fid.error()));
        m->fits_run.Inc();
        j["id"] = *fid;
        j["run_id"] = run_id;
        r(Response::Json(201, j));
      });
}

void Api::Impl::ListFits(Request&, const PathParams& p, Reply reply) {
  auto id = Id(p, "id");
  if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
  auto fits = readers.With([&](StoreReader& r) -> core::Result<std::vector<FitRecord>> {
    auto run = r.GetRun(*id);
    if (!run) return run.error();
    return r.ListFits(*id);
  });
  if (!fits) return reply(Response::FromError(fits.error()));
  json out = json::array();
  for (const FitRecord& f : *fits) out.push_back(FitSummary(f));
  reply(Response::Json(200, {{"fits", out}}));
}

core::Result<FitRecord> Api::Impl::LoadFit(const PathParams& p) {
  auto id = Id(p, "fid");
  if (!id) return core::Error{core::ErrorCode::kNotFound, "no such fit"};
  return readers.With([&](StoreReader& r) { return r.GetFit(*id); });
}

void Api::Impl::GetFit(Request&, const PathParams& p, Reply reply) {
  auto f = LoadFit(p);
  if (!f) return reply(Response::FromError(f.error()));
  json j = ParseOrEmpty(f->result_json);  // the figure series are stored apart
  j["id"] = f->id;
  j["run_id"] = f->run_id;
  j["trigger"] = f->trigger;
  j["created_at"] = Num(f->created_at);
  j["stale"] = f->stale;
  // A manual fit's stored result carries no status of its own; a fit
  // stored at all has one (the fits list shows the same).
  if (!j.contains("status")) j["status"] = f->status;
  reply(Response::Json(200, j));
}

// A stored residual series {t, inner_arcsec, outer_arcsec} re-decimated to
// ≤ n points (min/max per bucket); empty arrays when absent or malformed.
namespace api_detail {

std::optional<ResidualArrays> ResidualArraysOf(const json& s) {
  if (!s.is_object()) return std::nullopt;
  ResidualArrays r;
  for (auto [key, dst] : {std::pair<const char*, std::vector<double>*>{"t", &r.t},
                          {"inner_arcsec", &r.inner},
                          {"outer_arcsec", &r.outer}}) {
    const auto it = s.find(key);
    if (it == s.end() || !it->is_array()) return std::nullopt;
    dst->reserve(it->size());
    for (const json& v : *it) dst->push_back(v.is_number() ? v.get<double>() : NAN);
  }
  if (r.inner.size() != r.t.size() || r.outer.size() != r.t.size()) return std::nullopt;
  return r;
}

std::optional<ResidualArrays> ParseResidualSeries(std::string_view series_json) {
  const json series = json::parse(
      series_json,
      [](int depth, json::parse_event_t event, json& parsed) {
        return !(depth == 1 && event == json::parse_event_t::key && parsed != "residual_series");
      },
      false);
  if (series.is_discarded() || !series.is_object()) return std::nullopt;
  return ResidualArraysOf(At(series, {"residual_series"}));
}

}  // namespace api_detail

json Api::Impl::ResidualSeries(const std::optional<ResidualArrays>& r, int n) {
  const ResidualArrays none;
  const ResidualArrays& a = r ? *r : none;
  Decimated3 d = MinMaxDecimate(a.t, a.inner, a.outer, n);
  json ta = json::array(), aa = json::array(), ba = json::array();
  for (std::size_t i = 0; i < d.t.size(); ++i) {
    ta.push_back(Num(d.t[i]));
    aa.push_back(Num(d.a[i]));
    ba.push_back(Num(d.b[i]));
  }
  return {{"t", ta}, {"inner_arcsec", aa}, {"outer_arcsec", ba}, {"source_count", a.t.size()}};
}

core::Result<std::string> Api::Impl::LoadFitSeries(const PathParams& p) {
  auto id = Id(p, "fid");
  if (!id) return core::Error{core::ErrorCode::kNotFound, "no such fit"};
  return readers.With([&](StoreReader& r) { return r.GetFitSeries(*id); });
}

void Api::Impl::GetResiduals(Request& req, const PathParams& p, Reply reply) {
  auto n = MaxPoints(req);
  if (!n) return reply(Response::FromError(n.error()));
  auto text = LoadFitSeries(p);
  if (!text) return reply(Response::FromError(text.error()));
  json out = ResidualSeries(ParseResidualSeries(*text), *n);
  out["fit_id"] = *Id(p, "fid");
  reply(Response::Json(200, out));
}

// The figure data of a fit (reports/report_builder.h FigureSeries): days 2–3 as
// recorded, the fitted nominal curve over them, and the day-3 residuals
// (re-decimated to max_points). A member is null when the fit has none.
void Api::Impl::GetFitSeries(Request& req, const PathParams& p, Reply reply) {
  auto n = MaxPoints(req);
  if (!n) return reply(Response::FromError(n.error()));
  auto text = LoadFitSeries(p);
  if (!text) return reply(Response::FromError(text.error()));
  const json series = ParseOrEmpty(*text);
  const json residual = At(series, {"residual_series"});
  reply(Response::Json(
      200, {{"fit_id", *Id(p, "fid")},
            {"raw_series", At(series, {"raw_series"})},
            {"nominal_series", At(series, {"nominal_series"})},
            {"residual_series",
             residual.is_object() ? ResidualSeries(ResidualArraysOf(residual), *n) : json()}}));
}

}  // namespace servodrift::server
