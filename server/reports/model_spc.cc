// Fleet control charts of a gyro model (reports/model_spc.h; statistics in
// core/spc.h, core/METHOD.md §9).
#include "reports/model_spc.h"

#include <openssl/evp.h>

#include <algorithm>
#include <array>
#include <charconv>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "core/spc.h"
#include "reports/history_values.h"
#include "reports/report_builder.h"
#include "storage/store.h"
#include "wire/error_json.h"
#include "wire/json_util.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

struct Metric {
  const char* key;
  const char* label;
  const char* coefficient;      // its HistoryCoefficient key (reports/history_values.h)
  const char* limit = nullptr;  // the profile key of its limit
  bool two_sided = false;       // |value| ≤ limit, else value ≤ limit
  double default_limit = 0;     // core::Limits' default (0: none)
};

const std::vector<Metric>& Metrics() {
  static const std::vector<Metric> kAll = {
      {"a0", "a0 (inner-axis drift constant)", "a0_deg_per_h", "a0_abs_deg_per_h", true},
      {"b0", "b0 (outer-axis drift constant)", "b0_deg_per_h", "b0_abs_deg_per_h", true},
      {"std_x", "day-3 residual std, inner axis", "residual_std_inner_arcsec",
       "residual_std_inner_arcsec", false, 8.64},
      {"std_y", "day-3 residual std, outer axis", "residual_std_outer_arcsec",
       "residual_std_outer_arcsec", false, 8.64},
      {"warmup_h", "warm-up settling time (warmup_h auto)", "warmup_h"},
  };
  return kAll;
}

// The metrics' coefficients, in Metrics()' order, and the paths
// ListModelCampaignValues extracts for them.
const HistoryExtractor& Extractor() {
  static const HistoryExtractor kExtractor = [] {
    std::vector<const HistoryCoefficient*> cs;
    for (const Metric& m : Metrics()) cs.push_back(FindHistoryCoefficient(m.coefficient));
    return HistoryExtractor(std::move(cs));
  }();
  return kExtractor;
}

std::optional<double> ParseNumber(const std::string& s) {
  double v = 0;
  auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || p != s.data() + s.size() || !std::isfinite(v)) return std::nullopt;
  return v;
}

core::Error BadParam(const std::string& message) {
  return core::Error{core::ErrorCode::kBadParam, message};
}

std::vector<std::string> SplitComma(const std::string& text) {
  std::vector<std::string> out;
  std::size_t pos = 0;
  while (pos <= text.size()) {
    std::size_t end = text.find(',', pos);
    if (end == std::string::npos) end = text.size();
    out.push_back(text.substr(pos, end - pos));
    pos = end + 1;
  }
  return out;
}

// Lower-case hex SHA-256 of `text`.
core::Result<std::string> Sha256Hex(const std::string& text) {
  std::array<unsigned char, EVP_MAX_MD_SIZE> md{};
  unsigned int len = 0;
  if (EVP_Digest(text.data(), text.size(), md.data(), &len, EVP_sha256(), nullptr) != 1) {
    return core::Error{core::ErrorCode::kCryptoFailed, "SHA-256 failed"};
  }
  static constexpr char kHex[] = "0123456789abcdef";
  std::string hex;
  hex.reserve(2 * len);
  for (unsigned int i = 0; i < len; ++i) {
    hex.push_back(kHex[md[i] >> 4]);
    hex.push_back(kHex[md[i] & 15]);
  }
  return hex;
}

json CapabilityJson(const core::Capability& c) {
  return {{"lower", c.has_lower ? Num(c.lower) : json(nullptr)},
          {"upper", c.has_upper ? Num(c.upper) : json(nullptr)},
          {"n", c.n},
          {"mean", Num(c.mean)},
          {"sigma_within", Num(c.sigma_within)},
          {"sigma_overall", Num(c.sigma_overall)},
          {"cp", Num(c.cp)},
          {"cpk", Num(c.cpk)},
          {"pp", Num(c.pp)},
          {"ppk", Num(c.ppk)},
          {"cpk_ci_low", Num(c.cpk_ci_low)},
          {"cpk_ci_high", Num(c.cpk_ci_high)},
          {"confidence", 1 - c.alpha}};
}

struct Point {
  const ModelCampaignValues* row;
  double value, se;
};

json MetricJson(const Metric& m, std::size_t mi, const std::vector<ModelCampaignValues>& rows,
                const std::vector<json>& values, const json& profile,
                const std::string& profile_source, const ModelSpcOptions& o) {
  std::vector<Point> pts;
  for (std::size_t i = 0; i < rows.size(); ++i) {
    if (auto vs = Extractor().Extract(values[i], mi)) pts.push_back({&rows[i], vs->value, vs->se});
  }
  json points = json::array();
  std::vector<double> x;
  x.reserve(pts.size());
  for (const Point& p : pts) {
    x.push_back(p.value);
    points.push_back({{"serial", p.row->serial},
                      {"run", p.row->run_id},
                      {"fit", p.row->fit_id},
                      {"t", Num(p.row->fit_from)},
                      {"value", Num(p.value)},
                      {"se", Num(p.se)}});
  }
  json out = {{"unit", Extractor().coefficient(mi).unit},
              {"label", m.label},
              {"points", std::move(points)},
              {"chart", nullptr},
              {"mr", nullptr},
              {"violations", json::array()},
              {"out_of_control", false},
              {"capability", nullptr},
              {"capability_reason", nullptr},
              {"limit", nullptr}};
  auto chart = core::ComputeImrChart(x);
  if (!chart) {
    out["error"] = ErrorObject(chart.error());
    out["capability_reason"] = "no control chart: " + chart.error().message;
    return out;
  }
  const core::ImrChart& c = *chart;
  out["chart"] = {{"n", c.n},
                  {"centre", Num(c.centre)},
                  {"sigma_within", Num(c.sigma_within)},
                  {"sigma_overall", Num(c.sigma_overall)},
                  {"lcl", Num(c.lcl)},
                  {"ucl", Num(c.ucl)}};
  json mr = json::array({nullptr});
  for (double v : c.mr) mr.push_back(Num(v));
  json above = json::array();
  for (int j : c.mr_above) above.push_back(j + 1);
  out["mr"] = {{"values", std::move(mr)},
               {"centre", Num(c.mr_bar)},
               {"ucl", Num(c.mr_ucl)},
               {"lcl", Num(c.mr_lcl)},
               {"above", std::move(above)}};
  auto rules = core::NelsonRules(x, c.centre, c.sigma_within, o.rules);
  bool ooc = false;
  if (rules) {
    for (const core::RuleViolation& v : *rules) {
      if (v.indices.empty()) continue;
      ooc = true;
      std::set<std::string> serials;
      json runs = json::array();
      for (int i : v.indices) {
        serials.insert(pts[static_cast<std::size_t>(i)].row->serial);
        runs.push_back(pts[static_cast<std::size_t>(i)].row->run_id);
      }
      out["violations"].push_back({{"rule", v.rule},
                                   {"name", v.name},
                                   {"indices", v.indices},
                                   {"serials", serials},
                                   {"runs", std::move(runs)}});
    }
  }
  out["out_of_control"] = ooc;

  // Capability against the profile's limit for the metric.
  if (m.limit == nullptr) {
    out["capability_reason"] = "no acceptance limit applies to this metric";
    return out;
  }
  std::optional<double> limit;
  std::string source = profile_source;
  if (profile.is_object() && profile.contains(m.limit) && profile[m.limit].is_number()) {
    limit = profile[m.limit].get<double>();
  } else if (m.default_limit > 0) {
    limit = m.default_limit;
    source = "default";
  }
  if (!limit || !std::isfinite(*limit)) {
    out["capability_reason"] = profile_source == "none"
                                   ? std::string("the model has no acceptance profile")
                                   : std::string("the profile sets no ") + m.limit;
    return out;
  }
  out["limit"] = {
      {"key", m.limit}, {"value", Num(*limit)}, {"source", source}, {"two_sided", m.two_sided}};
  auto cap = m.two_sided ? core::ComputeCapability(c, true, -*limit, true, *limit, o.alpha)
                         : core::ComputeCapability(c, false, 0, true, *limit, o.alpha);
  if (!cap) {
    out["capability_reason"] = cap.error().message;
    return out;
  }
  out["capability"] = CapabilityJson(*cap);
  return out;
}

}  // namespace

const std::vector<std::string>& ModelSpcMetricKeys() {
  static const std::vector<std::string> kKeys = [] {
    std::vector<std::string> k;
    for (const Metric& m : Metrics()) k.emplace_back(m.key);
    return k;
  }();
  return kKeys;
}

core::Result<ModelSpcOptions> ParseModelSpcQuery(const std::map<std::string, std::string>& query) {
  ModelSpcOptions o;
  const auto get = [&](const char* name) -> const std::string* {
    auto it = query.find(name);
    return it == query.end() || it->second.empty() ? nullptr : &it->second;
  };
  if (const std::string* m = get("metrics")) {
    o.metrics.clear();
    for (const std::string& k : SplitComma(*m)) {
      const auto& keys = ModelSpcMetricKeys();
      if (std::find(keys.begin(), keys.end(), k) == keys.end()) {
        return BadParam("metrics: unknown metric '" + k + "' (a0, b0, std_x, std_y, warmup_h)");
      }
      if (std::find(o.metrics.begin(), o.metrics.end(), k) == o.metrics.end()) {
        o.metrics.push_back(k);
      }
    }
  }
  for (const char* name : {"since", "until"}) {
    if (const std::string* s = get(name)) {
      auto v = ParseNumber(*s);
      if (!v) return BadParam(std::string(name) + ": expected Unix seconds");
      (std::string_view(name) == "since" ? o.since : o.until) = *v;
    }
  }
  if (o.since > o.until) return BadParam("since: after until");
  if (const std::string* r = get("rules")) {
    if (*r == "we") {
      o.rules = {1, 5, 6, 2};
    } else if (*r != "all") {
      for (const std::string& item : SplitComma(*r)) {
        int v = 0;
        auto [p, ec] = std::from_chars(item.data(), item.data() + item.size(), v);
        if (ec != std::errc() || p != item.data() + item.size() || v < 1 || v > 8) {
          return BadParam("rules: expected Nelson rule numbers 1-8, 'all' or 'we', got '" + item +
                          "'");
        }
        if (std::find(o.rules.begin(), o.rules.end(), v) == o.rules.end()) o.rules.push_back(v);
      }
    }
  }
  if (const std::string* a = get("alpha")) {
    auto v = ParseNumber(*a);
    if (!v || !(*v > 0 && *v < 1)) return BadParam("alpha: expected a number in (0, 1)");
    o.alpha = *v;
  }
  return o;
}

core::Result<json> ModelSpcJson(StoreReader& reader, std::string_view model,
                                const ModelSpcOptions& o) {
  auto models = reader.ListModels();
  if (!models) return models.error();
  const auto mit = std::find_if(models->begin(), models->end(),
                                [&](const ModelCount& m) { return m.model == model; });
  if (mit == models->end()) {
    return core::Error{core::ErrorCode::kNotFound, "no gyro of model '" + std::string(model) + "'"};
  }
  auto listed = reader.ListModelCampaignValues(model, o.since, o.until, Extractor().paths(),
                                               o.max_campaigns + 1);
  if (!listed) return listed.error();
  std::vector<ModelCampaignValues> all_rows = std::move(listed).value();
  const bool truncated = static_cast<int>(all_rows.size()) > o.max_campaigns;
  if (truncated) all_rows.resize(static_cast<std::size_t>(o.max_campaigns));
  const std::vector<ModelCampaignValues>* rows = &all_rows;

  json profile = nullptr;
  std::string profile_text;
  std::string profile_source = "none";
  if (auto p = reader.GetProfile(model); p) {
    profile_text = p->limits_json;
    profile = ParseOr(p->limits_json, json());
    profile_source = "profile";
  } else if (p.error().code != core::ErrorCode::kNotFound) {
    return p.error();
  }

  std::vector<json> values;
  values.reserve(rows->size());
  std::string hashed = "profile:" + profile_text + "\n";
  std::set<std::string> serials;
  for (const ModelCampaignValues& r : *rows) {
    values.push_back(ParseOr(r.values_json, json()));
    serials.insert(r.serial);
    hashed += std::to_string(r.run_id) + " " + std::to_string(r.fit_id) + " " + r.serial + " " +
              r.values_json + "\n";
  }
  auto sha = Sha256Hex(hashed);
  if (!sha) return sha.error();

  json metrics = json::object();
  bool ooc = false;
  for (const std::string& key : o.metrics) {
    const auto& all = Metrics();
    const auto it =
        std::find_if(all.begin(), all.end(), [&](const Metric& m) { return key == m.key; });
    if (it == all.end()) continue;  // ParseModelSpcQuery rejects these
    const std::size_t mi = static_cast<std::size_t>(it - all.begin());
    json mj = MetricJson(*it, mi, *rows, values, profile, profile_source, o);
    ooc = ooc || mj["out_of_control"].get<bool>();
    metrics[key] = std::move(mj);
  }
  json rules = json::array();
  if (o.rules.empty()) {
    for (int r = 1; r <= 8; ++r) rules.push_back(r);
  } else {
    rules = o.rules;
  }
  return json{{"model", std::string(model)},
              {"since", std::isfinite(o.since) ? Num(o.since) : json(nullptr)},
              {"until", std::isfinite(o.until) ? Num(o.until) : json(nullptr)},
              {"campaigns", rows->size()},
              {"truncated", truncated},
              {"gyros", serials.size()},
              {"out_of_control", ooc},
              {"profile", {{"source", profile_source}, {"limits", profile}}},
              {"analysis",
               {{"software_version", SERVODRIFT_VERSION},
                {"inputs_sha256", *sha},
                {"rules", std::move(rules)},
                {"alpha", o.alpha}}},
              {"metrics", std::move(metrics)}};
}

core::Result<json> ModelsJson(StoreReader& reader) {
  auto models = reader.ListModels();
  if (!models) return models.error();
  json out = json::array();
  for (const ModelCount& m : *models) {
    out.push_back({{"model", m.model},
                   {"gyros", m.gyros},
                   {"campaigns", m.campaigns},
                   {"has_profile", m.has_profile}});
  }
  return json{{"models", std::move(out)}};
}

std::string ModelSpcSvg(const json& metric, std::string_view title) {
  const json* chart = metric.contains("chart") ? &metric["chart"] : nullptr;
  if (chart == nullptr || !chart->is_object()) return "";
  const json& pts = metric["points"];
  const auto num = [](const json& j) { return j.is_number() ? j.get<double>() : std::nan(""); };
  std::vector<double> xs, ys, mrs, fired_y(pts.size(), std::nan(""));
  for (std::size_t i = 0; i < pts.size(); ++i) {
    xs.push_back(static_cast<double>(i + 1));
    ys.push_back(num(pts[i]["value"]));
  }
  for (const json& v : metric["violations"]) {
    for (const json& i : v["indices"]) {
      if (!i.is_number_integer() || i.get<std::int64_t>() < 0) continue;
      const auto k = static_cast<std::size_t>(i.get<std::int64_t>());
      if (k < ys.size()) fired_y[k] = ys[k];
    }
  }
  const json& mr = metric["mr"];
  for (const json& v : mr["values"]) mrs.push_back(num(v));
  const std::string unit = metric.value("unit", "");
  svg::Panel ind;
  ind.x_label = "campaign (model order)";
  ind.y_label = metric.value("label", "") + " (" + unit + ")";
  ind.lines.push_back({xs, ys, "#1f4e9c", 1, false, true});
  svg::Line fired{xs, fired_y, "#c0262d", 0, false, true};
  ind.lines.push_back(fired);
  ind.h_rules.push_back({num((*chart)["centre"]), "#555", false, "x̄"});
  ind.h_rules.push_back({num((*chart)["ucl"]), "#c0262d", true, "UCL"});
  ind.h_rules.push_back({num((*chart)["lcl"]), "#c0262d", true, "LCL"});
  if (metric["limit"].is_object()) {
    const double l = num(metric["limit"]["value"]);
    ind.h_rules.push_back({l, "#2a7d2a", true, "limit"});
    if (metric["limit"].value("two_sided", false)) {
      ind.h_rules.push_back({-l, "#2a7d2a", true, "−limit"});
    }
  }
  ind.legend = {{"#1f4e9c", "campaign value"},
                {"#c0262d", "rule fired / ±3σ̂ limits", true},
                {"#2a7d2a", "acceptance limit", true}};
  svg::Panel mrp;
  mrp.x_label = "campaign (model order)";
  mrp.y_label = "moving range (" + unit + ")";
  mrp.lines.push_back({xs, mrs, "#1f4e9c", 1, false, true});
  mrp.h_rules.push_back({num(mr["centre"]), "#555", false, "MR̄"});
  mrp.h_rules.push_back({num(mr["ucl"]), "#c0262d", true, "UCL"});
  const svg::Panel panels[] = {ind, mrp};
  return svg::Render(panels, title, 720, 220);
}

}  // namespace servodrift::server
