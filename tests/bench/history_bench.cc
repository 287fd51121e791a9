// Benchmark of the gyro history (GET /api/v1/gyros/{serial}/history,
// server/api/gyro_history.cc; target ≤ 50 ms for 100 campaigns): a file
// database (temp directory, SERVODRIFT_BENCH_TMPDIR overrides) holding one
// gyro with 100 finished runs, each with a real stored fit JSON (a 3-day
// 1 Hz simulated campaign through core::RunCampaign and CampaignToJson,
// ~34 KB, its drift values varied per run), optionally with two rolling
// day-k results per run as in-run estimates. Each iteration builds the
// answer on a StoreReader and serialises it, as the handler does.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <memory>
#include <random>
#include <stdexcept>
#include <string>

#include "api/gyro_history.h"
#include "core/campaign.h"
#include "core/simulator.h"
#include "reports/fit_format.h"
#include "reports/model_spc.h"
#include "storage/store.h"
#include "support/temp_dir.h"

namespace {

using nlohmann::json;
using servodrift::server::GyroHistoryJson;
using servodrift::server::Store;
using servodrift::server::StoreReader;

constexpr int kCampaigns = 100;
constexpr double kDay = 86400.0;

template <typename T>
T Check(servodrift::core::Result<T> r) {
  if (!r.ok())
    throw std::runtime_error(std::string(servodrift::core::ErrorCodeName(r.error().code)) + ": " +
                             r.error().message);
  return std::move(r).value();
}

servodrift::server::RunSpec Spec(std::string serial, std::string table) {
  servodrift::server::RunSpec spec;
  spec.gyro_serial = std::move(serial);
  spec.table_name = std::move(table);
  return spec;
}

// One real campaign result as the window fit stores it.
const json& RealFitJson() {
  static const json j = [] {
    servodrift::core::SamplingOptions sampling;
    sampling.days = 3;
    sampling.rate_hz = 1;
    sampling.noise_x_arcsec = 2.0;
    sampling.noise_y_arcsec = 7.45;
    sampling.seed = 1;
    servodrift::core::ModelFormOptions model;
    model.t0_unix_s = sampling.start_unix_s;
    auto series = Check(servodrift::core::SimulateModelForm(sampling, model));
    servodrift::core::CampaignOptions options;
    auto result = Check(servodrift::core::RunCampaign(series, options));
    return servodrift::server::CampaignToJson(result, options);
  }();
  return j;
}

// Stores window `key` of run `run_id`: the real fit with a0 and b0 moved by
// N(0, 0.01 °/h), fitted on [from, from + 1 d], evaluated on the next day.
void SaveFit(Store& store, std::int64_t run_id, const std::string& key, double from,
             std::mt19937_64& rng) {
  std::normal_distribution<double> z(0.0, 1.0);
  json r = RealFitJson();
  r["drift"]["a0_deg_per_h"] = r["drift"]["a0_deg_per_h"].get<double>() + 0.01 * z(rng);
  r["drift"]["b0_deg_per_h"] = r["drift"]["b0_deg_per_h"].get<double>() + 0.01 * z(rng);
  servodrift::server::WindowResultSpec w;
  w.fit.run_id = run_id;
  w.fit.method = "refined";
  w.fit.trigger = "schedule";
  w.fit.fit_from = from;
  w.fit.fit_to = from + kDay;
  w.fit.eval_from = from + kDay;
  w.fit.eval_to = from + 2 * kDay;
  w.fit.result_json = r.dump();
  w.window_key = key;
  Check(store.SaveWindowResult(w));
}

// A database with one gyro of kCampaigns finished runs; `rolling`: two
// day-k results per run besides the campaign one. Made once per process.
std::string MakeDatabase(bool rolling) {
  static servodrift::test_support::TempDir dir("servodrift_bench_", "SERVODRIFT_BENCH_TMPDIR");
  const std::string path = dir.file(rolling ? "history_rolling.db" : "history.db");
  if (std::filesystem::exists(path)) return path;
  auto store = Check(Store::Open(path));
  Check(store->CreateTable("T1", 40.0));
  std::mt19937_64 rng(5);
  for (int i = 0; i < kCampaigns; ++i) {
    const auto run = Check(store->CreateRun(Spec("ESG-BENCH", "T1")));
    Check(store->FinishRun(run.id));
    const double t = 1.75e9 + 7.0 * kDay * i;
    SaveFit(*store, run.id, "campaign", t + kDay, rng);
    if (rolling) {
      SaveFit(*store, run.id, "day-1", t + kDay, rng);
      SaveFit(*store, run.id, "day-2", t + 2 * kDay, rng);
    }
  }
  return path;
}

void HistoryBench(benchmark::State& state, bool rolling) {
  const std::string path = MakeDatabase(rolling);
  auto reader = Check(StoreReader::Open(path));
  const servodrift::server::GyroHistoryOptions options;
  std::size_t bytes = 0;
  for (auto _ : state) {
    auto h = GyroHistoryJson(*reader, "ESG-BENCH", options);
    if (!h.ok()) {
      state.SkipWithError(h.error().message.c_str());
      break;
    }
    const std::string body = h->dump();
    bytes = body.size();
    benchmark::DoNotOptimize(body.data());
  }
  state.counters["campaigns"] = kCampaigns;
  state.counters["answer_bytes"] = static_cast<double>(bytes);
}

void BM_GyroHistory100(benchmark::State& state) { HistoryBench(state, false); }
void BM_GyroHistory100Rolling(benchmark::State& state) { HistoryBench(state, true); }

BENCHMARK(BM_GyroHistory100)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_GyroHistory100Rolling)->Unit(benchmark::kMillisecond);

// The fleet control charts of a model (GET /api/v1/models/{model}/spc,
// reports/model_spc.cc; target ≤ 200 ms for 1,000 campaigns): 1,000
// finished runs of 50 gyros of one model, each with the real ~34 KB stored
// fit (a0, b0 varied), and a profile. Each iteration runs the store query
// (values extracted inside SQLite), the four I-MR charts, the eight rules,
// capability, and serialises the answer.
constexpr int kFleetCampaigns = 1000;

std::string MakeFleetDatabase() {
  static servodrift::test_support::TempDir dir("servodrift_bench_", "SERVODRIFT_BENCH_TMPDIR");
  const std::string path = dir.file("fleet.db");
  if (std::filesystem::exists(path)) return path;
  auto store = Check(Store::Open(path));
  Check(store->CreateTable("T1", 40.0));
  Check(store->SetProfile("ESG-FLEET", R"({"a0_abs_deg_per_h": 0.5, "b0_abs_deg_per_h": 0.5})"));
  std::mt19937_64 rng(7);
  for (int i = 0; i < kFleetCampaigns; ++i) {
    auto spec = Spec("FLEET-" + std::to_string(i % 50), "T1");
    spec.gyro_model = "ESG-FLEET";
    const auto run = Check(store->CreateRun(spec));
    Check(store->FinishRun(run.id));
    const double t = 1.75e9 + 0.5 * kDay * i;
    SaveFit(*store, run.id, "campaign", t, rng);
  }
  return path;
}

void BM_ModelSpc1000(benchmark::State& state) {
  const std::string path = MakeFleetDatabase();
  auto reader = Check(StoreReader::Open(path));
  const servodrift::server::ModelSpcOptions options;
  std::size_t bytes = 0;
  std::size_t campaigns = 0;
  for (auto _ : state) {
    auto h = servodrift::server::ModelSpcJson(*reader, "ESG-FLEET", options);
    if (!h.ok()) {
      state.SkipWithError(h.error().message.c_str());
      break;
    }
    campaigns = (*h)["campaigns"].get<std::size_t>();
    const std::string body = h->dump();
    bytes = body.size();
    benchmark::DoNotOptimize(body.data());
  }
  state.counters["campaigns"] = static_cast<double>(campaigns);
  state.counters["answer_bytes"] = static_cast<double>(bytes);
}

BENCHMARK(BM_ModelSpc1000)->Unit(benchmark::kMillisecond);

}  // namespace
