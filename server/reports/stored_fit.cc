// The stored fit JSON, typed (see reports/stored_fit.h).
#include "reports/stored_fit.h"

#include <cmath>
#include <utility>
#include <vector>

namespace servodrift::server {
namespace {

using nlohmann::json;

const char* TypeName(const json& v) { return v.type_name(); }

// Walks the stored JSON once, collecting every missing required field and
// every field of the wrong type by its path.
class Reader {
 public:
  // The object at `key` of `parent` (nullptr when `parent` is null, the key
  // absent, or not an object; the latter two are problems when `required`
  // or the value is not an object).
  const json* Object(const json* parent, const char* key, const std::string& path, bool required) {
    const json* v = Find(parent, key, path, required);
    if (v == nullptr) return nullptr;
    if (!v->is_object()) {
      Problem(path + ": expected an object, got " + TypeName(*v));
      return nullptr;
    }
    return v;
  }

  // A number or null (null and non-finite are nullopt).
  std::optional<double> Number(const json* parent, const char* key, const std::string& path,
                               bool required) {
    const json* v = Find(parent, key, path, required);
    if (v == nullptr || v->is_null()) return std::nullopt;
    if (!v->is_number()) {
      Problem(path + ": expected a number or null, got " + TypeName(*v));
      return std::nullopt;
    }
    const double d = v->get<double>();
    return std::isfinite(d) ? std::optional<double>(d) : std::nullopt;
  }

  std::optional<std::string> String(const json* parent, const char* key, const std::string& path,
                                    bool required) {
    const json* v = Find(parent, key, path, required);
    if (v == nullptr) return std::nullopt;
    if (!v->is_string()) {
      Problem(path + ": expected a string, got " + TypeName(*v));
      return std::nullopt;
    }
    return v->get<std::string>();
  }

  // A block copied as stored: any JSON of the expected kind (`is`), null
  // when absent.
  json Copy(const json* parent, const char* key, const std::string& path,
            bool (json::*is)() const noexcept, const char* kind) {
    const json* v = Find(parent, key, path, false);
    if (v == nullptr || v->is_null()) return nullptr;
    if (!((*v).*is)()) {
      Problem(path + ": expected " + std::string(kind) + ", got " + TypeName(*v));
      return nullptr;
    }
    return *v;
  }

  StoredFit::Estimate Estimate(const json* parent, const char* key, const std::string& path,
                               bool required, bool has_se) {
    StoredFit::Estimate e;
    e.value = Number(parent, key, path, required);
    if (has_se) e.se = Number(parent, (std::string(key) + "_se").c_str(), path + "_se", false);
    return e;
  }

  void Problem(std::string p) { problems_.push_back(std::move(p)); }
  const std::vector<std::string>& problems() const { return problems_; }

 private:
  const json* Find(const json* parent, const char* key, const std::string& path, bool required) {
    if (parent == nullptr) {
      if (required) Problem(path + ": missing");
      return nullptr;
    }
    const auto it = parent->find(key);
    if (it == parent->end()) {
      if (required) Problem(path + ": missing");
      return nullptr;
    }
    return &*it;
  }

  std::vector<std::string> problems_;
};

std::optional<StoredFit::Window> ReadWindow(Reader& r, const json* windows, const char* name) {
  const std::string path = std::string("windows.") + name;
  const json* w = r.Object(windows, name, path, false);
  if (w == nullptr) return std::nullopt;
  StoredFit::Window out;
  out.from = r.Number(w, "from", path + ".from", false);
  out.to = r.Number(w, "to", path + ".to", false);
  out.samples = r.Number(w, "samples", path + ".samples", false);
  out.coverage = r.Number(w, "coverage", path + ".coverage", false);
  out.nominal_interval_s = r.Number(w, "nominal_interval_s", path + ".nominal_interval_s", false);
  out.gap_count = r.Number(w, "gap_count", path + ".gap_count", false);
  out.longest_gap_s = r.Number(w, "longest_gap_s", path + ".longest_gap_s", false);
  return out;
}

}  // namespace

StoredFit ParseStoredFit(std::string_view text) {
  StoredFit f;
  const json j = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object()) {
    f.error = core::Error{core::ErrorCode::kBadStoredFit,
                          j.is_discarded() ? "the stored fit result is not valid JSON"
                                           : "the stored fit result is not a JSON object"};
    return f;
  }
  Reader r;
  const json* root = &j;
  f.method = r.String(root, "method", "method", true);

  const json* verdict = r.Object(root, "verdict", "verdict", true);
  f.verdict = r.String(verdict, "result", "verdict.result", true);
  f.verdict_limits = r.Copy(verdict, "limits", "verdict.limits", &json::is_object, "an object");
  f.verdict_checks = r.Copy(verdict, "checks", "verdict.checks", &json::is_array, "an array");
  f.verdict_reasons = r.Copy(verdict, "reasons", "verdict.reasons", &json::is_array, "an array");

  const json* windows = r.Object(root, "windows", "windows", false);
  f.fit_window = ReadWindow(r, windows, "fit");
  f.eval_window = ReadWindow(r, windows, "eval");

  const json* residuals = r.Object(root, "residuals", "residuals", true);
  const json* inner = r.Object(residuals, "inner", "residuals.inner", true);
  const json* outer = r.Object(residuals, "outer", "residuals.outer", true);
  f.residual_mean_inner_arcsec =
      r.Estimate(inner, "mean_arcsec", "residuals.inner.mean_arcsec", true, false);
  f.residual_std_inner_arcsec =
      r.Estimate(inner, "std_arcsec", "residuals.inner.std_arcsec", true, false);
  f.residual_mean_outer_arcsec =
      r.Estimate(outer, "mean_arcsec", "residuals.outer.mean_arcsec", true, false);
  f.residual_std_outer_arcsec =
      r.Estimate(outer, "std_arcsec", "residuals.outer.std_arcsec", true, false);
  // Table 1's other columns: checked for type, copied with the object.
  for (const char* axis : {"inner", "outer"}) {
    const json* o = axis[0] == 'i' ? inner : outer;
    for (const char* k : {"std_ci_low_arcsec", "std_ci_high_arcsec", "max_abs_arcsec", "n"}) {
      r.Number(o, k, std::string("residuals.") + axis + "." + k, false);
    }
  }
  if (inner != nullptr) f.residuals_inner = *inner;
  if (outer != nullptr) f.residuals_outer = *outer;

  const json* drift = r.Object(root, "drift", "drift", false);
  f.a0_deg_per_h = r.Estimate(drift, "a0_deg_per_h", "drift.a0_deg_per_h", false, true);
  f.a1_per_h = r.Estimate(drift, "a1_per_h", "drift.a1_per_h", false, true);
  f.a2_per_h = r.Estimate(drift, "a2_per_h", "drift.a2_per_h", false, true);
  f.b0_deg_per_h = r.Estimate(drift, "b0_deg_per_h", "drift.b0_deg_per_h", false, true);
  f.b1_per_h = r.Estimate(drift, "b1_per_h", "drift.b1_per_h", false, true);
  f.b2_per_h = r.Estimate(drift, "b2_per_h", "drift.b2_per_h", false, true);
  if (drift != nullptr) f.drift = *drift;

  const json* model = r.Object(root, "model", "model", false);
  const json* model_inner = r.Object(model, "inner", "model.inner", false);
  const json* model_outer = r.Object(model, "outer", "model.outer", false);
  f.alpha1_deg_per_h =
      r.Estimate(model_inner, "alpha1_deg_per_h", "model.inner.alpha1_deg_per_h", false, true);
  f.beta1_deg_per_h =
      r.Estimate(model_outer, "beta1_deg_per_h", "model.outer.beta1_deg_per_h", false, true);
  f.omega_d_over_sidereal =
      r.Estimate(model, "omega_d_over_sidereal", "model.omega_d_over_sidereal", false, true);
  r.String(model, "coordinates", "model.coordinates", false);
  if (model != nullptr) f.model = *model;

  const json* robustness = r.Object(root, "robustness", "robustness", false);
  f.warmup_used_h = r.Number(robustness, "warmup_used_h", "robustness.warmup_used_h", false);

  f.diagnostics = r.Copy(root, "diagnostics", "diagnostics", &json::is_object, "an object");
  f.warnings = r.Copy(root, "warnings", "warnings", &json::is_array, "an array");
  f.options = r.Copy(root, "options", "options", &json::is_object, "an object");
  f.software = r.Copy(root, "software", "software", &json::is_object, "an object");
  f.allan = r.Copy(root, "allan", "allan", &json::is_object, "an object");
  f.raw_series = r.Copy(root, "raw_series", "raw_series", &json::is_object, "an object");
  f.nominal_series =
      r.Copy(root, "nominal_series", "nominal_series", &json::is_object, "an object");
  f.residual_series =
      r.Copy(root, "residual_series", "residual_series", &json::is_object, "an object");

  if (!r.problems().empty()) {
    std::string message = "the stored fit result lacks or mistypes fields the report shows: ";
    for (std::size_t i = 0; i < r.problems().size(); ++i) {
      message += (i ? "; " : "") + r.problems()[i];
    }
    f.error = core::Error{core::ErrorCode::kBadStoredFit, std::move(message)};
  }
  return f;
}

}  // namespace servodrift::server
