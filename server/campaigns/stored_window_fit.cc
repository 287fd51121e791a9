// The window fit of a stored run (see campaigns/stored_window_fit.h).
#include "campaigns/stored_window_fit.h"

#include <nlohmann/json.hpp>
#include <utility>

#include "campaigns/angle_unit.h"
#include "campaigns/warmup_auto.h"
#include "core/units.h"

namespace servodrift::server {
namespace {

constexpr std::size_t kMaxQuotedBytes = 200;

// The stored text as a message quotes it: at most kMaxQuotedBytes bytes,
// each byte outside printable ASCII shown as '?' (a corrupt row may hold
// anything, and the message goes into JSON).
std::string Quote(const std::string& text) {
  std::string q = "'";
  for (std::size_t i = 0; i < text.size() && i < kMaxQuotedBytes; ++i) {
    const auto c = static_cast<unsigned char>(text[i]);
    q.push_back(c >= 0x20 && c < 0x7f ? static_cast<char>(c) : '?');
  }
  q.push_back('\'');
  if (text.size() > kMaxQuotedBytes) q += "... (" + std::to_string(text.size()) + " bytes)";
  return q;
}

}  // namespace

core::Result<StoredWindow> LoadStoredWindow(StoreReader& reader, std::int64_t run_id,
                                            const WindowOfRun& window_of) {
  StoredWindow out;
  auto run = reader.GetRun(run_id);
  if (!run) return run.error();
  out.run = std::move(run).value();
  auto limits = reader.EffectiveLimitsOf(out.run);
  if (!limits) return limits.error();
  out.limits = std::move(limits).value();
  auto window = window_of(out.run);
  if (!window) return window.error();
  out.window = *window;
  auto series = reader.LoadSeries(run_id, TimeRange{out.window.fit_from, out.window.eval_to});
  if (!series) return series.error();
  out.series = std::move(series).value();
  return out;
}

core::Result<core::Limits> ParseStoredLimits(const RunInfo& run, const EffectiveLimits& limits) {
  const nlohmann::json j = nlohmann::json::parse(limits.limits_json, nullptr, false);
  core::Result<core::Limits> parsed =
      j.is_discarded()
          ? core::Result<core::Limits>(core::Error{core::ErrorCode::kInvalidArgument, "not JSON"})
          : ParseLimits(j);
  if (parsed) return parsed;
  const std::string what = limits.source == "profile"
                               ? "the acceptance profile of its gyro model '" + run.gyro_model + "'"
                               : "its stored limits_json";
  return core::Error{core::ErrorCode::kCorruptLimits,
                     "run " + std::to_string(run.id) + ": " + what + " is unusable (" +
                         parsed.error().message + "): " + Quote(limits.limits_json)};
}

StoredWindowFit FitStoredWindow(const StoredWindow& w, const StoredWindowFitOptions& options) {
  StoredWindowFit out;
  out.limits_source = w.limits.source;
  out.window = w.window;
  if (options.warmup_auto) {
    // Until a window is chosen: the planned one, from the first sample.
    out.window.eval_to = out.window.fit_to + w.run.plan.eval_h * core::kSecondsPerHour;
  }
  out.samples = SamplesIn(w.series, out.window.fit_from, out.window.eval_to);
  std::optional<core::Limits> limits;
  const auto parse_limits = [&] {
    auto parsed = ParseStoredLimits(w.run, w.limits);
    if (parsed)
      limits = std::move(parsed).value();
    else
      out.error = parsed.error();
    return parsed.ok();
  };
  std::optional<FitOutcome> fitted;
  if (options.warmup_auto) {
    out.status = "failed";
    if (!parse_limits()) return out;
    auto chosen =
        RunWarmupAutoFit(w.series, w.run.plan, *limits, options.method, options.residual_points);
    if (!chosen) {
      out.error = chosen.error();
      return out;
    }
    out.window = chosen->window;
    out.samples = chosen->samples;
    out.coverage = chosen->coverage;
    if (!chosen->coverage.sufficient) {
      out.status = "insufficient_data";
      return out;
    }
    fitted = std::move(chosen->outcome);
  } else {
    if (options.min_coverage) {
      out.coverage = CheckCoverage(w.series, w.window, *options.min_coverage);
      if (!out.coverage->sufficient) {
        out.status = "insufficient_data";
        return out;
      }
    }
    out.status = "failed";
    if (!parse_limits()) return out;
    auto fit = RunWindowFit(w.series, w.window, *limits, options.method, options.residual_points);
    if (!fit) {
      out.error = fit.error();
      return out;
    }
    fitted = std::move(fit).value();
  }
  AddAngleUnitInput(fitted->stored, w.series, w.run.angle_unit);
  out.status = "ok";
  out.outcome = std::move(fitted);
  return out;
}

}  // namespace servodrift::server
