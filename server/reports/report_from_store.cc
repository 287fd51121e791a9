// Acceptance reports from the store (see reports/report_from_store.h).
#include "reports/report_from_store.h"

#include <openssl/evp.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <map>
#include <memory>
#include <set>
#include <span>
#include <string_view>
#include <tuple>
#include <utility>

#include "reports/aging_limits.h"
#include "reports/model_spc.h"
#include "reports/report_builder.h"
#include "reports/time_zone.h"
#include "wire/json_util.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

json ParseOrNull(const std::string& text) { return ParseOr(text, nullptr); }

void PutLe64(unsigned char* out, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) out[i] = static_cast<unsigned char>(v >> (8 * i));
}

// Loads runs once per report.
class RunCache {
 public:
  explicit RunCache(StoreReader& r) : reader_(r) {}
  core::Result<const RunInfo*> Get(std::int64_t id) {
    auto it = runs_.find(id);
    if (it == runs_.end()) {
      auto run = reader_.GetRun(id);
      if (!run) return run.error();
      it = runs_.emplace(id, std::move(run).value()).first;
    }
    return &it->second;
  }

 private:
  StoreReader& reader_;
  std::map<std::int64_t, RunInfo> runs_;
};

core::Result<ReportCampaign> Campaign(StoreReader& reader, const RunInfo& run, FitRecord fit) {
  ReportCampaign c;
  c.run = run;
  auto hash = SamplesSha256(reader, run.id, TimeRange{fit.fit_from, fit.eval_to});
  if (!hash) return hash.error();
  c.samples_sha256 = std::move(hash).value();
  const std::int64_t run_ids[] = {run.id};
  auto signoff = CurrentSignoffs(reader, run_ids);
  if (!signoff) return signoff.error();
  if (!signoff->empty()) c.signoff = signoff->begin()->second;
  auto history = reader.ListEarlierCampaigns(run.gyro_id, run.id);
  if (!history) return history.error();
  c.history = std::move(history).value();
  // The gyro model's aging alarm limits for the history section.
  if (!run.gyro_model.empty()) {
    if (auto profile = reader.GetProfile(run.gyro_model); profile) {
      auto aging = ProfileAgingLimits(profile->limits_json);
      if (!aging) return aging.error();
      c.aging_limits = std::move(aging).value();
    } else if (profile.error().code != core::ErrorCode::kNotFound) {
      return profile.error();
    }
  }
  // The figures are stored apart (series_json); the builder reads them from
  // the fit's JSON.
  auto series = reader.GetFitSeries(fit.id);
  if (!series) return series.error();
  json merged = json::parse(fit.result_json, nullptr, false);
  const json figures = json::parse(*series, nullptr, false);
  if (merged.is_object() && figures.is_object()) {
    merged.update(figures);
    fit.result_json = merged.dump(-1, ' ', false, json::error_handler_t::replace);
  }
  c.fit = std::move(fit);
  return c;
}

json NotEvaluated(const RunInfo& run, const FitRecord& fit) {
  const json r = ParseOrNull(fit.result_json);
  return {
      {"run_id", run.id},
      {"serial", run.gyro_serial},
      {"fit_id", fit.id},
      {"status", fit.status},
      {"created_at", Num(fit.created_at)},
      {"coverage",
       {{"fit", At(r, {"fit_window", "coverage"})}, {"eval", At(r, {"eval_window", "coverage"})}}},
      {"error", At(r, {"error"})}};
}

struct Collected {
  std::vector<ReportCampaign> campaigns;
  std::vector<std::tuple<std::string, std::int64_t, std::int64_t, json>> skipped;
  double since = 0, until = 0;
};

core::Result<Collected> CollectRange(StoreReader& reader, const ReportRequest& req) {
  Collected out;
  out.since = req.since;
  out.until = req.until;
  auto fits = reader.ListCampaignResultsCreated(req.since, req.until);
  if (!fits) return fits.error();
  if (req.since_open && !fits->empty()) {
    out.since = fits->front().created_at;
    for (const FitRecord& fit : *fits) out.since = std::min(out.since, fit.created_at);
  }
  RunCache runs(reader);
  for (FitRecord& fit : fits.value()) {
    auto run = runs.Get(fit.run_id);
    if (!run) return run.error();
    if (fit.status != "ok") {
      out.skipped.emplace_back((*run)->gyro_serial, (*run)->id, fit.id, NotEvaluated(**run, fit));
      continue;
    }
    auto c = Campaign(reader, **run, std::move(fit));
    if (!c) return c.error();
    out.campaigns.push_back(std::move(c).value());
  }
  return out;
}

core::Result<Collected> CollectRun(StoreReader& reader, std::int64_t run_id) {
  auto run = reader.GetRun(run_id);
  if (!run) return run.error();
  auto results = reader.ListWindowResults(run_id);
  if (!results) return results.error();
  const auto it = std::find_if(results->begin(), results->end(), [](const WindowResult& w) {
    return w.window_key == kCampaignWindowKey;
  });
  const std::string name = "run " + std::to_string(run_id);
  if (it == results->end()) {
    return core::Error{core::ErrorCode::kNotFound, name + " has no evaluated campaign yet"};
  }
  if (it->status != "ok") {
    return core::Error{core::ErrorCode::kNotFound,
                       name + " has no evaluated campaign: its campaign window is " + it->status};
  }
  auto fit = reader.GetFit(it->fit_id);
  if (!fit) return fit.error();
  Collected out;
  out.since = out.until = fit->created_at;
  auto c = Campaign(reader, *run, std::move(fit).value());
  if (!c) return c.error();
  out.campaigns.push_back(std::move(c).value());
  return out;
}

// The report's "notes": a run report's every note, else the notes in
// [since, until) of the runs not deleted, each with its gyro's serial.
core::Result<json> ReportNotes(StoreReader& reader, const ReportRequest& req, double since,
                               double until) {
  auto notes =
      req.kind == "run" ? reader.ListNotes(*req.run_id) : reader.ListNotesBetween(since, until);
  if (!notes) return notes.error();
  std::map<std::int64_t, std::string> serials;
  json out = json::array();
  for (const NoteRecord& n : *notes) {
    auto it = serials.find(n.run_id);
    if (it == serials.end()) {
      auto run = reader.GetRun(n.run_id);
      if (!run) return run.error();
      it = serials.emplace(n.run_id, run->gyro_serial).first;
    }
    out.push_back({{"id", n.id},
                   {"run_id", n.run_id},
                   {"serial", it->second},
                   {"t_from", Num(n.t_from_s)},
                   {"t_to", Num(n.t_to_s)},
                   {"text", n.text},
                   {"author", n.author},
                   {"created_at", Num(n.created_at)}});
  }
  return out;
}

core::Result<ReportSpec> Make(StoreReader& reader, const ReportRequest& req) {
  auto collected = req.kind == "run" ? CollectRun(reader, *req.run_id) : CollectRange(reader, req);
  if (!collected) return collected.error();
  Collected c = std::move(collected).value();
  ReportMeta meta;
  meta.software_version = SERVODRIFT_VERSION;
  meta.generated_at = req.generated_at;
  meta.since = c.since;
  meta.until = c.until;
  meta.kind = req.kind;
  meta.since_open = req.kind != "run" && req.since_open;
  meta.figure_points = req.figure_points;
  meta.timezone = req.timezone;
  json report = BuildReport(meta, c.campaigns);
  std::sort(c.skipped.begin(), c.skipped.end(), [](const auto& a, const auto& b) {
    return std::tie(std::get<0>(a), std::get<1>(a), std::get<2>(a)) <
           std::tie(std::get<0>(b), std::get<1>(b), std::get<2>(b));
  });
  // A period report's fleet control charts: each gyro model of its
  // campaigns, over every campaign of the model with fit_from < until
  // (reports/model_spc.h); the out-of-control models in the summary.
  if (req.kind != "run") {
    std::set<std::string> model_names;
    for (const ReportCampaign& rc : c.campaigns) {
      if (!rc.run.gyro_model.empty()) model_names.insert(rc.run.gyro_model);
    }
    json models = json::array();
    json ooc = json::array();
    ModelSpcOptions spc;
    spc.until = c.until;
    for (const std::string& m : model_names) {
      auto mj = ModelSpcJson(reader, m, spc);
      if (!mj) return mj.error();
      if ((*mj)["out_of_control"].get<bool>()) ooc.push_back(m);
      models.push_back(std::move(mj).value());
    }
    report["summary"]["out_of_control_models"] = std::move(ooc);
    report["models"] = std::move(models);
  }
  json skipped = json::array();
  for (auto& s : c.skipped) skipped.push_back(std::move(std::get<3>(s)));
  report["summary"]["not_evaluated"] = skipped.size();
  report["not_evaluated"] = std::move(skipped);
  auto notes = ReportNotes(reader, req, c.since, c.until);
  if (!notes) return notes.error();
  report["summary"]["notes"] = notes->size();
  report["notes"] = std::move(notes).value();

  ReportSpec spec;
  spec.since = c.since;
  spec.until = c.until;
  spec.kind = req.kind;
  spec.run_id = req.kind == "run" ? req.run_id : std::nullopt;
  spec.html = RenderReportHtml(report);
  spec.json = report.dump(-1, ' ', false, json::error_handler_t::replace);
  return spec;
}

}  // namespace

core::Result<std::string> SamplesSha256(StoreReader& reader, std::int64_t run_id,
                                        const TimeRange& range) {
  const std::unique_ptr<EVP_MD_CTX, decltype(&EVP_MD_CTX_free)> ctx(EVP_MD_CTX_new(),
                                                                    &EVP_MD_CTX_free);
  if (!ctx || EVP_DigestInit_ex(ctx.get(), EVP_sha256(), nullptr) != 1) {
    return core::Error{core::ErrorCode::kCryptoFailed, "cannot initialise SHA-256"};
  }
  bool ok = true;
  std::vector<unsigned char> buf;
  auto n = reader.ReadSamples(run_id, range, [&](std::span<const Sample> block) {
    buf.resize(block.size() * 24);
    unsigned char* p = buf.data();
    for (const Sample& s : block) {
      PutLe64(p, static_cast<std::uint64_t>(TimeKeyUs(s.t_s)));
      PutLe64(p + 8, std::bit_cast<std::uint64_t>(s.theta_x_deg));
      PutLe64(p + 16, std::bit_cast<std::uint64_t>(s.theta_y_deg));
      p += 24;
    }
    ok = EVP_DigestUpdate(ctx.get(), buf.data(), buf.size()) == 1;
    return ok;
  });
  if (!n) return n.error();
  std::array<unsigned char, EVP_MAX_MD_SIZE> md{};
  unsigned int len = 0;
  if (!ok || EVP_DigestFinal_ex(ctx.get(), md.data(), &len) != 1) {
    return core::Error{core::ErrorCode::kCryptoFailed, "SHA-256 failed"};
  }
  static constexpr char kHex[] = "0123456789abcdef";
  std::string hex;
  hex.reserve(2 * len);
  for (unsigned int i = 0; i < len; ++i) {
    hex.push_back(kHex[md[i] >> 4]);
    hex.push_back(kHex[md[i] & 0xF]);
  }
  return hex;
}

core::Result<ReportSpec> MakeReport(StoreReader& reader, const ReportRequest& req) {
  if (req.kind != "nightly" && req.kind != "on_demand" && req.kind != "run") {
    return core::Error{core::ErrorCode::kInvalidArgument, "unknown report kind '" + req.kind + "'"};
  }
  if (req.kind == "run") {
    if (!req.run_id)
      return core::Error{core::ErrorCode::kInvalidArgument, "a run report needs a run_id"};
  } else if (!std::isfinite(req.since) || !std::isfinite(req.until) || req.since > req.until) {
    return core::Error{core::ErrorCode::kInvalidArgument,
                       "since and until must be finite with since <= until"};
  }
  if (auto why = TimeZoneNameProblem(req.timezone)) {
    return core::Error{core::ErrorCode::kInvalidArgument, "timezone: " + *why};
  }
  // One snapshot for every read (unless the caller already holds one).
  Database& db = reader.db();
  std::optional<Transaction> tx;
  if (!db.InTransaction()) {
    auto t = db.Begin(/*immediate=*/false);
    if (!t) return t.error();
    tx.emplace(std::move(t).value());
  }
  core::Result<ReportSpec> out = Make(reader, req);
  // Read-only: COMMIT just ends the snapshot (a ROLLBACK would also fire the
  // writer connection's rollback hook for ":memory:").
  if (tx) {
    auto c = tx->Commit();
    if (!c && out) return c.error();
  }
  return out;
}

core::Result<std::optional<double>> LastNightlyUntil(StoreReader& reader) {
  return reader.LastNightlyReportUntil();
}

core::Result<std::vector<ReportListItem>> ListReportSummaries(StoreReader& reader, int limit) {
  auto rows = reader.ListReportSummaries(limit);
  if (!rows) return rows.error();
  std::vector<ReportListItem> out;
  out.reserve(rows->size());
  for (ReportSummaryRow& row : rows.value()) {
    ReportListItem item;
    item.record = std::move(row.record);
    item.summary = row.summary_json ? ParseOrNull(*row.summary_json) : json(nullptr);
    out.push_back(std::move(item));
  }
  return out;
}

}  // namespace servodrift::server
